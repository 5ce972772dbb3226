/*
 * The sampling controller's rollouts (ftk_mppi_*): a one-step cost computed by hand, the clip's limits,
 * a single sample taking the whole weight, a closed loop that reaches a circle from an initial error,
 * and the refusals. Equality with the numpy implementation is checked by tests/test_mppi_c.py.
 */
#include "ftk_test.h"
#include "ftk_peers_api.h"

#define HORIZON 20
#define SAMPLES 200

static ftk_mppi_config mppi_config(size_t samples, size_t horizon)
{
    ftk_mppi_config m;
    m.samples = samples;
    m.horizon = horizon;
    m.step = 0.05;
    m.temperature = 0.3;
    m.gamma = 0.015;
    m.v_std = 0.2;
    m.omega_std = 0.4;
    m.q[0] = 1.0;
    m.q[1] = 1.0;
    m.q[2] = 0.5;
    m.r[0] = 0.5;
    m.r[1] = 0.05;
    return m;
}

/* Standard normal numbers (Box-Muller on a 64-bit linear congruential generator): test noise only. */
static unsigned long long lcg_state = 12345u;
static double uniform01(void)
{
    lcg_state = lcg_state * 6364136223846793005ull + 1442695040888963407ull;
    return ((double)(lcg_state >> 11) + 0.5) / 9007199254740992.0;
}
static double normal(void)
{
    return sqrt(-2.0 * log(uniform01())) * cos(6.283185307179586 * uniform01());
}

/* One step (N = 1) from the origin heading along x at (v, omega) = (1, 0) for h = 0.1 s: x = 0.1, y = 0,
 * theta = 0 after it; against the reference (0.2, 0.1, 0.3) the cost is q0 0.1^2 + q1 0.1^2 + q2 0.3^2
 * + r0 (1 - 0.8)^2 + r1 (0 - 0.5)^2 + gamma sum (U - u_r) Sigma^-1 eps, eps = 0 here (zero noise). */
static void test_cost_by_hand(void)
{
    ftk_config cfg = ftk_test_config();
    ftk_mppi_config m = mppi_config(1, 1);
    const ftk_real pose[3] = {0.0, 0.0, 0.0};
    /* rows x, y, theta, v, omega at k = 0, 1 */
    const ftk_real ref[10] = {0.0, 0.2, 0.0, 0.1, 0.0, 0.3, 0.8, 0.8, 0.5, 0.5};
    ftk_real noise[2] = {0.0, 0.0};
    ftk_real plan[2] = {1.0, 0.0}, cost, work[FTK_MPPI_WORK(1)];
    double expected;
    m.step = 0.1;
    CHECK_STATUS(ftk_mppi_iterate(&cfg, &m, pose, 1.0, 0.02, ref, noise, plan, &cost, work), FTK_OK);
    expected = 1.0 * 0.01 + 1.0 * 0.01 + 0.5 * 0.09 + 0.5 * 0.04 + 0.05 * 0.25;
    CHECK(fabs(cost - expected) < 1e-15);
    /* one sample takes the whole weight: the plan becomes its (noise-free) controls, which the
     * samples' buffer returns */
    CHECK(plan[0] == 1.0 && plan[1] == 0.0 && noise[0] == 1.0 && noise[1] == 0.0);
}

static void test_clip(void)
{
    const ftk_config cfg = ftk_test_limited_config();
    const ftk_mppi_config m = mppi_config(1, 3);
    /* speed 2 m/s over v_max; a_max 1.5 m/s^2 from v_prev = 0.5 over dt = 0.02 s, then h = 0.05 s */
    ftk_real u[6] = {2.0, 0.0, 2.0, 10.0, -1.0, 0.0};
    CHECK_STATUS(ftk_mppi_clip(&cfg, &m, 0.5, 0.02, u), FTK_OK);
    CHECK(fabs(u[0] - 0.53) < 1e-15);
    /* step 2: 0.53 + 0.075 = 0.605 m/s at omega = 3 (clipped from 10): wheels (0.605 +- 0.39) / 0.05 =
     * 19.9 rad/s, within 25 */
    CHECK(fabs(u[2] - 0.605) < 1e-15 && u[3] == 3.0);
    /* step 3: forward mode, v >= 0; then a_max from 0.605: 0.53 m/s */
    CHECK(fabs(u[4] - 0.53) < 1e-15 && u[5] == 0.0);
    {
        /* the wheel limit scales (v, omega) together: 1 m/s at 3 rad/s is (1 + 0.39) / 0.05 = 27.8 rad/s */
        ftk_config fast = cfg;
        const ftk_mppi_config one = mppi_config(1, 1);
        ftk_real w[2] = {1.0, 3.0};
        fast.limits.a_max = (ftk_real)INFINITY;
        CHECK_STATUS(ftk_mppi_clip(&fast, &one, 1.0, 0.02, w), FTK_OK);
        CHECK(fabs((w[0] + 0.13 * w[1]) / 0.05 - 25.0) < 1e-12 && fabs(w[1] / w[0] - 3.0) < 1e-12);
    }
}

/* The reference pose of the circle (radius 1 m, 0.5 m/s, CCW from (1, 0)) at t: x, y, theta, v, omega. */
static void circle_pose(ftk_real t, ftk_real *p)
{
    const ftk_real phase = 0.5 * t;
    p[0] = cos(phase);
    p[1] = sin(phase);
    p[2] = phase + 1.5707963267948966;
    p[3] = 0.5;
    p[4] = 0.5;
}

/* MPPI closes the loop on the unicycle (ftk_unicycle_rk4, dt = h = 0.05 s, the plan shifted by one
 * step): from 0.3 m off the circle and 0.4 rad off its heading it comes within 0.05 m of it. */
static void test_reaches_reference(void)
{
    static ftk_real noise[SAMPLES * HORIZON * 2];
    const ftk_config cfg = ftk_test_limited_config();
    const ftk_mppi_config m = mppi_config(SAMPLES, HORIZON);
    ftk_real pose[3] = {1.3, 0.0, 1.5707963267948966 + 0.4};
    ftk_real plan[2 * HORIZON], ref[5 * (HORIZON + 1)], costs[SAMPLES], work[FTK_MPPI_WORK(HORIZON)];
    ftk_real v_prev = 0.0, worst_late = 0.0;
    size_t step, k, i;
    for (k = 0; k < HORIZON; ++k) {
        plan[2 * k] = 0.5;
        plan[2 * k + 1] = 0.5;
    }
    for (step = 0; step < 400; ++step) {
        const ftk_real t = 0.05 * (ftk_real)step;
        ftk_real here[5], e;
        for (k = 0; k <= HORIZON; ++k) {
            circle_pose(t + 0.05 * (ftk_real)k, here);
            for (i = 0; i < 5; ++i) {
                ref[i * (HORIZON + 1) + k] = here[i];
            }
        }
        for (i = 0; i < SAMPLES * HORIZON * 2; ++i) {
            noise[i] = normal();
        }
        CHECK_STATUS(ftk_mppi_clip(&cfg, &m, v_prev, 0.05, plan), FTK_OK);
        CHECK_STATUS(ftk_mppi_iterate(&cfg, &m, pose, v_prev, 0.05, ref, noise, plan, costs, work), FTK_OK);
        CHECK(plan[0] <= cfg.limits.v_max && fabs(plan[0] - v_prev) <= cfg.limits.a_max * 0.05 + 1e-12);
        v_prev = plan[0];
        CHECK_STATUS(ftk_unicycle_rk4(pose, plan[0], plan[1], 0.05, 4), FTK_OK);
        for (k = 0; k + 1 < HORIZON; ++k) {
            plan[2 * k] = plan[2 * k + 2];
            plan[2 * k + 1] = plan[2 * k + 3];
        }
        e = hypot(pose[0] - cos(0.5 * (t + 0.05)), pose[1] - sin(0.5 * (t + 0.05)));
        if (step >= 300) {
            worst_late = e > worst_late ? e : worst_late;
        }
    }
    printf("mppi: largest error over the last 5 s %.3g m (from 0.3 m)\n", worst_late);
    CHECK(worst_late < 0.05);
}

static void test_refusals(void)
{
    const ftk_config cfg = ftk_test_limited_config();
    ftk_mppi_config m = mppi_config(1, 1);
    ftk_real pose[3] = {0.0, 0.0, 0.0}, ref[10] = {0}, noise[2] = {0}, plan[2] = {0}, cost, work[FTK_MPPI_WORK(1)];
    CHECK_STATUS(ftk_mppi_iterate(&cfg, &m, pose, 0.0, 0.02, ref, noise, plan, &cost, work), FTK_OK);
    CHECK_STATUS(ftk_mppi_iterate(NULL, &m, pose, 0.0, 0.02, ref, noise, plan, &cost, work), FTK_ERR_NULL);
    CHECK_STATUS(ftk_mppi_iterate(&cfg, &m, pose, 0.0, 0.02, ref, noise, plan, &cost, NULL), FTK_ERR_NULL);
    CHECK_STATUS(ftk_mppi_iterate(&cfg, &m, pose, 0.0, 0.0, ref, noise, plan, &cost, work), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_mppi_clip(&cfg, &m, 0.0, 0.02, NULL), FTK_ERR_NULL);
    pose[2] = (ftk_real)NAN;
    plan[0] = 0.25;
    CHECK_STATUS(ftk_mppi_iterate(&cfg, &m, pose, 0.0, 0.02, ref, noise, plan, &cost, work), FTK_ERR_NONFINITE);
    CHECK(plan[0] == 0.25);
    pose[2] = 0;
    m.temperature = 0;
    CHECK_STATUS(ftk_mppi_config_check(&m), FTK_ERR_RANGE);
    m = mppi_config(0, 1);
    CHECK_STATUS(ftk_mppi_config_check(&m), FTK_ERR_RANGE);
    m = mppi_config(FTK_MAX_MPPI_ROLLOUT_STEPS / 4, 4);
    CHECK_STATUS(ftk_mppi_config_check(&m), FTK_OK);
    m.samples += 1;
    CHECK_STATUS(ftk_mppi_config_check(&m), FTK_ERR_RANGE);
    m = mppi_config(((size_t)-1) / 2, 4);
    CHECK_STATUS(ftk_mppi_config_check(&m), FTK_ERR_RANGE);
    m = mppi_config(1, 1);
    m.q[2] = -1;
    CHECK_STATUS(ftk_mppi_config_check(&m), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_mppi_config_check(NULL), FTK_ERR_NULL);
}

int main(void)
{
    test_cost_by_hand();
    test_clip();
    test_reaches_reference();
    test_refusals();
    return ftk_test_finish("test_ftk_mppi");
}
