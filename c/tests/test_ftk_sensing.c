/* Unit tests of ftk_sensing.c: configuration checks and sizes, and the shared sensing vectors
 * (short runs of the Python sensor loop with every random number of the run). */
#include "ftk_test.h"

static const char *const COLUMN_NAMES[] = {
    "x", "y", "theta", "u", "x_hat", "y_hat", "theta_hat", "speed_hat", "fix_age", "v", "omega", "wheel_left",
    "wheel_right", "a_t", "a_x", "a_y", "wheel_left_applied", "wheel_right_applied", "saturated", "near_singular",
    "actuator_saturated", "limits"};
#define N_COLUMNS 22
#define MAX_ROWS 2048
/* Values of ftk_sensing_config (flatrack.simulation.sensing.backend_c.CONFIG_FIELDS). */
#define N_CONFIG 70

static const char *const METRIC_NAMES[] = {
    "max_deviation_m", "settling_time_s", "steady_state_mean_error_m", "rms_error_m", "iae_m_s", "ise_m2_s",
    "final_error_m", "peak_radial_accel_m_s2", "mean_radial_accel_m_s2", "control_effort_m2_s3", "time_saturated_s",
    "time_near_singular_s", "duration_s", "time_without_fix_s", "longest_fix_gap_s", "peak_error_m",
    "heading_rms_error_rad", "heading_max_error_rad", "position_estimate_rms_m", "time_actuator_saturated_s",
    "max_wheel_speed_rad_s", "max_abs_omega_rad_s", "outputs_finite"};
#define N_METRICS 23

static void metrics_values(const ftk_sensing_metrics *m, double *v)
{
    const ftk_tracking_metrics *t = &m->tracking;
    v[0] = t->max_deviation_m;
    v[1] = t->settling_time_s;
    v[2] = t->steady_state_mean_error_m;
    v[3] = t->rms_error_m;
    v[4] = t->iae_m_s;
    v[5] = t->ise_m2_s;
    v[6] = t->final_error_m;
    v[7] = t->peak_radial_accel_m_s2;
    v[8] = t->mean_radial_accel_m_s2;
    v[9] = t->control_effort_m2_s3;
    v[10] = t->time_saturated_s;
    v[11] = t->time_near_singular_s;
    v[12] = t->duration_s;
    v[13] = m->time_without_fix_s;
    v[14] = m->longest_fix_gap_s;
    v[15] = m->peak_error_m;
    v[16] = m->heading_rms_error_rad;
    v[17] = m->heading_max_error_rad;
    v[18] = m->position_estimate_rms_m;
    v[19] = m->time_actuator_saturated_s;
    v[20] = m->max_wheel_speed_rad_s;
    v[21] = m->max_abs_omega_rad_s;
    v[22] = m->outputs_finite;
}

static const char *const DRAW_NAMES[] = {"lps_noise", "lps_outlier", "gyro_noise", "gyro_bias", "gyro_outlier",
                                         "accel_noise", "accel_bias", "accel_outlier", "mag_noise", "mag_outlier",
                                         "encoder_offset", "encoder_outlier", "disturbance_noise"};
static const char *const VALID_NAMES[] = {"lps_valid", "gyro_valid", "accel_valid", "mag_valid", "encoder_valid"};
#define N_DRAWS 13
#define N_VALID 5

/* One case's random numbers: (samples, channels) arrays of robot 0. */
typedef struct vec_draws {
    double real[N_DRAWS][MAX_ROWS * 2];
    size_t samples[N_DRAWS];
    int present[N_DRAWS];
    unsigned char valid[N_VALID][MAX_ROWS];
    int valid_present[N_VALID];
} vec_draws;

static ftk_draws *draw_member(ftk_sensing_draws *d, int i)
{
    ftk_draws *members[N_DRAWS];
    members[0] = &d->lps_noise;
    members[1] = &d->lps_outlier;
    members[2] = &d->gyro_noise;
    members[3] = &d->gyro_bias;
    members[4] = &d->gyro_outlier;
    members[5] = &d->accel_noise;
    members[6] = &d->accel_bias;
    members[7] = &d->accel_outlier;
    members[8] = &d->mag_noise;
    members[9] = &d->mag_outlier;
    members[10] = &d->encoder_offset;
    members[11] = &d->encoder_outlier;
    members[12] = &d->disturbance_noise;
    return members[i];
}

static ftk_flag_draws *valid_member(ftk_sensing_draws *d, int i)
{
    ftk_flag_draws *members[N_VALID];
    members[0] = &d->lps_valid;
    members[1] = &d->gyro_valid;
    members[2] = &d->accel_valid;
    members[3] = &d->mag_valid;
    members[4] = &d->encoder_valid;
    return members[i];
}

static void sensor_from(ftk_sensor_spec *s, const double *v)
{
    s->enabled = v[0] != 0;
    s->rate_hz = v[1];
    s->noise_std = v[2];
    s->latency_s = v[3];
    s->stuck_from_s = v[4];
}

/* The N_CONFIG values in the order of flatrack.simulation.sensing.backend_c.CONFIG_FIELDS. */
static void config_from(ftk_sensing_config *c, const double *v)
{
    ftk_sensor_suite *s = &c->sensors;
    ftk_estimator_spec *e = &c->estimator;
    int i;
    s->ideal = v[0] != 0;
    sensor_from(&s->lps, v + 1);
    sensor_from(&s->gyro, v + 6);
    sensor_from(&s->accel, v + 11);
    sensor_from(&s->mag, v + 16);
    sensor_from(&s->encoders, v + 21);
    s->lps_bias[0] = v[26];
    s->lps_bias[1] = v[27];
    s->gyro_bias_walk = v[28];
    s->mag_hard_iron[0] = v[29];
    s->mag_hard_iron[1] = v[30];
    for (i = 0; i < 4; ++i) {
        s->mag_soft_iron[i] = v[31 + i];
    }
    s->encoder_ticks_per_rev = (int)v[35];
    e->heading = (ftk_heading_filter)(int)v[36];
    e->position = (ftk_position_mode)(int)v[37];
    e->position_gain = v[38];
    e->speed_gain = v[39];
    e->gate_m = v[40];
    e->heading_gate_sigma = v[41];
    e->complementary_tau_s = v[42];
    e->bias_tau_s = v[43];
    e->use_magnetometer = v[44] != 0;
    e->use_course = v[45] != 0;
    e->course_min_speed = v[46];
    e->initial_heading_std = v[47];
    e->gyro_bias_std = v[48];
    e->estimated_velocity = v[49] != 0;
    c->duration = v[50];
    c->inner_rate_hz = v[51];
    c->outer_rate_hz = v[52];
    c->predict_between = v[53] != 0;
    c->substeps = (int)v[54];
    c->disturbance_accel[0] = v[55];
    c->disturbance_accel[1] = v[56];
    c->actuator_delay_s = v[57];
    c->settling_band_m = v[58];
    c->steady_state_window_s = v[59];
    c->observer.bandwidth = v[60];
    c->observer.order = (int)v[61];
    c->calibration.enabled = v[62] != 0;
    c->calibration.window_s = v[63];
    c->calibration.forgetting = v[64];
    c->calibration.prior_m2 = v[65];
    c->calibration.min_distance_m = v[66];
    c->calibration.min_turn_rad = v[67];
    c->calibration.scale_min = v[68];
    c->calibration.scale_max = v[69];
}

static int index_of(const char *const *names, int n, const char *name)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (strcmp(names[i], name) == 0) {
            return i;
        }
    }
    fprintf(stderr, "unknown draw '%s'\n", name);
    exit(2);
}

/* "draws NAME SAMPLES CHANNELS v..." and "valid NAME SAMPLES v..." lines up to "rejected". */
static size_t read_draws(ftk_vec_file *vf, vec_draws *vd, ftk_sensing_draws *d)
{
    memset(d, 0, sizeof *d);
    memset(vd->present, 0, sizeof vd->present);
    memset(vd->valid_present, 0, sizeof vd->valid_present);
    for (;;) {
        const char *tok = ftk_vec_token(vf);
        if (strcmp(tok, "draws") == 0) {
            const int i = index_of(DRAW_NAMES, N_DRAWS, ftk_vec_token(vf));
            const size_t n = (size_t)ftk_vec_number(vf), ch = (size_t)ftk_vec_number(vf);
            ftk_draws *m = draw_member(d, i);
            if (n * ch > MAX_ROWS * 2) {
                fprintf(stderr, "%s: too many draws\n", vf->path);
                exit(2);
            }
            ftk_vec_numbers(vf, vd->real[i], n * ch);
            m->data = vd->real[i];
            m->sample_stride = ch;
            vd->present[i] = 1;
            vd->samples[i] = n;
        } else if (strcmp(tok, "valid") == 0) {
            const int i = index_of(VALID_NAMES, N_VALID, ftk_vec_token(vf));
            const size_t n = (size_t)ftk_vec_number(vf);
            size_t j;
            for (j = 0; j < n; ++j) {
                vd->valid[i][j] = ftk_vec_number(vf) != 0;
            }
            valid_member(d, i)->data = vd->valid[i];
            valid_member(d, i)->sample_stride = 1;
            vd->valid_present[i] = 1;
        } else if (strcmp(tok, "rejected") == 0) {
            return (size_t)ftk_vec_number(vf);
        } else {
            fprintf(stderr, "%s: unexpected '%s'\n", vf->path, tok);
            exit(2);
        }
    }
}

/* Every recorded series of robot 0 at sample stride 1. */
static void bind_record(ftk_sensing_record *rec, double (*cols)[MAX_ROWS], unsigned char (*flags)[MAX_ROWS])
{
    ftk_series *s[] = {&rec->x, &rec->y, &rec->theta, &rec->u, &rec->x_hat, &rec->y_hat, &rec->theta_hat,
                       &rec->speed_hat, &rec->fix_age, &rec->v, &rec->omega, &rec->wheel_left, &rec->wheel_right,
                       &rec->a_t, &rec->a_x, &rec->a_y, &rec->wheel_left_applied, &rec->wheel_right_applied};
    ftk_flag_series *f[] = {&rec->saturated, &rec->near_singular, &rec->actuator_saturated, &rec->limits};
    size_t i;
    memset(rec, 0, sizeof *rec);
    for (i = 0; i < sizeof s / sizeof s[0]; ++i) {
        s[i]->data = cols[i];
        s[i]->sample_stride = 1;
    }
    for (i = 0; i < sizeof f / sizeof f[0]; ++i) {
        f[i]->data = flags[i];
        f[i]->sample_stride = 1;
    }
}

static void run_case(ftk_vec_file *vf, const char *name, int *cases)
{
    static vec_draws vd;
    static ftk_vec_traj vt;
    static double cols[18][MAX_ROWS];
    static unsigned char flags[4][MAX_ROWS];
    static ftk_real workspace[1 << 16];
    double values[N_CONFIG], ini[4], plant_v[8], expected_metrics[N_METRICS], got_metrics[N_METRICS];
    ftk_sensing_config scfg;
    ftk_sensing_sizes sizes;
    ftk_sensing_draws draws;
    ftk_sensing_record rec;
    ftk_sensing_summary summary;
    ftk_plant_params plant;
    ftk_initial initial;
    ftk_config cfg;
    ftk_vec_diff diff;
    size_t n_rows, k, rejected;
    double tol_abs, tol_rel;
    int kind, i;
    kind = (int)ftk_vec_number(vf);
    n_rows = (size_t)ftk_vec_number(vf);
    tol_abs = ftk_vec_number(vf);
    tol_rel = ftk_vec_number(vf);
    cfg = ftk_vec_config(vf);
    ftk_vec_trajectory(vf, kind, &vt);
    ftk_vec_expect(vf, "sensing");
    CHECK((size_t)ftk_vec_number(vf) == N_CONFIG);
    ftk_vec_numbers(vf, values, N_CONFIG);
    config_from(&scfg, values);
    ftk_vec_expect(vf, "initial");
    ftk_vec_numbers(vf, ini, 4);
    initial.x = ini[0];
    initial.y = ini[1];
    initial.theta = ini[2];
    initial.u = ini[3];
    ftk_vec_expect(vf, "plant");
    ftk_vec_numbers(vf, plant_v, 8);
    memcpy(&plant, plant_v, sizeof plant);
    rejected = read_draws(vf, &vd, &draws);
    ftk_vec_expect(vf, "metrics");
    CHECK((size_t)ftk_vec_number(vf) == N_METRICS);
    ftk_vec_numbers(vf, expected_metrics, N_METRICS);
    CHECK_STATUS(ftk_sensing_check(&scfg, &sizes), FTK_OK);
    CHECK(sizes.steps + 1 == n_rows && n_rows <= MAX_ROWS && sizes.workspace <= sizeof workspace / sizeof workspace[0]);
    /* the C schedules give the sample counts the Python draws were made for */
    CHECK(!vd.present[0] || vd.samples[0] == sizes.lps);
    CHECK(!vd.present[2] || vd.samples[2] == sizes.gyro);
    CHECK(!vd.present[5] || vd.samples[5] == sizes.accel);
    CHECK(!vd.present[8] || vd.samples[8] == sizes.mag);
    CHECK(!vd.present[11] || vd.samples[11] == sizes.encoders);
    bind_record(&rec, cols, flags);
    CHECK_STATUS(ftk_simulate_sensing(&cfg, &vt.traj, &scfg, &initial, &plant, &draws, &rec, workspace,
                                      sizes.workspace, &summary), FTK_OK);
    CHECK(summary.fixes_rejected == rejected);
    memset(&diff, 0, sizeof diff);
    for (k = 0; k < n_rows; ++k) {
        double exp[N_COLUMNS], got[N_COLUMNS];
        ftk_vec_expect(vf, "row");
        ftk_vec_numbers(vf, exp, N_COLUMNS);
        for (i = 0; i < 18; ++i) {
            got[i] = cols[i][k];
        }
        for (i = 0; i < 4; ++i) {
            got[18 + i] = flags[i][k];
        }
        for (i = 0; i < N_COLUMNS; ++i) {
            const int flag = i >= 18;
            ftk_vec_compare(&diff, k, i, got[i], exp[i], flag ? 0 : tol_abs, flag ? 0 : tol_rel);
        }
    }
    ftk_vec_report(&diff, vf->path, name, COLUMN_NAMES, tol_abs, tol_rel);
    /* the metrics computed as the run went equal the Python ones from the recorded series (sums in another
     * order: to rounding) */
    metrics_values(&summary.metrics, got_metrics);
    memset(&diff, 0, sizeof diff);
    for (i = 0; i < N_METRICS; ++i) {
        ftk_vec_compare(&diff, 0, i, got_metrics[i], expected_metrics[i], tol_abs, tol_rel);
    }
    ftk_vec_report(&diff, vf->path, name, METRIC_NAMES, tol_abs, tol_rel);
    /* too small a workspace, and a missing draw the configuration needs, are refused */
    CHECK_STATUS(ftk_simulate_sensing(&cfg, &vt.traj, &scfg, &initial, &plant, &draws, NULL, workspace,
                                      sizes.workspace - 1, NULL), FTK_ERR_CAPACITY);
    if (!scfg.sensors.ideal) {
        const ftk_real *keep = draws.gyro_noise.data;
        draws.gyro_noise.data = NULL;
        CHECK_STATUS(ftk_simulate_sensing(&cfg, &vt.traj, &scfg, &initial, &plant, &draws, NULL, workspace,
                                          sizes.workspace, &summary), FTK_ERR_NULL);
        draws.gyro_noise.data = keep;
    }
    ++*cases;
}

static void test_vectors(const char *dir)
{
    ftk_vec_file vf;
    int n_cases = 0;
    char name[128];
    ftk_vec_open(&vf, dir, "sensing.txt", "sensing");
    while (ftk_vec_next_case(&vf, name, sizeof name)) {
        run_case(&vf, name, &n_cases);
    }
    fclose(vf.fh);
    CHECK(n_cases >= 5);
    printf("sensing vectors: %d cases\n", n_cases);
}

static ftk_sensing_config plain_config(void)
{
    ftk_sensing_config c;
    double v[N_CONFIG];
    int i;
    for (i = 0; i < N_CONFIG; ++i) {
        v[i] = 0;
    }
    for (i = 0; i < 5; ++i) {
        v[1 + 5 * i] = 1;      /* enabled */
        v[2 + 5 * i] = 50;     /* rate_hz */
        v[5 + 5 * i] = INFINITY; /* never stuck */
    }
    v[31] = v[34] = 1; /* soft iron: identity */
    v[35] = 1024;
    v[38] = 0.5;
    v[40] = 1;
    v[41] = 5;
    v[42] = 1;
    v[43] = 20;
    v[50] = 1;
    v[51] = 200;
    v[52] = 10;
    v[54] = 2;
    v[58] = 0.01;
    v[59] = 0.25;
    config_from(&c, v);
    return c;
}

static void test_check_and_sizes(void)
{
    ftk_sensing_config c = plain_config();
    ftk_sensing_sizes s;
    CHECK_STATUS(ftk_sensing_check(&c, &s), FTK_OK);
    /* 1 s at 200 Hz: 201 samples; a 50 Hz sensor samples every fourth step from step 0 */
    CHECK(s.steps == 200 && s.gyro == 51 && s.lps == 51 && s.encoders == 51 && s.workspace > 0);
    c.sensors.gyro.rate_hz = 400; /* faster than the inner loop: every step */
    CHECK_STATUS(ftk_sensing_check(&c, &s), FTK_OK);
    CHECK(s.gyro == 201);
    c.sensors.lps.rate_hz = 0;
    CHECK_STATUS(ftk_sensing_check(&c, &s), FTK_ERR_RANGE);
    CHECK(s.steps == 0);
    c = plain_config();
    c.sensors.mag.noise_std = NAN;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_NONFINITE);
    c = plain_config();
    c.substeps = 0;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    c = plain_config();
    c.estimator.heading = (ftk_heading_filter)9;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    c = plain_config();
    c.duration = 1e-4; /* shorter than one inner step */
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_sensing_check(NULL, NULL), FTK_ERR_NULL);
    /* the observer: order 0 is none (its bandwidth unread), else a valid observer configuration */
    c = plain_config();
    c.observer.bandwidth = NAN;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_OK);
    c.observer.order = 2;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_NONFINITE);
    c.observer.bandwidth = 3;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_OK);
    c.observer.order = 3;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    c.observer.order = 1;
    c.observer.bandwidth = -1;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    /* the calibration: checked only when enabled */
    c = plain_config();
    c.calibration.window_s = NAN;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_OK);
    c.calibration.enabled = 1;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_NONFINITE);
    c.calibration.window_s = 1;
    c.calibration.forgetting = 0.98;
    c.calibration.prior_m2 = 0.01;
    c.calibration.scale_min = 0.5;
    c.calibration.scale_max = 2;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_OK);
    c.calibration.forgetting = 1.5;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    c.calibration.forgetting = 1;
    c.calibration.scale_max = 0.9;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    /* a longer latency needs a longer history */
    c = plain_config();
    {
        size_t before;
        CHECK_STATUS(ftk_sensing_check(&c, &s), FTK_OK);
        before = s.workspace;
        c.sensors.lps.latency_s = 0.5;
        c.actuator_delay_s = 0.05;
        CHECK_STATUS(ftk_sensing_check(&c, &s), FTK_OK);
        CHECK(s.workspace >= before + 100 * 8 + 2 * 10);
    }
}

/* The soft-iron rule (flatrack.simulation.sensing.config.soft_iron_problem), the latency cap and the
 * history ring bounded by the run's steps whatever the fix interval. */
static void test_hostile_sizes(void)
{
    ftk_sensing_config c = plain_config();
    ftk_sensing_sizes t;
    static const ftk_real refused[][4] = {{1e308, 0, 0, 1}, {1, 1, 1, 1}, {1, 0, 0, 1e-7}, {0, 0, 0, 0},
                                          {1e-300, 0, 0, 1e-300}, {2e9, 0, 0, 2e9}, {1, 1e-9, 1e9, 1}};
    static const ftk_real accepted[][4] = {{1, 0, 0, 1}, {1.05, 0.02, -0.01, 0.97}, {1e3, 0, 0, 1e-2},
                                           {0, 2, -3, 0}};
    size_t i, j;
    for (i = 0; i < sizeof refused / sizeof refused[0]; ++i) {
        c = plain_config();
        for (j = 0; j < 4; ++j) {
            c.sensors.mag_soft_iron[j] = refused[i][j];
        }
        CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    }
    for (i = 0; i < sizeof accepted / sizeof accepted[0]; ++i) {
        c = plain_config();
        for (j = 0; j < 4; ++j) {
            c.sensors.mag_soft_iron[j] = accepted[i][j];
        }
        CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_OK);
    }
    c = plain_config();
    c.sensors.gyro.latency_s = FTK_MAX_LATENCY_S;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_OK);
    c.sensors.gyro.latency_s = 1e300;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    c = plain_config();
    c.actuator_delay_s = 11;
    CHECK_STATUS(ftk_sensing_check(&c, NULL), FTK_ERR_RANGE);
    /* a fix every 1e6 s on a 1 s run (200 steps): the ring holds the run, not 3e8 steps */
    c = plain_config();
    c.sensors.lps.rate_hz = 1e-6;
    c.sensors.lps.latency_s = FTK_MAX_LATENCY_S;
    CHECK_STATUS(ftk_sensing_check(&c, &t), FTK_OK);
    CHECK(t.steps == 200 && t.lps == 1 && t.workspace <= 256 * 16); /* 256 steps of at most 16 values */
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: test_ftk_sensing VECTOR_DIR\n");
        return 2;
    }
    test_check_and_sizes();
    test_hostile_sizes();
    test_vectors(argv[1]);
    return ftk_test_finish("test_ftk_sensing");
}
