/*
 * Unit tests of ftk_batch.c: many robots on threads give each robot's ftk_simulate (and
 * ftk_simulate_sensing) results bit for bit, whatever the number of threads; bad robots fail alone. Built twice: with
 * POSIX threads (flatrack_batch) and with FTK_NO_THREADS (flatrack_batch_nothreads).
 */
#include "ftk_test.h"

static ftk_trajectory paper_polynomial(void)
{
    static const ftk_real px[4] = {0.0, 0.15, -1.125e-2, 3.75e-4}, py[4] = {0.0, 0.0, 9e-3, -3e-4};
    ftk_trajectory traj;
    memset(&traj, 0, sizeof traj);
    traj.kind = FTK_TRAJ_POLYNOMIAL;
    traj.params.polynomial.x = px;
    traj.params.polynomial.nx = 4;
    traj.params.polynomial.y = py;
    traj.params.polynomial.ny = 4;
    return traj;
}

static void test_batch(void)
{
    enum { N = 37 };
    ftk_config configs[N];
    ftk_initial initials[N];
    ftk_run_summary one[N], many[N], most[N];
    ftk_sim_settings sim;
    ftk_trajectory traj = paper_polynomial();
    int i;
    sim.duration = 2.0;
    sim.rate_hz = 200.0;
    sim.substeps = 1;
    for (i = 0; i < N; ++i) {
        const double a = 0.5 + 0.1 * i;
        configs[i] = ftk_test_config();
        configs[i].kp = a * a;
        configs[i].kd = 2 * a;
        initials[i].x = 0.01 * i;
        initials[i].y = -0.02 * i;
        initials[i].theta = 0.1 * i;
        initials[i].u = 0.3;
    }
    CHECK_STATUS(ftk_simulate_batch(&traj, &sim, N, configs, initials, one, 1), FTK_OK);
    CHECK_STATUS(ftk_simulate_batch(&traj, &sim, N, configs, initials, many, 4), FTK_OK);
    /* more threads than robots: one robot per thread */
    CHECK_STATUS(ftk_simulate_batch(&traj, &sim, N, configs, initials, most, FTK_MAX_THREADS), FTK_OK);
    for (i = 0; i < N; ++i) {
        CHECK(memcmp(&most[i].final, &one[i].final, sizeof most[i].final) == 0 &&
              most[i].max_error == one[i].max_error && most[i].status == FTK_OK);
    }
    for (i = 0; i < N; ++i) {
        ftk_initial final;
        ftk_real worst;
        CHECK_STATUS(ftk_simulate(&configs[i], &traj, &sim, &initials[i], NULL, 0, &final, &worst), FTK_OK);
        /* threads split the robots; each robot's arithmetic is unchanged */
        CHECK(one[i].final.x == many[i].final.x && one[i].final.y == many[i].final.y &&
              one[i].final.theta == many[i].final.theta && one[i].final.u == many[i].final.u &&
              one[i].max_error == many[i].max_error && one[i].final_error == many[i].final_error &&
              one[i].status == many[i].status);
        CHECK(one[i].final.x == final.x && one[i].final.y == final.y && one[i].final.theta == final.theta);
        CHECK(one[i].max_error == worst);
    }
    /* one bad robot fails alone */
    configs[5].eps = -1;
    CHECK_STATUS(ftk_simulate_batch(&traj, &sim, N, configs, initials, many, 3), FTK_ERR_RANGE);
    CHECK(many[5].status == FTK_ERR_RANGE && many[4].status == FTK_OK && many[6].status == FTK_OK);
    CHECK(many[5].final.x == 0 && many[5].max_error == 0);
    CHECK_STATUS(ftk_simulate_batch(&traj, &sim, N, configs, initials, many, 0), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_simulate_batch(&traj, &sim, N, configs, initials, many, FTK_MAX_THREADS + 1), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_simulate_batch(&traj, &sim, 0, NULL, NULL, NULL, 2), FTK_OK);
    CHECK_STATUS(ftk_simulate_batch(&traj, &sim, 2, configs, NULL, many, 2), FTK_ERR_NULL);
}

/* ------------------------------------------------------------------ the sensor loop */

enum { SR = 11, STEPS = 201, SAMPLES = STEPS + 1 };

/* Deterministic stand-ins for the normal draws (a fixed LCG mapped to [-2, 2]). */
static void fill_draws(double *out, size_t n, unsigned seed)
{
    size_t i;
    unsigned state = seed * 2654435761u + 1u;
    for (i = 0; i < n; ++i) {
        state = state * 1664525u + 1013904223u;
        out[i] = 4.0 * ((double)(state >> 8) / 16777216.0) - 2.0;
    }
}

static ftk_sensing_config sensing_config(void)
{
    ftk_sensing_config c;
    ftk_sensor_spec plain = {1, 200.0, 0.01, 0.0, INFINITY};
    memset(&c, 0, sizeof c);
    c.sensors.lps = plain;
    c.sensors.lps.rate_hz = 10.0;
    c.sensors.lps.noise_std = 0.02;
    c.sensors.lps.latency_s = 0.05;
    c.sensors.gyro = plain;
    c.sensors.accel = plain;
    c.sensors.mag = plain;
    c.sensors.mag.rate_hz = 50.0;
    c.sensors.encoders = plain;
    c.sensors.gyro_bias_walk = 1e-4;
    c.sensors.mag_soft_iron[0] = 1;
    c.sensors.mag_soft_iron[3] = 1;
    c.sensors.encoder_ticks_per_rev = 1024;
    c.estimator.heading = FTK_HEADING_EKF;
    c.estimator.position = FTK_POSITION_ODOMETRY;
    c.estimator.position_gain = 0.5;
    c.estimator.gate_m = 1.0;
    c.estimator.heading_gate_sigma = 5.0;
    c.estimator.complementary_tau_s = 1.0;
    c.estimator.bias_tau_s = 20.0;
    c.estimator.use_magnetometer = 1;
    c.estimator.use_course = 1;
    c.estimator.course_min_speed = 0.2;
    c.estimator.initial_heading_std = 0.05;
    c.estimator.gyro_bias_std = 0.005;
    c.duration = (STEPS - 1) / 200.0;
    c.inner_rate_hz = 200.0;
    c.outer_rate_hz = 10.0;
    c.predict_between = 1;
    c.substeps = 2;
    c.actuator_delay_s = 0.01;
    return c;
}

static void test_sensing_batch(void)
{
    static double noise[SAMPLES * SR * 2], bias[SR], offset[SR * 2], disturbance[SAMPLES * SR * 2];
    static ftk_real workspace[SR * 4096];
    static double xs[SAMPLES * SR], xs2[SAMPLES * SR], alone[SAMPLES];
    ftk_sensing_config scfg = sensing_config();
    ftk_sensing_sizes sizes;
    ftk_sensing_draws d;
    ftk_sensing_record rec, rec2, one;
    ftk_sensing_summary sum[SR], sum2[SR], single;
    ftk_plant_params plants[SR];
    ftk_config cfg = ftk_test_config();
    ftk_trajectory traj = paper_polynomial();
    const ftk_initial ini = {0.1, 0.1, 0.5, 0.3};
    size_t i, k;
    fill_draws(noise, sizeof noise / sizeof noise[0], 1);
    fill_draws(bias, SR, 2);
    fill_draws(offset, SR * 2, 3);
    fill_draws(disturbance, sizeof disturbance / sizeof disturbance[0], 4);
    for (i = 0; i < SR; ++i) {
        bias[i] *= 0.005;
        offset[2 * i] = 0.001 * (offset[2 * i] + 2);
        offset[2 * i + 1] = 0.001 * (offset[2 * i + 1] + 2);
        plants[i].wheel_radius = 0.05 * (0.97 + 0.005 * (double)i);
        plants[i].track_width = 0.26;
        plants[i].longitudinal_slip = i % 3 == 0 ? 0.02 : 0.0;
        plants[i].lateral_slip_s = 0;
        plants[i].accel_std = i % 2 ? 0.1 : 0.0;
        plants[i].accel_time_constant_s = 1.0;
        plants[i].wheel_speed_max = INFINITY;
        plants[i].wheel_accel_max = i % 4 == 1 ? 40.0 : INFINITY;
    }
    /* every sensor reads the same (samples, robots, 2) array: the layout a batch hands in */
    memset(&d, 0, sizeof d);
    d.lps_noise.data = d.gyro_noise.data = d.mag_noise.data = noise;
    d.lps_noise.sample_stride = d.gyro_noise.sample_stride = d.mag_noise.sample_stride = 2 * SR;
    d.lps_noise.robot_stride = d.gyro_noise.robot_stride = d.mag_noise.robot_stride = 2;
    d.gyro_bias.data = bias;
    d.gyro_bias.robot_stride = 1;
    d.encoder_offset.data = offset;
    d.encoder_offset.robot_stride = 2;
    d.disturbance_noise.data = disturbance;
    d.disturbance_noise.sample_stride = 2 * SR;
    d.disturbance_noise.robot_stride = 2;
    CHECK_STATUS(ftk_sensing_check(&scfg, &sizes), FTK_OK);
    CHECK(sizes.steps + 1 == STEPS && sizes.workspace <= 4096);
    memset(&rec, 0, sizeof rec);
    rec.x.data = xs;
    rec.x.sample_stride = SR;
    rec.x.robot_stride = 1;
    rec2 = rec;
    rec2.x.data = xs2;
    CHECK_STATUS(ftk_simulate_sensing_batch(&cfg, &traj, &scfg, &ini, SR, plants, &d, &rec, workspace,
                                            SR * sizes.workspace, sum, 1), FTK_OK);
    CHECK_STATUS(ftk_simulate_sensing_batch(&cfg, &traj, &scfg, &ini, SR, plants, &d, &rec2, workspace,
                                            SR * sizes.workspace, sum2, 3), FTK_OK);
    CHECK(memcmp(xs, xs2, sizeof(double) * STEPS * SR) == 0);
    /* robot i of the batch is the single run with robot i's draws */
    for (i = 0; i < SR; i += 5) {
        ftk_sensing_draws di = d;
        ftk_draws *all[] = {&di.lps_noise, &di.gyro_noise, &di.mag_noise, &di.gyro_bias, &di.encoder_offset,
                            &di.disturbance_noise};
        size_t m;
        for (m = 0; m < sizeof all / sizeof all[0]; ++m) {
            all[m]->data += i * all[m]->robot_stride;
        }
        memset(&one, 0, sizeof one);
        one.x.data = alone;
        one.x.sample_stride = 1;
        CHECK_STATUS(ftk_simulate_sensing(&cfg, &traj, &scfg, &ini, &plants[i], &di, &one, workspace,
                                          sizes.workspace, &single), FTK_OK);
        for (k = 0; k < STEPS; ++k) {
            CHECK(alone[k] == xs[k * SR + i]);
        }
        CHECK(single.fixes_rejected == sum[i].fixes_rejected && sum2[i].fixes_rejected == sum[i].fixes_rejected);
    }
    /* a bad plant fails alone; a short workspace, no threads and missing inputs are refused */
    plants[3].wheel_radius = -1;
    CHECK_STATUS(ftk_simulate_sensing_batch(&cfg, &traj, &scfg, &ini, SR, plants, &d, NULL, workspace,
                                            SR * sizes.workspace, sum, 2), FTK_ERR_RANGE);
    CHECK(sum[3].status == FTK_ERR_RANGE && sum[2].status == FTK_OK && sum[4].status == FTK_OK);
    CHECK_STATUS(ftk_simulate_sensing_batch(&cfg, &traj, &scfg, &ini, SR, plants, &d, NULL, workspace,
                                            SR * sizes.workspace - 1, sum, 2), FTK_ERR_CAPACITY);
    CHECK_STATUS(ftk_simulate_sensing_batch(&cfg, &traj, &scfg, &ini, SR, plants, &d, NULL, workspace,
                                            SR * sizes.workspace, sum, 0), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_simulate_sensing_batch(&cfg, &traj, &scfg, &ini, SR, NULL, &d, NULL, workspace,
                                            SR * sizes.workspace, sum, 2), FTK_ERR_NULL);
    CHECK_STATUS(ftk_simulate_sensing_batch(&cfg, &traj, &scfg, &ini, 0, NULL, NULL, NULL, NULL, 0, NULL, 2),
                 FTK_OK);
}

int main(void)
{
    test_batch();
    test_sensing_batch();
    return ftk_test_finish("test_ftk_batch");
}
