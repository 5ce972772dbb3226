/*
 * Heading fusion and position estimation (flatrack.simulation.sensing.estimators)
 * as inline functions shared by the public, validated entry points
 * (ftk_estimators.c) and the sensor loop (ftk_sensing.c). Same operations, in
 * the same order, as the Python classes, so that both round alike.
 * Internal; not part of the public API.
 */
#ifndef FTK_ESTIMATORS_H
#define FTK_ESTIMATORS_H

#include "ftk_internal.h"

/* Python's (a + pi) % (2 pi) - pi: the floored remainder (sign of the divisor), as numpy computes it. */
static FTK_ALWAYS_INLINE ftk_real ftk_wrap(ftk_real a)
{
    const ftk_real two_pi = FTK_R(2.0) * FTK_PI;
    const ftk_real shifted = a + FTK_PI;
    ftk_real m;
    if (shifted >= 0 && shifted < two_pi) {
        return shifted - FTK_PI; /* fmod(x, y) is x itself for 0 <= x < y: the common case, without the call */
    }
    m = FTK_FMOD(shifted, two_pi);
    if (m != 0) {
        if (m < 0) {
            m += two_pi;
        }
    } else {
        m = FTK_R(0.0);
    }
    return m - FTK_PI;
}

static FTK_ALWAYS_INLINE void ftk_ekf_predict_core(ftk_heading_ekf *f, ftk_real gyro_rate, ftk_real dt)
{
    const ftk_real p00 = f->p00 - FTK_R(2.0) * dt * f->p01 + dt * dt * f->p11 + f->q_gyro * dt * dt;
    f->theta = f->theta + (gyro_rate - f->bias) * dt;
    /* F = [[1, -dt], [0, 1]]; P <- F P F' + Q */
    f->p01 = f->p01 - dt * f->p11;
    f->p00 = p00;
    f->p11 = f->p11 + f->q_walk * dt;
}

/* The update; returns whether the gate accepted the measurement (a rejected one changes nothing). */
static FTK_ALWAYS_INLINE int ftk_ekf_update_core(ftk_heading_ekf *f, ftk_real measured, ftk_real variance,
                                                 ftk_real reference)
{
    const ftk_real innov = ftk_wrap(measured - reference);
    const ftk_real s = f->p00 + variance;
    ftk_real k0, k1, p01;
    if (!(innov * innov <= (f->gate_sigma * f->gate_sigma) * s)) {
        return 0;
    }
    k0 = f->p00 / s;
    k1 = f->p01 / s;
    f->theta = f->theta + k0 * innov;
    f->bias = f->bias + k1 * innov;
    p01 = f->p01;
    f->p00 = (FTK_R(1.0) - k0) * f->p00;
    f->p01 = (FTK_R(1.0) - k0) * p01;
    f->p11 = f->p11 - k1 * p01;
    return 1;
}

static FTK_ALWAYS_INLINE void ftk_complementary_predict_core(ftk_complementary *f, ftk_real gyro_rate, ftk_real dt)
{
    f->theta = f->theta + (gyro_rate - f->bias) * dt;
}

static FTK_ALWAYS_INLINE void ftk_complementary_update_core(ftk_complementary *f, ftk_real measured,
                                                            ftk_real interval, ftk_real reference)
{
    const ftk_real innov = ftk_wrap(measured - reference);
    const ftk_real ratio = interval / f->tau;
    const ftk_real gain = ratio < FTK_R(1.0) ? ratio : FTK_R(1.0);
    f->theta = f->theta + gain * innov;
    /* Persistent innovation means the gyro reads high: a positive innovation lowers the bias. */
    f->bias = f->bias - gain * innov / f->bias_tau;
}

static FTK_ALWAYS_INLINE void ftk_position_predict_core(ftk_position_estimate *p, ftk_real speed, ftk_real c,
                                                        ftk_real s, ftk_real dt)
{
    p->speed = speed;
    p->x = p->x + speed * dt * c;
    p->y = p->y + speed * dt * s;
}

/* The correction; returns whether the fix passed the gate (a rejected one changes nothing). */
static FTK_ALWAYS_INLINE int ftk_position_correct_core(ftk_position_estimate *p, ftk_real zx, ftk_real zy,
                                                       ftk_real ref_x, ftk_real ref_y, ftk_real theta,
                                                       ftk_real interval)
{
    const ftk_real ix = zx - ref_x, iy = zy - ref_y;
    if (!(FTK_HYPOT(ix, iy) <= p->gate)) {
        return 0;
    }
    p->x = p->x + p->gain * ix;
    p->y = p->y + p->gain * iy;
    if (p->speed_gain > 0 && interval > 0) {
        const ftk_real along = ix * FTK_COS(theta) + iy * FTK_SIN(theta);
        p->speed = p->speed + p->speed_gain * along / interval;
    }
    return 1;
}

#endif /* FTK_ESTIMATORS_H */
