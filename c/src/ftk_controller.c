/*
 * The tracking controller: the two-loop law and the stateful step.
 *
 * Mirrors flatrack.controller (control_law, TrackingController) operation for
 * operation, so that the C and Python paths agree to rounding.
 */
#include "ftk_internal.h"

const char *ftk_status_string(ftk_status status)
{
    switch (status) {
    case FTK_OK:
        return "ok";
    case FTK_ERR_NULL:
        return "a required pointer is NULL";
    case FTK_ERR_NONFINITE:
        return "an input is not finite";
    case FTK_ERR_RANGE:
        return "an input is out of range";
    case FTK_ERR_TIME:
        return "step time is before the previous step";
    case FTK_ERR_OVERFLOW:
        return "the control law overflowed; the fallback command was returned";
    case FTK_ERR_REFERENCE:
        return "the reference could not be evaluated";
    case FTK_ERR_CAPACITY:
        return "an output buffer is too small";
    case FTK_ERR_THREAD:
        return "a worker thread could not be started";
    }
    return "unknown status";
}

/* A limit is valid when it is > 0 (NaN fails the comparison); +inf means none. */
static int limit_ok(ftk_real value)
{
    return value > 0;
}

ftk_status ftk_config_check(const ftk_config *cfg)
{
    if (cfg == NULL) {
        return FTK_ERR_NULL;
    }
    if (!FTK_FINITE(cfg->kp) || !FTK_FINITE(cfg->kd) || !FTK_FINITE(cfg->ki) || !FTK_FINITE(cfg->eps) ||
        !FTK_FINITE(cfg->wheel_radius) || !FTK_FINITE(cfg->track_width)) {
        return FTK_ERR_NONFINITE;
    }
    if (cfg->direction != FTK_FORWARD && cfg->direction != FTK_BIDIRECTIONAL) {
        return FTK_ERR_RANGE;
    }
    if (!(cfg->eps > 0) || !(cfg->wheel_radius > 0) || !(cfg->track_width > 0)) {
        return FTK_ERR_RANGE;
    }
    if (!limit_ok(cfg->limits.v_max) || !limit_ok(cfg->limits.omega_max) || !limit_ok(cfg->limits.a_max) ||
        !limit_ok(cfg->limits.wheel_speed_max) || !limit_ok(cfg->limits.integral_max)) {
        return FTK_ERR_RANGE;
    }
    return FTK_OK;
}

void ftk_u_bounds(const ftk_config *cfg, ftk_real *lo, ftk_real *hi)
{
    *hi = cfg->limits.v_max;
    *lo = cfg->direction == FTK_FORWARD ? FTK_R(0.0) : -cfg->limits.v_max;
}

static void zero_output(ftk_law_output *out)
{
    out->v = 0;
    out->omega = 0;
    out->u_dot = 0;
    out->a_t = 0;
    out->a_x = 0;
    out->a_y = 0;
    out->e_x = 0;
    out->e_y = 0;
    out->saturated = 1;
    out->near_singular = 0;
}

ftk_status ftk_law_unchecked(const ftk_config *cfg, ftk_real x, ftk_real y, ftk_real c, ftk_real s,
                             const ftk_measurement *velocity, ftk_real u, ftk_real ix, ftk_real iy,
                             const ftk_real *ref, ftk_law_output *out)
{
    const ftk_limits *lim = &cfg->limits;
    ftk_real vx, vy, e_x, e_y, a_x, a_y, a_t, num, omega, u_lo, u_hi, v, u_dot;
    int saturated = 0, near_singular;

    if (velocity != NULL) {
        vx = velocity->vx;
        vy = velocity->vy;
    } else {
        vx = u * c;
        vy = u * s;
    }
    e_x = x - ref[0];
    e_y = y - ref[1];
    a_x = ref[4] - cfg->kd * (vx - ref[2]) - cfg->kp * e_x - cfg->ki * ix;
    a_y = ref[5] - cfg->kd * (vy - ref[3]) - cfg->kp * e_y - cfg->ki * iy;

    a_t = a_x * c + a_y * s;
    if (FTK_FABS(a_t) > lim->a_max) {
        a_t = FTK_COPYSIGN(lim->a_max, a_t);
        saturated = 1;
    }

    num = a_y * c - a_x * s;
    if (cfg->direction == FTK_FORWARD) {
        near_singular = u < cfg->eps;
        omega = num / (cfg->eps > u ? cfg->eps : u);
    } else {
        near_singular = FTK_FABS(u) <= cfg->eps;
        omega = near_singular ? FTK_R(0.0) : num / u;
    }
    if (FTK_FABS(omega) > lim->omega_max) {
        omega = FTK_COPYSIGN(lim->omega_max, omega);
        saturated = 1;
    }

    ftk_u_bounds(cfg, &u_lo, &u_hi);
    v = ftk_clamp(u, u_lo, u_hi);
    u_dot = a_t;
    if ((u >= u_hi && a_t > 0) || (u <= u_lo && a_t < 0)) {
        u_dot = 0;
        saturated = 1;
    }

    if (FTK_FINITE(lim->wheel_speed_max)) {
        const ftk_real r = cfg->wheel_radius;
        const ftk_real half = FTK_R(0.5) * cfg->track_width;
        const ftk_real left = FTK_FABS(v - omega * half);
        const ftk_real right = FTK_FABS(v + omega * half);
        const ftk_real peak = (right > left ? right : left) / r;
        if (peak > lim->wheel_speed_max) {
            const ftk_real scale = lim->wheel_speed_max / peak;
            v *= scale;
            omega *= scale;
            saturated = 1;
            if (u_dot * u > 0) {
                u_dot = 0;
            }
        }
    }
    if (!FTK_FINITE(v) || !FTK_FINITE(omega) || !FTK_FINITE(u_dot) || !FTK_FINITE(a_x) || !FTK_FINITE(a_y)) {
        /* Overflow from absurd inputs: hold the speed and stop turning rather than emit inf/NaN. */
        const ftk_real v_wheels = lim->wheel_speed_max * cfg->wheel_radius; /* held speed within the wheel limit */
        ftk_real v_hold = FTK_FINITE(u) ? ftk_clamp(u, u_lo, u_hi) : FTK_R(0.0);
        if (FTK_FABS(v_hold) > v_wheels) {
            v_hold = FTK_COPYSIGN(v_wheels, v_hold);
        }
        out->v = v_hold;
        out->omega = 0;
        out->u_dot = 0;
        out->a_t = 0;
        out->a_x = 0;
        out->a_y = 0;
        out->e_x = FTK_FINITE(e_x) ? e_x : FTK_R(0.0);
        out->e_y = FTK_FINITE(e_y) ? e_y : FTK_R(0.0);
        out->saturated = 1;
        out->near_singular = near_singular;
        return FTK_ERR_OVERFLOW;
    }
    out->v = v;
    out->omega = omega;
    out->u_dot = u_dot;
    out->a_t = a_t;
    out->a_x = a_x;
    out->a_y = a_y;
    out->e_x = e_x;
    out->e_y = e_y;
    out->saturated = saturated;
    out->near_singular = near_singular;
    return FTK_OK;
}

static ftk_status check_inputs(const ftk_measurement *meas, const ftk_reference_point *ref)
{
    int i;
    if (!FTK_FINITE(meas->x) || !FTK_FINITE(meas->y) || !FTK_FINITE(meas->theta)) {
        return FTK_ERR_NONFINITE;
    }
    if (meas->has_velocity && (!FTK_FINITE(meas->vx) || !FTK_FINITE(meas->vy))) {
        return FTK_ERR_NONFINITE;
    }
    for (i = 0; i < 6; ++i) {
        if (!FTK_FINITE(ref->ref[i])) {
            return FTK_ERR_NONFINITE;
        }
    }
    return FTK_OK;
}

ftk_status ftk_law(const ftk_config *cfg, const ftk_measurement *meas, ftk_real u, ftk_real ix, ftk_real iy,
                   const ftk_reference_point *ref, ftk_law_output *out)
{
    ftk_status status;
    if (out == NULL) {
        return FTK_ERR_NULL;
    }
    zero_output(out);
    if (cfg == NULL || meas == NULL || ref == NULL) {
        return FTK_ERR_NULL;
    }
    status = ftk_config_check(cfg);
    if (status != FTK_OK) {
        return status;
    }
    status = check_inputs(meas, ref);
    if (status != FTK_OK) {
        return status;
    }
    if (!FTK_FINITE(u) || !FTK_FINITE(ix) || !FTK_FINITE(iy)) {
        return FTK_ERR_NONFINITE;
    }
    return ftk_law_unchecked(cfg, meas->x, meas->y, FTK_COS(meas->theta), FTK_SIN(meas->theta),
                             meas->has_velocity ? meas : NULL, u, ix, iy, ref->ref, out);
}

ftk_status ftk_reset(const ftk_config *cfg, ftk_state *state, ftk_real t0, ftk_real u0, ftk_real ix0,
                     ftk_real iy0)
{
    ftk_status status;
    ftk_real lo, hi;
    if (cfg == NULL || state == NULL) {
        return FTK_ERR_NULL;
    }
    status = ftk_config_check(cfg);
    if (status != FTK_OK) {
        return status;
    }
    if (!FTK_FINITE(t0) || !FTK_FINITE(u0) || !FTK_FINITE(ix0) || !FTK_FINITE(iy0)) {
        return FTK_ERR_NONFINITE;
    }
    ftk_u_bounds(cfg, &lo, &hi);
    state->u = ftk_clamp(u0, lo, hi);
    state->ix = ix0;
    state->iy = iy0;
    state->t_last = t0;
    state->has_last = 0;
    state->last_u_dot = 0;
    state->last_e_x = 0;
    state->last_e_y = 0;
    state->last_saturated = 0;
    return FTK_OK;
}

void ftk_advance_unchecked(const ftk_config *cfg, ftk_state *state, ftk_real t)
{
    ftk_real dt, lo, hi;
    if (!state->has_last) {
        return;
    }
    dt = t - state->t_last;
    ftk_u_bounds(cfg, &lo, &hi);
    state->u = ftk_clamp(state->u + state->last_u_dot * dt, lo, hi);
    if (cfg->ki != 0 && !state->last_saturated) {
        const ftk_real imax = cfg->limits.integral_max;
        state->ix = ftk_clamp(state->ix + state->last_e_x * dt, -imax, imax);
        state->iy = ftk_clamp(state->iy + state->last_e_y * dt, -imax, imax);
    }
}

static void zero_command(ftk_command *cmd)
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
}

ftk_status ftk_step(const ftk_config *cfg, ftk_state *state, ftk_real t, const ftk_measurement *meas,
                    const ftk_reference_point *ref, ftk_command *cmd)
{
    ftk_status status;
    ftk_state next;
    ftk_law_output out;
    ftk_real half;

    if (cmd == NULL) {
        return FTK_ERR_NULL;
    }
    zero_command(cmd);
    if (cfg == NULL || state == NULL || meas == NULL || ref == NULL) {
        return FTK_ERR_NULL;
    }
    status = ftk_config_check(cfg);
    if (status != FTK_OK) {
        return status;
    }
    if (!FTK_FINITE(t)) {
        return FTK_ERR_NONFINITE;
    }
    status = check_inputs(meas, ref);
    if (status != FTK_OK) {
        return status;
    }
    if (!FTK_FINITE(state->u) || !FTK_FINITE(state->ix) || !FTK_FINITE(state->iy) ||
        !FTK_FINITE(state->t_last) || !FTK_FINITE(state->last_u_dot) || !FTK_FINITE(state->last_e_x) ||
        !FTK_FINITE(state->last_e_y)) {
        return FTK_ERR_NONFINITE;
    }
    if (state->has_last && t < state->t_last) {
        return FTK_ERR_TIME;
    }
    next = *state;
    ftk_advance_unchecked(cfg, &next, t);
    if (!FTK_FINITE(next.u) || !FTK_FINITE(next.ix) || !FTK_FINITE(next.iy)) {
        /* u + u_dot dt overflowed (absurd time step): refuse rather than carry inf. */
        return FTK_ERR_RANGE;
    }
    status = ftk_law_unchecked(cfg, meas->x, meas->y, FTK_COS(meas->theta), FTK_SIN(meas->theta),
                               meas->has_velocity ? meas : NULL, next.u, next.ix, next.iy, ref->ref, &out);
    next.t_last = t;
    next.has_last = 1;
    next.last_u_dot = out.u_dot;
    next.last_e_x = out.e_x;
    next.last_e_y = out.e_y;
    next.last_saturated = out.saturated;
    *state = next;

    half = FTK_R(0.5) * cfg->track_width;
    cmd->v = out.v;
    cmd->omega = out.omega;
    cmd->wheel_left = (out.v - out.omega * half) / cfg->wheel_radius;
    cmd->wheel_right = (out.v + out.omega * half) / cfg->wheel_radius;
    /* The wheel scaling of the law keeps the peak at the limit up to rounding (and up to the
     * absolute rounding of subnormal products for absurdly small robots): clamp that last bit so
     * that the command never exceeds the limit. Changes nothing beyond the last ulp otherwise. */
    if (FTK_FABS(cmd->wheel_left) > cfg->limits.wheel_speed_max) {
        cmd->wheel_left = FTK_COPYSIGN(cfg->limits.wheel_speed_max, cmd->wheel_left);
    }
    if (FTK_FABS(cmd->wheel_right) > cfg->limits.wheel_speed_max) {
        cmd->wheel_right = FTK_COPYSIGN(cfg->limits.wheel_speed_max, cmd->wheel_right);
    }
    if (!FTK_FINITE(cmd->wheel_left) || !FTK_FINITE(cmd->wheel_right)) {
        /* A tiny wheel radius can overflow the wheel speeds of a finite command. */
        cmd->wheel_left = 0;
        cmd->wheel_right = 0;
        cmd->v = 0;
        cmd->omega = 0;
        out.saturated = 1;
        status = FTK_ERR_OVERFLOW;
    }
    cmd->a_t = out.a_t;
    cmd->a_x = out.a_x;
    cmd->a_y = out.a_y;
    cmd->e_x = out.e_x;
    cmd->e_y = out.e_y;
    cmd->saturated = out.saturated;
    cmd->near_singular = out.near_singular;
    return status;
}

ftk_status ftk_step_trajectory(const ftk_config *cfg, ftk_state *state, const ftk_trajectory *traj, ftk_real t,
                               const ftk_measurement *meas, ftk_command *cmd, ftk_reference_point *ref_out)
{
    ftk_reference_point ref;
    ftk_status status;
    if (cmd == NULL) {
        return FTK_ERR_NULL;
    }
    zero_command(cmd);
    status = ftk_reference_eval(traj, t, &ref);
    if (ref_out != NULL) {
        *ref_out = ref;
    }
    if (status != FTK_OK) {
        return status;
    }
    return ftk_step(cfg, state, t, meas, &ref, cmd);
}

ftk_status ftk_wheel_speeds(const ftk_config *cfg, ftk_real v, ftk_real omega, ftk_real *wheel_left,
                            ftk_real *wheel_right)
{
    ftk_status status;
    ftk_real half, left, right;
    if (wheel_left == NULL || wheel_right == NULL) {
        return FTK_ERR_NULL;
    }
    *wheel_left = 0;
    *wheel_right = 0;
    status = ftk_config_check(cfg);
    if (status != FTK_OK) {
        return status;
    }
    if (!FTK_FINITE(v) || !FTK_FINITE(omega)) {
        return FTK_ERR_NONFINITE;
    }
    half = FTK_R(0.5) * cfg->track_width;
    left = (v - omega * half) / cfg->wheel_radius;
    right = (v + omega * half) / cfg->wheel_radius;
    if (!FTK_FINITE(left) || !FTK_FINITE(right)) {
        return FTK_ERR_OVERFLOW;
    }
    *wheel_left = left;
    *wheel_right = right;
    return FTK_OK;
}
