/*
 * ftk_simulation_api.h - the simulators of flatrack's C core, for a host
 * computer: the unicycle plant, the sampled closed loop (ftk_simulate, the
 * loop of flatrack.simulation.sampled.simulate_sampled), the continuous closed
 * loop (ftk_continuous_rhs, ftk_continuous_solve: flatrack.simulation.continuous),
 * the multi-threaded batch (ftk_simulate_batch) and the sensor-in-the-loop
 * multi-rate loop (ftk_simulate_sensing, ftk_simulate_sensing_batch:
 * flatrack.simulation.sensing), each with the same results as its Python twin
 * to rounding.
 *
 * It builds on the microcontroller API (ftk_controller_api.h, included here,
 * whose conventions hold for this header too). Its sources are src/ftk_sim.c,
 * src/ftk_continuous.c, src/ftk_sensing.c, src/ftk_estimators.c and, for the
 * two batch functions, src/ftk_batch.c (POSIX threads, or -DFTK_NO_THREADS).
 *
 * The header is valid C99 and C++.
 */
#ifndef FTK_SIMULATION_API_H
#define FTK_SIMULATION_API_H

#include <stddef.h>

#include "ftk_controller_api.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Largest number of worker threads of ftk_simulate_batch and ftk_simulate_sensing_batch. */
#define FTK_MAX_THREADS 64

/** Largest number of RK4 steps per sample (ftk_sim_settings.substeps,
 *  ftk_sensing_config.substeps, ftk_unicycle_rk4); the limit of simulation.substeps
 *  in Python scenario files too (tests/test_c_api.py checks that they agree). */
#define FTK_MAX_SUBSTEPS 1000

/** Largest magnitude of a number the sensing configuration may hold where no range is stated
 *  (flatrack.core.numbers.MAX_MAGNITUDE; the soft-iron entries). */
#define FTK_MAX_MAGNITUDE 1e9

/** Largest condition number of the soft-iron matrix (ftk_sensor_suite.mag_soft_iron):
 *  flatrack.simulation.sensing.config.SOFT_IRON_MAX_CONDITION; ftk_sensing_check refuses a
 *  larger one (or a singular one) with FTK_ERR_RANGE. */
#define FTK_SOFT_IRON_MAX_CONDITION 1e6

/** Longest sensor latency and actuator delay, s (the range of the `latency_s` and
 *  `actuator_delay_s` keys in flatrack.core.parameters): they size look-backs and queues. */
#define FTK_MAX_LATENCY_S 10.0

/* ------------------------------------------------------------------ plant and simulator */

/** Robot posture plus speed state. */
typedef struct ftk_initial {
    ftk_real x;      /**< m */
    ftk_real y;      /**< m */
    ftk_real theta;  /**< rad, CCW */
    ftk_real u;      /**< initial speed state, m/s (clamped like ftk_reset) */
} ftk_initial;

/**
 * Advance the unicycle x' = v cos th, y' = v sin th, th' = omega with
 * constant (v, omega) by dt (s) using substeps RK4 steps: the plant step of the
 * simulators, that of flatrack.simulation.plants.rk4_unicycle to rounding (the
 * stage headings are reached by small-angle rotations of (cos, sin) when
 * |omega dt / substeps| <= 1/32). pose = {x, y, theta} in m, m, rad, updated in place.
 *
 * @return FTK_OK; FTK_ERR_RANGE unless 1 <= substeps <= FTK_MAX_SUBSTEPS;
 *         FTK_ERR_OVERFLOW if the pose overflows; FTK_ERR_NULL or
 *         FTK_ERR_NONFINITE for bad inputs. On an error pose is unchanged.
 */
ftk_status ftk_unicycle_rk4(ftk_real *pose, ftk_real v, ftk_real omega, ftk_real dt, int substeps);

/** Sampled-simulation settings (flatrack.simulation.scenario.SimulationSettings, sampled mode). */
typedef struct ftk_sim_settings {
    ftk_real duration;  /**< horizon, s, finite, > 0 */
    ftk_real rate_hz;   /**< controller rate, Hz, finite, > 0 */
    int substeps;       /**< RK4 steps per sample, 1..FTK_MAX_SUBSTEPS */
} ftk_sim_settings;

/** Columns of one output row of ftk_simulate (all SI; flags as 0 or 1). */
enum ftk_sample_column {
    FTK_COL_T = 0,          /**< time, s */
    FTK_COL_X,              /**< m */
    FTK_COL_Y,              /**< m */
    FTK_COL_THETA,          /**< rad (unwrapped) */
    FTK_COL_U,              /**< speed state, m/s */
    FTK_COL_REF,            /**< 6 columns: p_d, p_d', p_d'' (layout of ftk_reference_point) */
    FTK_COL_V = FTK_COL_REF + 6, /**< m/s */
    FTK_COL_OMEGA,          /**< rad/s */
    FTK_COL_A_T,            /**< m/s^2 */
    FTK_COL_A_X,            /**< m/s^2 */
    FTK_COL_A_Y,            /**< m/s^2 */
    FTK_COL_SATURATED,      /**< 0 or 1 */
    FTK_COL_NEAR_SINGULAR,  /**< 0 or 1 */
    FTK_COL_LIMITS,         /**< FTK_LIMIT_* bits of the command, as a number (0..31) */
    FTK_COL_E_X,            /**< tracking error x - x_d, m */
    FTK_COL_E_Y,            /**< tracking error y - y_d, m */
    FTK_COL_WHEEL_LEFT,     /**< (v - omega d / 2) / r, rad/s */
    FTK_COL_WHEEL_RIGHT,    /**< (v + omega d / 2) / r, rad/s */
    FTK_SAMPLE_WIDTH        /**< number of columns */
};

/**
 * Tracking metrics of a run (flatrack.core.metrics.tracking_metrics), from
 * the error e = p - p_d on the run's time grid: integrals by the trapezoid
 * rule, a flag's time counting each sample for the interval after it, the
 * steady state being the samples with t >= t_last - window - 1e-12.
 */
typedef struct ftk_tracking_metrics {
    ftk_real max_deviation_m;            /**< max |e| */
    ftk_real settling_time_s;            /**< first time after which |e| stays within the band; -1: never */
    ftk_real steady_state_mean_error_m;  /**< mean |e| over the steady state */
    ftk_real rms_error_m;                /**< sqrt(integral |e|^2 / duration) (|e| at t_0 for a zero duration) */
    ftk_real iae_m_s;                    /**< integral |e| */
    ftk_real ise_m2_s;                   /**< integral |e|^2 */
    ftk_real final_error_m;              /**< |e| at the last sample */
    ftk_real peak_radial_accel_m_s2;     /**< max |v omega| of the command */
    ftk_real mean_radial_accel_m_s2;     /**< mean |v omega| */
    ftk_real control_effort_m2_s3;       /**< integral a_x^2 + a_y^2 */
    ftk_real time_saturated_s;           /**< some limit active */
    ftk_real time_near_singular_s;       /**< the speed state in the singular set */
    ftk_real duration_s;                 /**< t_last - t_0 */
} ftk_tracking_metrics;

/**
 * The tracking metrics of n_rows rows of ftk_simulate (n_rows >= 1, times
 * increasing), with the settling band (m, >= 0) and the steady-state window
 * (s, >= 0). On an error out is zeros.
 */
ftk_status ftk_sample_metrics(const ftk_real *rows, size_t n_rows, ftk_real settling_band_m,
                              ftk_real steady_state_window_s, ftk_tracking_metrics *out);

/** Bit of the flags of ftk_simulate_metrics next to the FTK_LIMIT_* bits: the speed state is near singular. */
#define FTK_FLAG_NEAR_SINGULAR 32u

/**
 * ftk_simulate (every row into out, which must hold them) that also gives the
 * rows' tracking metrics (those of ftk_sample_metrics), computed as the rows
 * are written, and (flags, if not NULL, capacity bytes) one byte per row: the
 * command's FTK_LIMIT_* bits, with FTK_FLAG_NEAR_SINGULAR. On an error
 * metrics is zeros.
 */
ftk_status ftk_simulate_metrics(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sim_settings *sim,
                                const ftk_initial *initial, ftk_real *out, size_t capacity, ftk_real settling_band_m,
                                ftk_real steady_state_window_s, unsigned char *flags, ftk_tracking_metrics *metrics);

/**
 * Number of output rows of a sampled run: round(duration * rate_hz) + 1
 * (round half to even), or 0 if the settings are invalid.
 */
size_t ftk_sim_sample_count(const ftk_sim_settings *sim);

/**
 * Sampled closed-loop simulation (flatrack.simulation.sampled.simulate_sampled; the same
 * results to rounding, see ftk_law and ftk_unicycle_rk4).
 *
 * Sample k is at t_k = k * (1 / rate_hz), k = 0..N, N = round(duration * rate_hz).
 * At every sample the controller is stepped with the exact pose; for k < N the
 * plant is integrated over one sample with (v, omega) held.
 *
 * @param out       capacity rows of FTK_SAMPLE_WIDTH values (row-major), or NULL
 * @param capacity  rows available in out (ignored if out is NULL)
 * @param final     receives the state (x, y, theta, u) at t_N (may be NULL)
 * @param max_error receives max_k |p - p_d| in m (may be NULL)
 * @return FTK_OK, or an error: FTK_ERR_CAPACITY if out is too small,
 *         FTK_ERR_OVERFLOW if the simulated state overflows, FTK_ERR_REFERENCE,
 *         or a rejected input. (A law's FTK_FALLBACK is applied and the run
 *         goes on, as in the Python reference; it is not reported.) On an
 *         error final and max_error are zero and the rows of out from the
 *         failing sample on are not written.
 */
ftk_status ftk_simulate(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sim_settings *sim,
                        const ftk_initial *initial, ftk_real *out, size_t capacity, ftk_initial *final,
                        ftk_real *max_error);

/* ------------------------------------------------------------------ continuous closed loop
 * (src/ftk_continuous.c; flatrack.simulation.continuous). The closed loop of the paper's law and
 * the unicycle as one ODE in s = (x, y, theta, u, ix, iy) (m, m, rad, m/s, m s, m s): its
 * right-hand side, for an integrator the caller runs, and DOP853 on it. */

/** Number of components of the state of the continuous closed loop. */
#define FTK_CONTINUOUS_STATES 6

/** A count of right-hand-side evaluations and its limit (the caller owns it; set used = 0). */
typedef struct ftk_eval_budget {
    size_t used;   /**< evaluations so far */
    size_t limit;  /**< evaluations allowed */
} ftk_eval_budget;

/**
 * Right-hand side of the continuous closed loop at time t (s):
 * ds = (v cos theta, v sin theta, omega, u_dot, dix, diy), with (v, omega, u_dot) of ftk_law on
 * the exact pose, the speed state u and the integral (ix, iy), and the reference of traj at t.
 * For PID gains (ki != 0) the integral follows the continuous form of the anti-windup rule
 * (flatrack.core.law; the limit of ftk_step's sampled form as the period shrinks): dix = 0 while a
 * limit is active, and dix = 0 at a bound where the error pushes outward (|ix| >= integral_max and
 * ix e_x >= 0); else dix = e_x (likewise y). For PD gains dix = diy = 0.
 *
 * @param s       FTK_CONTINUOUS_STATES values
 * @param ds      receives FTK_CONTINUOUS_STATES values (zeros on an error)
 * @param budget  counts the call (may be NULL: no limit)
 * @return FTK_OK; FTK_FALLBACK (the law's fallback command was used); FTK_ERR_BUDGET if the
 *         budget was already spent (the call is not counted); FTK_ERR_REFERENCE; FTK_ERR_NULL,
 *         FTK_ERR_NONFINITE or FTK_ERR_RANGE for bad inputs (a non-finite state among them).
 */
ftk_status ftk_continuous_rhs(const ftk_config *cfg, const ftk_trajectory *traj, ftk_real t, const ftk_real *s,
                              ftk_real *ds, ftk_eval_budget *budget);

/** Settings of ftk_continuous_solve (flatrack.simulation.scenario.SimulationSettings, continuous mode). */
typedef struct ftk_continuous_settings {
    ftk_real t0;     /**< start time, s, finite */
    ftk_real t_end;  /**< end time, s, finite, > t0 */
    ftk_real rtol;   /**< relative tolerance, > 0 (raised to 100 machine epsilons if smaller, as SciPy does) */
    ftk_real atol;   /**< absolute tolerance (in each state's unit), >= 0 */
} ftk_continuous_settings;

/** What a run of ftk_continuous_solve did. */
typedef struct ftk_continuous_stats {
    size_t evaluations;  /**< right-hand-side evaluations (SciPy's nfev) */
    size_t steps;        /**< accepted steps */
    ftk_real t_stop;     /**< s: t_end, or on an error the time of the evaluation or step that failed */
    int step_too_small;  /**< 1 if the run stopped because the step size fell below the spacing of the times */
} ftk_continuous_stats;

/**
 * Integrate the continuous closed loop (ftk_continuous_rhs) from s0 at t0 to t_end by DOP853
 * (order 8, adaptive), the algorithm of SciPy's solve_ivp(method="DOP853", t_eval=t_out): its
 * tableau, initial step, error norm and step control, and the states at the output times from
 * its dense output; the results differ from SciPy's by rounding only.
 *
 * @param s0       FTK_CONTINUOUS_STATES initial values
 * @param t_out    n_out output times, increasing, within [t0, t_end]
 * @param s_out    receives n_out rows of FTK_CONTINUOUS_STATES values (row-major); zeros on an error
 * @param budget   counts every evaluation (may be NULL: no limit)
 * @param stats    receives the counts (may be NULL)
 * @return FTK_OK; FTK_ERR_BUDGET if the budget was spent (stats->t_stop: when);
 *         FTK_ERR_RANGE for invalid settings or output times, or if the step size fell below the
 *         spacing of the times (stats->step_too_small = 1);
 *         FTK_ERR_NONFINITE if the state stopped being finite (or a non-finite input);
 *         FTK_ERR_REFERENCE; FTK_ERR_NULL.
 */
ftk_status ftk_continuous_solve(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_real *s0,
                                const ftk_continuous_settings *settings, const ftk_real *t_out, size_t n_out,
                                ftk_real *s_out, ftk_eval_budget *budget, ftk_continuous_stats *stats);

/** Result of one robot of a batch. */
typedef struct ftk_run_summary {
    ftk_initial final;   /**< state at the end of the horizon */
    ftk_real max_error;  /**< max over samples of |p - p_d|, m */
    ftk_real final_error;/**< |p - p_d| at the last sample, m */
    ftk_status status;   /**< status of this robot's run */
} ftk_run_summary;

/**
 * Simulate n robots that track the same reference with their own gains and
 * initial states; the robots are split into contiguous blocks over n_threads
 * POSIX threads (1..FTK_MAX_THREADS; 1 runs on the calling thread). Each
 * robot's results are those of ftk_simulate.
 *
 * Defined in src/ftk_batch.c (CMake target flatrack_batch, which links the
 * core and POSIX threads); compiled with -DFTK_NO_THREADS it runs every block
 * on the calling thread. A callback reference (FTK_TRAJ_CALLBACK) is called
 * from every worker thread at once: see ftk_reference_fn.
 *
 * On an error of the shared inputs (a NULL pointer, n_threads out of range, an
 * invalid trajectory or settings) nothing is written; otherwise every summary
 * is written, zeros with its status for a robot that failed.
 *
 * @param configs    n controller configurations
 * @param initials   n initial states
 * @param summaries  n results written by the call
 * @return FTK_OK if every robot succeeded; otherwise the first failing
 *         robot's status (see summaries[i].status) or FTK_ERR_THREAD.
 */
ftk_status ftk_simulate_batch(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n,
                              const ftk_config *configs, const ftk_initial *initials,
                              ftk_run_summary *summaries, int n_threads);

/* ------------------------------------------------------------------ sensor-in-the-loop simulation */

/*
 * The multi-rate sensor loop of flatrack.simulation.sensing (simulate_batch):
 * per inner step k (t_k = k / inner_rate_hz) the interval sensors (gyro,
 * accelerometer, encoders) report the last step, the estimator propagates
 * heading and position, the absolute sensors (magnetometer, positioning fix,
 * with their latency) correct it, the outer loop runs at outer_rate_hz (or
 * every step with predict_between), the inner loop every step, and the
 * actuators and the kinematic plant (true geometry, slip, drift, delay,
 * wheel limits) apply the command over the step. The operations of the
 * Python stages in their order, so that a robot's run agrees with Python to
 * rounding (libm and numpy differ in the last bit of a few functions).
 *
 * Random numbers are not drawn here: every noise sample, initial bias,
 * encoder phase and fault of a run is drawn by the caller (the Python side
 * draws them from each robot's seed) and handed in as ftk_sensing_draws; the
 * faults arrive as a validity flag (dropouts, outages) and an additive
 * outlier per sample, only a stuck sensor is simulated here (stuck_from_s).
 * Arrays are addressed through strides, so one (samples, robots, channels)
 * or (robots, samples, channels) array serves a whole batch.
 */

/** Heading estimator (EstimatorSpec.heading). */
typedef enum ftk_heading_filter {
    FTK_HEADING_EKF = 0,            /**< two-state EKF (heading, gyro bias) */
    FTK_HEADING_COMPLEMENTARY = 1,  /**< gyro integration pulled towards absolute headings */
    FTK_HEADING_TRUTH = 2           /**< the true heading */
} ftk_heading_filter;

/** Position prediction between fixes (EstimatorSpec.position). */
typedef enum ftk_position_mode {
    FTK_POSITION_ODOMETRY = 0,  /**< encoder speed along the estimated heading */
    FTK_POSITION_IMU = 1,       /**< accelerometer-integrated speed */
    FTK_POSITION_HOLD = 2,      /**< the last fix held (gain 1, no gate) */
    FTK_POSITION_TRUTH = 3      /**< the true position */
} ftk_position_mode;

/** Heading EKF on (heading, gyro bias) (flatrack HeadingEKF). Angles rad, rates rad/s. */
typedef struct ftk_heading_ekf {
    ftk_real theta;       /**< heading estimate, rad (unwrapped) */
    ftk_real bias;        /**< gyro bias estimate, rad/s */
    ftk_real p00;         /**< covariance of the heading, rad^2 */
    ftk_real p01;         /**< covariance heading-bias, rad^2/s */
    ftk_real p11;         /**< covariance of the bias, rad^2/s^2 */
    ftk_real q_gyro;      /**< gyro white-noise variance per sample, rad^2/s^2 */
    ftk_real q_walk;      /**< bias random-walk intensity squared, rad^2/s^3 */
    ftk_real gate_sigma;  /**< measurements beyond this many standard deviations are rejected */
} ftk_heading_ekf;

/** Complementary heading filter (flatrack ComplementaryHeading). */
typedef struct ftk_complementary {
    ftk_real theta;     /**< heading estimate, rad (unwrapped) */
    ftk_real bias;      /**< gyro bias estimate, rad/s */
    ftk_real tau;       /**< crossover time constant, s, > 0 */
    ftk_real bias_tau;  /**< time constant of the bias integral, s, > 0 */
} ftk_complementary;

/** Position estimate between and at fixes (flatrack PositionEstimator). */
typedef struct ftk_position_estimate {
    ftk_real x, y;        /**< position, m, world frame */
    ftk_real speed;       /**< speed along the heading, m/s */
    ftk_real gain;        /**< fraction of a fix innovation applied, (0, 1] */
    ftk_real speed_gain;  /**< speed correction from the along-track innovation (imu mode), >= 0 */
    ftk_real gate;        /**< fixes farther than this from the prediction are rejected, m (INFINITY: none) */
} ftk_position_estimate;

/* The estimators of the sensor loop, one call at a time (src/ftk_estimators.c). On an error (status < 0)
 * the filter or estimate is unchanged and *accepted (if not NULL) is 0. */

/** Angle wrapped to [-pi, pi) (rad), as Python's (a + pi) % (2 pi) - pi; out = 0 if a is not finite. */
ftk_status ftk_wrap_angle(ftk_real a, ftk_real *out);

/**
 * Start an EKF at heading theta0 (rad) with prior standard deviations theta_std
 * (rad) and bias_std (rad/s, at least 1e-6 is used), gyro white noise per
 * sample gyro_noise_std (rad/s), bias walk (rad/s/sqrt(s)) and gate_sigma.
 */
ftk_status ftk_ekf_init(ftk_heading_ekf *f, ftk_real theta0, ftk_real theta_std, ftk_real bias_std,
                        ftk_real gyro_noise_std, ftk_real bias_walk, ftk_real gate_sigma);
/** Propagate over dt (s) with the measured turn rate (rad/s). */
ftk_status ftk_ekf_predict(ftk_heading_ekf *f, ftk_real gyro_rate, ftk_real dt);
/**
 * Fuse an absolute heading measured (rad) of variance (rad^2). The innovation
 * is wrap(measured - reference), reference being the estimate at the time the
 * measurement refers to (f->theta for a current one); it is applied to the
 * current estimate. *accepted (may be NULL) is 1 unless the gate rejected it.
 */
ftk_status ftk_ekf_update(ftk_heading_ekf *f, ftk_real measured, ftk_real variance, ftk_real reference,
                          int *accepted);
/** Start a complementary filter at theta0 (rad) with time constants tau and bias_tau (s, > 0). */
ftk_status ftk_complementary_init(ftk_complementary *f, ftk_real theta0, ftk_real tau, ftk_real bias_tau);
/** Propagate over dt (s) with the measured turn rate (rad/s). */
ftk_status ftk_complementary_predict(ftk_complementary *f, ftk_real gyro_rate, ftk_real dt);
/** Pull towards measured (rad) by min(1, interval / tau) of wrap(measured - reference); interval in s. */
ftk_status ftk_complementary_update(ftk_complementary *f, ftk_real measured, ftk_real interval, ftk_real reference);
/** Dead reckoning over dt (s) at speed (m/s) along theta_mid (rad); p->speed becomes speed. */
ftk_status ftk_position_predict(ftk_position_estimate *p, ftk_real speed, ftk_real theta_mid, ftk_real dt);
/**
 * Correct with a fix (zx, zy) (m): the innovation is taken against (ref_x,
 * ref_y), the estimate the (delayed) fix refers to, and applied to the
 * current estimate; beyond the gate the fix is rejected (*accepted = 0). With
 * speed_gain > 0 and interval > 0 (s) the speed is corrected by speed_gain
 * times the along-track innovation (along theta, rad) over interval.
 */
ftk_status ftk_position_correct(ftk_position_estimate *p, ftk_real zx, ftk_real zy, ftk_real ref_x, ftk_real ref_y,
                                ftk_real theta, ftk_real interval, int *accepted);

/** One sensor's timing and noise (unused fields of a sensor are ignored). */
typedef struct ftk_sensor_spec {
    int enabled;            /**< nonzero: it delivers samples (only lps and mag can be switched off) */
    ftk_real rate_hz;       /**< sample rate, Hz, > 0 (sampled on the inner-loop grid) */
    ftk_real noise_std;     /**< white noise per channel (m, rad/s, m/s^2, field units) */
    ftk_real latency_s;     /**< age of a sample, s, >= 0 (rounded to inner steps); not for encoders */
    ftk_real stuck_from_s;  /**< from this time on the sensor repeats its last output, s (INFINITY: never) */
} ftk_sensor_spec;

/** The sensor suite (SensorSuite). Draws of disabled or unused sensors are not read. */
typedef struct ftk_sensor_suite {
    int ideal;                 /**< nonzero: measurements are the truth (both estimators read the plant) */
    ftk_sensor_spec lps;       /**< positioning system, m */
    ftk_sensor_spec gyro;      /**< rate gyro, rad/s */
    ftk_sensor_spec accel;     /**< accelerometer, m/s^2 (read only by FTK_POSITION_IMU) */
    ftk_sensor_spec mag;       /**< magnetometer, units of the field norm */
    ftk_sensor_spec encoders;  /**< wheel encoders (rate and stuck_from_s) */
    ftk_real lps_bias[2];      /**< constant offset of every fix, m */
    ftk_real gyro_bias_walk;   /**< bias random walk, rad/s/sqrt(s) */
    ftk_real mag_hard_iron[2]; /**< body-frame offset, field units */
    ftk_real mag_soft_iron[4]; /**< body-frame distortion [[a, b], [c, d]] row-major */
    int encoder_ticks_per_rev; /**< counts per wheel revolution, >= 1 */
} ftk_sensor_suite;

/** State estimation (EstimatorSpec). */
typedef struct ftk_estimator_spec {
    ftk_heading_filter heading;
    ftk_position_mode position;
    ftk_real position_gain;        /**< fraction of a fix innovation applied, (0, 1] */
    ftk_real speed_gain;           /**< imu mode: speed correction gain, >= 0 */
    ftk_real gate_m;               /**< fix gate, m, > 0 */
    ftk_real heading_gate_sigma;   /**< EKF gate, standard deviations, > 0 */
    ftk_real complementary_tau_s;  /**< s, > 0 */
    ftk_real bias_tau_s;           /**< s, > 0 */
    int use_magnetometer;          /**< fuse the magnetometer heading */
    int use_course;                /**< fuse the course over ground from consecutive fixes */
    ftk_real course_min_speed;     /**< course used only above this speed, m/s */
    ftk_real initial_heading_std;  /**< EKF prior of the heading, rad */
    ftk_real gyro_bias_std;        /**< EKF prior of the bias, rad/s (hypot of the gyro's bias and bias_std) */
    int estimated_velocity;        /**< derivative term with the estimator's speed (else the speed state u) */
} ftk_estimator_spec;

/**
 * Online calibration of the wheel-radius and track-width scales (flatrack.simulation.sensing.calibration):
 * at accepted positioning fixes at least window_s apart, the chord between the fixes against the chord
 * of dead reckoning (nominal radius, estimated heading) and the change of the estimated heading against
 * the odometry's (nominal geometry) update two recursive least-squares ratios with forgetting; the loop
 * then uses the calibrated radius for odometry and the calibrated geometry for the wheel commands.
 * Active only with positioning fixes (not ideal sensors, lps enabled).
 */
typedef struct ftk_calibration_config {
    int enabled;              /**< nonzero: calibrate (the other fields are then checked) */
    ftk_real window_s;        /**< shortest time between the two fixes of a sample, s, > 0 */
    ftk_real forgetting;      /**< weight of the past per sample, (0, 1] */
    ftk_real prior_m2;        /**< weight of the nominal value at the start, m^2 (and rad^2), > 0 */
    ftk_real min_distance_m;  /**< windows with less dead-reckoning travel are skipped, m */
    ftk_real min_turn_rad;    /**< windows with less odometry turn leave the turn ratio, rad */
    ftk_real scale_min;       /**< lower bound of the scales, (0, 1) */
    ftk_real scale_max;       /**< upper bound of the scales, > 1 */
} ftk_calibration_config;

/** Everything a sensor-in-the-loop run needs beyond the controller and the reference. */
typedef struct ftk_sensing_config {
    ftk_sensor_suite sensors;
    ftk_estimator_spec estimator;
    ftk_real duration;             /**< horizon, s, > 0 */
    ftk_real inner_rate_hz;        /**< inner loop, estimator and sensor grid, Hz, > 0 */
    ftk_real outer_rate_hz;        /**< outer loop, Hz, > 0 */
    int predict_between;           /**< nonzero: the outer loop runs every inner step ("predict") */
    int substeps;                  /**< RK4 steps per inner step, 1..FTK_MAX_SUBSTEPS */
    ftk_real disturbance_accel[2]; /**< constant disturbance acceleration, world frame, m/s^2 */
    ftk_real actuator_delay_s;     /**< command-to-wheel dead time, s, >= 0 (rounded to inner steps) */
    ftk_real settling_band_m;      /**< metrics: band of the settling time, m, >= 0 */
    ftk_real steady_state_window_s;/**< metrics: final window of the steady-state figures, s, >= 0 */
    /** The outer loop's disturbance observer (flatrack ObserverController): predicted every inner
     *  step, corrected at every outer update with the estimated position; order 0: none (the
     *  PD/PID law with the velocity of estimated_velocity). */
    ftk_observer_config observer;
    ftk_calibration_config calibration; /**< online calibration (enabled 0: none) */
} ftk_sensing_config;

/** The true robot of one run (all ftk_real: an (R, 8) array of them casts to ftk_plant_params[R]). */
typedef struct ftk_plant_params {
    ftk_real wheel_radius;           /**< true wheel radius, m, > 0 */
    ftk_real track_width;            /**< true track width, m, > 0 */
    ftk_real longitudinal_slip;      /**< fraction of the rim speed lost, [0, 1) */
    ftk_real lateral_slip_s;         /**< sideways speed per unit v omega, s */
    ftk_real accel_std;              /**< white disturbance acceleration per axis, m/s^2, >= 0 */
    ftk_real accel_time_constant_s;  /**< drift time constant, s, > 0 */
    ftk_real wheel_speed_max;        /**< actuator wheel-speed limit, rad/s, > 0 (INFINITY: none) */
    ftk_real wheel_accel_max;        /**< actuator wheel-acceleration limit, rad/s^2, > 0 (INFINITY: none) */
} ftk_plant_params;

/** Read-only samples: robot i, sample j, channel c at data[i * robot_stride + j * sample_stride + c]. */
typedef struct ftk_draws {
    const ftk_real *data;  /**< NULL: absent (zero outliers, or draws of an unused sensor) */
    size_t sample_stride;
    size_t robot_stride;
} ftk_draws;

/** Read-only flags, addressed like ftk_draws (NULL: all set). */
typedef struct ftk_flag_draws {
    const unsigned char *data;
    size_t sample_stride;
    size_t robot_stride;
} ftk_flag_draws;

/** Everything random of a run, drawn by the caller (see ftk_sensing_check for the sample counts). */
typedef struct ftk_sensing_draws {
    ftk_draws lps_noise;            /**< standard normal, 2 channels, one sample per fix */
    ftk_draws lps_outlier;          /**< added to a fix, m, 2 channels */
    ftk_flag_draws lps_valid;       /**< 0: the fix is missing */
    ftk_draws gyro_noise;           /**< standard normal, 2 channels: white noise, bias-walk increment */
    ftk_draws gyro_bias;            /**< initial bias, rad/s (one value per robot: sample_stride unused) */
    ftk_draws gyro_outlier;         /**< rad/s, 1 channel */
    ftk_flag_draws gyro_valid;
    ftk_draws accel_noise;          /**< standard normal, 2 channels (longitudinal, lateral) */
    ftk_draws accel_bias;           /**< constant bias, m/s^2, 2 channels (one per robot) */
    ftk_draws accel_outlier;        /**< m/s^2, 2 channels */
    ftk_flag_draws accel_valid;
    ftk_draws mag_noise;            /**< standard normal, 2 channels (body x, y) */
    ftk_draws mag_outlier;          /**< added to the heading from the reading, rad, 1 channel */
    ftk_flag_draws mag_valid;
    ftk_draws encoder_offset;       /**< phase of each wheel within a tick, rad, 2 channels (one per robot) */
    ftk_draws encoder_outlier;      /**< added to the wheel speeds, rad/s, 2 channels */
    ftk_flag_draws encoder_valid;
    ftk_draws disturbance_noise;    /**< standard normal, 2 channels, one per inner step (read if accel_std > 0) */
} ftk_sensing_draws;

/** Output series: robot i, sample k (channel c) at data[i * robot_stride + k * sample_stride + c]. */
typedef struct ftk_series {
    ftk_real *data;  /**< NULL: not recorded */
    size_t sample_stride;
    size_t robot_stride;
} ftk_series;

/** Output flags (0 or 1, or FTK_LIMIT_* bits), addressed like ftk_series. */
typedef struct ftk_flag_series {
    unsigned char *data;
    size_t sample_stride;
    size_t robot_stride;
} ftk_flag_series;

/**
 * What a run records (the Python Recorder); every series is optional. Per
 * inner step (N + 1 samples): the true state, the estimate, the command and
 * the wheel speeds the actuators applied over the step that follows it.
 * Measurements at their own samples: lps (2 channels) and lps_valid per fix
 * sample, gyro per gyro sample, mag per magnetometer sample (only when it is
 * fused), odometry (encoder speed, m/s) per encoder sample after the first.
 */
typedef struct ftk_sensing_record {
    ftk_series x, y, theta;          /**< true pose, m, m, rad */
    ftk_series u;                    /**< controller speed state, m/s */
    ftk_series true_v, true_omega;   /**< true body speeds over the step ending at the sample, m/s, rad/s */
    ftk_series x_hat, y_hat, theta_hat, speed_hat; /**< the estimate, m, m, rad, m/s */
    ftk_series fix_age;              /**< time since the last accepted fix arrived, s */
    ftk_series v, omega, wheel_left, wheel_right, a_t, a_x, a_y; /**< the command (nominal geometry) */
    ftk_series wheel_left_applied, wheel_right_applied;          /**< rad/s */
    ftk_flag_series saturated;       /**< a controller or actuator limit was active */
    ftk_flag_series near_singular;
    ftk_flag_series actuator_saturated;
    ftk_flag_series limits;          /**< FTK_LIMIT_* bits of the command */
    ftk_series lps;                  /**< fixes as delivered, m, 2 channels */
    ftk_flag_series lps_valid;       /**< the fix is usable (present, not stuck) */
    ftk_series gyro, mag, odometry;  /**< rad/s, rad, m/s */
    /** Online calibration, per positioning sample: the scales after it (true / nominal) and whether
     *  the sample updated the estimate (a complete window between two accepted fixes). */
    ftk_series radius_scale, track_scale;
    ftk_flag_series calibration_used;
} ftk_sensing_record;

/** Sizes of a run (ftk_sensing_check). */
typedef struct ftk_sensing_sizes {
    size_t steps;      /**< N: inner steps; N + 1 samples are recorded */
    size_t lps;        /**< positioning samples (draws lps_*) */
    size_t gyro;       /**< gyro samples */
    size_t accel;      /**< accelerometer samples */
    size_t mag;        /**< magnetometer samples */
    size_t encoders;   /**< encoder samples (odometry holds one fewer) */
    size_t workspace;  /**< ftk_real of workspace per robot */
} ftk_sensing_sizes;

/**
 * Metrics of one robot's sensor-in-the-loop run, computed as the run goes:
 * the tracking metrics (ftk_tracking_metrics, of the true error) and those of
 * the sensor loop's batch metrics, on the inner-loop grid.
 */
typedef struct ftk_sensing_metrics {
    ftk_tracking_metrics tracking;       /**< with the true error; saturated: a controller or actuator limit */
    ftk_real time_without_fix_s;         /**< fix age above two nominal fix periods (never with ideal sensors) */
    ftk_real longest_fix_gap_s;          /**< largest fix age */
    ftk_real peak_error_m;               /**< max |e| over the steady state */
    ftk_real heading_rms_error_rad;      /**< RMS of wrap(theta_hat - theta) */
    ftk_real heading_max_error_rad;      /**< max |wrap(theta_hat - theta)| */
    ftk_real position_estimate_rms_m;    /**< RMS of |p_hat - p| */
    ftk_real time_actuator_saturated_s;  /**< an actuator limit active */
    ftk_real max_wheel_speed_rad_s;      /**< largest applied wheel speed */
    ftk_real max_abs_omega_rad_s;        /**< largest commanded |omega| */
    int outputs_finite;                  /**< every command (v, omega, wheel speeds) was finite */
} ftk_sensing_metrics;

/** Result of one robot's sensor-in-the-loop run. */
typedef struct ftk_sensing_summary {
    size_t fixes_rejected;        /**< fixes that were missing, stuck or beyond the gate */
    ftk_status status;            /**< FTK_OK, or FTK_ERR_OVERFLOW if the true state stopped being finite */
    ftk_sensing_metrics metrics;  /**< valid if status is FTK_OK (zeros otherwise) */
} ftk_sensing_summary;

/** Check a sensing configuration and give its sizes (sizes may be NULL). */
ftk_status ftk_sensing_check(const ftk_sensing_config *scfg, ftk_sensing_sizes *sizes);

/**
 * One robot's sensor-in-the-loop run (the core; no threads).
 *
 * @param cfg        the controller (its geometry is the nominal one the controller and odometry use)
 * @param traj       the reference
 * @param scfg       sensors, estimator, loops, shared disturbances
 * @param initial    initial pose and speed state (the wheels start at u / nominal radius)
 * @param plant      the true robot
 * @param draws      the run's random numbers (robot 0 of the strided arrays)
 * @param record     what to record (may be NULL; robot 0 of its series)
 * @param workspace  at least ftk_sensing_check().workspace values
 * @param summary    receives the result (may be NULL)
 * @return FTK_OK; a rejected input; FTK_ERR_CAPACITY (workspace too small);
 *         FTK_ERR_REFERENCE; FTK_ERR_OVERFLOW (the true state stopped being
 *         finite: the run stops there).
 */
ftk_status ftk_simulate_sensing(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sensing_config *scfg,
                                const ftk_initial *initial, const ftk_plant_params *plant,
                                const ftk_sensing_draws *draws, const ftk_sensing_record *record, ftk_real *workspace,
                                size_t workspace_size, ftk_sensing_summary *summary);

/**
 * ftk_simulate_sensing for n robots that share the controller, reference,
 * configuration and initial state and have their own plants, draws (robot i
 * of each strided array) and record series, on n_threads POSIX threads
 * (1..FTK_MAX_THREADS). A callback reference is called from every worker
 * thread at once: see ftk_reference_fn. workspace holds n * ftk_sensing_check().workspace
 * values (workspace_size counts them all). Defined in src/ftk_batch.c.
 *
 * @return FTK_OK if every robot succeeded; otherwise the first failing
 *         robot's status (see summaries[i].status), or an error of the
 *         shared inputs, or FTK_ERR_THREAD.
 */
ftk_status ftk_simulate_sensing_batch(const ftk_config *cfg, const ftk_trajectory *traj,
                                      const ftk_sensing_config *scfg, const ftk_initial *initial, size_t n,
                                      const ftk_plant_params *plants, const ftk_sensing_draws *draws,
                                      const ftk_sensing_record *record, ftk_real *workspace, size_t workspace_size,
                                      ftk_sensing_summary *summaries, int n_threads);


#ifdef __cplusplus
}
#endif

#endif /* FTK_SIMULATION_API_H */
