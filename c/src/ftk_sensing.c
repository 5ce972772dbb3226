/*
 * The sensor-in-the-loop multi-rate simulator (flatrack.simulation.sensing):
 * the stages of one inner step -- sensors, estimator, controller, actuators
 * and plant, recorder -- for one robot, and the single run.
 *
 * Every stage mirrors its Python twin (stages.py, estimators.py, the batch
 * FlatnessController, KinematicUnicycle) operation for operation, so that a
 * robot's run agrees with the Python loop to rounding. The random numbers
 * come from the caller (ftk_sensing_draws). The batch is in ftk_batch.c.
 */
#include "ftk_sensing.h"

#include "ftk_estimators.h"

/* Upper bound on inner steps (keeps k * dt and the sample counts exact). */
#define FTK_MAX_STEPS FTK_R(1e12)

#define DRAW(d, j, c) ((d).data[(size_t)(j) * (d).sample_stride + (c)])
#define FLAG(d, j) ((d).data == NULL || (d).data[(size_t)(j) * (d).sample_stride] != 0)
#define PUT(series, k, value)                                     \
    do {                                                          \
        if ((series).data != NULL) {                              \
            (series).data[(size_t)(k) * (series).sample_stride] = (value); \
        }                                                         \
    } while (0)
#define PUT2(series, k, c, value)                                         \
    do {                                                                  \
        if ((series).data != NULL) {                                      \
            (series).data[(size_t)(k) * (series).sample_stride + (c)] = (value); \
        }                                                                 \
    } while (0)

enum { CH_LPS = 0, CH_GYRO, CH_ACCEL, CH_MAG, CH_ENCODERS };

/* ------------------------------------------------------------------ plan and schedules */

static int finite_nonneg(ftk_real x)
{
    return FTK_FINITE(x) && x >= 0;
}

static ftk_status check_sensor(const ftk_sensor_spec *s)
{
    if (!FTK_FINITE(s->rate_hz) || !FTK_FINITE(s->noise_std) || !FTK_FINITE(s->latency_s) ||
        FTK_ISNAN(s->stuck_from_s)) {
        return FTK_ERR_NONFINITE;
    }
    if (!(s->rate_hz > 0) || s->noise_std < 0 || s->latency_s < 0 || s->latency_s > (ftk_real)FTK_MAX_LATENCY_S ||
        s->rate_hz > FTK_R(1e9)) {
        return FTK_ERR_RANGE;
    }
    return FTK_OK;
}

static ftk_status check_calibration(const ftk_calibration_config *k)
{
    if (!FTK_FINITE(k->window_s) || !FTK_FINITE(k->forgetting) || !FTK_FINITE(k->prior_m2) ||
        !FTK_FINITE(k->min_distance_m) || !FTK_FINITE(k->min_turn_rad) || !FTK_FINITE(k->scale_min) ||
        !FTK_FINITE(k->scale_max)) {
        return FTK_ERR_NONFINITE;
    }
    if (!(k->window_s > 0) || !(k->forgetting > 0) || k->forgetting > 1 || !(k->prior_m2 > 0) ||
        !(k->scale_min > 0) || !(k->scale_min < 1) || !(k->scale_max > 1)) {
        return FTK_ERR_RANGE;
    }
    return FTK_OK;
}

/* flatrack.simulation.sensing.config.soft_iron_problem: entries within FTK_MAX_MAGNITUDE (no overflow
 * below), invertible with condition number k <= FTK_SOFT_IRON_MAX_CONDITION, tested through
 * (a^2 + b^2 + c^2 + d^2) / |det| = k + 1/k, which grows with k. */
static int soft_iron_ok(const ftk_real *m)
{
    const ftk_real k = (ftk_real)FTK_SOFT_IRON_MAX_CONDITION;
    ftk_real det, sum;
    int i;
    for (i = 0; i < 4; ++i) {
        if (!(FTK_FABS(m[i]) <= (ftk_real)FTK_MAX_MAGNITUDE)) {
            return 0;
        }
    }
    det = FTK_FABS(m[0] * m[3] - m[1] * m[2]);
    sum = m[0] * m[0] + m[1] * m[1] + m[2] * m[2] + m[3] * m[3];
    return det > 0 && sum <= (k + FTK_R(1.0) / k) * det;
}

static ftk_status check_config(const ftk_sensing_config *c)
{
    const ftk_sensor_suite *s = &c->sensors;
    const ftk_estimator_spec *e = &c->estimator;
    const ftk_sensor_spec *all[5];
    ftk_real values[16];
    int i;
    all[0] = &s->lps;
    all[1] = &s->gyro;
    all[2] = &s->accel;
    all[3] = &s->mag;
    all[4] = &s->encoders;
    for (i = 0; i < 5; ++i) {
        const ftk_status status = check_sensor(all[i]);
        if (status != FTK_OK) {
            return status;
        }
    }
    values[0] = s->lps_bias[0];
    values[1] = s->lps_bias[1];
    values[2] = s->gyro_bias_walk;
    values[3] = s->mag_hard_iron[0];
    values[4] = s->mag_hard_iron[1];
    for (i = 0; i < 4; ++i) {
        values[5 + i] = s->mag_soft_iron[i];
    }
    values[9] = e->position_gain;
    values[10] = e->speed_gain;
    values[11] = e->course_min_speed;
    values[12] = e->initial_heading_std;
    values[13] = e->gyro_bias_std;
    values[14] = c->disturbance_accel[0];
    values[15] = c->disturbance_accel[1];
    for (i = 0; i < 16; ++i) {
        if (!FTK_FINITE(values[i])) {
            return FTK_ERR_NONFINITE;
        }
    }
    if (!FTK_FINITE(c->duration) || !FTK_FINITE(c->inner_rate_hz) || !FTK_FINITE(c->outer_rate_hz) ||
        !FTK_FINITE(c->actuator_delay_s) || !FTK_FINITE(c->settling_band_m) ||
        !FTK_FINITE(c->steady_state_window_s) || FTK_ISNAN(e->gate_m) || FTK_ISNAN(e->heading_gate_sigma) ||
        !FTK_FINITE(e->complementary_tau_s) || !FTK_FINITE(e->bias_tau_s)) {
        return FTK_ERR_NONFINITE;
    }
    if (!soft_iron_ok(s->mag_soft_iron)) {
        return FTK_ERR_RANGE;
    }
    if (c->observer.order != 0) {
        const ftk_status status = ftk_observer_config_check(&c->observer); /* order 0: no observer */
        if (status != FTK_OK) {
            return status;
        }
    }
    if (c->calibration.enabled) {
        const ftk_status status = check_calibration(&c->calibration);
        if (status != FTK_OK) {
            return status;
        }
    }
    if (!(c->duration > 0) || !(c->inner_rate_hz > 0) || !(c->outer_rate_hz > 0) || c->inner_rate_hz > FTK_R(1e9) ||
        c->substeps < 1 || c->substeps > FTK_MAX_SUBSTEPS || c->actuator_delay_s < 0 ||
        c->actuator_delay_s > (ftk_real)FTK_MAX_LATENCY_S || c->settling_band_m < 0 ||
        c->steady_state_window_s < 0 ||
        s->encoder_ticks_per_rev < 1 || s->gyro_bias_walk < 0 || (unsigned)e->heading > FTK_HEADING_TRUTH ||
        (unsigned)e->position > FTK_POSITION_TRUTH || !(e->position_gain > 0) || e->position_gain > 1 ||
        e->speed_gain < 0 || !(e->gate_m > 0) || !(e->heading_gate_sigma > 0) || !(e->complementary_tau_s > 0) ||
        !(e->bias_tau_s > 0) || e->initial_heading_std < 0 || e->gyro_bias_std < 0) {
        return FTK_ERR_RANGE;
    }
    return FTK_OK;
}

/* flatrack sample_steps: a sensor slower than the inner loop samples when floor(k rate / inner) increases. */
static ftk_real schedule_ratio(ftk_real rate_hz, ftk_real inner_hz)
{
    return rate_hz >= inner_hz ? FTK_R(-1.0) : rate_hz / inner_hz;
}

static FTK_ALWAYS_INLINE ftk_real schedule_count(ftk_real ratio, size_t k)
{
    return FTK_FLOOR((ftk_real)k * ratio + FTK_R(1e-9));
}

static int due(ftk_real ratio, size_t k)
{
    return ratio < 0 || k == 0 || schedule_count(ratio, k) > schedule_count(ratio, k - 1);
}

static size_t sample_count(ftk_real ratio, size_t n)
{
    return ratio < 0 ? n + 1 : (size_t)schedule_count(ratio, n) + 1;
}

/* Whole inner steps of a latency (Python int(round(seconds * rate)), halves to even). */
static size_t steps_of(ftk_real seconds, ftk_real rate_hz)
{
    return (size_t)FTK_NEARBYINT(seconds * rate_hz);
}

static void derive(ftk_sensing_plan *p)
{
    const ftk_sensing_config *c = p->scfg;
    const ftk_sensor_suite *s = &c->sensors;
    const ftk_real inner = c->inner_rate_hz;
    const ftk_real mag_rate = s->mag.rate_hz < inner ? s->mag.rate_hz : inner;
    const ftk_real lps_rate = s->lps.rate_hz < inner ? s->lps.rate_hz : inner;
    const ftk_real mag_std = s->mag.noise_std > FTK_R(1e-4) ? s->mag.noise_std : FTK_R(1e-4);
    ftk_real span_steps;
    size_t gap, back;
    p->ratio[FTK_SCHED_LPS] = schedule_ratio(s->lps.rate_hz, inner);
    p->ratio[FTK_SCHED_GYRO] = schedule_ratio(s->gyro.rate_hz, inner);
    p->ratio[FTK_SCHED_ACCEL] = schedule_ratio(s->accel.rate_hz, inner);
    p->ratio[FTK_SCHED_MAG] = schedule_ratio(s->mag.rate_hz, inner);
    p->ratio[FTK_SCHED_ENCODERS] = schedule_ratio(s->encoders.rate_hz, inner);
    p->ratio[FTK_SCHED_OUTER] = c->predict_between ? FTK_R(-1.0) : schedule_ratio(c->outer_rate_hz, inner);
    p->lat_lps = steps_of(s->lps.latency_s, inner);
    p->lat_gyro = steps_of(s->gyro.latency_s, inner);
    p->lat_accel = steps_of(s->accel.latency_s, inner);
    p->lat_mag = steps_of(s->mag.latency_s, inner);
    p->delay = (size_t)FTK_NEARBYINT(c->actuator_delay_s / p->dt); /* as KinematicUnicycle rounds it */
    p->fix_interval = FTK_R(1.0) / lps_rate;
    p->mag_interval = FTK_R(1.0) / mag_rate;
    p->mag_var = mag_std * mag_std;
    p->tick = FTK_R(2.0) * FTK_PI / (ftk_real)s->encoder_ticks_per_rev;
    p->course_span_max = FTK_R(3.0) * p->fix_interval + FTK_R(1e-9);
    p->course_noise_floor = FTK_R(6.0) * s->lps.noise_std;
    p->truth_heading = s->ideal || c->estimator.heading == FTK_HEADING_TRUTH;
    p->truth_position = s->ideal || c->estimator.position == FTK_POSITION_TRUTH;
    p->use_mag = s->mag.enabled && c->estimator.use_magnetometer && !p->truth_heading;
    p->fixes = !s->ideal && s->lps.enabled;
    p->need_accel = !s->ideal && c->estimator.position == FTK_POSITION_IMU;
    p->calibrate = c->calibration.enabled && p->fixes;
    /* Look-back of the latencies, and of the course: the heading midway between two fixes at most
     * course_span_max apart. */
    span_steps = p->course_span_max / p->dt;
    gap = span_steps < (ftk_real)p->n ? (size_t)span_steps + 1 : p->n + 1;
    back = p->lat_lps + gap / 2 + 1;
    back = p->lat_gyro > back ? p->lat_gyro : back;
    back = p->lat_accel + 1 > back ? p->lat_accel + 1 : back;
    back = p->lat_mag > back ? p->lat_mag : back;
    /* Steps 0..n are all a run has: a look-back past step 0 (a fix interval or a latency longer than
     * the run, e.g. lps.rate_hz = 1e-6) reads step 0, so n + 1 entries always suffice. */
    back = back + 2 > p->n + 1 ? p->n - 1 : back;
    /* a power of two, so that the ring index is a mask */
    p->history = 1;
    while (p->history < back + 2) {
        p->history *= 2;
    }
    p->ss_start = (ftk_real)p->n * p->dt - c->steady_state_window_s - FTK_R(1e-12);
    p->fix_age_limit = s->ideal ? (ftk_real)INFINITY : FTK_R(2.0) / s->lps.rate_hz + FTK_R(1e-9);
}

ftk_status ftk_sensing_prepare(ftk_sensing_plan *plan, const ftk_config *cfg, const ftk_trajectory *traj,
                               const ftk_sensing_config *scfg, const ftk_initial *initial)
{
    ftk_status status;
    ftk_real product, lo, hi;
    if (cfg == NULL || traj == NULL || scfg == NULL || initial == NULL) {
        return FTK_ERR_NULL;
    }
    status = ftk_config_check(cfg);
    if (status == FTK_OK) {
        status = ftk_trajectory_check(traj);
    }
    if (status == FTK_OK) {
        status = check_config(scfg);
    }
    if (status == FTK_OK) {
        status = ftk_sim_check_initial(initial);
    }
    if (status != FTK_OK) {
        return status;
    }
    product = scfg->duration * scfg->inner_rate_hz;
    if (!(product <= FTK_MAX_STEPS) || FTK_NEARBYINT(product) < 1) {
        return FTK_ERR_RANGE;
    }
    plan->cfg = cfg;
    plan->scfg = scfg;
    plan->initial = initial;
    plan->n = (size_t)FTK_NEARBYINT(product);
    plan->dt = FTK_R(1.0) / scfg->inner_rate_hz;
    plan->h = plan->dt / (ftk_real)scfg->substeps;
    ftk_u_bounds(cfg, &lo, &hi);
    plan->u0 = ftk_clamp(initial->u, lo, hi);
    derive(plan);
    ftk_sim_plan_reference(&plan->reference, traj);
    return FTK_OK;
}

size_t ftk_sensing_workspace(const ftk_sensing_plan *plan)
{
    return plan->history * FTK_H_WIDTH + 2 * plan->delay;
}

ftk_status ftk_sensing_check(const ftk_sensing_config *scfg, ftk_sensing_sizes *sizes)
{
    ftk_sensing_plan plan;
    ftk_config cfg;
    ftk_initial ini = {0, 0, 0, 0};
    ftk_trajectory traj;
    ftk_status status;
    /* any valid controller: the sizes depend on the sensing configuration alone */
    (void)ftk_config_default(&cfg, 1, 1);
    cfg.wheel_radius = 1;
    cfg.track_width = 1;
    traj.kind = FTK_TRAJ_CIRCLE;
    traj.params.circle.cx = 0;
    traj.params.circle.cy = 0;
    traj.params.circle.radius = 1;
    traj.params.circle.speed = 1;
    traj.params.circle.phase = 0;
    if (sizes != NULL) {
        memset(sizes, 0, sizeof *sizes);
    }
    status = ftk_sensing_prepare(&plan, &cfg, &traj, scfg, &ini);
    if (status != FTK_OK || sizes == NULL) {
        return status;
    }
    sizes->steps = plan.n;
    sizes->lps = sample_count(plan.ratio[FTK_SCHED_LPS], plan.n);
    sizes->gyro = sample_count(plan.ratio[FTK_SCHED_GYRO], plan.n);
    sizes->accel = sample_count(plan.ratio[FTK_SCHED_ACCEL], plan.n);
    sizes->mag = sample_count(plan.ratio[FTK_SCHED_MAG], plan.n);
    sizes->encoders = sample_count(plan.ratio[FTK_SCHED_ENCODERS], plan.n);
    sizes->workspace = ftk_sensing_workspace(&plan);
    return FTK_OK;
}

void ftk_sensing_tick(const ftk_sensing_plan *plan, ftk_sensing_clock *clk, size_t k)
{
    int i;
    clk->k = k;
    clk->t = (ftk_real)k * plan->dt;
    for (i = 0; i < FTK_SCHED_COUNT; ++i) {
        clk->due[i] = due(plan->ratio[i], k);
    }
    clk->gyro_walk_sqrt = 0;
    if (clk->due[FTK_SCHED_GYRO]) {
        size_t next = k + 1;
        while (next <= plan->n && !due(plan->ratio[FTK_SCHED_GYRO], next)) {
            ++next;
        }
        if (next <= plan->n) {
            clk->gyro_walk_sqrt = FTK_SQRT((ftk_real)next * plan->dt - clk->t);
        }
    }
}

/* ------------------------------------------------------------------ robot checks and start */

static int present(const ftk_draws *d)
{
    return d->data != NULL;
}

ftk_status ftk_sensing_check_robot(const ftk_sensing_plan *plan, const ftk_plant_params *plant,
                                   const ftk_sensing_draws *draws)
{
    const ftk_plant_params *p = plant;
    if (plant == NULL || draws == NULL) {
        return FTK_ERR_NULL;
    }
    if (!FTK_FINITE(p->wheel_radius) || !FTK_FINITE(p->track_width) || !FTK_FINITE(p->longitudinal_slip) ||
        !FTK_FINITE(p->lateral_slip_s) || !FTK_FINITE(p->accel_std) || !FTK_FINITE(p->accel_time_constant_s) ||
        FTK_ISNAN(p->wheel_speed_max) || FTK_ISNAN(p->wheel_accel_max)) {
        return FTK_ERR_NONFINITE;
    }
    if (!(p->wheel_radius > 0) || !(p->track_width > 0) || p->longitudinal_slip < 0 || !(p->longitudinal_slip < 1) ||
        !finite_nonneg(p->accel_std) || !(p->accel_time_constant_s > 0) || !(p->wheel_speed_max > 0) ||
        !(p->wheel_accel_max > 0)) {
        return FTK_ERR_RANGE;
    }
    if (!plan->scfg->sensors.ideal &&
        (!present(&draws->gyro_noise) || !present(&draws->gyro_bias) || !present(&draws->encoder_offset))) {
        return FTK_ERR_NULL;
    }
    if ((plan->fixes && !present(&draws->lps_noise)) || (plan->use_mag && !present(&draws->mag_noise)) ||
        (plan->need_accel && (!present(&draws->accel_noise) || !present(&draws->accel_bias))) ||
        (p->accel_std > 0 && !present(&draws->disturbance_noise))) {
        return FTK_ERR_NULL;
    }
    return FTK_OK;
}

static void offset_draws(ftk_draws *d, size_t index)
{
    if (d->data != NULL) {
        d->data += index * d->robot_stride;
    }
}

static void offset_flags(ftk_flag_draws *d, size_t index)
{
    if (d->data != NULL) {
        d->data += index * d->robot_stride;
    }
}

static void offset_series(ftk_series *s, size_t index)
{
    if (s->data != NULL) {
        s->data += index * s->robot_stride;
    }
}

static void offset_flag_series(ftk_flag_series *s, size_t index)
{
    if (s->data != NULL) {
        s->data += index * s->robot_stride;
    }
}

static void bind_robot(ftk_sensing_robot *r, const ftk_sensing_draws *draws, const ftk_sensing_record *record,
                       size_t index)
{
    ftk_draws *d[] = {&r->draws.lps_noise, &r->draws.lps_outlier, &r->draws.gyro_noise, &r->draws.gyro_bias,
                      &r->draws.gyro_outlier, &r->draws.accel_noise, &r->draws.accel_bias, &r->draws.accel_outlier,
                      &r->draws.mag_noise, &r->draws.mag_outlier, &r->draws.encoder_offset,
                      &r->draws.encoder_outlier, &r->draws.disturbance_noise};
    ftk_flag_draws *f[] = {&r->draws.lps_valid, &r->draws.gyro_valid, &r->draws.accel_valid, &r->draws.mag_valid,
                           &r->draws.encoder_valid};
    ftk_series *s[] = {&r->rec.x, &r->rec.y, &r->rec.theta, &r->rec.u, &r->rec.true_v, &r->rec.true_omega,
                       &r->rec.x_hat, &r->rec.y_hat, &r->rec.theta_hat, &r->rec.speed_hat, &r->rec.fix_age,
                       &r->rec.v, &r->rec.omega, &r->rec.wheel_left, &r->rec.wheel_right, &r->rec.a_t,
                       &r->rec.a_x, &r->rec.a_y, &r->rec.wheel_left_applied, &r->rec.wheel_right_applied,
                       &r->rec.lps, &r->rec.gyro, &r->rec.mag, &r->rec.odometry, &r->rec.radius_scale,
                       &r->rec.track_scale};
    ftk_flag_series *g[] = {&r->rec.saturated, &r->rec.near_singular, &r->rec.actuator_saturated, &r->rec.limits,
                            &r->rec.lps_valid, &r->rec.calibration_used};
    size_t i;
    r->draws = *draws;
    if (record != NULL) {
        r->rec = *record;
    } else {
        memset(&r->rec, 0, sizeof r->rec);
    }
    for (i = 0; i < sizeof d / sizeof d[0]; ++i) {
        offset_draws(d[i], index);
    }
    for (i = 0; i < sizeof f / sizeof f[0]; ++i) {
        offset_flags(f[i], index);
    }
    for (i = 0; i < sizeof s / sizeof s[0]; ++i) {
        offset_series(s[i], index);
    }
    for (i = 0; i < sizeof g / sizeof g[0]; ++i) {
        offset_flag_series(g[i], index);
    }
}

/* Body speeds (m/s, rad/s) from applied wheel speeds through the true geometry and the slip. */
static FTK_ALWAYS_INLINE void body_speeds(const ftk_sensing_robot *r, ftk_real wl, ftk_real wr, ftk_real *v,
                                          ftk_real *omega)
{
    ftk_body_from_wheels(r->plant->wheel_radius, r->plant->track_width, wl, wr, v, omega);
    *v = *v * r->keep;
    *omega = *omega * r->keep;
}

static void init_estimator(ftk_sensing_robot *r)
{
    const ftk_sensing_plan *plan = r->plan;
    const ftk_estimator_spec *e = &plan->scfg->estimator;
    const ftk_sensor_suite *s = &plan->scfg->sensors;
    const ftk_initial *ini = plan->initial;
    const ftk_real bias_std = e->gyro_bias_std > FTK_R(1e-6) ? e->gyro_bias_std : FTK_R(1e-6);
    r->theta_hat = ini->theta;
    r->ekf.theta = ini->theta;
    r->ekf.bias = 0;
    r->ekf.p00 = e->initial_heading_std * e->initial_heading_std;
    r->ekf.p01 = 0;
    r->ekf.p11 = bias_std * bias_std;
    r->ekf.q_gyro = s->gyro.noise_std * s->gyro.noise_std;
    r->ekf.q_walk = s->gyro_bias_walk * s->gyro_bias_walk;
    r->ekf.gate_sigma = e->heading_gate_sigma;
    r->comp.theta = ini->theta;
    r->comp.bias = 0;
    r->comp.tau = e->complementary_tau_s;
    r->comp.bias_tau = e->bias_tau_s;
    r->pos.x = ini->x;
    r->pos.y = ini->y;
    r->pos.speed = plan->u0;
    if (e->position == FTK_POSITION_HOLD) {
        /* Without prediction the estimate is the last fix itself: gain 1 and no gate. */
        r->pos.gain = 1;
        r->pos.speed_gain = 0;
        r->pos.gate = (ftk_real)INFINITY;
    } else {
        r->pos.gain = e->position_gain;
        r->pos.speed_gain = e->position == FTK_POSITION_IMU ? e->speed_gain : FTK_R(0.0);
        r->pos.gate = e->gate_m;
    }
    r->last_fix_k = 0; /* the known initial posture counts as a fix at t = 0 */
    r->prev_fix[0] = ini->x;
    r->prev_fix[1] = ini->y;
    r->prev_fix_valid = 0;
    r->prev_fix_k = 0;
    r->rejected = 0;
}

void ftk_sensing_robot_init(ftk_sensing_robot *r, const ftk_sensing_plan *plan, const ftk_plant_params *plant,
                            const ftk_sensing_draws *draws, const ftk_sensing_record *record, size_t index,
                            ftk_real *ring)
{
    const ftk_sensing_config *c = plan->scfg;
    const ftk_initial *ini = plan->initial;
    memset(r, 0, sizeof *r);
    r->plan = plan;
    r->plant = plant;
    r->ring = ring;
    bind_robot(r, draws, record, index);
    r->x = ini->x;
    r->y = ini->y;
    r->theta = ini->theta;
    r->c = FTK_COS(ini->theta);
    r->s = FTK_SIN(ini->theta);
    ftk_metrics_start(&r->sums.tracking, c->settling_band_m, plan->ss_start);
    r->sums.finite = 1;
    r->keep = FTK_R(1.0) - plant->longitudinal_slip;
    r->plain = plant->longitudinal_slip == 0 && plant->lateral_slip_s == 0 && plant->accel_std == 0 &&
               c->disturbance_accel[0] == 0 && c->disturbance_accel[1] == 0;
    r->decay = FTK_EXP(-plan->dt / plant->accel_time_constant_s);
    r->gain_drift = plant->accel_time_constant_s;
    r->radius_calibrated = plan->cfg->wheel_radius;
    r->cal.radius_scale = 1;
    r->cal.track_scale = 1;
    r->cal.sqq = c->calibration.prior_m2;
    r->cal.szq = c->calibration.prior_m2;
    r->cal.spp = c->calibration.prior_m2;
    r->cal.szp = c->calibration.prior_m2;
    /* the wheels start at the straight motion of the initial speed state */
    ftk_wheels_from_body(plan->cfg->wheel_radius, plan->cfg->track_width, plan->u0, 0, &r->wl0, &r->wr0);
    r->wl = r->wl0;
    r->wr = r->wr0;
    body_speeds(r, r->wl, r->wr, &r->v, &r->omega);
    if (!c->sensors.ideal) {
        r->gyro_bias = DRAW(r->draws.gyro_bias, 0, 0);
        r->ticks[0] = FTK_FLOOR((FTK_R(0.0) + DRAW(r->draws.encoder_offset, 0, 0)) / plan->tick);
        r->ticks[1] = FTK_FLOOR((FTK_R(0.0) + DRAW(r->draws.encoder_offset, 0, 1)) / plan->tick);
    }
    init_estimator(r);
    r->u = plan->u0;
    r->status = FTK_OK;
}

/* ------------------------------------------------------------------ sensors */

static FTK_ALWAYS_INLINE ftk_real *hist(const ftk_sensing_robot *r, size_t k)
{
    return r->ring + (k & (r->plan->history - 1)) * FTK_H_WIDTH;
}

static FTK_ALWAYS_INLINE size_t delayed(size_t k, size_t latency)
{
    return k > latency ? k - latency : 0;
}

/* One sample through its sensor's faults (flatrack Channel.apply): value is replaced in place. */
static int channel_apply(ftk_channel *ch, int channels, const ftk_draws *outlier, const ftk_flag_draws *valid,
                         size_t j, ftk_real t, ftk_real stuck_from, ftk_real *value)
{
    int c, ok;
    if (outlier->data != NULL) {
        for (c = 0; c < channels; ++c) {
            value[c] = value[c] + DRAW(*outlier, j, c);
        }
    }
    if (t >= stuck_from) {
        if (!ch->has_frozen) {
            for (c = 0; c < channels; ++c) {
                ch->frozen[c] = ch->has_last ? ch->last[c] : value[c];
            }
            ch->has_frozen = 1;
        }
        for (c = 0; c < channels; ++c) {
            value[c] = ch->frozen[c];
        }
        return 1;
    }
    ok = FLAG(*valid, j);
    if (!ch->has_last || ok) {
        for (c = 0; c < channels; ++c) {
            ch->last[c] = value[c];
        }
        ch->has_last = 1;
    }
    return ok;
}

static void sense_gyro(ftk_sensing_robot *r, const ftk_sensing_clock *clk)
{
    const ftk_sensor_suite *s = &r->plan->scfg->sensors;
    const size_t j = r->j[CH_GYRO];
    ftk_real val = hist(r, delayed(clk->k, r->plan->lat_gyro))[FTK_H_OMEGA] + r->gyro_bias +
                   s->gyro.noise_std * DRAW(r->draws.gyro_noise, j, 0);
    if (channel_apply(&r->channel[CH_GYRO], 1, &r->draws.gyro_outlier, &r->draws.gyro_valid, j, clk->t,
                      s->gyro.stuck_from_s, &val)) {
        r->gyro_rate = val;
    }
    PUT(r->rec.gyro, j, r->gyro_rate);
    if (clk->gyro_walk_sqrt > 0) {
        r->gyro_bias = r->gyro_bias + s->gyro_bias_walk * clk->gyro_walk_sqrt * DRAW(r->draws.gyro_noise, j, 1);
    }
    r->j[CH_GYRO] = j + 1;
}

static void sense_accel(ftk_sensing_robot *r, const ftk_sensing_clock *clk)
{
    const ftk_sensor_suite *s = &r->plan->scfg->sensors;
    const size_t j = r->j[CH_ACCEL];
    const size_t kk = delayed(clk->k, r->plan->lat_accel);
    const ftk_real *now = hist(r, kk), *before = hist(r, kk > 0 ? kk - 1 : 0);
    ftk_real val[2];
    val[0] = (now[FTK_H_V] - before[FTK_H_V]) / r->plan->dt + DRAW(r->draws.accel_bias, 0, 0) +
             s->accel.noise_std * DRAW(r->draws.accel_noise, j, 0);
    val[1] = now[FTK_H_V] * now[FTK_H_OMEGA] + DRAW(r->draws.accel_bias, 0, 1) +
             s->accel.noise_std * DRAW(r->draws.accel_noise, j, 1);
    if (channel_apply(&r->channel[CH_ACCEL], 2, &r->draws.accel_outlier, &r->draws.accel_valid, j, clk->t,
                      s->accel.stuck_from_s, val)) {
        r->acc_long = val[0];
    }
    r->j[CH_ACCEL] = j + 1;
}

static void sense_encoders(ftk_sensing_robot *r, const ftk_sensing_clock *clk)
{
    const ftk_sensing_plan *plan = r->plan;
    const size_t j = r->j[CH_ENCODERS];
    ftk_real ticks[2];
    ticks[0] = FTK_FLOOR((r->angle_l + DRAW(r->draws.encoder_offset, 0, 0)) / plan->tick);
    ticks[1] = FTK_FLOOR((r->angle_r + DRAW(r->draws.encoder_offset, 0, 1)) / plan->tick);
    if (clk->k > r->last_enc_k) {
        const ftk_real scale = plan->tick / ((ftk_real)(clk->k - r->last_enc_k) * plan->dt);
        ftk_real wheel[2];
        wheel[0] = (ticks[0] - r->ticks[0]) * scale;
        wheel[1] = (ticks[1] - r->ticks[1]) * scale;
        const int ok = channel_apply(&r->channel[CH_ENCODERS], 2, &r->draws.encoder_outlier, &r->draws.encoder_valid,
                                     j, clk->t, plan->scfg->sensors.encoders.stuck_from_s, wheel);
        if (ok) {
            ftk_body_from_wheels(r->radius_calibrated, plan->cfg->track_width, wheel[0], wheel[1], &r->v_odo, NULL);
        }
        if (ok || !r->cal.has_wheel) {
            /* the calibration's wheel speeds: the last usable ones (the first sample in any case) */
            r->cal.wheel[0] = wheel[0];
            r->cal.wheel[1] = wheel[1];
            r->cal.has_wheel = 1;
        }
        PUT(r->rec.odometry, r->odometry_count, r->v_odo);
        ++r->odometry_count;
    }
    r->ticks[0] = ticks[0];
    r->ticks[1] = ticks[1];
    r->last_enc_k = clk->k;
    r->j[CH_ENCODERS] = j + 1;
}

/* Stage 1: the interval sensors report the motion up to t_k (Sensors.interval). */
static void stage_interval(ftk_sensing_robot *r, const ftk_sensing_clock *clk)
{
    if (r->plan->scfg->sensors.ideal) {
        r->gyro_rate = r->omega;
        return;
    }
    if (clk->due[FTK_SCHED_GYRO]) {
        sense_gyro(r, clk);
    }
    if (r->plan->need_accel && clk->due[FTK_SCHED_ACCEL]) {
        sense_accel(r, clk);
    }
    if (clk->due[FTK_SCHED_ENCODERS]) {
        sense_encoders(r, clk);
    }
}

/* ------------------------------------------------------------------ estimator */

/* Stage 2: predict heading and position over [t_(k-1), t_k] (Estimator.propagate). */
static void stage_propagate(ftk_sensing_robot *r, const ftk_sensing_clock *clk)
{
    const ftk_sensing_plan *plan = r->plan;
    const ftk_position_mode mode = plan->scfg->estimator.position;
    const ftk_real th_old = r->theta_hat;
    if (clk->k == 0) {
        return;
    }
    if (plan->truth_heading) {
        r->theta_hat = r->theta;
    } else if (plan->scfg->estimator.heading == FTK_HEADING_EKF) {
        ftk_ekf_predict_core(&r->ekf, r->gyro_rate, plan->dt);
        r->theta_hat = r->ekf.theta;
    } else {
        ftk_complementary_predict_core(&r->comp, r->gyro_rate, plan->dt);
        r->theta_hat = r->comp.theta;
    }
    if (plan->truth_position) {
        r->pos.x = r->x;
        r->pos.y = r->y;
        r->pos.speed = r->v;
    } else if (mode == FTK_POSITION_ODOMETRY || mode == FTK_POSITION_IMU) {
        const ftk_real mid = FTK_R(0.5) * (th_old + r->theta_hat);
        const ftk_real speed = mode == FTK_POSITION_ODOMETRY ? r->v_odo : r->pos.speed + r->acc_long * plan->dt;
        const ftk_real turn = mid - th_old;
        ftk_real c, s;
        if (FTK_FABS(turn) <= FTK_R(0.5) * FTK_SERIES_MAX) {
            /* (cos, sin) of mid: those of the last heading estimate rotated by the small turn since */
            ftk_real cm1, sn;
            ftk_small_angle(turn, &cm1, &sn);
            ftk_rotate_small(r->c_hat, r->s_hat, cm1, sn, &c, &s);
        } else {
            c = FTK_COS(mid);
            s = FTK_SIN(mid);
        }
        ftk_position_predict_core(&r->pos, speed, c, s, plan->dt);
    }
}

static void update_heading(ftk_sensing_robot *r, ftk_real measured, ftk_real variance, ftk_real interval,
                           ftk_real reference)
{
    if (r->plan->scfg->estimator.heading == FTK_HEADING_EKF) {
        (void)ftk_ekf_update_core(&r->ekf, measured, variance, reference);
        r->theta_hat = r->ekf.theta;
    } else {
        ftk_complementary_update_core(&r->comp, measured, interval, reference);
        r->theta_hat = r->comp.theta;
    }
}

/* Stage 3a: a magnetometer sample corrects the heading (Sensors.magnetometer, Estimator.magnetometer). */
static void stage_magnetometer(ftk_sensing_robot *r, const ftk_sensing_clock *clk)
{
    const ftk_sensing_plan *plan = r->plan;
    const ftk_sensor_suite *s = &plan->scfg->sensors;
    const ftk_real *m = s->mag_soft_iron;
    const size_t j = r->j[CH_MAG], kk = delayed(clk->k, plan->lat_mag);
    const ftk_real th = hist(r, kk)[FTK_H_THETA];
    /* the world +x field seen in the body frame (the plant's cached cos/sin when there is no latency) */
    const ftk_real bx = kk == clk->k ? r->c : FTK_COS(th), by = kk == clk->k ? -r->s : -FTK_SIN(th);
    const ftk_real mx = m[0] * bx + m[1] * by + s->mag_hard_iron[0] + s->mag.noise_std * DRAW(r->draws.mag_noise, j, 0);
    const ftk_real my = m[2] * bx + m[3] * by + s->mag_hard_iron[1] + s->mag.noise_std * DRAW(r->draws.mag_noise, j, 1);
    ftk_real psi = FTK_ATAN2(-my, mx);
    const int ok = channel_apply(&r->channel[CH_MAG], 1, &r->draws.mag_outlier, &r->draws.mag_valid, j, clk->t,
                                 s->mag.stuck_from_s, &psi);
    PUT(r->rec.mag, j, psi);
    r->j[CH_MAG] = j + 1;
    if (ok) {
        update_heading(r, psi, plan->mag_var, plan->mag_interval,
                       kk < clk->k ? hist(r, kk)[FTK_H_THETA_HAT] : r->theta_hat);
    }
}

/* Heading from the chord between two accepted fixes (Estimator._course). */
static void course(ftk_sensing_robot *r, size_t k, size_t kk, const ftk_real *z)
{
    const ftk_sensing_plan *plan = r->plan;
    const ftk_estimator_spec *e = &plan->scfg->estimator;
    const ftk_real noise = plan->scfg->sensors.lps.noise_std;
    const ftk_real dx = z[0] - r->prev_fix[0], dy = z[1] - r->prev_fix[1];
    const ftk_real dist = FTK_HYPOT(dx, dy);
    ftk_real span, floor_m, dist_floor, var, reference, heading;
    size_t gap, mid;
    if (!r->prev_fix_valid || kk <= r->prev_fix_k) {
        return;
    }
    gap = kk - r->prev_fix_k;
    span = (ftk_real)gap * plan->dt;
    floor_m = e->course_min_speed * span;
    floor_m = floor_m > plan->course_noise_floor ? floor_m : plan->course_noise_floor;
    if (!(span <= plan->course_span_max) || !(dist > floor_m)) {
        return;
    }
    heading = FTK_ATAN2(dy, dx) + (r->pos.speed < 0 ? FTK_PI : FTK_R(0.0));
    /* The chord between two fixes is parallel to the heading midway between them. */
    mid = kk - gap / 2;
    mid = mid < k ? mid : (k > 0 ? k - 1 : 0);
    reference = mid < k ? hist(r, mid)[FTK_H_THETA_HAT] : r->theta_hat;
    dist_floor = dist > FTK_R(1e-9) ? dist : FTK_R(1e-9);
    var = FTK_R(2.0) * (noise * noise) / (dist_floor * dist_floor) + FTK_R(1e-6);
    update_heading(r, heading, var, plan->fix_interval, reference);
}

/* Stage 3b: a positioning fix corrects position and heading (Sensors.fix, Estimator.fix). */
static void stage_fix(ftk_sensing_robot *r, const ftk_sensing_clock *clk)
{
    const ftk_sensing_plan *plan = r->plan;
    const ftk_sensor_suite *s = &plan->scfg->sensors;
    const size_t k = clk->k, j = r->j[CH_LPS], kk = delayed(k, plan->lat_lps);
    const ftk_real *then = hist(r, kk);
    ftk_real z[2];
    int ok, accepted;
    if (!plan->fixes || !clk->due[FTK_SCHED_LPS]) {
        if (plan->truth_position) {
            r->last_fix_k = k;
        }
        return;
    }
    z[0] = then[FTK_H_X] + s->lps_bias[0] + s->lps.noise_std * DRAW(r->draws.lps_noise, j, 0);
    z[1] = then[FTK_H_Y] + s->lps_bias[1] + s->lps.noise_std * DRAW(r->draws.lps_noise, j, 1);
    ok = channel_apply(&r->channel[CH_LPS], 2, &r->draws.lps_outlier, &r->draws.lps_valid, j, clk->t,
                       s->lps.stuck_from_s, z);
    /* A sensor that repeats itself exactly is stuck: its fix carries no information. */
    if (r->has_raw_fix && z[0] == r->last_raw_fix[0] && z[1] == r->last_raw_fix[1]) {
        ok = 0;
    }
    r->last_raw_fix[0] = z[0];
    r->last_raw_fix[1] = z[1];
    r->has_raw_fix = 1;
    PUT2(r->rec.lps, j, 0, z[0]);
    PUT2(r->rec.lps, j, 1, z[1]);
    PUT(r->rec.lps_valid, j, (unsigned char)ok);
    r->j[CH_LPS] = j + 1;
    if (plan->truth_position) {
        accepted = ok;
    } else {
        accepted = ok && ftk_position_correct_core(&r->pos, z[0], z[1], kk < k ? then[FTK_H_X_HAT] : r->pos.x,
                                                   kk < k ? then[FTK_H_Y_HAT] : r->pos.y, r->theta_hat,
                                                   plan->fix_interval);
    }
    r->rejected += !accepted;
    if (accepted && !plan->truth_heading && plan->scfg->estimator.use_course) {
        course(r, k, kk, z);
    }
    if (accepted) {
        r->prev_fix[0] = z[0];
        r->prev_fix[1] = z[1];
        r->prev_fix_k = kk;
        r->prev_fix_valid = 1;
        r->last_fix_k = k;
    }
}

static void stage_record_estimate(ftk_sensing_robot *r, size_t k)
{
    ftk_real *h = hist(r, k);
    h[FTK_H_X_HAT] = r->pos.x;
    h[FTK_H_Y_HAT] = r->pos.y;
    h[FTK_H_THETA_HAT] = r->theta_hat;
    PUT(r->rec.x_hat, k, r->pos.x);
    PUT(r->rec.y_hat, k, r->pos.y);
    PUT(r->rec.theta_hat, k, r->theta_hat);
    PUT(r->rec.speed_hat, k, r->pos.speed);
    PUT(r->rec.fix_age, k, (ftk_real)(k - r->last_fix_k) * r->plan->dt);
}

/* ------------------------------------------------------------------ online calibration */

/* Dead reckoning to step k with the encoders' wheel speeds and the nominal geometry (OnlineCalibration.propagate). */
static void calibration_propagate(ftk_sensing_robot *r, size_t k)
{
    const ftk_sensing_plan *plan = r->plan;
    const ftk_config *cfg = plan->cfg;
    const ftk_real *before;
    ftk_real *h = hist(r, k);
    if (k == 0) {
        h[FTK_H_QX] = 0;
        h[FTK_H_QY] = 0;
        h[FTK_H_PHI] = 0;
        return;
    }
    before = hist(r, k - 1);
    if (!r->cal.has_wheel) { /* no encoder sample yet: no travel measured */
        h[FTK_H_QX] = before[FTK_H_QX];
        h[FTK_H_QY] = before[FTK_H_QY];
        h[FTK_H_PHI] = before[FTK_H_PHI];
    } else {
        /* the heading midway through the step, as the estimator */
        const ftk_real mid = FTK_R(0.5) * (before[FTK_H_THETA_HAT] + r->theta_hat);
        ftk_real v, omega;
        ftk_body_from_wheels(cfg->wheel_radius, cfg->track_width, r->cal.wheel[0], r->cal.wheel[1], &v, &omega);
        h[FTK_H_QX] = before[FTK_H_QX] + plan->dt * (v * FTK_COS(mid));
        h[FTK_H_QY] = before[FTK_H_QY] + plan->dt * (v * FTK_SIN(mid));
        h[FTK_H_PHI] = before[FTK_H_PHI] + plan->dt * omega;
    }
}

static void calibration_anchor(ftk_calibration_state *cal, size_t kk, const ftk_real *z, const ftk_real *then,
                               ftk_real psi, int accepted)
{
    cal->anchor_k = kk;
    cal->anchor_z[0] = z[0];
    cal->anchor_z[1] = z[1];
    cal->anchor_q[0] = then[FTK_H_QX];
    cal->anchor_q[1] = then[FTK_H_QY];
    cal->anchor_phi = then[FTK_H_PHI];
    cal->anchor_psi = psi;
    cal->anchor_ok = accepted;
    cal->has_anchor = 1;
}

/*
 * A fix (delayed step kk, position z) arriving at step k, `accepted` by the estimator
 * (OnlineCalibration.fix): once the window since the anchor fix is complete and both fixes were
 * accepted, the chords and heading changes update the regressions; then the odometry takes the
 * calibrated radius (OnlineCalibration.apply). Recorded per positioning sample j.
 */
static void calibration_fix(ftk_sensing_robot *r, size_t k, size_t kk, const ftk_real *z, int accepted, size_t j)
{
    const ftk_sensing_plan *plan = r->plan;
    const ftk_calibration_config *spec = &plan->scfg->calibration;
    ftk_calibration_state *cal = &r->cal;
    const ftk_real *then = hist(r, kk);
    const ftk_real psi = kk < k ? then[FTK_H_THETA_HAT] : r->theta_hat;
    const ftk_real lo = spec->scale_min, hi = spec->scale_max, lam = spec->forgetting;
    int due, use = 0;
    if (!cal->has_anchor) {
        calibration_anchor(cal, kk, z, then, psi, accepted);
    } else {
        const ftk_real dz[2] = {z[0] - cal->anchor_z[0], z[1] - cal->anchor_z[1]};
        const ftk_real dq[2] = {then[FTK_H_QX] - cal->anchor_q[0], then[FTK_H_QY] - cal->anchor_q[1]};
        const ftk_real dpsi = psi - cal->anchor_psi, dphi = then[FTK_H_PHI] - cal->anchor_phi;
        ftk_real ratio;
        due = (ftk_real)(kk - cal->anchor_k) * plan->dt >= spec->window_s - FTK_R(1e-9);
        use = due && cal->anchor_ok && accepted;
        if (use && FTK_HYPOT(dq[0], dq[1]) >= spec->min_distance_m) {
            cal->sqq = lam * cal->sqq + (dq[0] * dq[0] + dq[1] * dq[1]);
            cal->szq = lam * cal->szq + (dz[0] * dq[0] + dz[1] * dq[1]);
        }
        if (use && FTK_FABS(dphi) >= spec->min_turn_rad) {
            cal->spp = lam * cal->spp + dphi * dphi;
            cal->szp = lam * cal->szp + dpsi * dphi;
        }
        cal->radius_scale = ftk_clamp(cal->szq / cal->sqq, lo, hi);
        ratio = ftk_clamp(cal->szp / cal->spp, lo, hi); /* s_r / s_d */
        cal->track_scale = ftk_clamp(cal->radius_scale / ratio, lo, hi);
        /* a new window starts at this fix once this one is complete or its anchor was not accepted */
        if (due || !cal->anchor_ok) {
            calibration_anchor(cal, kk, z, then, psi, accepted);
        }
    }
    r->radius_calibrated = plan->cfg->wheel_radius * cal->radius_scale;
    PUT(r->rec.radius_scale, j, cal->radius_scale);
    PUT(r->rec.track_scale, j, cal->track_scale);
    PUT(r->rec.calibration_used, j, (unsigned char)use);
}

/* Stage 3c: the calibration after the estimator's fix (OnlineCalibration.propagate, fix and apply). */
static void stage_calibration(ftk_sensing_robot *r, const ftk_sensing_clock *clk)
{
    const size_t k = clk->k;
    calibration_propagate(r, k);
    if (clk->due[FTK_SCHED_LPS]) {
        /* the fix as the sensor delivered it (stage_fix keeps it) and whether the estimator accepted it */
        calibration_fix(r, k, delayed(k, r->plan->lat_lps), r->last_raw_fix, r->last_fix_k == k, r->j[CH_LPS] - 1);
    }
}

/* ------------------------------------------------------------------ controller, actuators, plant */

/*
 * The wheel commands of (v, omega) through the calibrated geometry (OnlineCalibration.drive): the
 * calibrated radius and the nominal track times track_scale. Without calibration both scales stay 1 and
 * the geometry is the nominal one exactly.
 */
static void wheel_commands(const ftk_sensing_robot *r, const ftk_law_output *law, ftk_real *wl, ftk_real *wr)
{
    ftk_wheels_from_body(r->radius_calibrated, r->plan->cfg->track_width * r->cal.track_scale, law->v, law->omega,
                         wl, wr);
}

/*
 * The disturbance observer of the outer loop at t (ObserverController._observe): started with the
 * estimated position and the law's velocity, then predicted over every step with the model
 * acceleration of the last command and corrected at outer updates (`correct`) with the estimated
 * position, the gains for the time since the last correction.
 */
static void stage_observe(ftk_sensing_robot *r, ftk_real t, ftk_real c, ftk_real s, int correct)
{
    const ftk_observer_config *ocfg = &r->plan->scfg->observer;
    ftk_observer *obs = &r->obs;
    const ftk_real y[2] = {r->pos.x, r->pos.y};
    if (!obs->started) {
        const ftk_real speed = r->plan->scfg->estimator.estimated_velocity ? r->pos.speed : r->u;
        ftk_observer_start(obs, r->pos.x, r->pos.y, speed * c, speed * s);
        obs->t_last = t;
        return;
    }
    ftk_observer_advance(ocfg, obs, t - r->t_last, correct, t - obs->t_last, y);
    if (correct) {
        obs->t_last = t;
    }
}

/*
 * Stage 4: the flatness controller in its multi-rate form (FlatnessController
 * with outer_update): the outer loop at its schedule (the PID integral advanced
 * over the outer period unless a limit was active since the last update),
 * the inner loop every step from the estimated heading. With the observer
 * (ObserverController) the outer loop's derivative term uses the observer's
 * velocity and its disturbance estimate is subtracted from the acceleration.
 */
static void stage_control(ftk_sensing_robot *r, const ftk_sensing_clock *clk, const ftk_real *ref,
                          ftk_law_output *law)
{
    const ftk_config *cfg = r->plan->cfg;
    const ftk_real t = clk->t, c = FTK_COS(r->theta_hat), s = FTK_SIN(r->theta_hat);
    const int update = clk->due[FTK_SCHED_OUTER] || !r->has_outer;
    const int observer = r->plan->scfg->observer.order != 0;
    r->c_hat = c;
    r->s_hat = s;
    if (observer) {
        stage_observe(r, t, c, s, update);
    }
    if (r->has_last) {
        /* has_outer too: the first step is an outer update */
        ftk_state_advance(cfg, r->u_dot, t - r->t_last, update, r->outer.e_x, r->outer.e_y, t - r->t_outer,
                          r->since_saturated, &r->u, &r->ix, &r->iy);
    }
    if (update) {
        ftk_real vx, vy;
        if (observer) {
            vx = r->obs.xi[0][1];
            vy = r->obs.xi[1][1];
        } else if (r->plan->scfg->estimator.estimated_velocity) {
            vx = r->pos.speed * c;
            vy = r->pos.speed * s;
        } else {
            vx = r->u * c;
            vy = r->u * s;
        }
        ftk_outer_eval(cfg, r->pos.x, r->pos.y, vx, vy, r->ix, r->iy, ref, &r->outer);
        if (observer) {
            r->outer.a_x = r->outer.a_x - r->obs.xi[0][2];
            r->outer.a_y = r->outer.a_y - r->obs.xi[1][2];
        }
        r->t_outer = t;
        r->has_outer = 1;
        r->since_saturated = 0;
    }
    law->a_x = r->outer.a_x;
    law->a_y = r->outer.a_y;
    law->e_x = r->outer.e_x;
    law->e_y = r->outer.e_y;
    ftk_inner_eval_as(cfg, c, s, r->u, law, 1);
    (void)ftk_law_fallback(cfg, r->u, law);
    /* The integral must not wind up on an error the held outputs did not act on. */
    r->outer.e_x = law->e_x;
    r->outer.e_y = law->e_y;
    r->since_saturated |= law->saturated;
    r->t_last = t;
    r->has_last = 1;
    r->u_dot = law->u_dot;
    if (observer) {
        ftk_observer_hold(&r->obs, law->u_dot, law->v, law->omega, c, s);
    }
}

/* Delay, acceleration and speed limits of the actuators (KinematicUnicycle._actuate). */
static void actuate(ftk_sensing_robot *r, ftk_real wl, ftk_real wr)
{
    const ftk_plant_params *p = r->plant;
    const size_t delay = r->plan->delay;
    int limited = 0;
    if (delay > 0) {
        ftk_real *line = r->ring + r->plan->history * FTK_H_WIDTH + 2 * (r->advances % delay);
        const ftk_real cl = wl, cr = wr;
        wl = r->advances >= delay ? line[0] : r->wl0;
        wr = r->advances >= delay ? line[1] : r->wr0;
        line[0] = cl;
        line[1] = cr;
    }
    if (FTK_FINITE(p->wheel_accel_max)) {
        const ftk_real step_max = p->wheel_accel_max * r->plan->dt;
        const ftk_real nl = r->wl + ftk_clamp(wl - r->wl, -step_max, step_max);
        const ftk_real nr = r->wr + ftk_clamp(wr - r->wr, -step_max, step_max);
        limited = nl != wl || nr != wr;
        wl = nl;
        wr = nr;
    }
    if (FTK_FINITE(p->wheel_speed_max)) {
        const ftk_real nl = ftk_clamp(wl, -p->wheel_speed_max, p->wheel_speed_max);
        const ftk_real nr = ftk_clamp(wr, -p->wheel_speed_max, p->wheel_speed_max);
        limited = limited || nl != wl || nr != wr;
        wl = nl;
        wr = nr;
    }
    r->wl = wl;
    r->wr = wr;
    r->actuator_saturated = limited;
}

/* Stage 5: the actuators apply the command and the plant moves over the step (KinematicUnicycle.advance). */
static void stage_plant(ftk_sensing_robot *r, const ftk_sensing_clock *clk, ftk_real wl_cmd, ftk_real wr_cmd)
{
    const ftk_sensing_plan *plan = r->plan;
    const ftk_plant_params *p = r->plant;
    ftk_real side = 0, drift_x = 0, drift_y = 0;
    actuate(r, wl_cmd, wr_cmd);
    if (clk->k == plan->n) {
        return; /* the motion after the last sample is not recorded */
    }
    body_speeds(r, r->wl, r->wr, &r->v, &r->omega);
    if (!r->plain) {
        ftk_real ax = plan->scfg->disturbance_accel[0], ay = plan->scfg->disturbance_accel[1];
        if (p->accel_std > 0) {
            ax = ax + p->accel_std * DRAW(r->draws.disturbance_noise, r->advances, 0);
            ay = ay + p->accel_std * DRAW(r->draws.disturbance_noise, r->advances, 1);
        }
        r->drift_x = r->drift_x * r->decay + ax * r->gain_drift * (FTK_R(1.0) - r->decay);
        r->drift_y = r->drift_y * r->decay + ay * r->gain_drift * (FTK_R(1.0) - r->decay);
        /* Sideways drift grows with the centripetal acceleration and points out of the turn. */
        side = -p->lateral_slip_s * r->v * r->omega;
        drift_x = r->drift_x;
        drift_y = r->drift_y;
    }
    /* the full slip form always (slip = 1), as the Python plant: its zeros then carry Python's signs */
    ftk_unicycle_rk4_step(&r->x, &r->y, &r->theta, &r->c, &r->s, r->v, r->omega, 1, side, drift_x, drift_y, plan->h,
                          plan->scfg->substeps, &r->rotations);
    r->angle_l = r->angle_l + r->wl * plan->dt;
    r->angle_r = r->angle_r + r->wr * plan->dt;
    ++r->advances;
    if (!FTK_FINITE(r->x + r->y + r->theta + r->angle_l + r->angle_r)) {
        r->status = FTK_ERR_OVERFLOW;
    }
}

/* Stage 6: the metrics of the sample (the truth at t_k, the estimate, the command and the actuators). */
static void stage_metrics(ftk_sensing_robot *r, const ftk_sensing_clock *clk, const ftk_real *truth,
                          const ftk_real *ref, const ftk_law_output *law, ftk_real wl, ftk_real wr, int saturated)
{
    const ftk_sensing_plan *plan = r->plan;
    ftk_metrics_sum *m = &r->sums;
    const ftk_real t = clk->t;
    const ftk_real err = ftk_metrics_add(&m->tracking, t, truth[FTK_H_X] - ref[0], truth[FTK_H_Y] - ref[1], law->v,
                                         law->omega, law->a_x, law->a_y, saturated, law->near_singular);
    const ftk_real dx = r->pos.x - truth[FTK_H_X], dy = r->pos.y - truth[FTK_H_Y];
    const ftk_real heading = ftk_wrap(r->theta_hat - truth[FTK_H_THETA]);
    const ftk_real age = (ftk_real)(clk->k - r->last_fix_k) * plan->dt;
    const ftk_real wheel = FTK_FABS(r->wl) > FTK_FABS(r->wr) ? FTK_FABS(r->wl) : FTK_FABS(r->wr);
    if (clk->k > 0) {
        const ftk_real dt = t - (ftk_real)(clk->k - 1) * plan->dt;
        m->t_without_fix += m->prev_without_fix ? dt : FTK_R(0.0);
        m->t_actuator += m->prev_actuator ? dt : FTK_R(0.0);
    }
    if (t >= plan->ss_start) {
        m->ss_peak = m->ss_count == 0 || err > m->ss_peak ? err : m->ss_peak;
        ++m->ss_count;
    }
    m->heading_sq += heading * heading;
    m->heading_max = FTK_FABS(heading) > m->heading_max ? FTK_FABS(heading) : m->heading_max;
    m->position_sq += dx * dx + dy * dy;
    m->longest_gap = age > m->longest_gap ? age : m->longest_gap;
    m->wheel_max = wheel > m->wheel_max ? wheel : m->wheel_max;
    m->omega_max = FTK_FABS(law->omega) > m->omega_max ? FTK_FABS(law->omega) : m->omega_max;
    m->finite = m->finite && FTK_FINITE(law->v + law->omega + wl + wr);
    m->prev_without_fix = age > plan->fix_age_limit;
    m->prev_actuator = r->actuator_saturated;
    ++m->samples;
}

void ftk_sensing_robot_metrics(const ftk_sensing_robot *r, ftk_sensing_metrics *out)
{
    const ftk_metrics_sum *m = &r->sums;
    const ftk_real samples = (ftk_real)(m->samples > 0 ? m->samples : 1);
    memset(out, 0, sizeof *out);
    if (r->status != FTK_OK) {
        return;
    }
    ftk_metrics_finish(&m->tracking, &out->tracking);
    out->time_without_fix_s = m->t_without_fix;
    out->longest_fix_gap_s = m->longest_gap;
    out->peak_error_m = m->ss_peak;
    out->heading_rms_error_rad = FTK_SQRT(m->heading_sq / samples);
    out->heading_max_error_rad = m->heading_max;
    out->position_estimate_rms_m = FTK_SQRT(m->position_sq / samples);
    out->time_actuator_saturated_s = m->t_actuator;
    out->max_wheel_speed_rad_s = m->wheel_max;
    out->max_abs_omega_rad_s = m->omega_max;
    out->outputs_finite = m->finite;
}

void ftk_sensing_robot_step(ftk_sensing_robot *r, const ftk_sensing_clock *clk, const ftk_real *ref)
{
    const ftk_sensing_plan *plan = r->plan;
    const size_t k = clk->k;
    ftk_real *h = hist(r, k);
    ftk_law_output law;
    ftk_real wl, wr;
    h[FTK_H_X] = r->x;
    h[FTK_H_Y] = r->y;
    h[FTK_H_THETA] = r->theta;
    h[FTK_H_V] = r->v;
    h[FTK_H_OMEGA] = r->omega;
    PUT(r->rec.x, k, r->x);
    PUT(r->rec.y, k, r->y);
    PUT(r->rec.theta, k, r->theta);
    PUT(r->rec.true_v, k, r->v);
    PUT(r->rec.true_omega, k, r->omega);
    stage_interval(r, clk);
    stage_propagate(r, clk);
    if (plan->use_mag && clk->due[FTK_SCHED_MAG]) {
        stage_magnetometer(r, clk);
    }
    stage_fix(r, clk);
    if (plan->calibrate) {
        stage_calibration(r, clk);
    }
    stage_record_estimate(r, k);
    stage_control(r, clk, ref, &law);
    wheel_commands(r, &law, &wl, &wr);
    PUT(r->rec.u, k, r->u);
    PUT(r->rec.v, k, law.v);
    PUT(r->rec.omega, k, law.omega);
    PUT(r->rec.wheel_left, k, wl);
    PUT(r->rec.wheel_right, k, wr);
    PUT(r->rec.a_t, k, law.a_t);
    PUT(r->rec.a_x, k, law.a_x);
    PUT(r->rec.a_y, k, law.a_y);
    PUT(r->rec.near_singular, k, (unsigned char)law.near_singular);
    PUT(r->rec.limits, k, (unsigned char)law.limits);
    stage_plant(r, clk, wl, wr);
    PUT(r->rec.wheel_left_applied, k, r->wl);
    PUT(r->rec.wheel_right_applied, k, r->wr);
    PUT(r->rec.actuator_saturated, k, (unsigned char)r->actuator_saturated);
    PUT(r->rec.saturated, k, (unsigned char)(law.saturated || r->actuator_saturated));
    stage_metrics(r, clk, h, ref, &law, wl, wr, law.saturated || r->actuator_saturated);
}

/* ------------------------------------------------------------------ the single run */

ftk_status ftk_simulate_sensing(const ftk_config *cfg, const ftk_trajectory *traj, const ftk_sensing_config *scfg,
                                const ftk_initial *initial, const ftk_plant_params *plant,
                                const ftk_sensing_draws *draws, const ftk_sensing_record *record, ftk_real *workspace,
                                size_t workspace_size, ftk_sensing_summary *summary)
{
    ftk_sensing_plan plan;
    ftk_sensing_robot robot;
    ftk_sensing_clock clk;
    ftk_real ref[6];
    ftk_status status;
    size_t k;
    if (summary != NULL) {
        memset(summary, 0, sizeof *summary);
        summary->status = FTK_ERR_NULL;
    }
    status = ftk_sensing_prepare(&plan, cfg, traj, scfg, initial);
    if (status == FTK_OK) {
        status = ftk_sensing_check_robot(&plan, plant, draws);
    }
    if (status == FTK_OK && workspace == NULL) {
        status = FTK_ERR_NULL;
    }
    if (status == FTK_OK && workspace_size < ftk_sensing_workspace(&plan)) {
        status = FTK_ERR_CAPACITY;
    }
    if (status == FTK_OK) {
        ftk_sensing_robot_init(&robot, &plan, plant, draws, record, 0, workspace);
        for (k = 0; k <= plan.n && robot.status == FTK_OK; ++k) {
            ftk_sensing_tick(&plan, &clk, k);
            robot.status = plan_eval(&plan.reference, clk.t, ref);
            if (robot.status == FTK_OK) {
                ftk_sensing_robot_step(&robot, &clk, ref);
            }
        }
        status = robot.status;
        if (summary != NULL) {
            summary->fixes_rejected = robot.rejected;
            ftk_sensing_robot_metrics(&robot, &summary->metrics);
        }
    }
    if (summary != NULL) {
        summary->status = status;
    }
    return status;
}
