"""cffi build script of :mod:`flatrack._ftk`, the compiled C core (``c/``).

Run by setuptools through ``setup.py`` (``cffi_modules``) during the normal
``pip install``; no manual step. The declarations below are checked against
``c/include/flatrack.h`` by the C compiler (cffi's API mode compiles them
together with the header), so a mismatch fails the build instead of
corrupting memory.
"""

from __future__ import annotations

from pathlib import Path

from cffi import FFI

# Paths relative to the project root (setuptools runs this from there).
_ROOT = Path("c")
# The core library's sources and the batch simulator (ftk_batch.c, POSIX threads).
SOURCES = [str(_ROOT / "src" / n) for n in ("ftk_controller.c", "ftk_trajectory.c", "ftk_sim.c", "ftk_status.c",
                                            "ftk_batch.c")] + [str(_ROOT / "gen" / "ftk_superellipse.c")]

CDEF = """
typedef double ftk_real;
#define FTK_MAX_THREADS 64
#define FTK_MAX_SUBSTEPS ...
#define FTK_VERSION ...

typedef enum ftk_status {
    FTK_OK = 0, FTK_FALLBACK = 1, FTK_ERR_NULL = -1, FTK_ERR_NONFINITE = -2, FTK_ERR_RANGE = -3,
    FTK_ERR_TIME = -4, FTK_ERR_OVERFLOW = -5, FTK_ERR_REFERENCE = -6, FTK_ERR_CAPACITY = -7,
    FTK_ERR_THREAD = -8, FTK_ERR_ABI = -9
} ftk_status;
typedef enum ftk_direction { FTK_FORWARD = 0, FTK_BIDIRECTIONAL = 1 } ftk_direction;

typedef struct ftk_limits {
    ftk_real v_max; ftk_real omega_max; ftk_real a_max; ftk_real wheel_speed_max; ftk_real integral_max;
} ftk_limits;
typedef struct ftk_config {
    ftk_real kp; ftk_real kd; ftk_real ki; ftk_direction direction; ftk_real eps; ftk_limits limits;
    ftk_real wheel_radius; ftk_real track_width;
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
} ftk_command;
typedef struct ftk_state {
    ftk_real u; ftk_real ix; ftk_real iy; ftk_real t_last; int has_last; ftk_real last_u_dot;
    ftk_real last_e_x; ftk_real last_e_y; int last_saturated; const ftk_config *config;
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
    FTK_SAMPLE_WIDTH
};
#define FTK_LIMIT_ACCEL ...
#define FTK_LIMIT_TURN_RATE ...
#define FTK_LIMIT_SPEED ...
#define FTK_LIMIT_WHEEL ...
#define FTK_LIMIT_HELD ...
size_t ftk_sim_sample_count(const ftk_sim_settings *sim);
ftk_status ftk_simulate(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sim_settings *sim,
                        const ftk_initial *initial, ftk_real *out, size_t capacity, ftk_initial *final,
                        ftk_real *max_error);
typedef struct ftk_run_summary {
    ftk_initial final; ftk_real max_error; ftk_real final_error; ftk_status status;
} ftk_run_summary;
ftk_status ftk_simulate_batch(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n,
                              const ftk_config *configs, const ftk_initial *initials,
                              ftk_run_summary *summaries, int n_threads);
const char *ftk_status_string(ftk_status status);
const char *ftk_version(void);
ftk_status ftk_abi_check(int version, size_t real_size);

extern "Python" int ftk_python_reference(void *user, ftk_real t, ftk_real *ref);
"""

ffibuilder = FFI()
ffibuilder.cdef(CDEF)
ffibuilder.set_source(
    "flatrack._ftk",
    '#include "flatrack.h"\n',
    sources=SOURCES,
    include_dirs=[str(_ROOT / "include"), str(_ROOT / "src")],
    # -fno-tree-slp-vectorize: see c/CMakeLists.txt (fewer instructions per controller step)
    extra_compile_args=["-std=c99", "-O2", "-ffp-contract=off", "-fno-tree-slp-vectorize"],
    libraries=["m", "pthread"],
)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
