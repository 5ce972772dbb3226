/*
 * The rollouts and weighted update of the sampling controller (ftk_peers_api.h, ftk_mppi_*): the C
 * twin of flatrack.control.mppi.MPPIController's iteration, in double precision (ftk_real), operation
 * for operation where numpy's order is sequential (the cumulative sums along the horizon, the clip),
 * so that the two agree to rounding. The noise comes from the caller (numpy's generator in Python).
 * No allocation: the caller provides the workspace (FTK_MPPI_WORK). Host code.
 */
#include "ftk_peers_api.h"

#include "ftk_internal.h"
#include "ftk_kinematics.h"
#include "ftk_law.h"

/*
 * Largest change of the midpoint heading between two steps (rad) that the rollout rotates by a
 * series instead of calling cos and sin (h omega_max: 0.05 s x 10 rad/s). On |x| <= 1/2 the first
 * omitted terms (x^18 / 18!, x^19 / 19!) are below 1e-21, so the series are exact to rounding; the
 * rotations add one rounding each, a few ulp over a horizon.
 */
#define MPPI_SERIES_MAX FTK_R(0.5)

/* cos(x) - 1 and sin(x) for |x| <= MPPI_SERIES_MAX (Estrin's scheme in x^2: a shorter chain of dependent
 * operations than Horner's, which the rollout waits on). */
static FTK_ALWAYS_INLINE void series_angle(ftk_real x, ftk_real *cm1, ftk_real *sn)
{
    const ftk_real z = x * x, z2 = z * z, z4 = z2 * z2;
    const ftk_real c01 = FTK_R(-1.0) / FTK_R(2.0) + z * (FTK_R(1.0) / FTK_R(24.0));
    const ftk_real c23 = FTK_R(-1.0) / FTK_R(720.0) + z * (FTK_R(1.0) / FTK_R(40320.0));
    const ftk_real c45 = FTK_R(-1.0) / FTK_R(3628800.0) + z * (FTK_R(1.0) / FTK_R(479001600.0));
    const ftk_real c67 = FTK_R(-1.0) / FTK_R(87178291200.0) + z * (FTK_R(1.0) / FTK_R(20922789888000.0));
    const ftk_real s01 = FTK_R(-1.0) / FTK_R(6.0) + z * (FTK_R(1.0) / FTK_R(120.0));
    const ftk_real s23 = FTK_R(-1.0) / FTK_R(5040.0) + z * (FTK_R(1.0) / FTK_R(362880.0));
    const ftk_real s45 = FTK_R(-1.0) / FTK_R(39916800.0) + z * (FTK_R(1.0) / FTK_R(6227020800.0));
    const ftk_real s67 = FTK_R(-1.0) / FTK_R(1307674368000.0) + z * (FTK_R(1.0) / FTK_R(355687428096000.0));
    *cm1 = z * ((c01 + z2 * c23) + z4 * (c45 + z2 * c67));
    *sn = x + x * z * ((s01 + z2 * s23) + z4 * (s45 + z2 * s67));
}

static int finite_nonneg(ftk_real x)
{
    return FTK_FINITE(x) && x >= 0;
}

static int finite_pos(ftk_real x)
{
    return FTK_FINITE(x) && x > 0;
}

ftk_status ftk_mppi_config_check(const ftk_mppi_config *mcfg)
{
    if (mcfg == NULL) {
        return FTK_ERR_NULL;
    }
    if (mcfg->samples < 1 || mcfg->horizon < 1 || mcfg->samples > FTK_MAX_MPPI_ROLLOUT_STEPS / mcfg->horizon) {
        return FTK_ERR_RANGE;
    }
    if (!finite_pos(mcfg->step) || !finite_pos(mcfg->temperature) || !finite_nonneg(mcfg->gamma) ||
        !finite_pos(mcfg->v_std) || !finite_pos(mcfg->omega_std)) {
        return FTK_ERR_RANGE;
    }
    if (!finite_nonneg(mcfg->q[0]) || !finite_nonneg(mcfg->q[1]) || !finite_nonneg(mcfg->q[2]) ||
        !finite_nonneg(mcfg->r[0]) || !finite_nonneg(mcfg->r[1])) {
        return FTK_ERR_RANGE;
    }
    return FTK_OK;
}

/* The limits of one step k of a sequence (MPPIController._clip, which applies each rule to the whole
 * sequence in turn: the same result step by step, since only the a_max rule looks back, at the speed
 * before the wheel scaling). *prev: that speed of step k - 1 (v_prev before the first), updated. */
typedef struct clip_limits {
    ftk_real lo, hi, omega_max, a_max, wheel_speed_max, half_track, wheel_radius;
    int accel, wheel;
} clip_limits;

static clip_limits clip_setup(const ftk_config *cfg)
{
    clip_limits c;
    ftk_u_bounds(cfg, &c.lo, &c.hi);
    c.omega_max = cfg->limits.omega_max;
    c.a_max = cfg->limits.a_max;
    c.accel = FTK_FINITE(c.a_max);
    c.wheel_speed_max = cfg->limits.wheel_speed_max;
    c.wheel = FTK_FINITE(c.wheel_speed_max);
    c.half_track = FTK_R(0.5) * cfg->track_width;
    c.wheel_radius = cfg->wheel_radius;
    return c;
}

static FTK_ALWAYS_INLINE void clip_step(const clip_limits *c, ftk_real bound, ftk_real *prev, ftk_real *v,
                                        ftk_real *omega)
{
    ftk_real vk = ftk_clamp(*v, c->lo, c->hi);
    ftk_real wk = ftk_clamp(*omega, -c->omega_max, c->omega_max);
    if (c->accel) {
        vk = ftk_clamp(vk, *prev - bound, *prev + bound);
        *prev = vk;
    }
    if (c->wheel) {
        /* the wheel scaling of ftk_limit_speed_state (flatrack.core.law.wheel_limit) */
        const ftk_real left = FTK_FABS(vk - wk * c->half_track) / c->wheel_radius;
        const ftk_real right = FTK_FABS(vk + wk * c->half_track) / c->wheel_radius;
        const ftk_real peak = right > left ? right : left;
        if (peak > c->wheel_speed_max) {
            const ftk_real scale = c->wheel_speed_max / peak;
            vk *= scale;
            wk *= scale;
        }
    }
    *v = vk;
    *omega = wk;
}

/* MPPIController._clip of one sequence u of n steps (a_max dt for the first step, a_max h after it). */
static void clip_sequence(const ftk_config *cfg, size_t n, ftk_real h, ftk_real v_prev, ftk_real dt, ftk_real *u)
{
    const clip_limits c = clip_setup(cfg);
    ftk_real prev = v_prev;
    size_t k;
    for (k = 0; k < n; ++k) {
        clip_step(&c, c.a_max * (k == 0 ? dt : h), &prev, &u[2 * k], &u[2 * k + 1]);
    }
}

static ftk_status check_inputs(const ftk_config *cfg, const ftk_mppi_config *mcfg, ftk_real v_prev, ftk_real dt)
{
    ftk_status status;
    if (cfg == NULL) {
        return FTK_ERR_NULL;
    }
    status = ftk_mppi_config_check(mcfg);
    if (status != FTK_OK) {
        return status;
    }
    status = ftk_config_check(cfg);
    if (status != FTK_OK) {
        return status;
    }
    return finite_pos(dt) && FTK_FINITE(v_prev) ? FTK_OK : FTK_ERR_RANGE;
}

ftk_status ftk_mppi_clip(const ftk_config *cfg, const ftk_mppi_config *mcfg, ftk_real v_prev, ftk_real dt,
                         ftk_real *u)
{
    const ftk_status status = check_inputs(cfg, mcfg, v_prev, dt);
    if (status != FTK_OK) {
        return status;
    }
    if (u == NULL) {
        return FTK_ERR_NULL;
    }
    clip_sequence(cfg, mcfg->horizon, mcfg->step, v_prev, dt, u);
    return FTK_OK;
}

/*
 * Sample i: its noise u (standard normal, 2 per step) becomes the clipped controls U + noise sigma
 * (MPPIController._optimise's `controls`), in place; returns its tracking cost
 * (MPPIController._rollout_cost: the heading and the position as h times the running sums of omega
 * and of v cos(mid), v sin(mid), mid the midpoint heading of each step) plus
 * gamma sum (U - u_r)' Sigma^-1 eps, with a = (U - u_r) Sigma^-1 given.
 */
static ftk_real sample_cost(const ftk_mppi_config *m, const clip_limits *c, ftk_real v_prev, ftk_real dt,
                            const ftk_real *pose, const ftk_real *ref, const ftk_real *plan, const ftk_real *a,
                            ftk_real *u)
{
    const size_t n = m->horizon, stride = n + 1;
    const ftk_real *rx = ref, *ry = ref + stride, *rth = ref + 2 * stride, *rv = ref + 3 * stride;
    const ftk_real *rw = ref + 4 * stride;
    const ftk_real h = m->step, half_h = FTK_R(0.5) * m->step;
    ftk_real prev = v_prev, sum_w = 0, sum_x = 0, sum_y = 0, cost = 0, control = 0, mid_prev = 0, cm = 1, sm = 0;
    size_t k;
    for (k = 0; k < n; ++k) {
        ftk_real v = plan[2 * k] + u[2 * k] * m->v_std, w = plan[2 * k + 1] + u[2 * k + 1] * m->omega_std;
        ftk_real th, mid, turn, x, y, dx, dy, e_th, dv, dw;
        clip_step(c, c->a_max * (k == 0 ? dt : h), &prev, &v, &w);
        u[2 * k] = v;
        u[2 * k + 1] = w;
        sum_w += w;
        th = pose[2] + h * sum_w;
        mid = th - half_h * w;
        /* (cos, sin) of mid: the previous step's rotated by the change of mid (cos and sin are most
         * of a rollout's time), or computed afresh for the first step and a large change */
        turn = mid - mid_prev;
        if (k > 0 && FTK_FABS(turn) <= MPPI_SERIES_MAX) {
            ftk_real cm1, sn;
            series_angle(turn, &cm1, &sn);
            ftk_rotate_small(cm, sm, cm1, sn, &cm, &sm);
        } else {
            cm = FTK_COS(mid);
            sm = FTK_SIN(mid);
        }
        mid_prev = mid;
        sum_x += v * cm;
        sum_y += v * sm;
        x = pose[0] + h * sum_x;
        y = pose[1] + h * sum_y;
        dx = x - rx[k + 1];
        dy = y - ry[k + 1];
        e_th = ftk_wrap_pi(th - rth[k + 1]);
        dv = v - rv[k];
        dw = w - rw[k];
        cost += m->q[0] * (dx * dx) + m->q[1] * (dy * dy) + m->q[2] * (e_th * e_th) + m->r[0] * (dv * dv) +
                m->r[1] * (dw * dw);
        control += a[2 * k] * (v - plan[2 * k]) + a[2 * k + 1] * (w - plan[2 * k + 1]);
    }
    return cost + m->gamma * control;
}

ftk_status ftk_mppi_iterate(const ftk_config *cfg, const ftk_mppi_config *mcfg, const ftk_real *pose,
                            ftk_real v_prev, ftk_real dt, const ftk_real *ref, ftk_real *samples, ftk_real *plan,
                            ftk_real *costs, ftk_real *work)
{
    const ftk_status status = check_inputs(cfg, mcfg, v_prev, dt);
    clip_limits c;
    size_t n, k, i;
    ftk_real *a, *step;
    ftk_real inv_v, inv_w, lowest, total;
    if (status != FTK_OK) {
        return status;
    }
    if (pose == NULL || ref == NULL || samples == NULL || plan == NULL || costs == NULL || work == NULL) {
        return FTK_ERR_NULL;
    }
    if (!FTK_FINITE(pose[0]) || !FTK_FINITE(pose[1]) || !FTK_FINITE(pose[2])) {
        return FTK_ERR_NONFINITE;
    }
    c = clip_setup(cfg);
    n = mcfg->horizon;
    a = work;
    step = work + 2 * n;
    inv_v = FTK_R(1.0) / (mcfg->v_std * mcfg->v_std);
    inv_w = FTK_R(1.0) / (mcfg->omega_std * mcfg->omega_std);
    for (k = 0; k < n; ++k) {
        a[2 * k] = (plan[2 * k] - ref[3 * (n + 1) + k]) * inv_v;
        a[2 * k + 1] = (plan[2 * k + 1] - ref[4 * (n + 1) + k]) * inv_w;
    }
    lowest = FTK_REAL_MAX;
    for (i = 0; i < mcfg->samples; ++i) {
        costs[i] = sample_cost(mcfg, &c, v_prev, dt, pose, ref, plan, a, samples + 2 * n * i);
        if (!FTK_FINITE(costs[i])) {
            return FTK_ERR_NONFINITE;
        }
        lowest = costs[i] < lowest ? costs[i] : lowest;
    }
    total = 0;
    for (i = 0; i < mcfg->samples; ++i) {
        total += FTK_EXP(-(costs[i] - lowest) / mcfg->temperature);
    }
    for (k = 0; k < 2 * n; ++k) {
        step[k] = 0;
    }
    for (i = 0; i < mcfg->samples; ++i) {
        const ftk_real weight = FTK_EXP(-(costs[i] - lowest) / mcfg->temperature) / total;
        const ftk_real *u = samples + 2 * n * i;
        for (k = 0; k < 2 * n; ++k) {
            step[k] += weight * (u[k] - plan[k]);
        }
    }
    for (k = 0; k < 2 * n; ++k) {
        plan[k] += step[k];
    }
    clip_sequence(cfg, n, mcfg->step, v_prev, dt, plan);
    return FTK_OK;
}
