/*
 * The peers of ftk_peers_api.h: each reaches a circle reference from an initial pose error in a
 * sampled closed loop under limits (ftk_peer_simulate), the limits bind and are flagged, and bad
 * inputs are refused. Equality with the Python peers is checked by tests/test_peers_c.py.
 */
#include "ftk_test.h"
#include "ftk_peers_api.h"

/* The LTV LQR gains (2 x 3, row-major) at 0.49, 0.50, 0.51 m/s for WPILib's tolerances and dt = 0.02 s,
 * from flatrack.control.ltv_lqr.lqr_gain (the C core does not solve Riccati equations). */
static const ftk_real LQR_TABLE[18] = {
    13.643505793500369, 0.0, 0.0, 0.0, 15.35974974667711, 3.996764281464374,
    13.643505793500369, 0.0, 0.0, 0.0, 15.353763394558772, 4.034180852891997,
    13.643505793500369, 0.0, 0.0, 0.0, 15.347835448625448, 4.07123236741229};

#define N_STEPS 1500 /* 30 s at 0.02 s */

static ftk_trajectory circle(void)
{
    ftk_trajectory traj;
    traj.kind = FTK_TRAJ_CIRCLE;
    traj.params.circle.cx = 0;
    traj.params.circle.cy = 0;
    traj.params.circle.radius = 1.0;
    traj.params.circle.speed = 0.5;
    traj.params.circle.phase = 0;
    return traj;
}

static ftk_peer_config peer(ftk_peer_kind kind)
{
    ftk_peer_config pcfg;
    CHECK_STATUS(ftk_peer_config_default(&pcfg, kind, 0.02), FTK_OK);
    if (kind == FTK_PEER_LTV_LQR) {
        pcfg.lqr_gains = LQR_TABLE;
        pcfg.lqr_count = 3;
        pcfg.lqr_index0 = 49;
        pcfg.lqr_step = 0.01;
    }
    return pcfg;
}

/* Largest position error (m) over the last 5 s of a run from (1.8, -0.5, pi/2 + 0.6) at rest, and the
 * OR of the limit bits over the run. */
static double reach(ftk_peer_kind kind, unsigned *limits)
{
    static ftk_real rows[N_STEPS * FTK_PEER_SIM_COLUMNS];
    const ftk_config cfg = ftk_test_limited_config();
    const ftk_trajectory traj = circle();
    const ftk_peer_config pcfg = peer(kind);
    double worst = 0;
    size_t k;
    *limits = 0;
    CHECK_STATUS(ftk_peer_simulate(&cfg, &pcfg, &traj, 0.0, 1.8, -0.5, 1.5707963267948966 + 0.6, 0.0, N_STEPS, 4,
                                   rows),
                 FTK_OK);
    for (k = 0; k < N_STEPS; ++k) {
        const ftk_real *row = rows + FTK_PEER_SIM_COLUMNS * k;
        ftk_reference_point ref;
        *limits |= (unsigned)row[10];
        CHECK_STATUS(ftk_reference_eval(&traj, row[0], &ref), FTK_OK);
        if (row[0] >= 25.0) {
            const double e = hypot(row[1] - ref.ref[0], row[2] - ref.ref[1]);
            worst = e > worst ? e : worst;
        }
        CHECK(fabs(row[5]) <= cfg.limits.v_max && fabs(row[6]) <= cfg.limits.omega_max);
    }
    return worst;
}

static void test_reaches_reference(void)
{
    /* Bounds (m): the trackers with an along-track term converge to the circle (the error decays
     * exponentially; 1e-3 m after 25 s from a 0.94 m initial error); pure pursuit too (its along-track
     * term keeps it on the time-indexed reference), within 1e-3 m. */
    static const struct {
        ftk_peer_kind kind;
        double bound;
        const char *name;
    } cases[] = {{FTK_PEER_KANAYAMA, 1e-3, "kanayama"},
                 {FTK_PEER_RAMSETE, 1e-3, "ramsete"},
                 {FTK_PEER_FEEDFORWARD, 1e-3, "feedforward"},
                 {FTK_PEER_LTV_LQR, 1e-3, "ltv_lqr"},
                 {FTK_PEER_PURE_PURSUIT, 1e-3, "pure_pursuit"}};
    size_t i;
    for (i = 0; i < sizeof cases / sizeof cases[0]; ++i) {
        unsigned limits;
        const double worst = reach(cases[i].kind, &limits);
        printf("%s: final error %.3g m, limits 0x%x\n", cases[i].name, worst, limits);
        CHECK(worst < cases[i].bound);
        /* the start at rest 0.94 m off: a limit binds on the way (the test covers the limited path) */
        CHECK(limits != 0);
    }
}

static void test_refusals(void)
{
    const ftk_config cfg = ftk_test_limited_config();
    const ftk_trajectory traj = circle();
    ftk_peer_config pcfg = peer(FTK_PEER_KANAYAMA);
    ftk_peer_state state;
    ftk_measurement m = {0.0, 0.0, 0.0, 0, 0.0, 0.0};
    ftk_command cmd;
    ftk_reference_point ref = {{1.0, 0.0, 0.0, 0.5, -0.25, 0.0}};
    ftk_real times[FTK_PEER_MAX_SAMPLES];
    size_t n;
    CHECK_STATUS(ftk_peer_reset(&cfg, &pcfg, &state, 0.0), FTK_OK);
    CHECK_STATUS(ftk_peer_step(&cfg, &pcfg, &state, 1.0, &m, &ref, 0, NULL, 0, &cmd, NULL), FTK_OK);
    CHECK_STATUS(ftk_peer_step(&cfg, &pcfg, &state, 0.5, &m, &ref, 0, NULL, 0, &cmd, NULL), FTK_ERR_TIME);
    CHECK(cmd.v == 0 && cmd.limits == FTK_LIMIT_HELD);
    m.x = (ftk_real)NAN;
    CHECK_STATUS(ftk_peer_step(&cfg, &pcfg, &state, 2.0, &m, &ref, 0, NULL, 0, &cmd, NULL), FTK_ERR_NONFINITE);
    m.x = 0;
    CHECK_STATUS(ftk_peer_step_trajectory(&cfg, &pcfg, &state, &traj, 2.0, &m, &cmd, NULL), FTK_OK);
    pcfg.k_x = -1;
    CHECK_STATUS(ftk_peer_step(&cfg, &pcfg, &state, 3.0, &m, &ref, 0, NULL, 0, &cmd, NULL), FTK_ERR_RANGE);
    /* pure pursuit needs its goal candidates */
    pcfg = peer(FTK_PEER_PURE_PURSUIT);
    CHECK_STATUS(ftk_peer_reset(&cfg, &pcfg, &state, 0.0), FTK_OK);
    CHECK_STATUS(ftk_peer_step(&cfg, &pcfg, &state, 0.0, &m, &ref, 0, NULL, 0, &cmd, NULL), FTK_ERR_RANGE);
    CHECK_STATUS(ftk_peer_goal_times(&pcfg, 0.0, 0.5, times, &n), FTK_OK);
    /* look-ahead 1.5 s * 0.5 m/s = 0.75 m (within [0.3, 0.9] m): horizon 2 * 0.75 / 0.5 = 3 s */
    CHECK(n == 40 && fabs(times[39] - 3.0) < 1e-12 && fabs(times[0] - 0.075) < 1e-12);
    /* the LQR's table: at most FTK_PEER_MAX_TABLE entries (flatrack.core.limits.MAX_GAIN_TABLE) */
    pcfg = peer(FTK_PEER_LTV_LQR);
    pcfg.lqr_count = (size_t)FTK_PEER_MAX_TABLE + 1;
    CHECK_STATUS(ftk_peer_config_check(&pcfg), FTK_ERR_RANGE);
    /* the LQR refuses a reference speed outside its table */
    pcfg = peer(FTK_PEER_LTV_LQR);
    CHECK_STATUS(ftk_peer_reset(&cfg, &pcfg, &state, 0.0), FTK_OK);
    ref.ref[3] = 2.0;
    CHECK_STATUS(ftk_peer_step(&cfg, &pcfg, &state, 0.0, &m, &ref, 0, NULL, 0, &cmd, NULL), FTK_ERR_RANGE);
    {
        /* a non-finite entry: ftk_peer_reset scans the table, a step the entries it reads */
        ftk_real table[18];
        size_t i;
        for (i = 0; i < 18; ++i) {
            table[i] = LQR_TABLE[i];
        }
        table[16] = (ftk_real)NAN;
        pcfg.lqr_gains = table;
        CHECK_STATUS(ftk_peer_reset(&cfg, &pcfg, &state, 0.0), FTK_ERR_NONFINITE);
        ref.ref[3] = 0.5; /* v_r = 0.5 m/s reads entry 1 only */
        CHECK_STATUS(ftk_peer_step(&cfg, &pcfg, &state, 0.0, &m, &ref, 0, NULL, 0, &cmd, NULL), FTK_OK);
        ref.ref[3] = 0.505; /* between entries 1 and 2 */
        CHECK_STATUS(ftk_peer_step(&cfg, &pcfg, &state, 0.02, &m, &ref, 0, NULL, 0, &cmd, NULL), FTK_ERR_NONFINITE);
        CHECK(cmd.limits == FTK_LIMIT_HELD && cmd.v == 0);
    }
    CHECK_STATUS(ftk_peer_config_default(&pcfg, (ftk_peer_kind)9, 0.02), FTK_ERR_RANGE);
    /* the exact feedforward needs Hurwitz gains in its ftk_config */
    {
        ftk_config bad = cfg;
        bad.kd = 0;
        pcfg = peer(FTK_PEER_FEEDFORWARD);
        CHECK_STATUS(ftk_peer_reset(&bad, &pcfg, &state, 0.0), FTK_ERR_RANGE);
    }
}

int main(void)
{
    test_reaches_reference();
    test_refusals();
    return ftk_test_finish("test_ftk_peers");
}
