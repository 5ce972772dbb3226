/* Unit tests of ftk_trajectory.c: parameter checks, callbacks, derivative consistency, shared vectors. */
#include "ftk_test.h"

static const char *const REF_NAMES[] = {"px", "py", "dpx", "dpy", "ddpx", "ddpy"};

static int callback_line(void *user, ftk_real t, ftk_real *ref)
{
    const double speed = *(const double *)user;
    ref[0] = speed * t;
    ref[1] = 1.0;
    ref[2] = speed;
    ref[3] = 0;
    ref[4] = 0;
    ref[5] = 0;
    return 0;
}

static int callback_fails(void *user, ftk_real t, ftk_real *ref)
{
    (void)user;
    (void)t;
    (void)ref;
    return 1;
}

static int callback_nan(void *user, ftk_real t, ftk_real *ref)
{
    int i;
    (void)user;
    for (i = 0; i < 6; ++i) {
        ref[i] = t;
    }
    ref[3] = NAN;
    return 0;
}

static void test_checks_and_callbacks(void)
{
    ftk_trajectory traj;
    ftk_reference_point p;
    double speed = 2.0;
    const ftk_real breaks[3] = {0.0, 1.0, 0.5};
    const ftk_real coeffs[16] = {0};
    memset(&traj, 0, sizeof traj);
    traj.kind = FTK_TRAJ_CIRCLE;
    traj.params.circle.radius = 0;
    CHECK_STATUS(ftk_trajectory_check(&traj), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_reference_eval(&traj, 0.0, &p), FTK_ERR_RANGE);
    traj.params.circle.radius = 1;
    traj.params.circle.speed = NAN;
    CHECK_STATUS(ftk_reference_eval(&traj, 0.0, &p), FTK_ERR_NONFINITE);
    traj.params.circle.speed = 1;
    CHECK_STATUS(ftk_reference_eval(&traj, INFINITY, &p), FTK_ERR_NONFINITE);
    CHECK(p.ref[0] == 0 && p.ref[5] == 0);
    traj.kind = (ftk_trajectory_kind)42;
    CHECK_STATUS(ftk_trajectory_check(&traj), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_trajectory_check(NULL), FTK_ERR_NULL);

    traj.kind = FTK_TRAJ_PIECEWISE;
    traj.params.piecewise.breaks = breaks;
    traj.params.piecewise.coeffs = coeffs;
    traj.params.piecewise.n_segments = 2;
    CHECK_STATUS(ftk_trajectory_check(&traj), FTK_ERR_RANGE); /* breaks not increasing */
    traj.params.piecewise.n_segments = 0;
    CHECK_STATUS(ftk_trajectory_check(&traj), FTK_ERR_RANGE);

    traj.kind = FTK_TRAJ_POLYNOMIAL;
    traj.params.polynomial.x = NULL;
    traj.params.polynomial.y = NULL;
    CHECK_STATUS(ftk_trajectory_check(&traj), FTK_ERR_NULL);

    traj.kind = FTK_TRAJ_CALLBACK;
    traj.params.callback.fn = callback_line;
    traj.params.callback.user = &speed;
    CHECK_STATUS(ftk_reference_eval(&traj, 3.0, &p), FTK_OK);
    CHECK(p.ref[0] == 6.0 && p.ref[2] == 2.0);
    traj.params.callback.fn = callback_fails;
    CHECK_STATUS(ftk_reference_eval(&traj, 3.0, &p), FTK_ERR_REFERENCE);
    traj.params.callback.fn = callback_nan;
    CHECK_STATUS(ftk_reference_eval(&traj, 3.0, &p), FTK_ERR_REFERENCE);
    CHECK(p.ref[0] == 0 && p.ref[3] == 0); /* outputs stay finite */
    traj.params.callback.fn = NULL;
    CHECK_STATUS(ftk_reference_eval(&traj, 3.0, &p), FTK_ERR_NULL);
}

/* The velocity and acceleration of each native kind are the derivatives of its position. */
static void check_derivatives(const ftk_trajectory *traj, const char *what)
{
    const double h = 1e-5;
    double t;
    for (t = 0.05; t < 9.0; t += 0.7) {
        ftk_reference_point a, b, c;
        int i;
        CHECK_STATUS(ftk_reference_eval(traj, t - h, &a), FTK_OK);
        CHECK_STATUS(ftk_reference_eval(traj, t, &b), FTK_OK);
        CHECK_STATUS(ftk_reference_eval(traj, t + h, &c), FTK_OK);
        for (i = 0; i < 4; ++i) {
            const double fd = (c.ref[i] - a.ref[i]) / (2 * h);
            /* central difference: O(h^2) truncation plus 1e-16/h rounding */
            if (fabs(fd - b.ref[i + 2]) > 1e-6 * (1 + fabs(b.ref[i + 2]))) {
                fprintf(stderr, "%s: t = %g: derivative %d is %.12g, finite difference %.12g\n", what, t, i,
                        b.ref[i + 2], fd);
                ++ftk_test_failures;
            }
        }
    }
}

static void test_derivative_consistency(void)
{
    ftk_trajectory traj;
    const ftk_real px[4] = {0.0, 0.15, -1.125e-2, 3.75e-4}, py[4] = {0.0, 0.0, 9e-3, -3e-4};
    memset(&traj, 0, sizeof traj);
    traj.kind = FTK_TRAJ_SINUSOID;
    traj.params.sinusoid.speed = 1;
    traj.params.sinusoid.amplitude = 1.5;
    traj.params.sinusoid.omega = 0.5;
    traj.params.sinusoid.phase = 0.3;
    check_derivatives(&traj, "sinusoid");
    memset(&traj, 0, sizeof traj);
    traj.kind = FTK_TRAJ_FIGURE_EIGHT;
    traj.params.figure_eight.x_amplitude = 2;
    traj.params.figure_eight.y_amplitude = 1;
    traj.params.figure_eight.period = 20;
    check_derivatives(&traj, "figure_eight");
    memset(&traj, 0, sizeof traj);
    traj.kind = FTK_TRAJ_CIRCLE;
    traj.params.circle.cx = 1;
    traj.params.circle.cy = 4;
    traj.params.circle.radius = 5;
    traj.params.circle.speed = 5;
    check_derivatives(&traj, "circle");
    memset(&traj, 0, sizeof traj);
    traj.kind = FTK_TRAJ_POLYNOMIAL;
    traj.params.polynomial.x = px;
    traj.params.polynomial.nx = 4;
    traj.params.polynomial.y = py;
    traj.params.polynomial.ny = 4;
    check_derivatives(&traj, "polynomial");
}

static void test_vectors(const char *dir)
{
    static ftk_vec_traj vt;
    ftk_vec_file vf;
    int n_cases = 0;
    ftk_vec_open(&vf, dir, "trajectory.txt", "trajectory");
    for (;;) {
        char name[128];
        size_t n_times, k;
        double tol_abs, tol_rel;
        int kind;
        ftk_vec_diff diff;
        if (!ftk_vec_next_case(&vf, name, sizeof name)) {
            break;
        }
        kind = (int)ftk_vec_number(&vf);
        n_times = (size_t)ftk_vec_number(&vf);
        tol_abs = ftk_vec_number(&vf);
        tol_rel = ftk_vec_number(&vf);
        ftk_vec_trajectory(&vf, kind, &vt);
        CHECK_STATUS(ftk_trajectory_check(&vt.traj), FTK_OK);
        memset(&diff, 0, sizeof diff);
        for (k = 0; k < n_times; ++k) {
            double row[7];
            ftk_reference_point p;
            int i;
            ftk_vec_expect(&vf, "eval");
            ftk_vec_numbers(&vf, row, 7);
            CHECK_STATUS(ftk_reference_eval(&vt.traj, row[0], &p), FTK_OK);
            for (i = 0; i < 6; ++i) {
                ftk_vec_compare(&diff, k, i, p.ref[i], row[1 + i], tol_abs, tol_rel);
            }
        }
        ftk_vec_report(&diff, vf.path, name, REF_NAMES, tol_abs, tol_rel);
        ++n_cases;
    }
    fclose(vf.fh);
    CHECK(n_cases >= 6);
    printf("trajectory vectors: %d cases\n", n_cases);
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: test_ftk_trajectory VECTOR_DIR\n");
        return 2;
    }
    test_checks_and_callbacks();
    test_derivative_consistency();
    test_vectors(argv[1]);
    return ftk_test_finish("test_ftk_trajectory");
}
