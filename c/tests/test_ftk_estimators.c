/* Unit tests of ftk_estimators.c against the textbook formulas written out here: the angle wrap,
 * the two-state Kalman filter (F P F' + Q, K = P H' / (H P H' + R)), the complementary filter and
 * the position estimator. */
#include "ftk_test.h"

#define PI 3.14159265358979323846

static void test_wrap(void)
{
    ftk_real w;
    int i;
    for (i = -4000; i <= 4000; ++i) {
        const double a = 0.0137 * i * i * (i < 0 ? -1 : 1) / 37.0;
        const double expected = a - 2 * PI * floor((a + PI) / (2 * PI));
        CHECK_STATUS(ftk_wrap_angle(a, &w), FTK_OK);
        CHECK(w >= -PI && w < PI);
        CHECK(fabs(w - expected) <= 1e-12 * (1 + fabs(a)));
    }
    CHECK_STATUS(ftk_wrap_angle(PI, &w), FTK_OK);
    CHECK(w == -PI);
    CHECK_STATUS(ftk_wrap_angle(-PI, &w), FTK_OK);
    CHECK(w == -PI);
    CHECK_STATUS(ftk_wrap_angle(0.0, &w), FTK_OK);
    CHECK(w == 0);
    CHECK_STATUS(ftk_wrap_angle(NAN, &w), FTK_ERR_NONFINITE);
    CHECK(w == 0);
    CHECK_STATUS(ftk_wrap_angle(1.0, NULL), FTK_ERR_NULL);
}

static void test_ekf(void)
{
    ftk_heading_ekf f;
    double p[2][2], fp[2][2], q00, q11, s, k0, k1;
    const double dt = 0.005, rate = 0.3, theta_std = 0.05, bias_std = 0.01, noise = 0.004, walk = 2e-4;
    int accepted, i;
    CHECK_STATUS(ftk_ekf_init(&f, 0.2, theta_std, bias_std, noise, walk, 5.0), FTK_OK);
    CHECK(f.theta == 0.2 && f.bias == 0 && f.p01 == 0);
    CHECK(fabs(f.p00 - theta_std * theta_std) < 1e-18 && fabs(f.p11 - bias_std * bias_std) < 1e-18);
    /* predict: x = F x + B u with F = [[1, -dt], [0, 1]]; P = F P F' + diag(noise^2 dt^2, walk^2 dt) */
    f.bias = 0.01;
    f.p01 = 1e-5;
    p[0][0] = f.p00;
    p[0][1] = p[1][0] = f.p01;
    p[1][1] = f.p11;
    CHECK_STATUS(ftk_ekf_predict(&f, rate, dt), FTK_OK);
    CHECK(fabs(f.theta - (0.2 + (rate - 0.01) * dt)) < 1e-15);
    fp[0][0] = p[0][0] - dt * p[1][0];
    fp[0][1] = p[0][1] - dt * p[1][1];
    fp[1][0] = p[1][0];
    fp[1][1] = p[1][1];
    q00 = noise * noise * dt * dt;
    q11 = walk * walk * dt;
    CHECK(fabs(f.p00 - (fp[0][0] - dt * fp[0][1] + q00)) < 1e-17);
    CHECK(fabs(f.p01 - fp[0][1]) < 1e-17);
    CHECK(fabs(f.p11 - (fp[1][1] + q11)) < 1e-17);
    /* update with H = [1, 0], R = 0.02^2: K = P H' / S, x += K innovation, P = (I - K H) P */
    p[0][0] = f.p00;
    p[0][1] = f.p01;
    p[1][1] = f.p11;
    s = p[0][0] + 4e-4;
    k0 = p[0][0] / s;
    k1 = p[0][1] / s;
    {
        const double theta0 = f.theta, bias0 = f.bias, innov = 0.03;
        CHECK_STATUS(ftk_ekf_update(&f, theta0 + innov, 4e-4, theta0, &accepted), FTK_OK);
        CHECK(accepted);
        CHECK(fabs(f.theta - (theta0 + k0 * innov)) < 1e-15 && fabs(f.bias - (bias0 + k1 * innov)) < 1e-15);
        CHECK(fabs(f.p00 - (1 - k0) * p[0][0]) < 1e-18 && fabs(f.p01 - (1 - k0) * p[0][1]) < 1e-18);
        CHECK(fabs(f.p11 - (p[1][1] - k1 * p[0][1])) < 1e-18);
    }
    /* the innovation is wrapped: a measurement 2 pi away is the same measurement */
    {
        ftk_heading_ekf a = f, b = f;
        CHECK_STATUS(ftk_ekf_update(&a, f.theta + 0.01, 4e-4, f.theta, NULL), FTK_OK);
        CHECK_STATUS(ftk_ekf_update(&b, f.theta + 0.01 + 2 * PI, 4e-4, f.theta, NULL), FTK_OK);
        CHECK(fabs(a.theta - b.theta) < 1e-12);
    }
    /* beyond gate_sigma standard deviations of the innovation: rejected, nothing changes */
    {
        ftk_heading_ekf before = f;
        const double sigma = sqrt(f.p00 + 4e-4);
        CHECK_STATUS(ftk_ekf_update(&f, f.theta + 5.01 * sigma, 4e-4, f.theta, &accepted), FTK_OK);
        CHECK(!accepted && memcmp(&before, &f, sizeof f) == 0);
        CHECK_STATUS(ftk_ekf_update(&f, f.theta + 4.99 * sigma, 4e-4, f.theta, &accepted), FTK_OK);
        CHECK(accepted);
    }
    /* a constant gyro bias is learned from absolute headings of a robot at rest */
    CHECK_STATUS(ftk_ekf_init(&f, 0.0, 0.01, 0.05, 0.001, 1e-5, 5.0), FTK_OK);
    for (i = 0; i < 20000; ++i) {
        CHECK_STATUS(ftk_ekf_predict(&f, 0.02, dt), FTK_OK); /* the gyro reads 0.02 rad/s of bias */
        if (i % 4 == 0) {
            CHECK_STATUS(ftk_ekf_update(&f, 0.0, 1e-4, f.theta, NULL), FTK_OK);
        }
    }
    CHECK(fabs(f.bias - 0.02) < 1e-3 && fabs(f.theta) < 1e-3);
    CHECK_STATUS(ftk_ekf_init(&f, 0.0, -1, 0.05, 0.001, 1e-5, 5.0), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_ekf_predict(&f, NAN, dt), FTK_ERR_NONFINITE);
    CHECK_STATUS(ftk_ekf_update(NULL, 0, 1, 0, &accepted), FTK_ERR_NULL);
    CHECK(!accepted);
}

static void test_complementary(void)
{
    ftk_complementary f;
    int i;
    CHECK_STATUS(ftk_complementary_init(&f, 1.0, 2.0, 20.0), FTK_OK);
    CHECK_STATUS(ftk_complementary_predict(&f, 0.5, 0.1), FTK_OK);
    CHECK(fabs(f.theta - 1.05) < 1e-15);
    /* a measurement every 0.5 s pulls by 0.5 / 2 of the innovation; the bias moves against it */
    CHECK_STATUS(ftk_complementary_update(&f, 1.25, 0.5, 1.05), FTK_OK);
    CHECK(fabs(f.theta - (1.05 + 0.25 * 0.2)) < 1e-15 && fabs(f.bias + 0.25 * 0.2 / 20.0) < 1e-15);
    /* the gain is at most 1 */
    f.theta = 0;
    CHECK_STATUS(ftk_complementary_update(&f, 0.3, 10.0, 0.0), FTK_OK);
    CHECK(fabs(f.theta - 0.3) < 1e-15);
    /* a biased gyro on a robot at rest: the bias estimate converges to it */
    CHECK_STATUS(ftk_complementary_init(&f, 0.0, 1.0, 5.0), FTK_OK);
    for (i = 0; i < 200000; ++i) {
        CHECK_STATUS(ftk_complementary_predict(&f, 0.01, 0.005), FTK_OK);
        if (i % 10 == 0) {
            CHECK_STATUS(ftk_complementary_update(&f, 0.0, 0.05, f.theta), FTK_OK);
        }
    }
    CHECK(fabs(f.bias - 0.01) < 1e-4);
    CHECK_STATUS(ftk_complementary_init(&f, 0.0, 0.0, 5.0), FTK_ERR_RANGE);
}

static void test_position(void)
{
    ftk_position_estimate p;
    int accepted;
    p.x = 1.0;
    p.y = 2.0;
    p.speed = 0;
    p.gain = 0.5;
    p.speed_gain = 0.2;
    p.gate = 1.0;
    CHECK_STATUS(ftk_position_predict(&p, 2.0, PI / 3, 0.1), FTK_OK);
    CHECK(fabs(p.x - (1.0 + 0.2 * 0.5)) < 1e-15 && fabs(p.y - (2.0 + 0.2 * sin(PI / 3))) < 1e-15 && p.speed == 2.0);
    /* half the innovation against the estimate the fix refers to; the along-track part corrects the speed */
    {
        const double x0 = p.x, y0 = p.y;
        CHECK_STATUS(ftk_position_correct(&p, x0 + 0.2, y0 - 0.1, x0 + 0.1, y0, 0.0, 0.1, &accepted), FTK_OK);
        CHECK(accepted && fabs(p.x - (x0 + 0.05)) < 1e-15 && fabs(p.y - (y0 - 0.05)) < 1e-15);
        CHECK(fabs(p.speed - (2.0 + 0.2 * 0.1 / 0.1)) < 1e-14);
    }
    /* beyond the gate: rejected */
    {
        const ftk_position_estimate before = p;
        CHECK_STATUS(ftk_position_correct(&p, p.x + 0.8, p.y + 0.8, p.x, p.y, 0.0, 0.1, &accepted), FTK_OK);
        CHECK(!accepted && memcmp(&before, &p, sizeof p) == 0);
    }
    CHECK_STATUS(ftk_position_correct(&p, NAN, 0, 0, 0, 0, 0.1, &accepted), FTK_ERR_NONFINITE);
    CHECK_STATUS(ftk_position_predict(NULL, 1, 0, 0.1), FTK_ERR_NULL);
}

int main(void)
{
    test_wrap();
    test_ekf();
    test_complementary();
    test_position();
    return ftk_test_finish("test_ftk_estimators");
}
