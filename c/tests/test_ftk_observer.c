/* Unit tests of ftk_observer.c: validation, the pole placement of the gains, and the shared observer vectors. */
#include "ftk_test.h"

static const char *const OUTPUT_NAMES[] = {"v", "omega", "wheel_left", "wheel_right", "a_t", "a_x", "a_y", "e_x",
                                           "e_y", "saturated", "near_singular", "u", "ix", "iy",
                                           "xi_x0", "xi_x1", "xi_x2", "xi_x3", "xi_y0", "xi_y1", "xi_y2", "xi_y3"};
#define N_OUTPUTS 22

static void test_config(void)
{
    ftk_observer_config ocfg = {4.0, 1};
    ftk_observer obs;
    ftk_real k[4];
    CHECK_STATUS(ftk_observer_config_check(&ocfg), FTK_OK);
    CHECK_STATUS(ftk_observer_config_check(NULL), FTK_ERR_NULL);
    ocfg.bandwidth = NAN;
    CHECK_STATUS(ftk_observer_config_check(&ocfg), FTK_ERR_NONFINITE);
    ocfg.bandwidth = 0;
    CHECK_STATUS(ftk_observer_config_check(&ocfg), FTK_ERR_RANGE);
    ocfg.bandwidth = 4.0;
    ocfg.order = 3;
    CHECK_STATUS(ftk_observer_config_check(&ocfg), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_observer_reset(&ocfg, &obs), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_observer_gains(&ocfg, 0.1, k), FTK_ERR_RANGE);
    ocfg.order = 1;
    CHECK_STATUS(ftk_observer_reset(&ocfg, NULL), FTK_ERR_NULL);
    CHECK_STATUS(ftk_observer_gains(&ocfg, 0.1, NULL), FTK_ERR_NULL);
    CHECK_STATUS(ftk_observer_gains(&ocfg, INFINITY, k), FTK_ERR_NONFINITE);
    /* a repeated instant carries no information: no correction */
    CHECK_STATUS(ftk_observer_gains(&ocfg, 0.0, k), FTK_OK);
    CHECK(k[0] == 0 && k[1] == 0 && k[2] == 0);
}

/* Order 1: the error transition (I - K C) Phi(T) has the characteristic polynomial (z - beta)^3. */
static void test_gains_place_the_poles(void)
{
    const double spans[] = {1e-3, 0.02, 0.1, 0.7};
    ftk_observer_config ocfg = {5.0, 1};
    size_t n;
    for (n = 0; n < sizeof spans / sizeof spans[0]; ++n) {
        const double T = spans[n], beta = exp(-ocfg.bandwidth * T);
        const double phi[3][3] = {{1, T, 0.5 * T * T}, {0, 1, T}, {0, 0, 1}};
        double m[3][3], trace, minors, det;
        ftk_real k[4];
        int i, j;
        CHECK_STATUS(ftk_observer_gains(&ocfg, T, k), FTK_OK);
        for (i = 0; i < 3; ++i) {
            for (j = 0; j < 3; ++j) {
                m[i][j] = phi[i][j] - k[i] * phi[0][j];
            }
        }
        trace = m[0][0] + m[1][1] + m[2][2];
        minors = (m[0][0] * m[1][1] - m[0][1] * m[1][0]) + (m[0][0] * m[2][2] - m[0][2] * m[2][0]) +
                 (m[1][1] * m[2][2] - m[1][2] * m[2][1]);
        det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
              m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        CHECK(fabs(trace - 3 * beta) < 1e-12);
        CHECK(fabs(minors - 3 * beta * beta) < 1e-12);
        CHECK(fabs(det - beta * beta * beta) < 1e-12);
    }
}

static void test_errors_leave_state(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_observer_config ocfg = {4.0, 2};
    ftk_state state, before;
    ftk_observer obs, obs_before;
    ftk_measurement m = {0.1, 0.2, 0.3, 0, 0, 0};
    ftk_reference_point ref = {{0, 0, 0.5, 0, 0, 0}};
    ftk_command cmd;
    CHECK_STATUS(ftk_reset(&cfg, &state, 0.0, 0.5, 0, 0), FTK_OK);
    CHECK_STATUS(ftk_observer_reset(&ocfg, &obs), FTK_OK);
    CHECK_STATUS(ftk_observer_step(&cfg, &state, &ocfg, &obs, 0.0, &m, &ref, &cmd), FTK_OK);
    CHECK(obs.started && obs.xi[0][0] == 0.1 && obs.xi[1][0] == 0.2 && obs.xi[0][2] == 0);
    CHECK_STATUS(ftk_observer_step(&cfg, &state, &ocfg, &obs, 0.01, &m, &ref, &cmd), FTK_OK);
    before = state;
    obs_before = obs;
    CHECK_STATUS(ftk_observer_step(&cfg, &state, &ocfg, &obs, 0.005, &m, &ref, &cmd), FTK_ERR_TIME);
    CHECK(cmd.saturated == 1 && cmd.v == 0);
    m.x = NAN;
    CHECK_STATUS(ftk_observer_step(&cfg, &state, &ocfg, &obs, 0.02, &m, &ref, &cmd), FTK_ERR_NONFINITE);
    m.x = 0.1;
    CHECK_STATUS(ftk_observer_step(&cfg, &state, &ocfg, &obs, NAN, &m, &ref, &cmd), FTK_ERR_NONFINITE);
    CHECK_STATUS(ftk_observer_step(&cfg, &state, NULL, &obs, 0.02, &m, &ref, &cmd), FTK_ERR_NULL);
    CHECK_STATUS(ftk_observer_step(&cfg, &state, &ocfg, &obs, 0.02, &m, &ref, NULL), FTK_ERR_NULL);
    CHECK(memcmp(&state, &before, sizeof state) == 0);
    CHECK(memcmp(&obs, &obs_before, sizeof obs) == 0);
}

static void test_vectors(const char *dir)
{
    ftk_vec_file vf;
    char name[128];
    ftk_vec_open(&vf, dir, "observer.txt", "observer");
    while (ftk_vec_next_case(&vf, name, sizeof name)) {
        const size_t n = (size_t)ftk_vec_number(&vf);
        const double tol_abs = ftk_vec_number(&vf), tol_rel = ftk_vec_number(&vf);
        ftk_config cfg = ftk_vec_config(&vf);
        ftk_observer_config ocfg;
        ftk_state state;
        ftk_observer obs;
        ftk_vec_diff diff;
        double r[4];
        size_t k;
        memset(&diff, 0, sizeof diff);
        ftk_vec_expect(&vf, "observer");
        ocfg.bandwidth = (ftk_real)ftk_vec_number(&vf);
        ocfg.order = (int)ftk_vec_number(&vf);
        ftk_vec_expect(&vf, "reset");
        ftk_vec_numbers(&vf, r, 4);
        CHECK_STATUS(ftk_reset(&cfg, &state, r[0], r[1], r[2], r[3]), FTK_OK);
        CHECK_STATUS(ftk_observer_reset(&ocfg, &obs), FTK_OK);
        for (k = 0; k < n; ++k) {
            double in[13], expected[N_OUTPUTS], got[N_OUTPUTS];
            ftk_measurement m;
            ftk_reference_point ref;
            ftk_command cmd;
            ftk_status status;
            int i;
            ftk_vec_expect(&vf, "step");
            ftk_vec_numbers(&vf, in, 13);
            ftk_vec_expect(&vf, "expect");
            ftk_vec_numbers(&vf, expected, N_OUTPUTS);
            m.x = in[1];
            m.y = in[2];
            m.theta = in[3];
            m.has_velocity = in[4] != 0;
            m.vx = in[5];
            m.vy = in[6];
            for (i = 0; i < 6; ++i) {
                ref.ref[i] = in[7 + i];
            }
            status = ftk_observer_step(&cfg, &state, &ocfg, &obs, in[0], &m, &ref, &cmd);
            CHECK(status == FTK_OK || status == FTK_FALLBACK);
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
            got[11] = state.u;
            got[12] = state.ix;
            got[13] = state.iy;
            for (i = 0; i < 4; ++i) {
                got[14 + i] = obs.xi[0][i];
                got[18 + i] = obs.xi[1][i];
            }
            for (i = 0; i < N_OUTPUTS; ++i) {
                const int flag = i == 9 || i == 10;
                ftk_vec_compare(&diff, k, i, got[i], expected[i], flag ? 0 : tol_abs, flag ? 0 : tol_rel);
            }
        }
        ftk_vec_report(&diff, vf.path, name, OUTPUT_NAMES, tol_abs, tol_rel);
    }
    fclose(vf.fh);
}

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "tests/vectors";
    test_config();
    test_gains_place_the_poles();
    test_errors_leave_state();
    test_vectors(dir);
    return ftk_test_finish("test_ftk_observer");
}
