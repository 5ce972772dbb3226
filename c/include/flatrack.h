/*
 * flatrack.h - the embedded core of flatrack: flatness-based trajectory
 * tracking of a differential-drive robot (Krasavin et al., Sensors 2026).
 *
 * This is the one public header of the C library. It gives
 *
 *   - the tracking controller step (outer PD/PID loop per axis plus the class C
 *     linearising inner loop, forward or bidirectional motion, actuator limits
 *     with anti-windup and the eps rule at u = 0), with exactly the semantics of
 *     the Python reference flatrack.controller (control_law, FlatnessController);
 *   - reference evaluators p_d, p_d', p_d'' for the paper's trajectory kinds,
 *     piecewise cubic polynomials (waypoint and sampled references) and a user
 *     callback;
 *   - the unicycle plant, the sampled closed-loop simulator (zero-order hold of
 *     (v, omega), fixed-step RK4, the same arithmetic as
 *     flatrack.simulate.simulate_sampled) and a multi-threaded batch entry point.
 *
 * Conventions
 *   - Units are SI: m, s, rad, m/s, rad/s, m/s^2. World frame: x, y in m,
 *     heading theta in rad counter-clockwise from the x axis; omega > 0 turns
 *     left (counter-clockwise).
 *   - Every public name starts with ftk_ (types, functions) or FTK_ (macros,
 *     enum constants).
 *   - Configuration structs are passed as const pointers and never written; the
 *     mutable controller state lives in an ftk_state that the caller owns.
 *   - The library allocates no memory (no malloc), performs no I/O and has no
 *     global or static mutable state; every buffer is provided by the caller.
 *   - Every function returns an ftk_status, except three that return a value
 *     instead: ftk_sim_sample_count (a row count, 0 for invalid settings),
 *     ftk_status_string and ftk_version (static strings, never NULL).
 *     A status >= 0 means the outputs are valid: FTK_OK, or FTK_FALLBACK (the
 *     safe fallback command of an overflowing law). A status < 0 is an error.
 *     Non-finite or out-of-range inputs are rejected with an error status;
 *     every output a function writes is finite, also when it fails.
 *   - ftk_real is double, or float when compiled with -DFTK_USE_FLOAT (the
 *     library, and every program including this header, must agree; a program
 *     checks that with FTK_ABI_CHECK()).
 *   - Two libraries: the core (everything but the two batch functions) uses no
 *     threads; ftk_simulate_batch and ftk_simulate_sensing_batch are in their own translation unit
 *     (src/ftk_batch.c, CMake target flatrack_batch), which uses POSIX
 *     threads, or runs on the calling thread only when compiled with
 *     -DFTK_NO_THREADS (for targets without POSIX threads).
 *
 * The header is valid C99 and C++.
 */
#ifndef FLATRACK_H
#define FLATRACK_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Version of this API (of this header): FTK_VERSION is major * 10000 +
 *  minor * 100 + patch; ftk_version() gives the library's as "major.minor.patch",
 *  and FTK_ABI_CHECK() compares the two. */
#define FTK_VERSION_MAJOR 4
#define FTK_VERSION_MINOR 0
#define FTK_VERSION_PATCH 0
#define FTK_VERSION (FTK_VERSION_MAJOR * 10000 + FTK_VERSION_MINOR * 100 + FTK_VERSION_PATCH)

/** Floating-point type of every real quantity (double unless FTK_USE_FLOAT). */
#ifdef FTK_USE_FLOAT
typedef float ftk_real;
#else
typedef double ftk_real;
#endif

/** Largest number of worker threads of ftk_simulate_batch. */
#define FTK_MAX_THREADS 64

/** Largest number of RK4 steps per sample (ftk_sim_settings.substeps,
 *  ftk_unicycle_rk4); the limit of substeps in Python scenario files too. */
#define FTK_MAX_SUBSTEPS 1000

/**
 * Status of a call: >= 0 the outputs are valid, < 0 an error.
 * Every function returns one except ftk_sim_sample_count, ftk_status_string
 * and ftk_version.
 */
typedef enum ftk_status {
    /** Success. */
    FTK_OK = 0,
    /** Not an error: the control law overflowed (absurd but finite inputs) and
     *  the output is the safe fallback command of the Python reference: the
     *  speed held at the clamped u (within the wheel limit), no turn, no
     *  acceleration, saturated = 1 (ftk_law, ftk_step); or, when only the
     *  wheel speeds overflow (a tiny wheel radius), a stop: v = omega = 0 and
     *  zero wheel speeds (ftk_step). ftk_step advances the state as usual. */
    FTK_FALLBACK = 1,
    /** A required pointer argument is NULL. */
    FTK_ERR_NULL = -1,
    /** An input is NaN or infinite where a finite value is required. */
    FTK_ERR_NONFINITE = -2,
    /** An input is outside its documented range (e.g. a gain limit <= 0,
     *  an unknown enum value, a zero-length polynomial, decreasing breaks). */
    FTK_ERR_RANGE = -3,
    /** ftk_step was called with a time before the previous step. */
    FTK_ERR_TIME = -4,
    /** A result overflowed (absurd but finite inputs) and no valid value
     *  exists: the wheel speeds of ftk_wheel_speeds, the pose of
     *  ftk_unicycle_rk4, the simulated state of ftk_simulate. The outputs are
     *  zero or left unchanged, as each function documents. */
    FTK_ERR_OVERFLOW = -5,
    /** The reference could not be evaluated: the callback reported an error or
     *  returned a non-finite value. */
    FTK_ERR_REFERENCE = -6,
    /** A caller-provided output buffer or workspace is too small. */
    FTK_ERR_CAPACITY = -7,
    /** A worker thread could not be started (batch simulator). */
    FTK_ERR_THREAD = -8,
    /** The program and the library disagree on the API version or on ftk_real
     *  (FTK_USE_FLOAT); see ftk_abi_check. */
    FTK_ERR_ABI = -9,
    /** An evaluation budget (ftk_eval_budget) is spent: ftk_continuous_rhs,
     *  ftk_continuous_solve. */
    FTK_ERR_BUDGET = -10
} ftk_status;

/** Motion direction rule (the eps rule at the singular speed u = 0). */
typedef enum ftk_direction {
    /** u kept in [0, v_max]; omega = (a_y cos th - a_x sin th) / max(u, eps). */
    FTK_FORWARD = 0,
    /** u in [-v_max, v_max]; omega = 0 whenever |u| <= eps (paper eq. 55). */
    FTK_BIDIRECTIONAL = 1
} ftk_direction;

/** Actuator limits. Use INFINITY (from <math.h>) for "no limit". */
typedef struct ftk_limits {
    ftk_real v_max;           /**< largest |v|, m/s, > 0 */
    ftk_real omega_max;       /**< largest |omega|, rad/s, > 0 */
    ftk_real a_max;           /**< largest |a_t| (tangential acceleration), m/s^2, > 0 */
    ftk_real wheel_speed_max; /**< largest wheel angular speed, rad/s, > 0 */
    ftk_real integral_max;    /**< largest |integral of e| per axis (PID), m s, > 0 */
} ftk_limits;

/**
 * Controller configuration (constant during a run; the "model" of the loop).
 *
 * Outer loop per axis k in {x, y}:
 *   a_k = p_d,k'' - kd (v_k - p_d,k') - kp (p_k - p_d,k) - ki * integral(p_k - p_d,k)
 * Inner loop: a_t = a_x cos th + a_y sin th, omega = (a_y cos th - a_x sin th) / u.
 */
typedef struct ftk_config {
    ftk_real kp;              /**< proportional gain, 1/s^2, finite */
    ftk_real kd;              /**< derivative gain, 1/s, finite */
    ftk_real ki;              /**< integral gain, 1/s^3, finite; 0 for PD */
    ftk_direction direction;  /**< FTK_FORWARD or FTK_BIDIRECTIONAL */
    ftk_real eps;             /**< singular-speed threshold, m/s, finite, > 0 */
    ftk_limits limits;        /**< actuator limits */
    ftk_real wheel_radius;    /**< wheel radius r, m, finite, > 0 */
    ftk_real track_width;     /**< distance d between the wheels, m, finite, > 0 */
} ftk_config;

/** One measurement at a control instant. */
typedef struct ftk_measurement {
    ftk_real x;          /**< position of the robot centre, m, world frame */
    ftk_real y;          /**< position of the robot centre, m, world frame */
    ftk_real theta;      /**< heading, rad, CCW from the x axis */
    int has_velocity;    /**< nonzero: use (vx, vy) in the derivative term instead of u (cos th, sin th) */
    ftk_real vx;         /**< measured centre velocity, m/s (read only if has_velocity) */
    ftk_real vy;         /**< measured centre velocity, m/s (read only if has_velocity) */
} ftk_measurement;

/**
 * Reference at one time: ref[2 * k + i] is the k-th time derivative of
 * coordinate i (i = 0 for x, 1 for y), k = 0, 1, 2, in m/s^k. This is the
 * row-major layout of the Python array of shape (3, 2).
 */
typedef struct ftk_reference_point {
    ftk_real ref[6];
} ftk_reference_point;

/**
 * Bits of ftk_law_output.limits and ftk_command.limits: which limit was active
 * (the per-limit flags of the Python Command, flatrack.core.law.LIMIT_FLAGS).
 */
#define FTK_LIMIT_ACCEL 1u      /**< |a_t| clamped to a_max (accel_limited) */
#define FTK_LIMIT_TURN_RATE 2u  /**< |omega| clamped to omega_max (turn_rate_limited) */
#define FTK_LIMIT_SPEED 4u      /**< u at a speed bound with a_t pushing outward: u held (speed_limited) */
#define FTK_LIMIT_WHEEL 8u      /**< (v, omega) scaled down to the wheel-speed limit (wheel_limited) */
/** A result overflowed: the fallback command (FTK_FALLBACK), speed held and no turn (held); also set,
 *  alone, in the zero command that an error status leaves in the output. */
#define FTK_LIMIT_HELD 16u

/** Output of one evaluation of the control law (flatrack.controller.LawOutput). */
typedef struct ftk_law_output {
    ftk_real v;          /**< commanded speed along the heading, m/s */
    ftk_real omega;      /**< commanded turn rate, rad/s, CCW positive */
    ftk_real u_dot;      /**< rate of the speed state u after anti-windup, m/s^2 */
    ftk_real a_t;        /**< tangential acceleration after its limit, m/s^2 */
    ftk_real a_x;        /**< outer-loop acceleration command, x, m/s^2 */
    ftk_real a_y;        /**< outer-loop acceleration command, y, m/s^2 */
    ftk_real e_x;        /**< position error p - p_d, x, m */
    ftk_real e_y;        /**< position error p - p_d, y, m */
    int saturated;       /**< 1 if some limit was active (limits != 0) */
    int near_singular;   /**< 1 if u < eps (forward) or |u| <= eps (bidirectional) */
    unsigned limits;     /**< FTK_LIMIT_* bits of the active limits */
} ftk_law_output;

/** The command of one controller step (flatrack.controller.Command). */
typedef struct ftk_command {
    ftk_real v;            /**< speed along the heading, m/s */
    ftk_real omega;        /**< turn rate, rad/s, CCW positive */
    ftk_real wheel_left;   /**< left wheel angular speed, rad/s */
    ftk_real wheel_right;  /**< right wheel angular speed, rad/s */
    ftk_real a_t;          /**< tangential acceleration of the speed state, m/s^2 */
    ftk_real a_x;          /**< outer-loop acceleration command, x, m/s^2 */
    ftk_real a_y;          /**< outer-loop acceleration command, y, m/s^2 */
    ftk_real e_x;          /**< position error, x, m */
    ftk_real e_y;          /**< position error, y, m */
    int saturated;         /**< 1 if some limit was active (limits != 0) */
    int near_singular;     /**< 1 if the speed state is in the singular set */
    unsigned limits;       /**< FTK_LIMIT_* bits of the active limits */
} ftk_command;

/**
 * Mutable state of the stateful controller (flatrack.controller.FlatnessController).
 * Initialise with ftk_reset; treat the fields as read-only.
 */
typedef struct ftk_state {
    ftk_real u;            /**< speed state, m/s (the commanded speed before wheel scaling) */
    ftk_real ix;           /**< integral of e_x, m s (PID) */
    ftk_real iy;           /**< integral of e_y, m s (PID) */
    ftk_real t_last;       /**< time of the previous step, s (valid if has_last) */
    int has_last;          /**< nonzero once a step was taken since the reset */
    ftk_real last_u_dot;   /**< u_dot of the previous step, m/s^2 */
    ftk_real last_e_x;     /**< e_x of the previous step, m */
    ftk_real last_e_y;     /**< e_y of the previous step, m */
    int last_saturated;    /**< saturated flag of the previous step */
    /** The configuration ftk_reset validated and bound this state to. ftk_step
     *  with this same configuration object skips re-validating it; so a bound
     *  configuration must not be changed (call ftk_reset after changing it). */
    const ftk_config *config;
} ftk_state;

/* ------------------------------------------------------------------ references */

/** Kinds of reference trajectory. */
typedef enum ftk_trajectory_kind {
    FTK_TRAJ_SINUSOID = 1,      /**< params.sinusoid */
    FTK_TRAJ_FIGURE_EIGHT = 2,  /**< params.figure_eight */
    FTK_TRAJ_SUPERELLIPSE = 3,  /**< params.superellipse */
    FTK_TRAJ_POLYNOMIAL = 4,    /**< params.polynomial */
    FTK_TRAJ_CIRCLE = 5,        /**< params.circle */
    FTK_TRAJ_PIECEWISE = 6,     /**< params.piecewise (waypoint splines, sampled references) */
    FTK_TRAJ_CALLBACK = 7       /**< params.callback (any other reference) */
} ftk_trajectory_kind;

/** x = x0 + speed t, y = y0 + amplitude sin(omega t + phase). */
typedef struct ftk_sinusoid {
    ftk_real speed;      /**< m/s */
    ftk_real amplitude;  /**< m */
    ftk_real omega;      /**< rad/s */
    ftk_real phase;      /**< rad */
    ftk_real x0;         /**< m */
    ftk_real y0;         /**< m */
} ftk_sinusoid;

/** x = cx + x_amplitude cos(w t), y = cy + y_amplitude sin(2 w t), w = 2 pi / period. */
typedef struct ftk_figure_eight {
    ftk_real x_amplitude;  /**< m */
    ftk_real y_amplitude;  /**< m */
    ftk_real period;       /**< s, != 0 */
    ftk_real cx;           /**< m */
    ftk_real cy;           /**< m */
} ftk_figure_eight;

/**
 * Rounded rectangle in polar form: r = radius (|cos w t|^n + |sin w t|^n)^(-1/n),
 * phi = w t, w = 2 pi / period; x = cx + r cos phi, y = cy + r sin phi.
 */
typedef struct ftk_superellipse {
    ftk_real radius;    /**< m, > 0 */
    ftk_real period;    /**< s, > 0 */
    ftk_real exponent;  /**< n, in [1, 64] */
    ftk_real cx;        /**< m */
    ftk_real cy;        /**< m */
} ftk_superellipse;

/** x = sum_i x[i] t^i, y = sum_i y[i] t^i (ascending powers, SI units). */
typedef struct ftk_polynomial {
    const ftk_real *x;  /**< nx coefficients of x, m/s^i */
    size_t nx;          /**< >= 1 */
    const ftk_real *y;  /**< ny coefficients of y, m/s^i */
    size_t ny;          /**< >= 1 */
} ftk_polynomial;

/** x = cx + radius cos(w t + phase), y = cy + radius sin(w t + phase), w = speed / radius. */
typedef struct ftk_circle {
    ftk_real cx;      /**< m */
    ftk_real cy;      /**< m */
    ftk_real radius;  /**< m, > 0 */
    ftk_real speed;   /**< m/s; positive counter-clockwise */
    ftk_real phase;   /**< polar angle of the start point, rad */
} ftk_circle;

/**
 * Piecewise cubic polynomial (the layout of SciPy's PPoly, highest power first).
 * On segment k (breaks[k] <= t < breaks[k+1]) coordinate i is
 *   sum_j coeffs[(k * 4 + j) * 2 + i] (t - breaks[k])^(3 - j).
 * Outside [breaks[0], breaks[n_segments]] the first or last segment is
 * extrapolated (as PPoly does).
 */
typedef struct ftk_piecewise {
    const ftk_real *breaks;  /**< n_segments + 1 increasing times, s */
    size_t n_segments;       /**< >= 1 */
    const ftk_real *coeffs;  /**< n_segments * 4 * 2 coefficients, m/s^(3-j) */
} ftk_piecewise;

/**
 * Reference callback: write p_d, p_d', p_d'' at time t (s) into ref (layout
 * of ftk_reference_point.ref) and return 0, or return nonzero on failure.
 */
typedef int (*ftk_reference_fn)(void *user, ftk_real t, ftk_real *ref);

/** A user-supplied reference. */
typedef struct ftk_callback {
    ftk_reference_fn fn;  /**< the evaluator, not NULL */
    void *user;           /**< passed unchanged to fn */
} ftk_callback;

/** Parameters of each kind (the member named by ftk_trajectory.kind is used). */
typedef union ftk_trajectory_params {
    ftk_sinusoid sinusoid;
    ftk_figure_eight figure_eight;
    ftk_superellipse superellipse;
    ftk_polynomial polynomial;
    ftk_circle circle;
    ftk_piecewise piecewise;
    ftk_callback callback;
} ftk_trajectory_params;

/** A reference trajectory p_d(t) (constant; arrays it points to are not copied). */
typedef struct ftk_trajectory {
    ftk_trajectory_kind kind;
    ftk_trajectory_params params;
} ftk_trajectory;

/** Check that a trajectory's parameters are finite and in range. */
ftk_status ftk_trajectory_check(const ftk_trajectory *traj);

/**
 * Evaluate p_d, p_d', p_d'' at time t (s) into out.
 * On any error out is set to zeros.
 */
ftk_status ftk_reference_eval(const ftk_trajectory *traj, ftk_real t, ftk_reference_point *out);

/* ------------------------------------------------------------------ controller */

/** Check a controller configuration (finite gains, eps > 0, limits > 0, geometry > 0). */
ftk_status ftk_config_check(const ftk_config *cfg);

/**
 * Fill cfg with PD gains kp (1/s^2) and kd (1/s) and the defaults of the Python
 * ControllerConfig: forward direction, eps = 1e-3 m/s, no limits (INFINITY),
 * wheel radius 0.05 m, track width 0.26 m. Change fields afterwards as needed.
 *
 * @return ftk_config_check of the filled configuration (FTK_OK, or
 *         FTK_ERR_NONFINITE if kp or kd is not finite: cfg is filled all the
 *         same); FTK_ERR_NULL if cfg is NULL.
 */
ftk_status ftk_config_default(ftk_config *cfg, ftk_real kp, ftk_real kd);

/**
 * Evaluate the two-loop control law once (flatrack.controller.control_law).
 *
 * @param cfg    configuration
 * @param meas   measured position (m), heading (rad), optional velocity (m/s)
 * @param u      controller speed state, m/s
 * @param ix     integral of e_x, m s (0 for PD)
 * @param iy     integral of e_y, m s
 * @param ref    reference position, velocity, acceleration at this time
 * @param out    the law's output (always finite)
 * @return FTK_OK; FTK_FALLBACK (out holds the fallback command); FTK_ERR_NULL,
 *         FTK_ERR_NONFINITE or FTK_ERR_RANGE (out, if not NULL, then holds a
 *         zero command with saturated = 1).
 */
ftk_status ftk_law(const ftk_config *cfg, const ftk_measurement *meas, ftk_real u, ftk_real ix,
                   ftk_real iy, const ftk_reference_point *ref, ftk_law_output *out);

/**
 * Start the stateful controller at time t0 (s) with speed state u0 (m/s,
 * clamped to the speed range of the direction rule) and PID integral
 * (ix0, iy0) in m s.
 */
ftk_status ftk_reset(const ftk_config *cfg, ftk_state *state, ftk_real t0, ftk_real u0, ftk_real ix0,
                     ftk_real iy0);

/**
 * One controller step at time t (s) with the reference given by the caller.
 *
 * The speed state u and the PID integral are first advanced from the previous
 * step by explicit Euler over t - t_previous (the integral only while the
 * previous step was not saturated, and clamped to +-integral_max); then the
 * law is evaluated. On an error (status < 0) the state is left unchanged and
 * cmd (if not NULL) holds a zero command with saturated = 1.
 *
 * A state bound to cfg by ftk_reset (state->config == cfg) takes a fast path
 * that does not re-validate cfg and tests the measurement, reference, time and
 * state with one combined finiteness test; anything it rejects is redone by
 * the fully validated path, so results and statuses do not depend on the path.
 *
 * @return FTK_OK; FTK_FALLBACK (fallback command, state advanced);
 *         FTK_ERR_TIME if t is before the previous step; FTK_ERR_RANGE if the
 *         elapsed time is so long that advancing u or the integral overflows;
 *         FTK_ERR_NONFINITE / FTK_ERR_NULL / FTK_ERR_RANGE for bad inputs.
 */
ftk_status ftk_step(const ftk_config *cfg, ftk_state *state, ftk_real t, const ftk_measurement *meas,
                    const ftk_reference_point *ref, ftk_command *cmd);

/** ftk_step with the reference evaluated from traj at time t; ref_out (may be NULL) receives it. */
ftk_status ftk_step_trajectory(const ftk_config *cfg, ftk_state *state, const ftk_trajectory *traj,
                               ftk_real t, const ftk_measurement *meas, ftk_command *cmd,
                               ftk_reference_point *ref_out);

/**
 * Wheel angular speeds (rad/s) from v (m/s) and omega (rad/s): (v -+ omega d / 2) / r.
 * No wheel limit is applied. On an error both outputs (if not NULL) are 0.
 *
 * @return FTK_OK; FTK_ERR_OVERFLOW if a wheel speed overflows; FTK_ERR_NULL,
 *         FTK_ERR_NONFINITE or FTK_ERR_RANGE for bad inputs.
 */
ftk_status ftk_wheel_speeds(const ftk_config *cfg, ftk_real v, ftk_real omega, ftk_real *wheel_left,
                            ftk_real *wheel_right);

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
 * constant (v, omega) by dt (s) using substeps RK4 steps (flatrack.simulate.rk4_unicycle).
 * pose = {x, y, theta} in m, m, rad, updated in place.
 *
 * @return FTK_OK; FTK_ERR_RANGE unless 1 <= substeps <= FTK_MAX_SUBSTEPS;
 *         FTK_ERR_OVERFLOW if the pose overflows; FTK_ERR_NULL or
 *         FTK_ERR_NONFINITE for bad inputs. On an error pose is unchanged.
 */
ftk_status ftk_unicycle_rk4(ftk_real *pose, ftk_real v, ftk_real omega, ftk_real dt, int substeps);

/** Sampled-simulation settings (flatrack.scenario.SimulationSettings, sampled mode). */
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
 * Sampled closed-loop simulation (flatrack.simulate.simulate_sampled).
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
 * For PID gains (ki != 0) the integral integrates the error (dix = e_x) unless the command is
 * saturated, or |ix| >= integral_max and ix e_x >= 0 (anti-windup; likewise y); otherwise 0.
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

/** Settings of ftk_continuous_solve (flatrack.scenario.SimulationSettings, continuous mode). */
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
 * on the calling thread.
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

/* ------------------------------------------------------------------ disturbance observer
 * (src/ftk_observer.c; flatrack.control.observer). Per axis of the flat output p = (x, y) the
 * robot obeys p'' = a + d, a the acceleration the inner loop realises in the model and d a lumped
 * disturbance (model mismatch, slip, pushes). The observer estimates (p, v, d) (order 1, d' = 0) or
 * (p, v, d, d') (order 2, d'' = 0) from the measured position: a prediction over each step (exact
 * for the chain of integrators with a held) and a correction with gains K(T) that put every
 * eigenvalue of the error transition at exp(-bandwidth T), T the time since the previous
 * correction. The outer loop then uses v_hat in its derivative term and subtracts d_hat from its
 * acceleration command. */

/** Largest number of observer states per axis (order 2). */
#define FTK_OBSERVER_MAX_STATES 4

/** Settings of the disturbance observer (flatrack.control.observer.ObserverConfig). */
typedef struct ftk_observer_config {
    ftk_real bandwidth;  /**< omega_o, rad/s, finite, > 0: every pole of the estimation error at -omega_o */
    int order;           /**< disturbance model: 1 constant (d' = 0), 2 ramp (d'' = 0) */
} ftk_observer_config;

/**
 * Mutable state of the observer (the caller owns it; initialise with ftk_observer_reset and treat
 * the fields as read-only).
 */
typedef struct ftk_observer {
    /** Per axis (0 = x, 1 = y): position (m), velocity (m/s), disturbance d (m/s^2) and, for
     *  order 2, its rate (m/s^3); unused entries are 0. World frame. */
    ftk_real xi[2][FTK_OBSERVER_MAX_STATES];
    /** Model acceleration held since the previous step, m/s^2, world frame:
     *  u' (cos th, sin th) + v omega (-sin th, cos th) of that step's command. */
    ftk_real a_model[2];
    ftk_real t_last;      /**< time of the previous step (and correction), s (valid if started) */
    int started;          /**< nonzero once a step was taken since the reset */
} ftk_observer;

/** Check an observer configuration (finite bandwidth > 0, order 1 or 2). */
ftk_status ftk_observer_config_check(const ftk_observer_config *ocfg);

/**
 * The correction gains K(T) for a correction span seconds after the previous one: order + 2
 * values (1, 1/s, 1/s^2 and, for order 2, 1/s^3) written to gains; all 0 if span <= 0.
 * With beta = exp(-bandwidth span) and q = 1 - beta:
 *   order 1: (1 - beta^3, 3 q^2 (1 + beta) / (2 span), q^3 / span^2)
 *   order 2: (1 - beta^4, q^2 (11 beta^2 + 14 beta + 11) / (6 span), 2 q^3 (1 + beta) / span^2, q^4 / span^3)
 *
 * @return FTK_OK; FTK_ERR_NULL, FTK_ERR_NONFINITE (span) or a configuration error.
 */
ftk_status ftk_observer_gains(const ftk_observer_config *ocfg, ftk_real span, ftk_real *gains);

/** Start the observer over: it is initialised at the next ftk_observer_step (the measured position, the
 *  law's velocity: measured, or u (cos th, sin th); d = 0). */
ftk_status ftk_observer_reset(const ftk_observer_config *ocfg, ftk_observer *obs);

/**
 * One controller step with the observer in the outer loop (ObserverController.step of the Python
 * reference with outer_update true: the C controller has no held outer loop, so every call
 * corrects the observer with meas->x, meas->y).
 *
 * The observer is predicted to t and corrected; then ftk_step runs with the velocity v_hat
 * (has_velocity = 1; a measured velocity only starts the observer) and the reference
 * acceleration ref - d_hat, which is the outer loop
 * a = p_d'' - kd (v_hat - p_d') - kp e [- ki int e] - d_hat.
 *
 * @param cfg, state  the controller, as for ftk_step (reset with ftk_reset)
 * @param ocfg, obs   the observer (reset with ftk_observer_reset)
 * @param t           time, s (not before the previous step)
 * @param meas        measured position (m), heading (rad), optional velocity (m/s)
 * @param ref         reference at t
 * @param cmd         the command
 * @return the status of ftk_step; FTK_ERR_NULL, FTK_ERR_NONFINITE, FTK_ERR_RANGE or FTK_ERR_TIME for
 *         bad inputs. On an error (status < 0) neither state nor obs changes and cmd (if not
 *         NULL) holds a zero command with saturated = 1.
 */
ftk_status ftk_observer_step(const ftk_config *cfg, ftk_state *state, const ftk_observer_config *ocfg,
                             ftk_observer *obs, ftk_real t, const ftk_measurement *meas,
                             const ftk_reference_point *ref, ftk_command *cmd);

/* ------------------------------------------------------------------ sensor-in-the-loop simulation */

/*
 * The multi-rate sensor loop of flatrack.simulation.sensing (simulate_batch):
 * per inner step k (t_k = k / inner_rate_hz) the interval sensors (gyro,
 * accelerometer, encoders) report the last step, the estimator propagates
 * heading and position, the absolute sensors (magnetometer, positioning fix,
 * with their latency) correct it, the outer loop runs at outer_rate_hz (or
 * every step with predict_between), the inner loop every step, and the
 * actuators and the kinematic plant (true geometry, slip, drift, delay,
 * wheel limits) apply the command over the step. Same arithmetic as the
 * Python stages, so that a robot's run agrees with Python to rounding.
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
 * (1..FTK_MAX_THREADS). workspace holds n * ftk_sensing_check().workspace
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

/* ------------------------------------------------------------------ library */

/** A short English description of a status (a static string, never NULL). */
const char *ftk_status_string(ftk_status status);

/** The library's version, "major.minor.patch" (a static string; the FTK_VERSION the
 *  library was compiled with). */
const char *ftk_version(void);

/**
 * Check that a program and the library agree: the program's FTK_VERSION has
 * the library's major version and is not newer than the library's, and the
 * program's sizeof(ftk_real) is the library's (both built with or both without
 * FTK_USE_FLOAT). Call it through FTK_ABI_CHECK(), once at start-up.
 *
 * @param version    the program's FTK_VERSION
 * @param real_size  the program's sizeof(ftk_real), bytes
 * @return FTK_OK, or FTK_ERR_ABI if they disagree.
 */
ftk_status ftk_abi_check(int version, size_t real_size);

/** ftk_abi_check with the including program's FTK_VERSION and sizeof(ftk_real). */
#define FTK_ABI_CHECK() ftk_abi_check(FTK_VERSION, sizeof(ftk_real))

#ifdef __cplusplus
}
#endif

#endif /* FLATRACK_H */
