/* Unit tests of the generated c/gen/ftk_superellipse.c (paper case 3, the rounded rectangle). */
#include "ftk_internal.h"
#include "ftk_test.h"

static void test_shape(void)
{
    const double radius = 2.0, w = 2 * 3.14159265358979323846 / 10.0;
    double out[6];
    /* On the axes the rounded rectangle passes through (R, 0), (0, R): r = R there. */
    ftk_superellipse_derivatives(radius, w, 16.0, 0.0, out);
    CHECK(fabs(out[0] - radius) < 1e-14 && fabs(out[1]) < 1e-14);
    CHECK(isfinite(out[2]) && isfinite(out[3]) && isfinite(out[4]) && isfinite(out[5]));
    /* At phi = pi/4, |cos| = |sin| = 1/sqrt 2, so r = R sqrt 2 2^(-1/n) and x = y = R 2^(-1/n). */
    ftk_superellipse_derivatives(radius, w, 16.0, 1.25, out);
    CHECK(fabs(out[0] - radius * pow(2.0, -1.0 / 16.0)) < 1e-13);
    CHECK(fabs(out[0] - out[1]) < 1e-13);
    /* n = 2 is the circle of radius R: speed R w, centripetal acceleration R w^2. */
    ftk_superellipse_derivatives(radius, w, 2.0, 0.7, out);
    CHECK(fabs(hypot(out[0], out[1]) - radius) < 1e-13);
    CHECK(fabs(hypot(out[2], out[3]) - radius * w) < 1e-13);
    CHECK(fabs(hypot(out[4], out[5]) - radius * w * w) < 1e-13);
}

static void test_derivatives(void)
{
    const double radius = 2.0, w = 2 * 3.14159265358979323846 / 10.0, h = 1e-5;
    double t;
    for (t = 0.0; t < 10.0; t += 0.37) {
        double a[6], b[6], c[6];
        int i;
        ftk_superellipse_derivatives(radius, w, 16.0, t - h, a);
        ftk_superellipse_derivatives(radius, w, 16.0, t, b);
        ftk_superellipse_derivatives(radius, w, 16.0, t + h, c);
        for (i = 0; i < 4; ++i) {
            const double fd = (c[i] - a[i]) / (2 * h);
            if (fabs(fd - b[i + 2]) > 1e-5 * (1 + fabs(b[i + 2]))) {
                fprintf(stderr, "t = %g: derivative %d is %.12g, finite difference %.12g\n", t, i, b[i + 2], fd);
                ++ftk_test_failures;
            }
        }
    }
}

int main(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    test_shape();
    test_derivatives();
    return ftk_test_finish("test_ftk_superellipse");
}
