"""cffi build script of :mod:`flatrack._ftk`, the compiled C core (``c/``).

Run by setuptools through ``setup.py`` (``cffi_modules``) during the normal
``pip install``; no manual step. The declarations below are checked against
the C headers by the C compiler (cffi's API mode compiles them together with
``c/include/flatrack.h``, which includes the microcontroller API
``ftk_controller_api.h`` and the simulators' ``ftk_simulation_api.h``), so a
mismatch fails the build instead of corrupting memory.
"""

from __future__ import annotations

from pathlib import Path

from cffi import FFI

# Paths relative to the project root (setuptools runs this from there).
_ROOT = Path("c")
# The core library's sources (c/CMakeLists.txt FTK_SOURCES) and the batch simulator (ftk_batch.c, POSIX threads).
SOURCES = [str(_ROOT / "src" / n) for n in ("ftk_controller.c", "ftk_trajectory.c", "ftk_sim.c", "ftk_status.c",
                                            "ftk_estimators.c", "ftk_observer.c", "ftk_sensing.c", "ftk_batch.c",
                                            "ftk_continuous.c", "ftk_peers.c", "ftk_mppi.c")] + \
    [str(_ROOT / "gen" / "ftk_superellipse.c")]

CDEF = """
typedef double ftk_real;
#define FTK_MAX_THREADS ...
#define FTK_MAX_SUBSTEPS ...
static const double FTK_MAX_MAGNITUDE;
static const double FTK_SOFT_IRON_MAX_CONDITION;
static const double FTK_MAX_LATENCY_S;
#define FTK_VERSION ...

typedef enum ftk_status {
    FTK_OK = 0, FTK_FALLBACK = 1, FTK_ERR_NULL = -1, FTK_ERR_NONFINITE = -2, FTK_ERR_RANGE = -3,
    FTK_ERR_TIME = -4, FTK_ERR_OVERFLOW = -5, FTK_ERR_REFERENCE = -6, FTK_ERR_CAPACITY = -7,
    FTK_ERR_THREAD = -8, FTK_ERR_ABI = -9, FTK_ERR_BUDGET = -10
} ftk_status;
typedef enum ftk_direction { FTK_FORWARD = 0, FTK_BIDIRECTIONAL = 1 } ftk_direction;
typedef enum ftk_at_end { FTK_AT_END_STOP = 0, FTK_AT_END_HOLD = 1 } ftk_at_end;
static const double FTK_SPAN_SLACK;

typedef struct ftk_limits {
    ftk_real v_max; ftk_real omega_max; ftk_real a_max; ftk_real wheel_speed_max; ftk_real integral_max;
} ftk_limits;
typedef struct ftk_config {
    ftk_real kp; ftk_real kd; ftk_real ki; ftk_direction direction; ftk_real eps; ftk_limits limits;
    ftk_real wheel_radius; ftk_real track_width; ftk_at_end at_end;
} ftk_config;
typedef struct ftk_measurement {
    ftk_real x; ftk_real y; ftk_real theta; int has_velocity; ftk_real vx; ftk_real vy;
} ftk_measurement;
typedef struct ftk_reference_point { ftk_real ref[6]; } ftk_reference_point;
typedef struct ftk_law_output {
    ftk_real v; ftk_real omega; ftk_real u_dot; ftk_real a_t; ftk_real a_x; ftk_real a_y; ftk_real e_x;
    ftk_real e_y; int saturated; int near_singular; unsigned limits;
} ftk_law_output;
typedef struct ftk_command {
    ftk_real v; ftk_real omega; ftk_real wheel_left; ftk_real wheel_right; ftk_real a_t; ftk_real a_x;
    ftk_real a_y; ftk_real e_x; ftk_real e_y; int saturated; int near_singular; unsigned limits;
    int reference_ended;
} ftk_command;
typedef struct ftk_state {
    ftk_real u; ftk_real ix; ftk_real iy; ftk_real t_last; int has_last; ftk_real last_u_dot;
    ftk_real last_e_x; ftk_real last_e_y; int last_saturated; int stopping; const ftk_config *config;
} ftk_state;

typedef enum ftk_trajectory_kind {
    FTK_TRAJ_SINUSOID = 1, FTK_TRAJ_FIGURE_EIGHT = 2, FTK_TRAJ_SUPERELLIPSE = 3, FTK_TRAJ_POLYNOMIAL = 4,
    FTK_TRAJ_CIRCLE = 5, FTK_TRAJ_PIECEWISE = 6, FTK_TRAJ_CALLBACK = 7
} ftk_trajectory_kind;
typedef struct ftk_sinusoid {
    ftk_real speed; ftk_real amplitude; ftk_real omega; ftk_real phase; ftk_real x0; ftk_real y0;
} ftk_sinusoid;
typedef struct ftk_figure_eight {
    ftk_real x_amplitude; ftk_real y_amplitude; ftk_real period; ftk_real cx; ftk_real cy;
} ftk_figure_eight;
typedef struct ftk_superellipse {
    ftk_real radius; ftk_real period; ftk_real exponent; ftk_real cx; ftk_real cy;
} ftk_superellipse;
typedef struct ftk_polynomial { const ftk_real *x; size_t nx; const ftk_real *y; size_t ny; } ftk_polynomial;
typedef struct ftk_circle { ftk_real cx; ftk_real cy; ftk_real radius; ftk_real speed; ftk_real phase; } ftk_circle;
typedef struct ftk_piecewise { const ftk_real *breaks; size_t n_segments; const ftk_real *coeffs; } ftk_piecewise;
typedef int (*ftk_reference_fn)(void *user, ftk_real t, ftk_real *ref);
typedef struct ftk_callback { ftk_reference_fn fn; void *user; } ftk_callback;
typedef union ftk_trajectory_params {
    ftk_sinusoid sinusoid; ftk_figure_eight figure_eight; ftk_superellipse superellipse;
    ftk_polynomial polynomial; ftk_circle circle; ftk_piecewise piecewise; ftk_callback callback;
} ftk_trajectory_params;
typedef struct ftk_trajectory { ftk_trajectory_kind kind; ftk_trajectory_params params; } ftk_trajectory;

ftk_status ftk_trajectory_check(const ftk_trajectory *traj);
ftk_status ftk_reference_eval(const ftk_trajectory *traj, ftk_real t, ftk_reference_point *out);
ftk_status ftk_config_check(const ftk_config *cfg);
ftk_status ftk_config_default(ftk_config *cfg, ftk_real kp, ftk_real kd);
ftk_status ftk_law(const ftk_config *cfg, const ftk_measurement *meas, ftk_real u, ftk_real ix, ftk_real iy,
                   const ftk_reference_point *ref, ftk_law_output *out);
ftk_status ftk_reset(const ftk_config *cfg, ftk_state *state, ftk_real t0, ftk_real u0, ftk_real ix0, ftk_real iy0);
ftk_status ftk_step(const ftk_config *cfg, ftk_state *state, ftk_real t, const ftk_measurement *meas,
                    const ftk_reference_point *ref, ftk_command *cmd);
ftk_status ftk_step_trajectory(const ftk_config *cfg, ftk_state *state, const ftk_trajectory *traj, ftk_real t,
                               const ftk_measurement *meas, ftk_command *cmd, ftk_reference_point *ref_out);
ftk_status ftk_wheel_speeds(const ftk_config *cfg, ftk_real v, ftk_real omega, ftk_real *wheel_left,
                            ftk_real *wheel_right);

typedef struct ftk_initial { ftk_real x; ftk_real y; ftk_real theta; ftk_real u; } ftk_initial;
ftk_status ftk_unicycle_rk4(ftk_real *pose, ftk_real v, ftk_real omega, ftk_real dt, int substeps);
typedef struct ftk_sim_settings { ftk_real duration; ftk_real rate_hz; int substeps; } ftk_sim_settings;
enum ftk_sample_column {
    FTK_COL_T = 0, FTK_COL_X, FTK_COL_Y, FTK_COL_THETA, FTK_COL_U, FTK_COL_REF, FTK_COL_V = 11, FTK_COL_OMEGA,
    FTK_COL_A_T, FTK_COL_A_X, FTK_COL_A_Y, FTK_COL_SATURATED, FTK_COL_NEAR_SINGULAR, FTK_COL_LIMITS,
    FTK_COL_E_X, FTK_COL_E_Y, FTK_COL_WHEEL_LEFT, FTK_COL_WHEEL_RIGHT, FTK_SAMPLE_WIDTH
};
typedef struct ftk_tracking_metrics {
    ftk_real max_deviation_m; ftk_real settling_time_s; ftk_real steady_state_mean_error_m; ftk_real rms_error_m;
    ftk_real iae_m_s; ftk_real ise_m2_s; ftk_real final_error_m; ftk_real peak_radial_accel_m_s2;
    ftk_real mean_radial_accel_m_s2; ftk_real control_effort_m2_s3; ftk_real time_saturated_s;
    ftk_real time_near_singular_s; ftk_real duration_s;
} ftk_tracking_metrics;
ftk_status ftk_sample_metrics(const ftk_real *rows, size_t n_rows, ftk_real settling_band_m,
                              ftk_real steady_state_window_s, ftk_tracking_metrics *out);
#define FTK_FLAG_NEAR_SINGULAR ...
ftk_status ftk_simulate_metrics(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sim_settings *sim,
                                const ftk_initial *initial, ftk_real *out, size_t capacity, ftk_real settling_band_m,
                                ftk_real steady_state_window_s, unsigned char *flags, ftk_tracking_metrics *metrics);
#define FTK_LIMIT_ACCEL ...
#define FTK_LIMIT_TURN_RATE ...
#define FTK_LIMIT_SPEED ...
#define FTK_LIMIT_WHEEL ...
#define FTK_LIMIT_HELD ...
size_t ftk_sim_sample_count(const ftk_sim_settings *sim);
ftk_status ftk_simulate(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sim_settings *sim,
                        const ftk_initial *initial, ftk_real *out, size_t capacity, ftk_initial *final,
                        ftk_real *max_error);
#define FTK_CONTINUOUS_STATES 6
typedef struct ftk_eval_budget { size_t used; size_t limit; } ftk_eval_budget;
ftk_status ftk_continuous_rhs(const ftk_config *cfg, const ftk_trajectory *traj, ftk_real t, const ftk_real *s,
                              ftk_real *ds, ftk_eval_budget *budget);
typedef struct ftk_continuous_settings {
    ftk_real t0; ftk_real t_end; ftk_real rtol; ftk_real atol;
} ftk_continuous_settings;
typedef struct ftk_continuous_stats {
    size_t evaluations; size_t steps; ftk_real t_stop; int step_too_small;
} ftk_continuous_stats;
ftk_status ftk_continuous_solve(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_real *s0,
                                const ftk_continuous_settings *settings, const ftk_real *t_out, size_t n_out,
                                ftk_real *s_out, ftk_eval_budget *budget, ftk_continuous_stats *stats);

typedef struct ftk_run_summary {
    ftk_initial final; ftk_real max_error; ftk_real final_error; ftk_status status;
} ftk_run_summary;
ftk_status ftk_simulate_batch(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n,
                              const ftk_config *configs, const ftk_initial *initials,
                              ftk_run_summary *summaries, int n_threads);
typedef enum ftk_heading_filter {
    FTK_HEADING_EKF = 0, FTK_HEADING_COMPLEMENTARY = 1, FTK_HEADING_TRUTH = 2
} ftk_heading_filter;
typedef enum ftk_position_mode {
    FTK_POSITION_ODOMETRY = 0, FTK_POSITION_IMU = 1, FTK_POSITION_HOLD = 2, FTK_POSITION_TRUTH = 3
} ftk_position_mode;
typedef struct ftk_heading_ekf {
    ftk_real theta; ftk_real bias; ftk_real p00; ftk_real p01; ftk_real p11; ftk_real q_gyro; ftk_real q_walk;
    ftk_real gate_sigma;
} ftk_heading_ekf;
typedef struct ftk_complementary { ftk_real theta; ftk_real bias; ftk_real tau; ftk_real bias_tau; } ftk_complementary;
typedef struct ftk_position_estimate {
    ftk_real x, y; ftk_real speed; ftk_real gain; ftk_real speed_gain; ftk_real gate;
} ftk_position_estimate;
ftk_status ftk_wrap_angle(ftk_real a, ftk_real *out);
ftk_status ftk_ekf_init(ftk_heading_ekf *f, ftk_real theta0, ftk_real theta_std, ftk_real bias_std,
                        ftk_real gyro_noise_std, ftk_real bias_walk, ftk_real gate_sigma);
ftk_status ftk_ekf_predict(ftk_heading_ekf *f, ftk_real gyro_rate, ftk_real dt);
ftk_status ftk_ekf_update(ftk_heading_ekf *f, ftk_real measured, ftk_real variance, ftk_real reference,
                          int *accepted);
ftk_status ftk_complementary_init(ftk_complementary *f, ftk_real theta0, ftk_real tau, ftk_real bias_tau);
ftk_status ftk_complementary_predict(ftk_complementary *f, ftk_real gyro_rate, ftk_real dt);
ftk_status ftk_complementary_update(ftk_complementary *f, ftk_real measured, ftk_real interval, ftk_real reference);
ftk_status ftk_position_predict(ftk_position_estimate *p, ftk_real speed, ftk_real theta_mid, ftk_real dt);
ftk_status ftk_position_correct(ftk_position_estimate *p, ftk_real zx, ftk_real zy, ftk_real ref_x, ftk_real ref_y,
                                ftk_real theta, ftk_real interval, int *accepted);
typedef struct ftk_sensor_spec {
    int enabled; ftk_real rate_hz; ftk_real noise_std; ftk_real latency_s; ftk_real stuck_from_s;
} ftk_sensor_spec;
typedef struct ftk_sensor_suite {
    int ideal; ftk_sensor_spec lps; ftk_sensor_spec gyro; ftk_sensor_spec accel; ftk_sensor_spec mag;
    ftk_sensor_spec encoders; ftk_real lps_bias[2]; ftk_real gyro_bias_walk; ftk_real mag_hard_iron[2];
    ftk_real mag_soft_iron[4]; int encoder_ticks_per_rev;
} ftk_sensor_suite;
typedef struct ftk_estimator_spec {
    ftk_heading_filter heading; ftk_position_mode position; ftk_real position_gain; ftk_real speed_gain;
    ftk_real gate_m; ftk_real heading_gate_sigma; ftk_real complementary_tau_s; ftk_real bias_tau_s;
    int use_magnetometer; int use_course; ftk_real course_min_speed; ftk_real initial_heading_std;
    ftk_real gyro_bias_std; int estimated_velocity;
} ftk_estimator_spec;
typedef struct ftk_observer_config { ftk_real bandwidth; int order; } ftk_observer_config;
typedef struct ftk_calibration_config {
    int enabled; ftk_real window_s; ftk_real forgetting; ftk_real prior_m2; ftk_real min_distance_m;
    ftk_real min_turn_rad; ftk_real scale_min; ftk_real scale_max;
} ftk_calibration_config;
typedef struct ftk_sensing_config {
    ftk_sensor_suite sensors; ftk_estimator_spec estimator; ftk_real duration; ftk_real inner_rate_hz;
    ftk_real outer_rate_hz; int predict_between; int substeps; ftk_real disturbance_accel[2];
    ftk_real actuator_delay_s; ftk_real settling_band_m; ftk_real steady_state_window_s;
    ftk_observer_config observer; ftk_calibration_config calibration;
} ftk_sensing_config;
typedef struct ftk_plant_params {
    ftk_real wheel_radius; ftk_real track_width; ftk_real longitudinal_slip; ftk_real lateral_slip_s;
    ftk_real accel_std; ftk_real accel_time_constant_s; ftk_real wheel_speed_max; ftk_real wheel_accel_max;
} ftk_plant_params;
typedef struct ftk_draws { const ftk_real *data; size_t sample_stride; size_t robot_stride; } ftk_draws;
typedef struct ftk_flag_draws { const unsigned char *data; size_t sample_stride; size_t robot_stride; } ftk_flag_draws;
typedef struct ftk_sensing_draws {
    ftk_draws lps_noise; ftk_draws lps_outlier; ftk_flag_draws lps_valid;
    ftk_draws gyro_noise; ftk_draws gyro_bias; ftk_draws gyro_outlier; ftk_flag_draws gyro_valid;
    ftk_draws accel_noise; ftk_draws accel_bias; ftk_draws accel_outlier; ftk_flag_draws accel_valid;
    ftk_draws mag_noise; ftk_draws mag_outlier; ftk_flag_draws mag_valid;
    ftk_draws encoder_offset; ftk_draws encoder_outlier; ftk_flag_draws encoder_valid;
    ftk_draws disturbance_noise;
} ftk_sensing_draws;
typedef struct ftk_series { ftk_real *data; size_t sample_stride; size_t robot_stride; } ftk_series;
typedef struct ftk_flag_series { unsigned char *data; size_t sample_stride; size_t robot_stride; } ftk_flag_series;
typedef struct ftk_sensing_record {
    ftk_series x, y, theta; ftk_series u; ftk_series true_v, true_omega;
    ftk_series x_hat, y_hat, theta_hat, speed_hat; ftk_series fix_age;
    ftk_series v, omega, wheel_left, wheel_right, a_t, a_x, a_y; ftk_series wheel_left_applied, wheel_right_applied;
    ftk_flag_series saturated; ftk_flag_series near_singular; ftk_flag_series actuator_saturated;
    ftk_flag_series limits; ftk_series lps; ftk_flag_series lps_valid; ftk_series gyro, mag, odometry;
    ftk_series radius_scale, track_scale; ftk_flag_series calibration_used;
} ftk_sensing_record;
typedef struct ftk_sensing_sizes {
    size_t steps; size_t lps; size_t gyro; size_t accel; size_t mag; size_t encoders; size_t workspace;
} ftk_sensing_sizes;
typedef struct ftk_sensing_metrics {
    ftk_tracking_metrics tracking; ftk_real time_without_fix_s; ftk_real longest_fix_gap_s;
    ftk_real peak_error_m; ftk_real heading_rms_error_rad; ftk_real heading_max_error_rad;
    ftk_real position_estimate_rms_m; ftk_real time_actuator_saturated_s; ftk_real max_wheel_speed_rad_s;
    ftk_real max_abs_omega_rad_s; int outputs_finite;
} ftk_sensing_metrics;
typedef struct ftk_sensing_summary {
    size_t fixes_rejected; ftk_status status; ftk_sensing_metrics metrics;
} ftk_sensing_summary;
ftk_status ftk_sensing_check(const ftk_sensing_config *scfg, ftk_sensing_sizes *sizes);
ftk_status ftk_simulate_sensing(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sensing_config *scfg,
                                const ftk_initial *initial, const ftk_plant_params *plant,
                                const ftk_sensing_draws *draws, const ftk_sensing_record *record, ftk_real *workspace,
                                size_t workspace_size, ftk_sensing_summary *summary);
ftk_status ftk_simulate_sensing_batch(const ftk_config *cfg, const ftk_trajectory *traj,
                                      const ftk_sensing_config *scfg, const ftk_initial *initial, size_t n,
                                      const ftk_plant_params *plants, const ftk_sensing_draws *draws,
                                      const ftk_sensing_record *record, ftk_real *workspace, size_t workspace_size,
                                      ftk_sensing_summary *summaries, int n_threads);

const char *ftk_status_string(ftk_status status);
const char *ftk_version(void);
ftk_status ftk_abi_check(int version, size_t real_size);

/* the closed-form peers (c/include/ftk_peers_api.h) */
typedef enum ftk_peer_kind {
    FTK_PEER_KANAYAMA = 0, FTK_PEER_RAMSETE = 1, FTK_PEER_FEEDFORWARD = 2, FTK_PEER_PURE_PURSUIT = 3,
    FTK_PEER_LTV_LQR = 4
} ftk_peer_kind;
#define FTK_PEER_MAX_SAMPLES ...
#define FTK_PEER_MAX_TABLE ...
#define FTK_PEER_SIM_COLUMNS ...
typedef struct ftk_peer_config {
    ftk_peer_kind kind; ftk_real dt; ftk_real k_x; ftk_real k_y; ftk_real k_th; ftk_real b; ftk_real zeta;
    int lookahead_by_time; ftk_real lookahead_time; ftk_real min_lookahead;
    ftk_real max_lookahead; ftk_real k_along; int samples; ftk_real rotate_min_angle; ftk_real rotate_omega;
    const ftk_real *lqr_gains; size_t lqr_count; long lqr_index0; ftk_real lqr_step;
} ftk_peer_config;
typedef struct ftk_peer_state {
    ftk_real v; ftk_real u; ftk_real u_dot; ftk_real t_last; int has_last; ftk_real ref_direction;
    int ref_reverse; ftk_real ref_theta; int has_ref;
} ftk_peer_state;
typedef struct ftk_peer_pose {
    ftk_real x; ftk_real y; ftk_real theta; ftk_real v; ftk_real omega; ftk_real a; ftk_real direction;
    int reverse;
} ftk_peer_pose;
ftk_status ftk_peer_config_default(ftk_peer_config *pcfg, ftk_peer_kind kind, ftk_real dt);
ftk_status ftk_peer_config_check(const ftk_peer_config *pcfg);
ftk_status ftk_peer_reset(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state, ftk_real u0);
ftk_status ftk_peer_goal_times(const ftk_peer_config *pcfg, ftk_real t, ftk_real speed, ftk_real *times, size_t *n);
ftk_status ftk_peer_step(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state, ftk_real t,
                         const ftk_measurement *meas, const ftk_reference_point *ref, int ended,
                         const ftk_real *goals, size_t n_goals, ftk_command *cmd, ftk_peer_pose *pose_out);
ftk_status ftk_peer_step_trajectory(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state,
                                    const ftk_trajectory *traj, ftk_real t, const ftk_measurement *meas,
                                    ftk_command *cmd, ftk_peer_pose *pose_out);
ftk_status ftk_peer_simulate(const ftk_config *cfg, const ftk_peer_config *pcfg, const ftk_trajectory *traj,
                             ftk_real t0, ftk_real x0, ftk_real y0, ftk_real theta0, ftk_real u0, size_t n_steps,
                             int substeps, ftk_real *rows);

/* the sampling controller's rollouts (c/include/ftk_peers_api.h, c/src/ftk_mppi.c) */
typedef struct ftk_mppi_config {
    size_t samples; size_t horizon; ftk_real step; ftk_real temperature; ftk_real gamma; ftk_real v_std;
    ftk_real omega_std; ftk_real q[3]; ftk_real r[2];
} ftk_mppi_config;
#define FTK_MPPI_WORK_PER_STEP ...
#define FTK_MAX_MPPI_ROLLOUT_STEPS ...
ftk_status ftk_mppi_config_check(const ftk_mppi_config *mcfg);
ftk_status ftk_mppi_clip(const ftk_config *cfg, const ftk_mppi_config *mcfg, ftk_real v_prev, ftk_real dt,
                         ftk_real *u);
ftk_status ftk_mppi_iterate(const ftk_config *cfg, const ftk_mppi_config *mcfg, const ftk_real *pose,
                            ftk_real v_prev, ftk_real dt, const ftk_real *ref, ftk_real *samples, ftk_real *plan,
                            ftk_real *costs, ftk_real *work);

extern "Python" int ftk_python_reference(void *user, ftk_real t, ftk_real *ref);
"""

ffibuilder = FFI()
ffibuilder.cdef(CDEF)
ffibuilder.set_source(
    "flatrack._ftk",
    '#include "flatrack.h"\n#include "ftk_peers_api.h"\n',
    sources=SOURCES,
    include_dirs=[str(_ROOT / "include"), str(_ROOT / "src")],
    # -fno-tree-slp-vectorize: see c/CMakeLists.txt (fewer instructions per controller step)
    extra_compile_args=["-std=c99", "-O2", "-ffp-contract=off", "-fno-tree-slp-vectorize"],
    libraries=["m", "pthread"],
)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
