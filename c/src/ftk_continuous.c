/*
 * The continuous closed loop (flatrack.simulation.continuous): the right-hand
 * side of the ODE in s = (x, y, theta, u, ix, iy) that an adaptive integrator
 * solves, with the reference of a C trajectory and the law of ftk_law.
 */
#include "ftk_internal.h"

ftk_status ftk_continuous_rhs(const ftk_config *cfg, const ftk_trajectory *traj, ftk_real t, const ftk_real *s,
                              ftk_real *ds, ftk_eval_budget *budget)
{
    ftk_reference_point ref;
    ftk_measurement meas;
    ftk_law_output out;
    ftk_status status;
    int i;
    if (ds == NULL) {
        return FTK_ERR_NULL;
    }
    for (i = 0; i < FTK_CONTINUOUS_STATES; ++i) {
        ds[i] = 0;
    }
    if (cfg == NULL || traj == NULL || s == NULL) {
        return FTK_ERR_NULL;
    }
    if (budget != NULL) {
        /* Counted before anything else can fail, as the Python right-hand side counts every call. */
        if (budget->used >= budget->limit) {
            return FTK_ERR_CAPACITY;
        }
        ++budget->used;
    }
    status = ftk_reference_eval(traj, t, &ref);
    if (status != FTK_OK) {
        return status;
    }
    meas.x = s[0];
    meas.y = s[1];
    meas.theta = s[2];
    meas.has_velocity = 0;
    meas.vx = 0;
    meas.vy = 0;
    status = ftk_law(cfg, &meas, s[3], s[4], s[5], &ref, &out);
    if (status < 0) {
        return status;
    }
    ds[0] = out.v * FTK_COS(s[2]);
    ds[1] = out.v * FTK_SIN(s[2]);
    ds[2] = out.omega;
    ds[3] = out.u_dot;
    if (cfg->ki != 0 && !out.saturated) {
        /* Anti-windup: past +-integral_max an axis integrates only back towards zero. */
        const ftk_real imax = cfg->limits.integral_max;
        ds[4] = (FTK_FABS(s[4]) < imax || s[4] * out.e_x < 0) ? out.e_x : FTK_R(0.0);
        ds[5] = (FTK_FABS(s[5]) < imax || s[5] * out.e_y < 0) ? out.e_y : FTK_R(0.0);
    }
    return status;
}
