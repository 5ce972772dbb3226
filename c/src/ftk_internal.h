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
#endif

#define FTK_PI FTK_R(3.14159265358979323846)

/* Inlining of the simulator's per-sample functions into its loops (a hint elsewhere). */
#if defined(__GNUC__)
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

/* Speed-state range (lo, hi) of the direction rule, m/s. */
void ftk_u_bounds(const ftk_config *cfg, ftk_real *lo, ftk_real *hi);

/* Reference evaluation without parameter checks; returns FTK_ERR_REFERENCE if not finite. */
ftk_status ftk_reference_eval_unchecked(const ftk_trajectory *traj, ftk_real t, ftk_real *ref);

/* Generated from SymPy (c/gen/ftk_superellipse.c): the superellipse's derivatives
 * about its centre, out[2k + i] = d^k/dt^k of coordinate i, k = 0..2. */
void ftk_superellipse_derivatives(ftk_real radius, ftk_real w, ftk_real n, ftk_real t, ftk_real *out);

/* The disturbance observer's parts (ftk_observer.c; inputs not validated), which ftk_observer_step and
 * the sensor loop's multi-rate outer loop (predictions every step, corrections at outer updates) share. */
void ftk_observer_gains_core(const ftk_observer_config *ocfg, ftk_real span, ftk_real *k);
void ftk_observer_predict_axis(int order, const ftk_real *xi, ftk_real a, ftk_real span, ftk_real *out);
void ftk_observer_correct_axis(int order, ftk_real *xi, const ftk_real *k, ftk_real y);
void ftk_observer_start(ftk_observer *obs, ftk_real x, ftk_real y, ftk_real vx, ftk_real vy);
void ftk_observer_hold(ftk_observer *obs, ftk_real u_dot, ftk_real v, ftk_real omega, ftk_real c, ftk_real s);

#endif /* FTK_INTERNAL_H */
