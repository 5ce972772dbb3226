/*
 * The reference-pose trackers compared with the flatness tracker (ftk_peers_api.h): Kanayama, Ramsete,
 * the exact feedforward linearization, pure pursuit and the LTV unicycle LQR. Mirrors
 * flatrack.control.common.PoseTracker and the peers of flatrack.control operation for operation, so
 * that the C and Python paths agree to rounding. Host code: the controller firmware does not link it.
 */
#include "ftk_peers_api.h"

#include "ftk_internal.h"
#include "ftk_kinematics.h"
#include "ftk_law.h"

static int positive(ftk_real x)
{
    return FTK_FINITE(x) && x > 0;
}

ftk_status ftk_peer_config_default(ftk_peer_config *pcfg, ftk_peer_kind kind, ftk_real dt)
{
    if (pcfg == NULL) {
        return FTK_ERR_NULL;
    }
    pcfg->kind = kind;
    pcfg->dt = dt;
    /* the published defaults of the Python controllers (their DEFAULTS) */
    pcfg->k_x = FTK_R(10.0);
    pcfg->k_y = FTK_R(64.0);
    pcfg->k_th = FTK_R(16.0);
    pcfg->b = FTK_R(2.0);
    pcfg->zeta = FTK_R(0.7);
    pcfg->lookahead_by_time = 0;
    pcfg->lookahead_time = FTK_R(1.5);
    pcfg->min_lookahead = FTK_R(0.3);
    pcfg->max_lookahead = FTK_R(0.9);
    pcfg->k_along = FTK_R(1.0);
    pcfg->samples = 40;
    pcfg->rotate_min_angle = FTK_R(0.785);
    pcfg->rotate_omega = FTK_R(1.8);
    pcfg->lqr_gains = NULL;
    pcfg->lqr_count = 0;
    pcfg->lqr_index0 = 0;
    pcfg->lqr_step = FTK_R(0.01);
    if (kind != FTK_PEER_KANAYAMA && kind != FTK_PEER_RAMSETE && kind != FTK_PEER_FEEDFORWARD &&
        kind != FTK_PEER_PURE_PURSUIT && kind != FTK_PEER_LTV_LQR) {
        pcfg->kind = FTK_PEER_KANAYAMA;
        return FTK_ERR_RANGE;
    }
    return FTK_OK;
}

/* ftk_peer_config_check; with table = 0 the LQR table's entries are not scanned (a step checks the
 * entries it reads). */
static ftk_status peer_check(const ftk_peer_config *pcfg, int table)
{
    size_t i;
    if (pcfg == NULL) {
        return FTK_ERR_NULL;
    }
    if (!positive(pcfg->dt)) {
        return FTK_ERR_RANGE;
    }
    switch (pcfg->kind) {
    case FTK_PEER_KANAYAMA:
        return positive(pcfg->k_x) && positive(pcfg->k_y) && positive(pcfg->k_th) ? FTK_OK : FTK_ERR_RANGE;
    case FTK_PEER_RAMSETE:
        return positive(pcfg->b) && positive(pcfg->zeta) ? FTK_OK : FTK_ERR_RANGE;
    case FTK_PEER_FEEDFORWARD:
        return FTK_OK; /* its gains are the ftk_config's (check_pair) */
    case FTK_PEER_PURE_PURSUIT:
        if (!positive(pcfg->lookahead_time) || !positive(pcfg->min_lookahead) || !positive(pcfg->max_lookahead) ||
            !positive(pcfg->k_along) || !positive(pcfg->rotate_min_angle) || !positive(pcfg->rotate_omega) ||
            pcfg->max_lookahead < pcfg->min_lookahead || pcfg->samples < 1 || pcfg->samples > FTK_PEER_MAX_SAMPLES) {
            return FTK_ERR_RANGE;
        }
        return FTK_OK;
    case FTK_PEER_LTV_LQR:
        if (pcfg->lqr_gains == NULL) {
            return FTK_ERR_NULL;
        }
        if (pcfg->lqr_count < 1 || pcfg->lqr_count > FTK_PEER_MAX_TABLE || !positive(pcfg->lqr_step)) {
            return FTK_ERR_RANGE;
        }
        for (i = 0; table && i < 6 * pcfg->lqr_count; ++i) {
            if (!FTK_FINITE(pcfg->lqr_gains[i])) {
                return FTK_ERR_NONFINITE;
            }
        }
        return FTK_OK;
    default:
        return FTK_ERR_RANGE;
    }
}

ftk_status ftk_peer_config_check(const ftk_peer_config *pcfg)
{
    return peer_check(pcfg, 1);
}

/* A configuration pair a peer runs with: each valid, and the exact feedforward's PD gains (those of the
 * flatness tracker's configuration, as the Python controller's defaults) Hurwitz (flatrack.core.gains.Gains). */
static ftk_status check_pair(const ftk_config *cfg, const ftk_peer_config *pcfg, int table)
{
    ftk_status status = ftk_config_check(cfg);
    if (status == FTK_OK) {
        status = pcfg == NULL ? FTK_ERR_NULL : peer_check(pcfg, table);
    }
    if (status == FTK_OK && pcfg->kind == FTK_PEER_FEEDFORWARD && !(cfg->kp > 0 && cfg->kd > 0)) {
        status = FTK_ERR_RANGE;
    }
    return status;
}

ftk_status ftk_peer_reset(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state, ftk_real u0)
{
    ftk_status status;
    ftk_real lo, hi;
    if (state == NULL) {
        return FTK_ERR_NULL;
    }
    status = check_pair(cfg, pcfg, 1);
    if (status != FTK_OK) {
        return status;
    }
    if (!FTK_FINITE(u0)) {
        return FTK_ERR_NONFINITE;
    }
    ftk_u_bounds(cfg, &lo, &hi);
    state->v = ftk_clamp(u0, lo, hi);
    state->u = state->v;
    state->u_dot = 0;
    state->t_last = 0;
    state->has_last = 0;
    state->ref_direction = 0;
    state->ref_reverse = 0;
    state->ref_theta = 0;
    state->has_ref = 0;
    return FTK_OK;
}

/* The reference pose at one sample (flatrack.control.common.ReferenceSampler.poses with K = 1). */
static void reference_pose(const ftk_config *cfg, const ftk_peer_state *state, const ftk_real *d, ftk_peer_pose *p)
{
    const ftk_real vx = d[2], vy = d[3], ax = d[4], ay = d[5];
    const ftk_real speed = FTK_HYPOT(vx, vy);
    const int moving = speed > (ftk_real)FTK_PEER_SPEED_EPS;
    const ftk_real raw = FTK_ATAN2(vy, vx);
    const ftk_real start = state->has_ref ? state->ref_direction : (moving ? raw : FTK_R(0.0));
    const ftk_real direction = moving ? raw : start;
    const ftk_real turn = ftk_wrap_pi(direction - start);
    const int reverse = cfg->direction == FTK_BIDIRECTIONAL ? (state->ref_reverse != 0) ^ (FTK_FABS(turn) > FTK_R(0.5) * FTK_PI)
                                                            : 0;
    const ftk_real heading = direction + (reverse ? FTK_PI : FTK_R(0.0));
    const ftk_real first = state->has_ref ? state->ref_theta : heading;
    const ftk_real sign = reverse ? FTK_R(-1.0) : FTK_R(1.0);
    p->x = d[0];
    p->y = d[1];
    p->theta = first + ftk_wrap_pi(heading - first);
    p->v = moving ? sign * speed : FTK_R(0.0);
    p->omega = moving ? (vx * ay - vy * ax) / (speed * speed) : FTK_R(0.0);
    p->a = moving ? sign * (vx * ax + vy * ay) / speed : FTK_R(0.0);
    p->direction = direction;
    p->reverse = reverse;
}

/* Robot-frame errors of the reference pose (flatrack.control.common.frame_errors). */
static void frame_errors(ftk_real x, ftk_real y, ftk_real theta, const ftk_peer_pose *p, ftk_real *e_x, ftk_real *e_y,
                         ftk_real *e_th)
{
    const ftk_real dx = p->x - x, dy = p->y - y;
    const ftk_real c = FTK_COS(theta), s = FTK_SIN(theta);
    *e_x = c * dx + s * dy;
    *e_y = -s * dx + c * dy;
    *e_th = ftk_wrap_pi(p->theta - theta);
}

/* flatrack.control.ramsete.sinc */
static ftk_real sinc(ftk_real x)
{
    return FTK_FABS(x) < FTK_R(1e-9) ? FTK_R(1.0) - x * x / FTK_R(6.0) : FTK_SIN(x) / x;
}

/*
 * The pose trackers' limits (flatrack.control.common.limit_command): a non-finite command is not sent
 * (the previous speed held without turning), a_max bounds the change from v_prev over dt, then the turn
 * rate, the speed bounds and the wheel limit (the wheel scaling of ftk_limit_speed_state, the one copy
 * of that rule, with a speed state at rest so that its anti-windup does not apply).
 */
static void limit_command(const ftk_config *cfg, ftk_real v, ftk_real omega, ftk_real v_prev, ftk_real dt,
                          ftk_law_output *out)
{
    const ftk_limits *lim = &cfg->limits;
    ftk_real lo, hi, step;
    unsigned limits = 0;
    if (!FTK_FINITE(v) || !FTK_FINITE(omega)) {
        v = v_prev;
        omega = 0;
        limits |= FTK_LIMIT_HELD;
    }
    step = v - v_prev;
    if (FTK_FABS(step) > lim->a_max * dt) {
        v = v_prev + FTK_COPYSIGN(lim->a_max * dt, step);
        limits |= FTK_LIMIT_ACCEL;
    }
    if (FTK_FABS(omega) > lim->omega_max) {
        omega = FTK_COPYSIGN(lim->omega_max, omega);
        limits |= FTK_LIMIT_TURN_RATE;
    }
    ftk_u_bounds(cfg, &lo, &hi);
    if (v > hi || v < lo) {
        limits |= FTK_LIMIT_SPEED;
    }
    v = ftk_clamp(v, lo, hi);
    /* u = v within the bounds and a_t = 0: ftk_limit_speed_state then changes (v, omega) by the
     * wheel limit only and flags nothing else (its a_max and omega_max tests see values already within) */
    ftk_limit_speed_state(cfg, v, FTK_R(0.0), omega, 0, out);
    out->limits = (out->limits & FTK_LIMIT_WHEEL) | limits;
    out->saturated = out->limits != 0;
    out->u_dot = 0;
    out->a_t = (out->v - v_prev) / dt;
    out->a_x = 0;
    out->a_y = 0;
}

/* min(max(lookahead_time |v_r|, min_lookahead), max_lookahead): the goal's choice and the candidates'
 * horizon must see the same distance. */
static ftk_real lookahead_distance(const ftk_peer_config *pcfg, ftk_real speed)
{
    ftk_real dist = pcfg->lookahead_time * speed;
    dist = dist > pcfg->min_lookahead ? dist : pcfg->min_lookahead;
    return dist < pcfg->max_lookahead ? dist : pcfg->max_lookahead;
}

/* The goal point of pure pursuit among the candidates (PurePursuitController._goal). */
static void pursuit_goal(const ftk_peer_config *pcfg, ftk_real speed, ftk_real x, ftk_real y, const ftk_real *goals,
                         size_t n, ftk_real *gx, ftk_real *gy)
{
    size_t k, pick = n - 1;
    if (!pcfg->lookahead_by_time) {
        const ftk_real dist = lookahead_distance(pcfg, speed);
        for (k = 0; k < n; ++k) {
            if (FTK_HYPOT(goals[2 * k] - x, goals[2 * k + 1] - y) >= dist) {
                pick = k;
                break;
            }
        }
    }
    *gx = goals[2 * pick];
    *gy = goals[2 * pick + 1];
}

ftk_status ftk_peer_goal_times(const ftk_peer_config *pcfg, ftk_real t, ftk_real speed, ftk_real *times, size_t *n)
{
    ftk_real dist, horizon;
    int k;
    if (pcfg == NULL || times == NULL || n == NULL) {
        return FTK_ERR_NULL;
    }
    *n = 0;
    if (ftk_peer_config_check(pcfg) != FTK_OK || pcfg->kind != FTK_PEER_PURE_PURSUIT) {
        return FTK_ERR_RANGE;
    }
    if (!FTK_FINITE(t) || !FTK_FINITE(speed)) {
        return FTK_ERR_NONFINITE;
    }
    if (pcfg->lookahead_by_time) {
        times[0] = t + pcfg->lookahead_time;
        *n = 1;
        return FTK_OK;
    }
    /* min(max(lookahead_time |v_r|, min), max) and min(2 dist / max(|v_r|, 1e-3), 10 s) */
    dist = lookahead_distance(pcfg, speed);
    horizon = FTK_R(2.0) * dist / (speed > FTK_R(1e-3) ? speed : FTK_R(1e-3));
    horizon = horizon < FTK_R(10.0) ? horizon : FTK_R(10.0);
    for (k = 1; k <= pcfg->samples; ++k) {
        times[k - 1] = t + horizon * (ftk_real)k / (ftk_real)pcfg->samples;
    }
    *n = (size_t)pcfg->samples;
    return FTK_OK;
}

/* The LQR gain at reference speed v (LTVUnicycleController.gain): linear in the table. */
static ftk_status lqr_gain(const ftk_peer_config *pcfg, ftk_real v, ftk_real *k)
{
    const ftk_real h = pcfg->lqr_step;
    const ftk_real pos = v / h;
    const ftk_real lo = FTK_FLOOR(pos);
    const ftk_real frac = pos - lo;
    const ftk_real idx = lo - (ftk_real)pcfg->lqr_index0;
    const ftk_real *k_lo, *k_hi;
    int i;
    if (!(idx >= 0) || idx + (frac == 0 ? 0 : 1) >= (ftk_real)pcfg->lqr_count) {
        return FTK_ERR_RANGE;
    }
    k_lo = pcfg->lqr_gains + 6 * (size_t)idx;
    k_hi = frac == 0 ? k_lo : k_lo + 6;
    for (i = 0; i < 6; ++i) {
        if (!FTK_FINITE(k_lo[i]) || !FTK_FINITE(k_hi[i])) {
            return FTK_ERR_NONFINITE;
        }
        k[i] = frac == 0 ? k_lo[i] : (FTK_R(1.0) - frac) * k_lo[i] + frac * k_hi[i];
    }
    return FTK_OK;
}

/* The desired (v, omega) of a pose tracker's law (the _law of each Python peer). */
static ftk_status pose_law(const ftk_peer_config *pcfg, const ftk_peer_pose *p, const ftk_measurement *m,
                           const ftk_real *goals, size_t n_goals, ftk_real *v, ftk_real *omega)
{
    ftk_real e_x, e_y, e_th;
    const ftk_real v_r = p->v, w_r = p->omega;
    frame_errors(m->x, m->y, m->theta, p, &e_x, &e_y, &e_th);
    switch (pcfg->kind) {
    case FTK_PEER_KANAYAMA:
        *v = v_r * FTK_COS(e_th) + pcfg->k_x * e_x;
        *omega = w_r + v_r * pcfg->k_y * e_y + FTK_FABS(v_r) * pcfg->k_th * FTK_SIN(e_th);
        return FTK_OK;
    case FTK_PEER_RAMSETE: {
        const ftk_real k = FTK_R(2.0) * pcfg->zeta * FTK_SQRT(w_r * w_r + pcfg->b * v_r * v_r);
        *v = v_r * FTK_COS(e_th) + k * e_x;
        *omega = w_r + k * e_th + pcfg->b * v_r * sinc(e_th) * e_y;
        return FTK_OK;
    }
    case FTK_PEER_LTV_LQR: {
        ftk_real k[6];
        const ftk_status status = lqr_gain(pcfg, v_r, k);
        if (status != FTK_OK) {
            return status;
        }
        *v = v_r + ((k[0] * e_x + k[1] * e_y) + k[2] * e_th);
        *omega = w_r + ((k[3] * e_x + k[4] * e_y) + k[5] * e_th);
        return FTK_OK;
    }
    case FTK_PEER_PURE_PURSUIT: {
        const ftk_real c = FTK_COS(m->theta), s = FTK_SIN(m->theta);
        ftk_real gwx, gwy, dx, dy, gx, gy, d2, kappa, off, speed_cmd;
        int turn;
        if (goals == NULL || n_goals < 1 || n_goals > FTK_PEER_MAX_SAMPLES) {
            return FTK_ERR_RANGE;
        }
        pursuit_goal(pcfg, FTK_FABS(v_r), m->x, m->y, goals, n_goals, &gwx, &gwy);
        dx = gwx - m->x;
        dy = gwy - m->y;
        gx = c * dx + s * dy;
        gy = -s * dx + c * dy;
        d2 = gx * gx + gy * gy;
        kappa = d2 > FTK_R(1e-12) ? FTK_R(2.0) * gy / d2 : FTK_R(0.0);
        speed_cmd = v_r + pcfg->k_along * e_x;
        /* off the driving direction by more than the threshold: turn on the spot towards the goal */
        off = ftk_wrap_pi(FTK_ATAN2(gy, gx) + (v_r < 0 ? FTK_PI : FTK_R(0.0)));
        turn = FTK_FABS(off) > pcfg->rotate_min_angle && d2 > FTK_R(1e-12);
        *omega = turn ? FTK_COPYSIGN(pcfg->rotate_omega, off) : speed_cmd * kappa;
        *v = turn ? FTK_R(0.0) : speed_cmd;
        return FTK_OK;
    }
    default:
        return FTK_ERR_RANGE;
    }
}

/* The exact feedforward's control (FeedforwardController._control) from its advanced speed state u. */
static void feedforward_law(const ftk_config *cfg, const ftk_peer_pose *p, const ftk_measurement *m,
                            const ftk_real *ref, ftk_real u, ftk_law_output *out)
{
    ftk_config pd = *cfg;
    ftk_real vx, vy, c, s, a_t, num, omega;
    int near;
    pd.ki = 0; /* PD: the outer loop of the flatness tracker without its integral */
    if (m->has_velocity) {
        vx = m->vx;
        vy = m->vy;
    } else {
        vx = u * FTK_COS(m->theta);
        vy = u * FTK_SIN(m->theta);
    }
    ftk_outer_eval(&pd, m->x, m->y, vx, vy, 0, 0, ref, out);
    /* the linearising feedback at the reference's heading and speed (flatrack.core.law.linearising_feedback,
     * which divides exactly) */
    c = FTK_COS(p->theta);
    s = FTK_SIN(p->theta);
    a_t = out->a_x * c + out->a_y * s;
    num = out->a_y * c - out->a_x * s;
    near = ftk_near_singular(cfg, p->v);
    if (cfg->direction == FTK_FORWARD) {
        omega = num / (cfg->eps > p->v ? cfg->eps : p->v);
    } else {
        omega = near ? FTK_R(0.0) : num / p->v;
    }
    ftk_limit_speed_state(cfg, u, a_t, omega, near, out);
}

static void finish(const ftk_config *cfg, const ftk_law_output *out, const ftk_measurement *m,
                   const ftk_peer_pose *p, int ended, ftk_command *cmd)
{
    cmd->v = out->v;
    cmd->omega = out->omega;
    ftk_wheels_from_body(cfg->wheel_radius, cfg->track_width, out->v, out->omega, &cmd->wheel_left, &cmd->wheel_right);
    cmd->a_t = out->a_t;
    cmd->a_x = out->a_x;
    cmd->a_y = out->a_y;
    cmd->e_x = m->x - p->x;
    cmd->e_y = m->y - p->y;
    cmd->saturated = out->limits != 0;
    cmd->near_singular = out->near_singular;
    cmd->limits = out->limits;
    cmd->reference_ended = ended != 0;
}

ftk_status ftk_peer_step(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state, ftk_real t,
                         const ftk_measurement *meas, const ftk_reference_point *ref, int ended,
                         const ftk_real *goals, size_t n_goals, ftk_command *cmd, ftk_peer_pose *pose_out)
{
    ftk_peer_pose p;
    ftk_law_output out;
    ftk_status status;
    ftk_real elapsed, u = 0;
    if (cmd == NULL) {
        return FTK_ERR_NULL;
    }
    ftk_command_zero(cmd);
    if (state == NULL || meas == NULL || ref == NULL) {
        return FTK_ERR_NULL;
    }
    status = check_pair(cfg, pcfg, 0);
    if (status != FTK_OK) {
        return status;
    }
    if (!FTK_FINITE(t)) {
        return FTK_ERR_NONFINITE;
    }
    status = ftk_inputs_check(meas, ref);
    if (status != FTK_OK) {
        return status;
    }
    if (state->has_last && t < state->t_last) {
        return FTK_ERR_TIME;
    }
    elapsed = (!state->has_last || t <= state->t_last) ? pcfg->dt : t - state->t_last;
    reference_pose(cfg, state, ref->ref, &p);
    if (pcfg->kind == FTK_PEER_FEEDFORWARD) {
        u = state->has_last ? ftk_speed_advance(cfg, state->u, state->u_dot, elapsed) : state->u;
    }
    if (ended && cfg->at_end == FTK_AT_END_STOP) {
        limit_command(cfg, FTK_R(0.0), FTK_R(0.0), state->v, elapsed, &out);
        out.near_singular = 0;
        if (pcfg->kind == FTK_PEER_FEEDFORWARD) {
            u = out.v;
            state->u_dot = 0;
        }
    } else if (pcfg->kind == FTK_PEER_FEEDFORWARD) {
        feedforward_law(cfg, &p, meas, ref->ref, u, &out);
        status = ftk_law_fallback(cfg, u, &out);
        state->u_dot = out.u_dot;
    } else {
        ftk_real v, omega;
        status = pose_law(pcfg, &p, meas, goals, n_goals, &v, &omega);
        if (status < 0) {
            return status;
        }
        limit_command(cfg, v, omega, state->v, elapsed, &out);
        out.near_singular = 0;
        status = (out.limits & FTK_LIMIT_HELD) ? FTK_FALLBACK : FTK_OK;
    }
    if (pcfg->kind == FTK_PEER_FEEDFORWARD) {
        state->u = u;
    }
    state->v = out.v;
    state->ref_direction = p.direction;
    state->ref_reverse = p.reverse;
    state->ref_theta = p.theta;
    state->has_ref = 1;
    state->t_last = t;
    state->has_last = 1;
    finish(cfg, &out, meas, &p, ended, cmd);
    if (pose_out != NULL) {
        *pose_out = p;
    }
    return status;
}

/* The reference at t on traj's span (ReferenceSampler.poses): clamped to it, at rest after its end. */
static ftk_status span_eval(const ftk_trajectory *traj, int has_span, ftk_real start, ftk_real end, ftk_real t,
                            ftk_reference_point *ref)
{
    const ftk_real tt = has_span ? ftk_clamp(t, start, end) : t;
    const ftk_status status = ftk_reference_eval(traj, tt, ref);
    int i;
    if (status == FTK_OK && has_span && t > end + (ftk_real)FTK_SPAN_SLACK) {
        for (i = 2; i < 6; ++i) {
            ref->ref[i] = 0;
        }
    }
    return status;
}

ftk_status ftk_peer_step_trajectory(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state,
                                    const ftk_trajectory *traj, ftk_real t, const ftk_measurement *meas,
                                    ftk_command *cmd, ftk_peer_pose *pose_out)
{
    ftk_reference_point ref;
    ftk_real goals[2 * FTK_PEER_MAX_SAMPLES];
    ftk_real start = 0, end = 0;
    size_t n = 0, k;
    int has_span, ended = 0;
    ftk_status status;
    if (cmd == NULL) {
        return FTK_ERR_NULL;
    }
    ftk_command_zero(cmd);
    if (pcfg == NULL || traj == NULL) {
        return FTK_ERR_NULL;
    }
    if (!FTK_FINITE(t)) {
        return FTK_ERR_NONFINITE;
    }
    has_span = ftk_reference_span(traj, &start, &end);
    if (has_span) {
        if (t < start - (ftk_real)FTK_SPAN_SLACK) {
            return FTK_ERR_TIME;
        }
        ended = t > end + (ftk_real)FTK_SPAN_SLACK;
    }
    status = span_eval(traj, has_span, start, end, t, &ref);
    if (status != FTK_OK) {
        return status;
    }
    if (pcfg->kind == FTK_PEER_PURE_PURSUIT) {
        ftk_real times[FTK_PEER_MAX_SAMPLES];
        const ftk_real speed = FTK_HYPOT(ref.ref[2], ref.ref[3]);
        /* |v_r| of the reference pose: 0 while the reference stands */
        status = ftk_peer_goal_times(pcfg, t, speed > (ftk_real)FTK_PEER_SPEED_EPS ? speed : FTK_R(0.0), times, &n);
        for (k = 0; status == FTK_OK && k < n; ++k) {
            ftk_reference_point g;
            status = span_eval(traj, has_span, start, end, times[k], &g);
            goals[2 * k] = g.ref[0];
            goals[2 * k + 1] = g.ref[1];
        }
        if (status != FTK_OK) {
            return status;
        }
    }
    return ftk_peer_step(cfg, pcfg, state, t, meas, &ref, ended, n ? goals : NULL, n, cmd, pose_out);
}

ftk_status ftk_peer_simulate(const ftk_config *cfg, const ftk_peer_config *pcfg, const ftk_trajectory *traj,
                             ftk_real t0, ftk_real x0, ftk_real y0, ftk_real theta0, ftk_real u0, size_t n_steps,
                             int substeps, ftk_real *rows)
{
    ftk_peer_state state;
    ftk_measurement m;
    ftk_command cmd;
    ftk_real c, s, v, omega;
    ftk_status status;
    size_t k;
    if (rows == NULL && n_steps > 0) {
        return FTK_ERR_NULL;
    }
    if (substeps < 1) {
        return FTK_ERR_RANGE;
    }
    if (!FTK_FINITE(t0) || !FTK_FINITE(x0) || !FTK_FINITE(y0) || !FTK_FINITE(theta0)) {
        return FTK_ERR_NONFINITE;
    }
    status = ftk_peer_reset(cfg, pcfg, &state, u0);
    if (status != FTK_OK) {
        return status;
    }
    m.x = x0;
    m.y = y0;
    m.theta = theta0;
    m.has_velocity = 0;
    m.vx = 0;
    m.vy = 0;
    for (k = 0; k < n_steps; ++k) {
        const ftk_real t = t0 + (ftk_real)k * pcfg->dt;
        ftk_real *row = rows + FTK_PEER_SIM_COLUMNS * k;
        status = ftk_peer_step_trajectory(cfg, pcfg, &state, traj, t, &m, &cmd, NULL);
        if (status < 0) {
            return status;
        }
        row[0] = t;
        row[1] = m.x;
        row[2] = m.y;
        row[3] = m.theta;
        row[4] = pcfg->kind == FTK_PEER_FEEDFORWARD ? state.u : state.v;
        row[5] = cmd.v;
        row[6] = cmd.omega;
        row[7] = cmd.a_t;
        row[8] = cmd.a_x;
        row[9] = cmd.a_y;
        row[10] = (ftk_real)cmd.limits;
        row[11] = (ftk_real)cmd.near_singular;
        row[12] = (ftk_real)cmd.reference_ended;
        /* the plant (flatrack.simulation.plants.KinematicUnicycle without departures from the model):
         * the command's wheel speeds held over one period, their body speeds integrated by RK4; each
         * period starts from (cos, sin) of the heading */
        ftk_body_from_wheels(cfg->wheel_radius, cfg->track_width, cmd.wheel_left, cmd.wheel_right, &v, &omega);
        c = FTK_COS(m.theta);
        s = FTK_SIN(m.theta);
        ftk_unicycle_rk4_step(&m.x, &m.y, &m.theta, &c, &s, v, omega, 0, FTK_R(0.0), FTK_R(0.0), FTK_R(0.0),
                              pcfg->dt / (ftk_real)substeps, substeps, NULL);
        if (!FTK_FINITE(m.x) || !FTK_FINITE(m.y) || !FTK_FINITE(m.theta)) {
            return FTK_ERR_OVERFLOW;
        }
    }
    return FTK_OK;
}
