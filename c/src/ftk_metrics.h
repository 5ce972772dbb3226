/*
 * The tracking metrics of a run as it goes (flatrack.core.metrics.tracking_metrics):
 * one accumulator, fed sample by sample, shared by the sampled simulator's
 * ftk_sample_metrics (ftk_sim.c) and the sensor loop (ftk_sensing.c).
 * Internal; not part of the public API.
 */
#ifndef FTK_METRICS_H
#define FTK_METRICS_H

#include <string.h>

#include "ftk_internal.h"

typedef struct ftk_metrics_acc {
    ftk_real band, ss_start; /* settling band (m); first time of the steady state (s) */
    ftk_real max_err, ss_sum, iae, ise, effort, radial_max, radial_sum, t_saturated, t_singular;
    ftk_real prev_t, prev_err, prev_err2, prev_effort, first_t, first_err, last_err, settle_t;
    size_t n, ss_count;
    int prev_saturated, prev_singular, pending, any_outside;
} ftk_metrics_acc;

static inline void ftk_metrics_start(ftk_metrics_acc *m, ftk_real band, ftk_real ss_start)
{
    memset(m, 0, sizeof *m);
    m->band = band;
    m->ss_start = ss_start;
}

/* Add the sample at t (s): error (ex, ey) in m, command v (m/s), omega (rad/s), a_x, a_y (m/s^2),
 * flags. Returns |e| (m). */
static FTK_ALWAYS_INLINE ftk_real ftk_metrics_add(ftk_metrics_acc *m, ftk_real t, ftk_real ex, ftk_real ey,
                                                  ftk_real v, ftk_real omega, ftk_real a_x, ftk_real a_y,
                                                  int saturated, int singular)
{
    const ftk_real err2 = ex * ex + ey * ey, err = FTK_SQRT(err2);
    const ftk_real effort = a_x * a_x + a_y * a_y;
    const ftk_real radial = FTK_FABS(v * omega);
    if (m->n > 0) {
        const ftk_real dt = t - m->prev_t;
        m->iae += FTK_R(0.5) * (err + m->prev_err) * dt;
        m->ise += FTK_R(0.5) * (err2 + m->prev_err2) * dt;
        m->effort += FTK_R(0.5) * (effort + m->prev_effort) * dt;
        m->t_saturated += m->prev_saturated ? dt : FTK_R(0.0);
        m->t_singular += m->prev_singular ? dt : FTK_R(0.0);
    } else {
        m->first_t = t;
        m->first_err = err;
    }
    if (m->pending) { /* the sample after the last one outside the band so far */
        m->settle_t = t;
        m->pending = 0;
    }
    if (err > m->band) {
        m->pending = 1;
        m->any_outside = 1;
    }
    m->max_err = err > m->max_err ? err : m->max_err;
    if (t >= m->ss_start) {
        m->ss_sum += err;
        ++m->ss_count;
    }
    m->radial_max = radial > m->radial_max ? radial : m->radial_max;
    m->radial_sum += radial;
    m->prev_t = t;
    m->prev_err = err;
    m->prev_err2 = err2;
    m->prev_effort = effort;
    m->prev_saturated = saturated;
    m->prev_singular = singular;
    m->last_err = err;
    ++m->n;
    return err;
}

static inline void ftk_metrics_finish(const ftk_metrics_acc *m, ftk_tracking_metrics *out)
{
    const ftk_real duration = m->prev_t - m->first_t;
    const ftk_real n = (ftk_real)(m->n > 0 ? m->n : 1);
    out->max_deviation_m = m->max_err;
    out->settling_time_s = !m->any_outside ? FTK_R(0.0) : (m->pending ? FTK_R(-1.0) : m->settle_t);
    out->steady_state_mean_error_m = m->ss_count > 0 ? m->ss_sum / (ftk_real)m->ss_count : FTK_R(0.0);
    out->rms_error_m = duration > 0 ? FTK_SQRT(m->ise / duration) : m->first_err;
    out->iae_m_s = m->iae;
    out->ise_m2_s = m->ise;
    out->final_error_m = m->last_err;
    out->peak_radial_accel_m_s2 = m->radial_max;
    out->mean_radial_accel_m_s2 = m->radial_sum / n;
    out->control_effort_m2_s3 = m->effort;
    out->time_saturated_s = m->t_saturated;
    out->time_near_singular_s = m->t_singular;
    out->duration_s = duration;
}

#endif /* FTK_METRICS_H */
