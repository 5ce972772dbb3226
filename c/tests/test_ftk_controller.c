/* Unit tests of ftk_controller.c: validation, the law's invariants, and the shared controller vectors. */
#include "ftk_test.h"

static const char *const OUTPUT_NAMES[] = {"v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y", "e_x",
                                           "e_y", "saturated", "near_singular", "u", "ix", "iy", "limits"};

static ftk_reference_point ref_at_origin(void)
{
    ftk_reference_point ref;
    int i;
    for (i = 0; i < 6; ++i) {
        ref.ref[i] = 0;
    }
    ref.ref[2] = 0.5; /* moving along x at 0.5 m/s */
    return ref;
}

static ftk_measurement meas_at(double x, double y, double theta)
{
    ftk_measurement m;
    m.x = x;
    m.y = y;
    m.theta = theta;
    m.has_velocity = 0;
    m.vx = 0;
    m.vy = 0;
    return m;
}

static void test_config_default(void)
{
    ftk_config cfg;
    CHECK_STATUS(ftk_config_default(&cfg, 2.0, 3.0), FTK_OK);
    CHECK_STATUS(ftk_config_check(&cfg), FTK_OK);
    CHECK(cfg.kp == 2.0 && cfg.kd == 3.0 && cfg.ki == 0);
    CHECK(cfg.direction == FTK_FORWARD && cfg.eps == 1e-3);
    CHECK(isinf(cfg.limits.v_max) && isinf(cfg.limits.omega_max) && isinf(cfg.limits.a_max));
    CHECK(isinf(cfg.limits.wheel_speed_max) && isinf(cfg.limits.integral_max));
    CHECK(cfg.wheel_radius == 0.05 && cfg.track_width == 0.26);
    /* the status is that of ftk_config_check; the configuration is filled all the same */
    CHECK_STATUS(ftk_config_default(&cfg, NAN, 3.0), FTK_ERR_NONFINITE);
    CHECK(isnan(cfg.kp) && cfg.kd == 3.0 && cfg.wheel_radius == 0.05);
    CHECK_STATUS(ftk_config_default(NULL, 2.0, 3.0), FTK_ERR_NULL);
}

static void test_config_check(void)
{
    ftk_config cfg = ftk_test_config();
    CHECK_STATUS(ftk_config_check(&cfg), FTK_OK);
    CHECK_STATUS(ftk_config_check(NULL), FTK_ERR_NULL);
    cfg.kp = NAN;
    CHECK_STATUS(ftk_config_check(&cfg), FTK_ERR_NONFINITE);
    cfg = ftk_test_config();
    cfg.eps = 0;
    CHECK_STATUS(ftk_config_check(&cfg), FTK_ERR_RANGE);
    cfg = ftk_test_config();
    cfg.limits.v_max = -1;
    CHECK_STATUS(ftk_config_check(&cfg), FTK_ERR_RANGE);
    cfg = ftk_test_config();
    cfg.limits.a_max = NAN;
    CHECK_STATUS(ftk_config_check(&cfg), FTK_ERR_RANGE);
    cfg = ftk_test_config();
    cfg.direction = (ftk_direction)7;
    CHECK_STATUS(ftk_config_check(&cfg), FTK_ERR_RANGE);
    cfg = ftk_test_config();
    cfg.wheel_radius = 0;
    CHECK_STATUS(ftk_config_check(&cfg), FTK_ERR_RANGE);
}

static void test_law_rejects_bad_inputs(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_reference_point ref = ref_at_origin();
    ftk_measurement m = meas_at(0.1, 0.2, 0.3);
    ftk_law_output out;
    CHECK_STATUS(ftk_law(&cfg, &m, 0.5, 0, 0, &ref, &out), FTK_OK);
    m.theta = INFINITY;
    CHECK_STATUS(ftk_law(&cfg, &m, 0.5, 0, 0, &ref, &out), FTK_ERR_NONFINITE);
    CHECK(out.v == 0 && out.omega == 0 && out.saturated == 1);
    m = meas_at(0.1, 0.2, 0.3);
    ref.ref[4] = NAN;
    CHECK_STATUS(ftk_law(&cfg, &m, 0.5, 0, 0, &ref, &out), FTK_ERR_NONFINITE);
    ref = ref_at_origin();
    CHECK_STATUS(ftk_law(&cfg, &m, NAN, 0, 0, &ref, &out), FTK_ERR_NONFINITE);
    m.has_velocity = 1;
    m.vx = NAN;
    CHECK_STATUS(ftk_law(&cfg, &m, 0.5, 0, 0, &ref, &out), FTK_ERR_NONFINITE);
    CHECK_STATUS(ftk_law(&cfg, NULL, 0.5, 0, 0, &ref, &out), FTK_ERR_NULL);
    CHECK_STATUS(ftk_law(&cfg, &m, 0.5, 0, 0, &ref, NULL), FTK_ERR_NULL);
}

/* Without limits the inner loop is exact: u * omega = a_y cos th - a_x sin th and a_t = a . heading. */
static void test_law_linearises(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_reference_point ref = ref_at_origin();
    ftk_measurement m = meas_at(0.3, -0.2, 0.7);
    ftk_law_output out;
    const double u = 0.8;
    CHECK_STATUS(ftk_law(&cfg, &m, u, 0, 0, &ref, &out), FTK_OK);
    CHECK(fabs(u * out.omega - (out.a_y * cos(0.7) - out.a_x * sin(0.7))) < 1e-12);
    CHECK(fabs(out.a_t - (out.a_x * cos(0.7) + out.a_y * sin(0.7))) < 1e-12);
    CHECK(out.u_dot == out.a_t && out.v == u && !out.saturated && !out.near_singular);
    CHECK(fabs(out.e_x - 0.3) < 1e-15 && fabs(out.e_y + 0.2) < 1e-15);
}

static void test_eps_rule(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_reference_point ref = ref_at_origin();
    ftk_measurement m = meas_at(0.0, 0.5, 0.0);
    ftk_law_output out;
    cfg.direction = FTK_BIDIRECTIONAL;
    CHECK_STATUS(ftk_law(&cfg, &m, 0.5 * cfg.eps, 0, 0, &ref, &out), FTK_OK);
    CHECK(out.omega == 0 && out.near_singular);
    cfg.direction = FTK_FORWARD;
    CHECK_STATUS(ftk_law(&cfg, &m, 0.0, 0, 0, &ref, &out), FTK_OK);
    CHECK(out.near_singular && fabs(out.omega - (out.a_y * 1.0 - out.a_x * 0.0) / cfg.eps) < 1e-9);
}

static void test_limits(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_reference_point ref = ref_at_origin();
    ftk_measurement m = meas_at(-3.0, 2.0, 2.0);
    ftk_law_output out;
    ftk_command cmd;
    ftk_state st;
    cfg.limits.v_max = 1.0;
    cfg.limits.omega_max = 0.5;
    cfg.limits.a_max = 0.2;
    cfg.limits.wheel_speed_max = 15.0;
    CHECK_STATUS(ftk_law(&cfg, &m, 1.0, 0, 0, &ref, &out), FTK_OK);
    CHECK(out.saturated);
    CHECK(fabs(out.omega) <= 0.5 && fabs(out.a_t) <= 0.2 && fabs(out.v) <= 1.0);
    /* each limit is reported by its own bit: with only one limit set, only its bit */
    {
        ftk_config one = ftk_test_config();
        const double u = 0.8;
        one.limits.a_max = 1e-3;
        CHECK_STATUS(ftk_law(&one, &m, u, 0, 0, &ref, &out), FTK_OK);
        CHECK(out.limits == FTK_LIMIT_ACCEL && out.saturated);
        one = ftk_test_config();
        one.limits.omega_max = 1e-3;
        CHECK_STATUS(ftk_law(&one, &m, u, 0, 0, &ref, &out), FTK_OK);
        CHECK(out.limits == FTK_LIMIT_TURN_RATE);
        one = ftk_test_config();
        one.limits.v_max = u; /* at the bound: limited only while a_t pushes outward */
        CHECK_STATUS(ftk_law(&one, &m, u, 0, 0, &ref, &out), FTK_OK);
        CHECK(out.limits == (out.a_t > 0 ? FTK_LIMIT_SPEED : 0u));
        one = ftk_test_config();
        one.limits.wheel_speed_max = 1.0;
        CHECK_STATUS(ftk_law(&one, &m, u, 0, 0, &ref, &out), FTK_OK);
        CHECK(out.limits == FTK_LIMIT_WHEEL);
        one = ftk_test_config();
        CHECK_STATUS(ftk_law(&one, &m, u, 0, 0, &ref, &out), FTK_OK);
        CHECK(out.limits == 0 && !out.saturated);
    }
    CHECK_STATUS(ftk_reset(&cfg, &st, 0.0, 5.0, 0, 0), FTK_OK);
    CHECK(st.u == 1.0); /* clamped to v_max */
    CHECK_STATUS(ftk_step(&cfg, &st, 0.0, &m, &ref, &cmd), FTK_OK);
    CHECK(fabs(cmd.wheel_left) <= 15.0 * (1 + 1e-12) && fabs(cmd.wheel_right) <= 15.0 * (1 + 1e-12));
}

static void test_overflow_fallback(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_reference_point ref = ref_at_origin();
    ftk_measurement m = meas_at(1e300, -1e300, 0.4);
    ftk_law_output out;
    ftk_command cmd;
    ftk_state st;
    cfg.kp = 1e300;
    cfg.limits.v_max = 2.0;
    CHECK_STATUS(ftk_law(&cfg, &m, 3.0, 0, 0, &ref, &out), FTK_FALLBACK);
    CHECK(FTK_FALLBACK > 0); /* not an error: the output is a valid command */
    CHECK(out.v == 2.0 && out.omega == 0 && out.u_dot == 0 && out.saturated);
    CHECK((out.limits & FTK_LIMIT_HELD) != 0);
    CHECK(isfinite(out.e_x) && isfinite(out.e_y));
    /* the step too: fallback command, state advanced (bound fast path and checked path alike) */
    CHECK_STATUS(ftk_reset(&cfg, &st, 0.0, 3.0, 0, 0), FTK_OK);
    CHECK_STATUS(ftk_step(&cfg, &st, 0.0, &m, &ref, &cmd), FTK_FALLBACK);
    CHECK(cmd.v == 2.0 && cmd.omega == 0 && cmd.saturated && st.has_last && st.last_u_dot == 0);
    st.config = NULL;
    CHECK_STATUS(ftk_step(&cfg, &st, 0.5, &m, &ref, &cmd), FTK_FALLBACK);
    CHECK(cmd.v == 2.0 && cmd.omega == 0 && st.t_last == 0.5);
}

/* A finite command whose wheel speeds overflow (a tiny wheel radius): the stop command. */
static void test_wheel_overflow(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_reference_point ref = ref_at_origin();
    ftk_measurement m = meas_at(0.0, 0.0, 0.0);
    ftk_command cmd;
    ftk_state st;
    ftk_real wl = 1, wr = 1;
    cfg.wheel_radius = 1e-320;
    CHECK_STATUS(ftk_reset(&cfg, &st, 0.0, 0.5, 0, 0), FTK_OK);
    CHECK_STATUS(ftk_step(&cfg, &st, 0.0, &m, &ref, &cmd), FTK_FALLBACK);
    CHECK(cmd.v == 0 && cmd.omega == 0 && cmd.wheel_left == 0 && cmd.wheel_right == 0 && cmd.saturated);
    CHECK((cmd.limits & FTK_LIMIT_HELD) != 0);
    CHECK(st.has_last && st.t_last == 0.0);
    /* ftk_wheel_speeds has no fallback: there the overflow is an error */
    CHECK_STATUS(ftk_wheel_speeds(&cfg, 0.5, 0.0, &wl, &wr), FTK_ERR_OVERFLOW);
    CHECK(wl == 0 && wr == 0);
    cfg = ftk_test_config();
    CHECK_STATUS(ftk_wheel_speeds(&cfg, 0.5, 0.0, &wl, &wr), FTK_OK);
    CHECK(fabs(wl - 10.0) < 1e-12 && fabs(wr - 10.0) < 1e-12);
}

static void test_step_time_and_state(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_reference_point ref = ref_at_origin();
    ftk_measurement m = meas_at(0.1, 0.1, 0.5);
    ftk_command cmd;
    ftk_state st, saved;
    CHECK_STATUS(ftk_reset(&cfg, &st, 0.0, 0.5, 0, 0), FTK_OK);
    CHECK_STATUS(ftk_step(&cfg, &st, 1.0, &m, &ref, &cmd), FTK_OK);
    saved = st;
    CHECK_STATUS(ftk_step(&cfg, &st, 0.5, &m, &ref, &cmd), FTK_ERR_TIME);
    CHECK(memcmp(&saved, &st, sizeof st) == 0); /* state untouched on error */
    CHECK(cmd.v == 0 && cmd.saturated && cmd.limits == FTK_LIMIT_HELD);
    /* u advances by explicit Euler with the previous u_dot */
    CHECK_STATUS(ftk_step(&cfg, &st, 1.25, &m, &ref, &cmd), FTK_OK);
    CHECK(fabs(st.u - (saved.u + saved.last_u_dot * 0.25)) < 1e-15);
    CHECK_STATUS(ftk_reset(&cfg, &st, NAN, 0.5, 0, 0), FTK_ERR_NONFINITE);
}

static void test_vectors(const char *dir)
{
    ftk_vec_file vf;
    int n_cases = 0;
    ftk_vec_open(&vf, dir, "controller.txt", "controller");
    for (;;) {
        char name[128];
        size_t n_steps, k;
        double tol_abs, tol_rel, reset[4];
        ftk_config cfg;
        ftk_state st;
        ftk_vec_diff diff;
        if (!ftk_vec_next_case(&vf, name, sizeof name)) {
            break;
        }
        n_steps = (size_t)ftk_vec_number(&vf);
        tol_abs = ftk_vec_number(&vf);
        tol_rel = ftk_vec_number(&vf);
        cfg = ftk_vec_config(&vf);
        ftk_vec_expect(&vf, "reset");
        ftk_vec_numbers(&vf, reset, 4);
        CHECK_STATUS(ftk_reset(&cfg, &st, reset[0], reset[1], reset[2], reset[3]), FTK_OK);
        memset(&diff, 0, sizeof diff);
        for (k = 0; k < n_steps; ++k) {
            double in[13], exp[15], got[15];
            ftk_measurement m;
            ftk_reference_point ref;
            ftk_command cmd;
            ftk_status status;
            int i;
            ftk_vec_expect(&vf, "step");
            ftk_vec_numbers(&vf, in, 13);
            ftk_vec_expect(&vf, "expect");
            ftk_vec_numbers(&vf, exp, 15);
            m.x = in[1];
            m.y = in[2];
            m.theta = in[3];
            m.has_velocity = in[4] != 0;
            m.vx = in[5];
            m.vy = in[6];
            for (i = 0; i < 6; ++i) {
                ref.ref[i] = in[7 + i];
            }
            status = ftk_step(&cfg, &st, in[0], &m, &ref, &cmd);
            if (status < 0) {
                fprintf(stderr, "case %s, index %zu: ftk_step failed: %s\n", name, k, ftk_status_string(status));
                ++ftk_test_failures;
            }
            got[0] = cmd.v;
            got[1] = cmd.omega;
            got[2] = cmd.wheel_left;
            got[3] = cmd.wheel_right;
            got[4] = cmd.a_t;
            got[5] = cmd.a_x;
            got[6] = cmd.a_y;
            got[7] = cmd.e_x;
            got[8] = cmd.e_y;
            got[9] = cmd.saturated;
            got[10] = cmd.near_singular;
            got[11] = st.u;
            got[12] = st.ix;
            got[13] = st.iy;
            got[14] = cmd.limits;
            CHECK(cmd.saturated == (cmd.limits != 0));
            for (i = 0; i < 15; ++i) {
                /* flags must match exactly */
                const int flag = i == 9 || i == 10 || i == 14;
                ftk_vec_compare(&diff, k, i, got[i], exp[i], flag ? 0 : tol_abs, flag ? 0 : tol_rel);
            }
        }
        ftk_vec_report(&diff, vf.path, name, OUTPUT_NAMES, tol_abs, tol_rel);
        ++n_cases;
    }
    fclose(vf.fh);
    CHECK(n_cases >= 5);
    printf("controller vectors: %d cases\n", n_cases);
}

int main(int argc, char **argv)
{
    test_config_default();
    test_config_check();
    test_law_rejects_bad_inputs();
    test_law_linearises();
    test_eps_rule();
    test_limits();
    test_overflow_fallback();
    test_wheel_overflow();
    test_step_time_and_state();
    if (argc > 1) {
        test_vectors(argv[1]);
    } else {
        fprintf(stderr, "usage: test_ftk_controller VECTOR_DIR\n");
        return 2;
    }
    return ftk_test_finish("test_ftk_controller");
}
