/* Unit tests of ftk_continuous.c: the right-hand side against the law written out here, its
 * anti-windup and budget, an RK4 integration of it against the closed form of the error, and
 * the DOP853 solver against the closed form, with its budget and input checks. */
#include "ftk_test.h"

static const ftk_real PX[4] = {0.0, 0.15, -1.125e-2, 3.75e-4}, PY[4] = {0.0, 0.0, 9e-3, -3e-4};

/* The paper's case 4 reference (a cubic polynomial). */
static ftk_trajectory paper_polynomial(void)
{
    ftk_trajectory traj;
    memset(&traj, 0, sizeof traj);
    traj.kind = FTK_TRAJ_POLYNOMIAL;
    traj.params.polynomial.x = PX;
    traj.params.polynomial.nx = 4;
    traj.params.polynomial.y = PY;
    traj.params.polynomial.ny = 4;
    return traj;
}

static int failing_reference(void *user, ftk_real t, ftk_real *ref)
{
    (void)user;
    (void)t;
    (void)ref;
    return 1;
}

/* The law without limits, written out (docs/method.md): the derivative of the state. */
static void expected_rhs(const ftk_config *cfg, double t, const double *s, double *ds)
{
    const double px = PX[0] + t * (PX[1] + t * (PX[2] + t * PX[3]));
    const double py = PY[0] + t * (PY[1] + t * (PY[2] + t * PY[3]));
    const double dpx = PX[1] + t * (2 * PX[2] + 3 * t * PX[3]), dpy = PY[1] + t * (2 * PY[2] + 3 * t * PY[3]);
    const double ddpx = 2 * PX[2] + 6 * t * PX[3], ddpy = 2 * PY[2] + 6 * t * PY[3];
    const double c = cos(s[2]), sn = sin(s[2]), u = s[3];
    const double ex = s[0] - px, ey = s[1] - py;
    const double ax = ddpx - cfg->kd * (u * c - dpx) - cfg->kp * ex - cfg->ki * s[4];
    const double ay = ddpy - cfg->kd * (u * sn - dpy) - cfg->kp * ey - cfg->ki * s[5];
    ds[0] = u * c;
    ds[1] = u * sn;
    ds[2] = (ay * c - ax * sn) / u;
    ds[3] = ax * c + ay * sn;
    ds[4] = cfg->ki != 0 ? ex : 0;
    ds[5] = cfg->ki != 0 ? ey : 0;
}

static int close_to(double got, double expected, double tol)
{
    return fabs(got - expected) <= tol * (1 + fabs(expected));
}

static void test_law_written_out(void)
{
    ftk_config cfg = ftk_test_config();
    const ftk_trajectory traj = paper_polynomial();
    const double s[FTK_CONTINUOUS_STATES] = {0.3, -0.2, 0.7, 0.4, 0.05, -0.03};
    double ds[FTK_CONTINUOUS_STATES], expected[FTK_CONTINUOUS_STATES];
    int pid, i;
    for (pid = 0; pid < 2; ++pid) {
        cfg.ki = pid ? 0.5 : 0.0;
        CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 3.5, s, ds, NULL), FTK_OK);
        expected_rhs(&cfg, 3.5, s, expected);
        for (i = 0; i < FTK_CONTINUOUS_STATES; ++i) {
            CHECK(close_to(ds[i], expected[i], 1e-14));
        }
    }
}

static void test_anti_windup(void)
{
    ftk_config cfg = ftk_test_config();
    const ftk_trajectory traj = paper_polynomial();
    double s[FTK_CONTINUOUS_STATES] = {0.5, 0.5, 0.0, 0.5, 0.2, -0.2};
    double ds[FTK_CONTINUOUS_STATES];
    cfg.ki = 0.1;
    cfg.limits.integral_max = 0.1;
    /* at t = 0 the errors are e = (0.5, 0.5) > 0: ix = 0.2 beyond the bound and pushing outward stops,
     * iy = -0.2 beyond the bound but pulled back keeps integrating */
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, ds, NULL), FTK_OK);
    CHECK(ds[4] == 0);
    CHECK(ds[5] == 0.5);
    s[4] = 0.05; /* within the bound */
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, ds, NULL), FTK_OK);
    CHECK(ds[4] == 0.5);
    /* a saturated command integrates nothing */
    cfg.limits.a_max = 1e-3;
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, ds, NULL), FTK_OK);
    CHECK(ds[4] == 0 && ds[5] == 0);
    CHECK(fabs(ds[3]) == 1e-3);
    /* PD: no integral */
    cfg.ki = 0;
    cfg.limits.a_max = INFINITY;
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, ds, NULL), FTK_OK);
    CHECK(ds[4] == 0 && ds[5] == 0);
}

static void test_budget_and_errors(void)
{
    const ftk_config cfg = ftk_test_config();
    ftk_trajectory traj = paper_polynomial();
    double s[FTK_CONTINUOUS_STATES] = {0.1, 0.1, 0.5, 0.5, 0, 0};
    double ds[FTK_CONTINUOUS_STATES];
    ftk_eval_budget budget = {0, 2};
    int i;
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, ds, &budget), FTK_OK);
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.1, s, ds, &budget), FTK_OK);
    CHECK(budget.used == 2);
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.2, s, ds, &budget), FTK_ERR_BUDGET);
    CHECK(budget.used == 2);
    for (i = 0; i < FTK_CONTINUOUS_STATES; ++i) {
        CHECK(ds[i] == 0);
    }
    CHECK_STATUS(ftk_continuous_rhs(NULL, &traj, 0.0, s, ds, NULL), FTK_ERR_NULL);
    CHECK_STATUS(ftk_continuous_rhs(&cfg, NULL, 0.0, s, ds, NULL), FTK_ERR_NULL);
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, NULL, ds, NULL), FTK_ERR_NULL);
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, NULL, NULL), FTK_ERR_NULL);
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, NAN, s, ds, NULL), FTK_ERR_NONFINITE);
    s[3] = NAN;
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, ds, NULL), FTK_ERR_NONFINITE);
    s[3] = 0.5;
    /* absurd but finite: the law's fallback holds the speed and stops turning */
    s[0] = 1.7e308;
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, ds, NULL), FTK_FALLBACK);
    CHECK(ds[2] == 0 && ds[3] == 0 && fabs(ds[0] - 0.5 * cos(0.5)) < 1e-15);
    s[0] = 0.1;
    traj.kind = FTK_TRAJ_CALLBACK;
    traj.params.callback.fn = failing_reference;
    traj.params.callback.user = NULL;
    CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, 0.0, s, ds, NULL), FTK_ERR_REFERENCE);
}

/* The start of the closed-form runs: e0 = (0.1, 0.1), e0' = 0.5 (cos 0.5, sin 0.5) - p_d'(0). */
static const double CASE4_S0[FTK_CONTINUOUS_STATES] = {0.1, 0.1, 0.5, 0.5, 0, 0};

/* The paper's case 4, controller A (a double root at -a) from CASE4_S0: the larger deviation of the
 * position in s at t from the reference plus the closed form e(t) = ((a e0 + e0') t + e0) exp(-a t)
 * of the linearised error. */
static double closed_form_deviation(double t, const double *s)
{
    const double a = 1.2, e0x = 0.1, e0y = 0.1, de0x = 0.5 * cos(0.5) - 0.15, de0y = 0.5 * sin(0.5);
    const double px = PX[0] + t * (PX[1] + t * (PX[2] + t * PX[3]));
    const double py = PY[0] + t * (PY[1] + t * (PY[2] + t * PY[3]));
    const double cx = ((a * e0x + de0x) * t + e0x) * exp(-a * t);
    const double cy = ((a * e0y + de0y) * t + e0y) * exp(-a * t);
    return fmax(fabs(s[0] - px - cx), fabs(s[1] - py - cy));
}

/* Fixed-step RK4 of the right-hand side against the closed form of case 4. */
static void test_closed_form(void)
{
    const ftk_config cfg = ftk_test_config();
    const ftk_trajectory traj = paper_polynomial();
    double s[FTK_CONTINUOUS_STATES];
    double k1[6], k2[6], k3[6], k4[6], tmp[6];
    const double h = 1e-3;
    double worst = 0;
    int n, i;
    memcpy(s, CASE4_S0, sizeof s);
    for (n = 0; n < 20000; ++n) {
        const double t = n * h;
        CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, t, s, k1, NULL), FTK_OK);
        for (i = 0; i < 6; ++i) tmp[i] = s[i] + 0.5 * h * k1[i];
        CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, t + 0.5 * h, tmp, k2, NULL), FTK_OK);
        for (i = 0; i < 6; ++i) tmp[i] = s[i] + 0.5 * h * k2[i];
        CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, t + 0.5 * h, tmp, k3, NULL), FTK_OK);
        for (i = 0; i < 6; ++i) tmp[i] = s[i] + h * k3[i];
        CHECK_STATUS(ftk_continuous_rhs(&cfg, &traj, t + h, tmp, k4, NULL), FTK_OK);
        for (i = 0; i < 6; ++i) s[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
        worst = fmax(worst, closed_form_deviation((n + 1) * h, s));
    }
    printf("case 4 by RK4 at 1 ms: max deviation from the closed form %.3g m\n", worst);
    CHECK(worst < 1e-9);
}

/* The paper's case 4, controller A, by ftk_continuous_solve at rtol 1e-11 (the scenario's settings):
 * the closed form at every output time (100 Hz, dense output between the steps). */
static void test_solve_closed_form(void)
{
    static double t_out[2001], s_out[2001 * FTK_CONTINUOUS_STATES];
    const ftk_config cfg = ftk_test_config();
    const ftk_trajectory traj = paper_polynomial();
    const ftk_continuous_settings settings = {0.0, 20.0, 1e-11, 1e-12};
    ftk_continuous_stats stats;
    double worst = 0;
    int n;
    for (n = 0; n <= 2000; ++n) {
        t_out[n] = n * 0.01;
    }
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, CASE4_S0, &settings, t_out, 2001, s_out, NULL, &stats), FTK_OK);
    for (n = 0; n <= 2000; ++n) {
        worst = fmax(worst, closed_form_deviation(t_out[n], s_out + n * FTK_CONTINUOUS_STATES));
    }
    printf("case 4 by DOP853: %zu evaluations, %zu steps, max deviation from the closed form %.3g m\n",
           stats.evaluations, stats.steps, worst);
    CHECK(worst < 1e-9);
    CHECK(s_out[0] == 0.1 && s_out[2] == 0.5); /* the first output time is the start */
    /* SciPy's solve_ivp takes 2447 evaluations on this run; libm roundings may shift a step or two */
    CHECK(stats.evaluations + 30 >= 2447 && stats.evaluations <= 2447 + 30);
    CHECK(stats.t_stop == 20.0 && !stats.step_too_small);
}

static void test_solve_budget_and_errors(void)
{
    double t_out[3] = {0.0, 1.0, 2.0}, s_out[3 * FTK_CONTINUOUS_STATES];
    const ftk_config cfg = ftk_test_config();
    const ftk_trajectory traj = paper_polynomial();
    double s0[FTK_CONTINUOUS_STATES] = {0.1, 0.1, 0.5, 0.5, 0, 0};
    ftk_continuous_settings settings = {0.0, 2.0, 1e-11, 1e-12};
    ftk_eval_budget budget = {0, 100};
    ftk_continuous_stats stats;
    int i;
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, t_out, 3, s_out, &budget, &stats),
                 FTK_ERR_BUDGET);
    CHECK(budget.used == 100 && stats.evaluations == 100);
    CHECK(stats.t_stop > 0 && stats.t_stop < 2.0);
    for (i = 0; i < 3 * FTK_CONTINUOUS_STATES; ++i) {
        CHECK(s_out[i] == 0);
    }
    budget.used = 0;
    budget.limit = 100000;
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, t_out, 3, s_out, &budget, &stats), FTK_OK);
    CHECK(budget.used == stats.evaluations && stats.steps > 0);
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, NULL, 0, NULL, NULL, NULL), FTK_OK);
    CHECK_STATUS(ftk_continuous_solve(NULL, &traj, s0, &settings, t_out, 3, s_out, NULL, NULL), FTK_ERR_NULL);
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, NULL, 3, s_out, NULL, NULL), FTK_ERR_NULL);
    t_out[1] = 3.0; /* beyond t_end */
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, t_out, 3, s_out, NULL, NULL), FTK_ERR_RANGE);
    t_out[1] = 2.0; /* not increasing */
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, t_out, 3, s_out, NULL, NULL), FTK_ERR_RANGE);
    t_out[1] = 1.0;
    settings.t_end = 0.0;
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, t_out, 1, s_out, NULL, NULL), FTK_ERR_RANGE);
    settings.t_end = 2.0;
    settings.rtol = 0.0;
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, t_out, 3, s_out, NULL, NULL), FTK_ERR_RANGE);
    settings.rtol = NAN;
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, t_out, 3, s_out, NULL, NULL), FTK_ERR_NONFINITE);
    settings.rtol = 1e-11;
    s0[2] = INFINITY;
    CHECK_STATUS(ftk_continuous_solve(&cfg, &traj, s0, &settings, t_out, 3, s_out, NULL, &stats), FTK_ERR_NONFINITE);
    CHECK(stats.evaluations == 0);
}

int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    test_law_written_out();
    test_anti_windup();
    test_budget_and_errors();
    test_closed_form();
    test_solve_closed_form();
    test_solve_budget_and_errors();
    return ftk_test_finish("test_ftk_continuous");
}
