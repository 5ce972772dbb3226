/*
 * Internal declarations shared by the library's translation units.
 * Not installed; not part of the public API.
 */
#ifndef FTK_INTERNAL_H
#define FTK_INTERNAL_H

#include <float.h>
#include <math.h>

#include "flatrack.h"

/* Precision-dependent math: the library is built either all double or all float. */
#ifdef FTK_USE_FLOAT
#define FTK_COS cosf
#define FTK_SIN sinf
#define FTK_POW powf
#define FTK_SQRT sqrtf
#define FTK_FABS fabsf
#define FTK_COPYSIGN copysignf
#define FTK_NEARBYINT nearbyintf
#define FTK_FMOD fmodf
#define FTK_FLOOR floorf
#define FTK_HYPOT hypotf
#define FTK_ATAN2 atan2f
#define FTK_EXP expf
#define FTK_R(x) x##f
#define FTK_REAL_MAX FLT_MAX
#define FTK_EPSILON FLT_EPSILON
#define FTK_NEXTAFTER nextafterf
#else
#define FTK_COS cos
#define FTK_SIN sin
#define FTK_POW pow
#define FTK_SQRT sqrt
#define FTK_FABS fabs
#define FTK_COPYSIGN copysign
#define FTK_NEARBYINT nearbyint
#define FTK_FMOD fmod
#define FTK_FLOOR floor
#define FTK_HYPOT hypot
#define FTK_ATAN2 atan2
#define FTK_EXP exp
#define FTK_R(x) x
#define FTK_REAL_MAX DBL_MAX
#define FTK_EPSILON DBL_EPSILON
#define FTK_NEXTAFTER nextafter
#endif

#define FTK_PI FTK_R(3.14159265358979323846)

/* Inlining of the simulator's per-sample functions into its loops (a hint elsewhere). A build for size
 * (-Os, __OPTIMIZE_SIZE__) leaves the choice to the compiler, which then keeps one copy of the law that
 * both paths of ftk_step call. */
#if defined(__GNUC__) && !defined(__OPTIMIZE_SIZE__)
#define FTK_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define FTK_ALWAYS_INLINE inline
#endif

/* isfinite is a macro in C99 <math.h> and a function in C++; both spellings work here. */
#define FTK_FINITE(x) (isfinite(x))
#define FTK_SIGNBIT(x) (signbit(x))
#define FTK_ISNAN(x) (isnan(x))

/* Python's min(max(x, lo), hi): keeps x unless a bound is strictly beyond it. */
static inline ftk_real ftk_clamp(ftk_real x, ftk_real lo, ftk_real hi)
{
    if (lo > x) {
        x = lo;
    }
    if (hi < x) {
        x = hi;
    }
    return x;
}

/* numpy's float remainder (np.remainder, Python's %): the sign of the divisor. */
static inline ftk_real ftk_py_mod(ftk_real a, ftk_real b)
{
    ftk_real m = FTK_FMOD(a, b);
    if (m != 0) {
        if ((b < 0) != (m < 0)) {
            m += b;
        }
    } else {
        m = FTK_COPYSIGN(FTK_R(0.0), b);
    }
    return m;
}

/* flatrack.control.common.wrap_angle: (a + pi) % (2 pi) - pi, rad in [-pi, pi); the remainder only when
 * a leaves [-pi, pi), where (a + pi) % (2 pi) is a + pi itself (the same value, without fmod's cost). */
static inline ftk_real ftk_wrap_pi(ftk_real a)
{
    const ftk_real shifted = a + FTK_PI;
    if (shifted >= 0 && shifted < FTK_R(2.0) * FTK_PI) {
        return shifted - FTK_PI;
    }
    return ftk_py_mod(shifted, FTK_R(2.0) * FTK_PI) - FTK_PI;
}

/* The command of a refused step: at rest, flagged as held so that a caller that ignores the status
 * still sees that the law did not run. */
static inline void ftk_command_zero(ftk_command *cmd)
{
    cmd->v = 0;
    cmd->omega = 0;
    cmd->wheel_left = 0;
    cmd->wheel_right = 0;
    cmd->a_t = 0;
    cmd->a_x = 0;
    cmd->a_y = 0;
    cmd->e_x = 0;
    cmd->e_y = 0;
    cmd->saturated = 1;
    cmd->near_singular = 0;
    cmd->limits = FTK_LIMIT_HELD;
    cmd->reference_ended = 0;
}

/* 0 * x is 0 for every finite x and NaN for inf or NaN: one test covers many values. */
#define FTK_ZERO_IF_FINITE(x) (FTK_R(0.0) * (x))

/* FTK_ERR_NONFINITE unless the measurement (its velocity if it has one) and the reference are finite. */
static inline ftk_status ftk_inputs_check(const ftk_measurement *meas, const ftk_reference_point *ref)
{
    const ftk_real *r = ref->ref;
    ftk_real z = FTK_ZERO_IF_FINITE(meas->x) + FTK_ZERO_IF_FINITE(meas->y) + FTK_ZERO_IF_FINITE(meas->theta) +
                 FTK_ZERO_IF_FINITE(r[0]) + FTK_ZERO_IF_FINITE(r[1]) + FTK_ZERO_IF_FINITE(r[2]) +
                 FTK_ZERO_IF_FINITE(r[3]) + FTK_ZERO_IF_FINITE(r[4]) + FTK_ZERO_IF_FINITE(r[5]);
    if (meas->has_velocity) {
        z += FTK_ZERO_IF_FINITE(meas->vx) + FTK_ZERO_IF_FINITE(meas->vy);
    }
    return z == 0 ? FTK_OK : FTK_ERR_NONFINITE;
}

/* Speed-state range (lo, hi) of the direction rule, m/s. */
static FTK_ALWAYS_INLINE void ftk_u_bounds(const ftk_config *cfg, ftk_real *lo, ftk_real *hi)
{
    *hi = cfg->limits.v_max;
    *lo = cfg->direction == FTK_FORWARD ? FTK_R(0.0) : -cfg->limits.v_max;
}

/* The time span [start, end] (s) of a reference defined on one (a piecewise reference: its first and last
 * breaks): 1, or 0 for a reference defined for all t (and for parameters ftk_trajectory_check refuses). */
int ftk_reference_span(const ftk_trajectory *traj, ftk_real *start, ftk_real *end);

/* Reference evaluation without parameter checks; returns FTK_ERR_REFERENCE if not finite. */
ftk_status ftk_reference_eval_unchecked(const ftk_trajectory *traj, ftk_real t, ftk_real *ref);

/* Generated from SymPy (c/gen/ftk_superellipse.c): the superellipse's derivatives
 * about its centre, out[2k + i] = d^k/dt^k of coordinate i, k = 0..2. */
void ftk_superellipse_derivatives(ftk_real radius, ftk_real w, ftk_real n, ftk_real t, ftk_real *out);

/* The disturbance observer's parts (ftk_observer.c; inputs not validated), which ftk_observer_step and
 * the sensor loop's multi-rate outer loop (predictions every step, corrections at outer updates) share.
 * ftk_observer_advance predicts both axes over predict_span with the held model acceleration (observer_predict
 * in Python) and then, if correct, corrects them with the measured position y[0], y[1] and the gains for
 * gain_span (_correct); it leaves t_last to the caller. */
void ftk_observer_advance(const ftk_observer_config *ocfg, ftk_observer *obs, ftk_real predict_span, int correct,
                          ftk_real gain_span, const ftk_real *y);
void ftk_observer_start(ftk_observer *obs, ftk_real x, ftk_real y, ftk_real vx, ftk_real vy);
void ftk_observer_hold(ftk_observer *obs, ftk_real u_dot, ftk_real v, ftk_real omega, ftk_real c, ftk_real s);

#endif /* FTK_INTERNAL_H */
