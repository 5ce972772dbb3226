/*
 * The unicycle plant, the sampled closed-loop simulator and its batch form.
 *
 * Same arithmetic as flatrack.simulate (rk4_unicycle, simulate_sampled): the
 * controller is stepped at t_k = k * (1 / rate_hz) with the exact pose, and
 * (v, omega) are held while RK4 integrates the plant to the next sample.
 */
#if !defined(FTK_NO_THREADS) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 200809L
#endif

#include "ftk_internal.h"
#include "ftk_law.h"

#ifndef FTK_NO_THREADS
#include <pthread.h>
#endif

/*
 * RK4 with theta' = omega constant: the stages differ only in the heading.
 * (c, s) enter as cos/sin of the initial heading and leave as cos/sin of the
 * final one, the values the next controller step needs (computing them once
 * gives the same bits as computing them twice).
 */
static void rk4_cached(ftk_real *x, ftk_real *y, ftk_real *theta, ftk_real *c, ftk_real *s, ftk_real v,
                       ftk_real omega, ftk_real dt, int substeps)
{
    const ftk_real h = dt / (ftk_real)substeps;
    ftk_real c1 = *c, s1 = *s;
    int i;
    for (i = 0; i < substeps; ++i) {
        const ftk_real th2 = *theta + FTK_R(0.5) * h * omega;
        const ftk_real th4 = *theta + h * omega;
        const ftk_real c2 = FTK_COS(th2), s2 = FTK_SIN(th2);
        const ftk_real c4 = FTK_COS(th4), s4 = FTK_SIN(th4);
        *x += h * v * (c1 + FTK_R(4.0) * c2 + c4) / FTK_R(6.0);
        *y += h * v * (s1 + FTK_R(4.0) * s2 + s4) / FTK_R(6.0);
        *theta = th4;
        c1 = c4;
        s1 = s4;
    }
    *c = c1;
    *s = s1;
}

/*
 * cos(x) - 1 and sin(x) for |x| <= FTK_SERIES_MAX / 2 by their Taylor series:
 * the first omitted terms (x^8 / 8!, x^9 / 9!) are below 1e-19 of the result
 * there, so both are exact to rounding.
 */
#define FTK_SERIES_MAX FTK_R(0.03125)

static FTK_ALWAYS_INLINE void small_angle(ftk_real x, ftk_real *cm1, ftk_real *sn)
{
    const ftk_real z = x * x;
    *cm1 = z * (FTK_R(-0.5) + z * (FTK_R(1.0) / FTK_R(24.0) + z * (FTK_R(-1.0) / FTK_R(720.0))));
    *sn = x + x * z * (FTK_R(-1.0) / FTK_R(6.0) + z * (FTK_R(1.0) / FTK_R(120.0) + z * (FTK_R(-1.0) / FTK_R(5040.0))));
}

/*
 * rk4_cached for the simulator: the stage headings theta + h omega / 2 and
 * theta + h omega are reached by rotating (c, s) by those small angles
 * (c' = c + (c (cos a - 1) - s sin a), the increment form keeps the rounding
 * at that of the last addition) instead of by two cos/sin evaluations; for
 * |h omega| > FTK_SERIES_MAX it evaluates them as rk4_cached does. The
 * result differs from rk4_cached by rounding only (of order 1e-16 relative
 * per step); the simulator re-evaluates (c, s) from theta every
 * FTK_RESYNC samples so that the rounding of the rotations cannot accumulate.
 */
static FTK_ALWAYS_INLINE void rk4_rotated(ftk_real *x, ftk_real *y, ftk_real *theta, ftk_real *c, ftk_real *s,
                                          ftk_real v, ftk_real omega, ftk_real h, int substeps)
{
    ftk_real c1 = *c, s1 = *s;
    const ftk_real half_turn = FTK_R(0.5) * h * omega, turn = h * omega;
    const ftk_real hv6 = h * v / FTK_R(6.0);
    int i;
    if (FTK_FABS(turn) <= FTK_SERIES_MAX) {
        ftk_real cm_half, sn_half, cm_full, sn_full;
        small_angle(half_turn, &cm_half, &sn_half);
        /* double angle: cos 2a - 1 = 2 (cos a - 1)(cos a + 1), sin 2a = 2 sin a cos a */
        cm_full = FTK_R(2.0) * cm_half * (cm_half + FTK_R(2.0));
        sn_full = FTK_R(2.0) * sn_half * (cm_half + FTK_R(1.0));
        for (i = 0; i < substeps; ++i) {
            const ftk_real c2 = c1 + (c1 * cm_half - s1 * sn_half), s2 = s1 + (s1 * cm_half + c1 * sn_half);
            const ftk_real c4 = c1 + (c1 * cm_full - s1 * sn_full), s4 = s1 + (s1 * cm_full + c1 * sn_full);
            *x += hv6 * (c1 + FTK_R(4.0) * c2 + c4);
            *y += hv6 * (s1 + FTK_R(4.0) * s2 + s4);
            *theta += turn;
            c1 = c4;
            s1 = s4;
        }
    } else {
        for (i = 0; i < substeps; ++i) {
            const ftk_real th2 = *theta + half_turn;
            const ftk_real th4 = *theta + turn;
            const ftk_real c2 = FTK_COS(th2), s2 = FTK_SIN(th2);
            const ftk_real c4 = FTK_COS(th4), s4 = FTK_SIN(th4);
            *x += hv6 * (c1 + FTK_R(4.0) * c2 + c4);
            *y += hv6 * (s1 + FTK_R(4.0) * s2 + s4);
            *theta = th4;
            c1 = c4;
            s1 = s4;
        }
    }
    *c = c1;
    *s = s1;
}

/* Samples between two evaluations of (cos, sin) of the heading from the heading itself. */
#define FTK_RESYNC 256u

ftk_status ftk_unicycle_rk4(ftk_real *pose, ftk_real v, ftk_real omega, ftk_real dt, int substeps)
{
    ftk_real c, s, x, y, theta;
    if (pose == NULL) {
        return FTK_ERR_NULL;
    }
    if (!FTK_FINITE(pose[0]) || !FTK_FINITE(pose[1]) || !FTK_FINITE(pose[2]) || !FTK_FINITE(v) ||
        !FTK_FINITE(omega) || !FTK_FINITE(dt)) {
        return FTK_ERR_NONFINITE;
    }
    if (substeps < 1 || substeps > 1000000) {
        return FTK_ERR_RANGE;
    }
    x = pose[0];
    y = pose[1];
    theta = pose[2];
    c = FTK_COS(theta);
    s = FTK_SIN(theta);
    rk4_cached(&x, &y, &theta, &c, &s, v, omega, dt, substeps);
    if (!FTK_FINITE(x) || !FTK_FINITE(y) || !FTK_FINITE(theta)) {
        return FTK_ERR_OVERFLOW;
    }
    pose[0] = x;
    pose[1] = y;
    pose[2] = theta;
    return FTK_OK;
}

/* Upper bound on samples; keeps k * dt and the row count exact. */
#define FTK_MAX_SAMPLES FTK_R(1e12)

static ftk_status check_settings(const ftk_sim_settings *sim, size_t *n_intervals)
{
    ftk_real product;
    if (sim == NULL) {
        return FTK_ERR_NULL;
    }
    if (!FTK_FINITE(sim->duration) || !FTK_FINITE(sim->rate_hz)) {
        return FTK_ERR_NONFINITE;
    }
    if (!(sim->duration > 0) || !(sim->rate_hz > 0) || sim->substeps < 1 || sim->substeps > 1000) {
        return FTK_ERR_RANGE;
    }
    product = sim->duration * sim->rate_hz;
    if (!(product <= FTK_MAX_SAMPLES)) {
        return FTK_ERR_RANGE;
    }
    *n_intervals = (size_t)FTK_NEARBYINT(product);
    return FTK_OK;
}

size_t ftk_sim_sample_count(const ftk_sim_settings *sim)
{
    size_t n;
    return check_settings(sim, &n) == FTK_OK ? n + 1 : 0;
}

static ftk_status check_initial(const ftk_initial *ini)
{
    if (ini == NULL) {
        return FTK_ERR_NULL;
    }
    if (!FTK_FINITE(ini->x) || !FTK_FINITE(ini->y) || !FTK_FINITE(ini->theta) || !FTK_FINITE(ini->u)) {
        return FTK_ERR_NONFINITE;
    }
    return FTK_OK;
}

/* One simulated robot: controller state, pose and the cos/sin of its heading. */
typedef struct ftk_robot {
    const ftk_config *cfg;
    ftk_state state;
    ftk_real x, y, theta, c, s;
    unsigned rotations; /* samples since (c, s) were evaluated from theta */
    ftk_real worst2; /* max |e|^2 so far, m^2 */
    ftk_real last2;  /* |e|^2 at the last sample, m^2 */
    ftk_status status;
} ftk_robot;

static FTK_ALWAYS_INLINE void robot_init(ftk_robot *r, const ftk_config *cfg, const ftk_initial *ini)
{
    ftk_real lo, hi;
    ftk_u_bounds(cfg, &lo, &hi);
    r->cfg = cfg;
    r->state.u = ftk_clamp(ini->u, lo, hi);
    r->state.ix = 0;
    r->state.iy = 0;
    r->state.t_last = 0;
    r->state.has_last = 0;
    r->state.last_u_dot = 0;
    r->state.last_e_x = 0;
    r->state.last_e_y = 0;
    r->state.last_saturated = 0;
    r->state.config = cfg;
    r->x = ini->x;
    r->y = ini->y;
    r->theta = ini->theta;
    r->c = FTK_COS(ini->theta);
    r->s = FTK_SIN(ini->theta);
    r->rotations = 0;
    r->worst2 = 0;
    r->last2 = 0;
    r->status = FTK_OK;
}

/*
 * Sample k of a run: step the controller at t with the exact pose (row, if
 * not NULL, receives the sample), then, unless this is the last sample,
 * integrate the plant over dt with (v, omega) held.
 */
static FTK_ALWAYS_INLINE void robot_sample(ftk_robot *r, ftk_real t, const ftk_real *ref, ftk_real h,
                                           int substeps, int last, ftk_real *row)
{
    ftk_real sum;
    ftk_law_output out;
    ftk_advance_core(r->cfg, &r->state, t);
    /* FTK_ERR_OVERFLOW leaves the fallback command in out: apply it, as the Python reference does. */
    (void)ftk_law_core(r->cfg, r->x, r->y, r->c, r->s, NULL, r->state.u, r->state.ix, r->state.iy, ref, &out);
    r->state.t_last = t;
    r->state.has_last = 1;
    r->state.last_u_dot = out.u_dot;
    r->state.last_e_x = out.e_x;
    r->state.last_e_y = out.e_y;
    r->state.last_saturated = out.saturated;
    r->last2 = out.e_x * out.e_x + out.e_y * out.e_y;
    if (r->last2 > r->worst2) {
        r->worst2 = r->last2;
    }
    if (row != NULL) {
        row[FTK_COL_T] = t;
        row[FTK_COL_X] = r->x;
        row[FTK_COL_Y] = r->y;
        row[FTK_COL_THETA] = r->theta;
        row[FTK_COL_U] = r->state.u;
        row[FTK_COL_REF] = ref[0];
        row[FTK_COL_REF + 1] = ref[1];
        row[FTK_COL_REF + 2] = ref[2];
        row[FTK_COL_REF + 3] = ref[3];
        row[FTK_COL_REF + 4] = ref[4];
        row[FTK_COL_REF + 5] = ref[5];
        row[FTK_COL_V] = out.v;
        row[FTK_COL_OMEGA] = out.omega;
        row[FTK_COL_A_T] = out.a_t;
        row[FTK_COL_A_X] = out.a_x;
        row[FTK_COL_A_Y] = out.a_y;
        row[FTK_COL_SATURATED] = (ftk_real)out.saturated;
        row[FTK_COL_NEAR_SINGULAR] = (ftk_real)out.near_singular;
    }
    if (!last) {
        rk4_rotated(&r->x, &r->y, &r->theta, &r->c, &r->s, out.v, out.omega, h, substeps);
        if (++r->rotations == FTK_RESYNC) {
            r->rotations = 0;
            r->c = FTK_COS(r->theta);
            r->s = FTK_SIN(r->theta);
        }
        sum = (r->x + r->y) + (r->theta + r->state.u); /* finite unless a term is not, or it overflows */
        if (sum - sum != 0 &&
            (!FTK_FINITE(r->x) || !FTK_FINITE(r->y) || !FTK_FINITE(r->theta) || !FTK_FINITE(r->state.u))) {
            r->status = FTK_ERR_OVERFLOW;
        }
    } else if (!FTK_FINITE(r->worst2)) {
        r->status = FTK_ERR_OVERFLOW;
    }
}

static FTK_ALWAYS_INLINE void robot_result(const ftk_robot *r, ftk_initial *final, ftk_real *max_error,
                                           ftk_real *final_error)
{
    const int ok = r->status == FTK_OK;
    if (final != NULL) {
        final->x = ok ? r->x : FTK_R(0.0);
        final->y = ok ? r->y : FTK_R(0.0);
        final->theta = ok ? r->theta : FTK_R(0.0);
        final->u = ok ? r->state.u : FTK_R(0.0);
    }
    if (max_error != NULL) {
        *max_error = ok ? FTK_SQRT(r->worst2) : FTK_R(0.0);
    }
    if (final_error != NULL) {
        *final_error = ok ? FTK_SQRT(r->last2) : FTK_R(0.0);
    }
}

/*
 * A reference prepared for a run. A polynomial of degree <= 3 per axis (the
 * paper's cubics) gets its derivative coefficients formed once, as the
 * products poly_derivative forms at every call (same order, so the same bits),
 * padded with leading zeros to four, three and two terms: for t >= 0 a
 * leading zero leaves Horner's accumulator at +0, so the padded sums are
 * those of poly_derivative bit for bit (Horner's first step, 0 t + c, is
 * folded into the leading coefficient). Any other reference is evaluated by
 * ftk_reference_eval_unchecked.
 */
typedef struct ftk_reference_plan {
    const ftk_trajectory *traj;
    int cubic;
    ftk_real p[2][4], d1[2][3], d2[2][2]; /* ascending powers, per axis */
    ftk_real t_safe; /* for 0 <= t <= t_safe no value can overflow (s) */
} ftk_reference_plan;

static void plan_reference(ftk_reference_plan *plan, const ftk_trajectory *traj)
{
    const ftk_polynomial *q = &traj->params.polynomial;
    size_t m, j;
    int i;
    ftk_real largest = 1;
    plan->traj = traj;
    plan->cubic = traj->kind == FTK_TRAJ_POLYNOMIAL && q->nx <= 4 && q->ny <= 4;
    plan->t_safe = 0;
    if (!plan->cubic) {
        return;
    }
    for (i = 0; i < 2; ++i) {
        const ftk_real *c = i == 0 ? q->x : q->y;
        const size_t n = i == 0 ? q->nx : q->ny;
        ftk_real padded[4] = {0, 0, 0, 0};
        for (m = 0; m < n; ++m) {
            padded[m] = c[m];
        }
        for (m = 0; m < 4; ++m) {
            plan->p[i][m] = padded[m];
        }
        /* Horner's first step from 0 is 0 t + c = c + 0 for t >= 0 (-0 becomes +0): done here. */
        plan->p[i][3] = padded[3] + FTK_R(0.0);
        for (m = 0; m < 3; ++m) {
            ftk_real coef = padded[m + 1];
            for (j = m + 1; j > m; --j) {
                coef = (ftk_real)j * coef;
            }
            plan->d1[i][m] = coef;
        }
        plan->d1[i][2] += FTK_R(0.0);
        for (m = 0; m < 2; ++m) {
            ftk_real coef = padded[m + 2];
            for (j = m + 2; j > m; --j) {
                coef = (ftk_real)j * coef;
            }
            plan->d2[i][m] = coef;
        }
        plan->d2[i][1] += FTK_R(0.0);
        for (m = 0; m < 4; ++m) {
            largest = FTK_FABS(plan->p[i][m]) > largest ? FTK_FABS(plan->p[i][m]) : largest;
            largest = m < 3 && FTK_FABS(plan->d1[i][m]) > largest ? FTK_FABS(plan->d1[i][m]) : largest;
            largest = m < 2 && FTK_FABS(plan->d2[i][m]) > largest ? FTK_FABS(plan->d2[i][m]) : largest;
        }
    }
    /* Every partial Horner sum is at most 4 largest max(1, t)^3 in magnitude: keep that below
     * a sixteenth of the largest finite value, so the values need no finiteness test. */
    plan->t_safe = largest <= FTK_R(1e30) ? FTK_POW(FTK_REAL_MAX / (FTK_R(64.0) * largest), FTK_R(1.0) / FTK_R(3.0))
                                          : FTK_R(-1.0); /* absurd coefficients: always the checked evaluator */
}

static FTK_ALWAYS_INLINE ftk_status plan_eval(const ftk_reference_plan *plan, ftk_real t, ftk_real *ref)
{
    const ftk_real(*p)[4] = plan->p, (*d1)[3] = plan->d1, (*d2)[2] = plan->d2;
    if (!plan->cubic || !(t >= 0 && t <= plan->t_safe)) {
        return ftk_reference_eval_unchecked(plan->traj, t, ref);
    }
    /* written out per axis (a loop over the axes is vectorised into shuffles) */
    ref[0] = ((p[0][3] * t + p[0][2]) * t + p[0][1]) * t + p[0][0];
    ref[1] = ((p[1][3] * t + p[1][2]) * t + p[1][1]) * t + p[1][0];
    ref[2] = (d1[0][2] * t + d1[0][1]) * t + d1[0][0];
    ref[3] = (d1[1][2] * t + d1[1][1]) * t + d1[1][0];
    ref[4] = d2[0][1] * t + d2[0][0];
    ref[5] = d2[1][1] * t + d2[1][0];
    return FTK_OK;
}

/* One run with validated inputs; rows (may be NULL) receives n + 1 rows. */
static ftk_status run(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n,
                      const ftk_initial *ini, ftk_real *rows, ftk_initial *final, ftk_real *max_error,
                      ftk_real *final_error)
{
    const ftk_real dt = FTK_R(1.0) / sim->rate_hz;
    const ftk_real h = dt / (ftk_real)sim->substeps;
    ftk_robot robot;
    ftk_reference_plan plan;
    ftk_real ref[6];
    size_t k;
    robot_init(&robot, cfg, ini);
    plan_reference(&plan, traj);
    for (k = 0; k <= n && robot.status == FTK_OK; ++k) {
        const ftk_real t = (ftk_real)k * dt;
        robot.status = plan_eval(&plan, t, ref);
        if (robot.status == FTK_OK) {
            robot_sample(&robot, t, ref, h, sim->substeps, k == n, rows != NULL ? rows + k * FTK_SAMPLE_WIDTH : NULL);
        }
    }
    robot_result(&robot, final, max_error, final_error);
    return robot.status;
}

/*
 * Robots of a batch are simulated in lockstep groups: they share each sample's
 * reference, and the independent robots give the processor work to overlap
 * (one robot alone is a chain of dependent operations). Each robot's
 * arithmetic is exactly that of run().
 */
#define FTK_GROUP 4

static void run_group(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n, ftk_robot *robots,
                      int count)
{
    const ftk_real dt = FTK_R(1.0) / sim->rate_hz;
    const ftk_real h = dt / (ftk_real)sim->substeps;
    ftk_reference_plan plan;
    ftk_real ref[6];
    size_t k;
    int j, active = count;
    plan_reference(&plan, traj);
    for (k = 0; k <= n && active > 0; ++k) {
        const ftk_real t = (ftk_real)k * dt;
        const ftk_status status = plan_eval(&plan, t, ref);
        if (status != FTK_OK) {
            for (j = 0; j < count; ++j) {
                if (robots[j].status == FTK_OK) {
                    robots[j].status = status;
                }
            }
            return;
        }
        active = 0;
        for (j = 0; j < count; ++j) {
            if (robots[j].status == FTK_OK) {
                robot_sample(&robots[j], t, ref, h, sim->substeps, k == n, NULL);
                active += robots[j].status == FTK_OK;
            }
        }
    }
}

static ftk_status check_run(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sim_settings *sim,
                            const ftk_initial *initial, size_t *n)
{
    ftk_status status = ftk_config_check(cfg);
    if (status == FTK_OK) {
        status = ftk_trajectory_check(traj);
    }
    if (status == FTK_OK) {
        status = check_settings(sim, n);
    }
    if (status == FTK_OK) {
        status = check_initial(initial);
    }
    return status;
}

static void zero_initial(ftk_initial *state)
{
    state->x = 0;
    state->y = 0;
    state->theta = 0;
    state->u = 0;
}

ftk_status ftk_simulate(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sim_settings *sim,
                        const ftk_initial *initial, ftk_real *out, size_t capacity, ftk_initial *final,
                        ftk_real *max_error)
{
    ftk_initial end;
    ftk_real worst = 0;
    size_t n = 0;
    ftk_status status = check_run(cfg, traj, sim, initial, &n);
    zero_initial(&end);
    if (status == FTK_OK && out != NULL && capacity < n + 1) {
        status = FTK_ERR_CAPACITY;
    }
    if (status == FTK_OK) {
        status = run(cfg, traj, sim, n, initial, out, &end, &worst, NULL);
    }
    if (status != FTK_OK) {
        zero_initial(&end);
        worst = 0;
    }
    if (final != NULL) {
        *final = end;
    }
    if (max_error != NULL) {
        *max_error = worst;
    }
    return status;
}

/* ------------------------------------------------------------------ batch */

typedef struct ftk_batch_job {
    const ftk_trajectory *traj;
    const ftk_sim_settings *sim;
    size_t n_intervals;
    size_t begin;
    size_t end;
    const ftk_config *configs;
    const ftk_initial *initials;
    ftk_run_summary *summaries;
} ftk_batch_job;

static void run_block(const ftk_batch_job *job)
{
    ftk_robot robots[FTK_GROUP];
    size_t members[FTK_GROUP];
    size_t i = job->begin;
    int j, count;
    while (i < job->end) {
        /* gather up to FTK_GROUP valid robots; invalid ones are answered at once */
        count = 0;
        while (i < job->end && count < FTK_GROUP) {
            ftk_run_summary *out = &job->summaries[i];
            ftk_status status = ftk_config_check(&job->configs[i]);
            if (status == FTK_OK) {
                status = check_initial(&job->initials[i]);
            }
            if (status == FTK_OK) {
                robot_init(&robots[count], &job->configs[i], &job->initials[i]);
                members[count++] = i;
            } else {
                zero_initial(&out->final);
                out->max_error = 0;
                out->final_error = 0;
                out->status = status;
            }
            ++i;
        }
        run_group(job->traj, job->sim, job->n_intervals, robots, count);
        for (j = 0; j < count; ++j) {
            ftk_run_summary *out = &job->summaries[members[j]];
            robot_result(&robots[j], &out->final, &out->max_error, &out->final_error);
            out->status = robots[j].status;
        }
    }
}

#ifndef FTK_NO_THREADS
static void *run_block_thread(void *arg)
{
    run_block((const ftk_batch_job *)arg);
    return NULL;
}
#endif

ftk_status ftk_simulate_batch(const ftk_trajectory *traj, const ftk_sim_settings *sim, size_t n,
                              const ftk_config *configs, const ftk_initial *initials,
                              ftk_run_summary *summaries, int n_threads)
{
    ftk_batch_job jobs[FTK_MAX_THREADS];
    size_t n_intervals = 0, i, chunk;
    int j, workers, started = 0;
    ftk_status status;

    if (traj == NULL || sim == NULL || ((configs == NULL || initials == NULL || summaries == NULL) && n > 0)) {
        return FTK_ERR_NULL;
    }
    if (n_threads < 1 || n_threads > FTK_MAX_THREADS) {
        return FTK_ERR_RANGE;
    }
    status = ftk_trajectory_check(traj);
    if (status == FTK_OK) {
        status = check_settings(sim, &n_intervals);
    }
    if (status != FTK_OK) {
        return status;
    }
    if (n == 0) {
        return FTK_OK;
    }
    workers = (size_t)n_threads < n ? n_threads : (int)n;
#ifdef FTK_NO_THREADS
    workers = 1;
#endif
    chunk = (n + (size_t)workers - 1) / (size_t)workers;
    for (j = 0; j < workers; ++j) {
        jobs[j].traj = traj;
        jobs[j].sim = sim;
        jobs[j].n_intervals = n_intervals;
        jobs[j].begin = (size_t)j * chunk < n ? (size_t)j * chunk : n;
        jobs[j].end = jobs[j].begin + chunk < n ? jobs[j].begin + chunk : n;
        jobs[j].configs = configs;
        jobs[j].initials = initials;
        jobs[j].summaries = summaries;
    }
#ifndef FTK_NO_THREADS
    {
        pthread_t threads[FTK_MAX_THREADS];
        int thread_failed = 0;
        /* Block 0 runs on the calling thread; the others on their own threads. */
        for (j = 1; j < workers; ++j) {
            if (pthread_create(&threads[j], NULL, run_block_thread, &jobs[j]) != 0) {
                thread_failed = 1;
                break;
            }
            started = j;
        }
        run_block(&jobs[0]);
        for (j = 1; j <= started; ++j) {
            pthread_join(threads[j], NULL);
        }
        if (thread_failed) {
            /* Mark the robots whose block never ran. */
            for (j = started + 1; j < workers; ++j) {
                for (i = jobs[j].begin; i < jobs[j].end; ++i) {
                    zero_initial(&summaries[i].final);
                    summaries[i].max_error = 0;
                    summaries[i].final_error = 0;
                    summaries[i].status = FTK_ERR_THREAD;
                }
            }
            return FTK_ERR_THREAD;
        }
    }
#else
    (void)started;
    run_block(&jobs[0]);
    for (j = 1; j < workers; ++j) {
        run_block(&jobs[j]);
    }
#endif
    for (i = 0; i < n; ++i) {
        if (summaries[i].status != FTK_OK) {
            return summaries[i].status;
        }
    }
    return FTK_OK;
}
