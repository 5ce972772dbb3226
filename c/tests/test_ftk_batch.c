/*
 * Unit tests of ftk_batch.c: many robots on threads give each robot's ftk_simulate results
 * bit for bit, whatever the number of threads; bad robots fail alone. Built twice: with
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

int main(void)
{
    test_batch();
    return ftk_test_finish("test_ftk_batch");
}
