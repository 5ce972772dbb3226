/*
 * ftk_peers_api.h - the reference-pose trackers that flatrack compares with the flatness tracker, in C
 * (host code: src/ftk_peers.c, which the controller firmware does not link):
 *
 *   - Kanayama et al. 1990          (flatrack.control.kanayama.KanayamaController)
 *   - Ramsete                       (flatrack.control.ramsete.RamseteController)
 *   - exact feedforward linearization (flatrack.control.feedforward.FeedforwardController)
 *   - pure pursuit                  (flatrack.control.pure_pursuit.PurePursuitController)
 *   - the LTV unicycle LQR, its gain table computed by the caller
 *                                   (flatrack.control.ltv_lqr.LTVUnicycleController)
 *   - the rollouts and weighted update of MPPI (flatrack.control.mppi.MPPIController; src/ftk_mppi.c)
 *
 * Each step is the Python controller's step operation for operation: the reference pose of
 * flatrack.control.common.ReferenceSampler (heading unwrapped from step to step, reversed at cusps
 * in bidirectional mode), the law, then the limits the Python peer applies (the pose trackers:
 * flatrack.control.common.limit_command; the exact feedforward: the flatness tracker's inner-loop
 * limits, ftk_limit_speed_state). The conventions are those of ftk_controller_api.h (SI units,
 * world frame, CCW positive, no allocation, no I/O, no global state). Valid C99 and C++.
 */
#ifndef FTK_PEERS_API_H
#define FTK_PEERS_API_H

#include "ftk_controller_api.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Which peer law an ftk_peer_config selects. */
typedef enum ftk_peer_kind {
    FTK_PEER_KANAYAMA = 0,     /**< Kanayama's Lyapunov tracker (k_x, k_y, k_th) */
    FTK_PEER_RAMSETE = 1,      /**< Ramsete (b, zeta) */
    FTK_PEER_FEEDFORWARD = 2,  /**< exact feedforward linearization with a speed state, the PD gains
                                    ftk_config.kp and kd (> 0; ki is not used) */
    FTK_PEER_PURE_PURSUIT = 3, /**< pure pursuit of a look-ahead goal point */
    FTK_PEER_LTV_LQR = 4       /**< LTV unicycle LQR, gains scheduled on v_r through lqr_gains */
} ftk_peer_kind;

/** Most goal candidates of pure pursuit (ftk_peer_config.samples). */
#define FTK_PEER_MAX_SAMPLES 256

/** Most entries of the LTV LQR's gain table (ftk_peer_config.lqr_count;
 *  flatrack.core.limits.MAX_GAIN_TABLE). */
#define FTK_PEER_MAX_TABLE 20000

/** Speed (m/s) at or below which the reference heading is held (flatrack.control.common.SPEED_EPS). */
#define FTK_PEER_SPEED_EPS 1e-6

/**
 * A peer's parameters (constant during a run). Only the fields of the selected kind are read;
 * ftk_peer_config_default fills every field with the Python controller's published defaults.
 */
typedef struct ftk_peer_config {
    ftk_peer_kind kind;       /**< the law */
    ftk_real dt;              /**< loop period, s, > 0: the elapsed time of a first step */
    /* Kanayama */
    ftk_real k_x;             /**< along-track gain K_x, 1/s, > 0 */
    ftk_real k_y;             /**< cross-track gain K_y, 1/m^2, > 0 */
    ftk_real k_th;            /**< heading gain K_th, 1/m, > 0 */
    /* Ramsete */
    ftk_real b;               /**< aggressiveness b, rad^2/m^2, > 0 */
    ftk_real zeta;            /**< damping zeta, 1/rad, > 0 */
    /* pure pursuit */
    int lookahead_by_time;    /**< nonzero: the goal is p_r(t + lookahead_time) ("time"); 0: by distance */
    ftk_real lookahead_time;  /**< look-ahead time, s, > 0 */
    ftk_real min_lookahead;   /**< shortest look-ahead distance, m, > 0 */
    ftk_real max_lookahead;   /**< longest look-ahead distance, m, >= min_lookahead */
    ftk_real k_along;         /**< gain of the along-track error on the speed, 1/s, > 0 */
    int samples;              /**< goal candidates on the look-ahead arc, 1..FTK_PEER_MAX_SAMPLES */
    ftk_real rotate_min_angle; /**< goal angle off the driving direction beyond which the robot turns on the spot, rad, > 0 */
    ftk_real rotate_omega;    /**< turn rate of the turn on the spot, rad/s, > 0 */
    /* LTV LQR */
    /** lqr_count gains K (2 x 3, row-major: rows v, omega; columns e_x, e_y, e_th; units 1/s, 1/s,
     *  m/(s rad) and rad/(s m), rad/(s m), 1/s) at the reference speeds (lqr_index0 + i) lqr_step,
     *  i = 0..lqr_count-1; not copied */
    const ftk_real *lqr_gains;
    size_t lqr_count;         /**< entries of lqr_gains (each 6 reals), 1..FTK_PEER_MAX_TABLE */
    long lqr_index0;          /**< table index of the first entry (its speed is lqr_index0 lqr_step) */
    ftk_real lqr_step;        /**< speed step of the table, m/s, > 0 */
} ftk_peer_config;

/** Mutable state of a peer (initialise with ftk_peer_reset; treat as read-only). */
typedef struct ftk_peer_state {
    ftk_real v;               /**< previous speed command, m/s (the initial speed before the first step) */
    ftk_real u;               /**< speed state of the exact feedforward, m/s */
    ftk_real u_dot;           /**< rate of that speed state after the previous step, m/s^2 */
    ftk_real t_last;          /**< time of the previous step, s (valid if has_last) */
    int has_last;             /**< nonzero once a step was taken since the reset */
    ftk_real ref_direction;   /**< direction of p_r' at the previous step, rad (valid if has_ref) */
    int ref_reverse;          /**< nonzero if the reference was driven backwards at the previous step */
    ftk_real ref_theta;       /**< reference heading of the previous step, rad, continuous */
    int has_ref;              /**< nonzero once a reference pose was committed */
} ftk_peer_state;

/** The reference pose at one time (flatrack.control.common.ReferencePose, one sample). */
typedef struct ftk_peer_pose {
    ftk_real x;               /**< position, m, world frame */
    ftk_real y;               /**< position, m, world frame */
    ftk_real theta;           /**< heading, rad, continuous with the previous step */
    ftk_real v;               /**< speed along theta, m/s (negative: driven backwards) */
    ftk_real omega;           /**< turn rate, rad/s, CCW positive */
    ftk_real a;               /**< rate of v, m/s^2 */
    ftk_real direction;       /**< direction of p_r', rad */
    int reverse;              /**< nonzero if driven backwards */
} ftk_peer_pose;

/** Fill pcfg with the Python controller's defaults for kind and the loop period dt (s).
 *  @return FTK_OK; FTK_ERR_NULL; FTK_ERR_RANGE for an unknown kind (pcfg then holds Kanayama's). */
ftk_status ftk_peer_config_default(ftk_peer_config *pcfg, ftk_peer_kind kind, ftk_real dt);

/** Check a peer configuration (the fields of its kind: finite and in range; FTK_ERR_RANGE otherwise).
 *  The exact feedforward's gains are those of the ftk_config it runs with: ftk_peer_reset and
 *  ftk_peer_step refuse kp <= 0 or kd <= 0 there (FTK_ERR_RANGE; the error dynamics must be Hurwitz). */
ftk_status ftk_peer_config_check(const ftk_peer_config *pcfg);

/** Start over with the previous speed command u0 (m/s, clamped to the speed range of cfg's direction
 *  rule; PoseTracker.reset). On an error state is unchanged. */
ftk_status ftk_peer_reset(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state, ftk_real u0);

/**
 * The times (s) of pure pursuit's goal candidates at a step at t (s) with the reference speed |v_r|
 * speed (m/s): t + lookahead_time ("time", *n = 1) or t + h k / samples, k = 1..samples, h the look-ahead
 * horizon (*n = samples). times must hold FTK_PEER_MAX_SAMPLES values.
 */
ftk_status ftk_peer_goal_times(const ftk_peer_config *pcfg, ftk_real t, ftk_real speed, ftk_real *times, size_t *n);

/**
 * One step of a peer at time t (s) from the measurement (pose; the measured velocity is used by the
 * exact feedforward only), the reference at t (ref: p_r, p_r', p_r''; velocity and acceleration 0
 * after the end of the reference's span) and, for pure pursuit, n_goals goal candidates goals[2 k],
 * goals[2 k + 1] (world positions, m) at the times of ftk_peer_goal_times (NULL and 0 otherwise).
 * ended nonzero: the step is after the end of the reference's span; with cfg->at_end = FTK_AT_END_STOP
 * the command is then (0, 0) through the limits. The command's e_x, e_y are p - p_r (m), a_x, a_y the
 * outer-loop acceleration (m/s^2, the exact feedforward; 0 otherwise). pose_out (may be NULL) receives
 * the reference pose. On an error cmd holds the zero command (limits = FTK_LIMIT_HELD) and the state
 * is unchanged.
 * @return FTK_OK; FTK_FALLBACK (a non-finite law: the speed held, no turn); FTK_ERR_TIME (t before
 *         the previous step); FTK_ERR_RANGE (a reference speed outside the LQR table, a bad goal count);
 *         FTK_ERR_NULL, FTK_ERR_NONFINITE for bad inputs (a step checks the LQR table entries it reads;
 *         ftk_peer_reset and ftk_peer_config_check scan the whole table).
 */
ftk_status ftk_peer_step(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state, ftk_real t,
                         const ftk_measurement *meas, const ftk_reference_point *ref, int ended,
                         const ftk_real *goals, size_t n_goals, ftk_command *cmd, ftk_peer_pose *pose_out);

/**
 * ftk_peer_step with the reference (and the goal candidates) evaluated from traj: a piecewise reference
 * is evaluated on its span (times clamped to it, velocity and acceleration 0 after its end, refused
 * with FTK_ERR_TIME before its start), as flatrack.control.common.ReferenceSampler does.
 */
ftk_status ftk_peer_step_trajectory(const ftk_config *cfg, const ftk_peer_config *pcfg, ftk_peer_state *state,
                                    const ftk_trajectory *traj, ftk_real t, const ftk_measurement *meas,
                                    ftk_command *cmd, ftk_peer_pose *pose_out);

/**
 * A sampled closed-loop run of a peer on the kinematic unicycle (flatrack.simulation.sampled: the
 * command's wheel speeds held over each period, their body speeds integrated by RK4 with
 * `substeps` steps per period, ftk_kinematics.h): from the pose (x0, y0, theta0) (m, m, rad) and speed
 * command u0 (m/s) at t0 (s), n_steps control steps of pcfg->dt seconds. Row k of rows
 * (FTK_PEER_SIM_COLUMNS reals) is the state at t0 + k dt and the command computed there: t (s), x, y (m),
 * theta (rad), the speed state after the step (m/s; the previous command for the pose trackers), v (m/s),
 * omega (rad/s), a_t, a_x, a_y (m/s^2), the FTK_LIMIT_* bits, near_singular and reference_ended (0 or 1).
 * @return the first status < 0 of a step (rows before it are written), FTK_ERR_OVERFLOW if the pose
 *         overflows, FTK_ERR_RANGE for substeps < 1, else FTK_OK.
 */
ftk_status ftk_peer_simulate(const ftk_config *cfg, const ftk_peer_config *pcfg, const ftk_trajectory *traj,
                             ftk_real t0, ftk_real x0, ftk_real y0, ftk_real theta0, ftk_real u0, size_t n_steps,
                             int substeps, ftk_real *rows);

/** Columns of a row of ftk_peer_simulate. */
#define FTK_PEER_SIM_COLUMNS 13

/* ------------------------------------------------------------------ MPPI rollouts (src/ftk_mppi.c) */

/**
 * The sampling controller's parameters (flatrack.control.mppi.MPPIController's options): `samples`
 * control sequences of `horizon` steps of `step` seconds are rolled out on the unicycle (midpoint
 * rule) from the measured pose; each sequence costs
 *   S = sum_k q0 (x_k - x_r,k)^2 + q1 (y_k - y_r,k)^2 + q2 wrap(th_k - th_r,k)^2       (k = 1..N)
 *     + sum_k r0 (v_k - v_r,k)^2 + r1 (w_k - w_r,k)^2 + gamma (U_k - u_r,k)' Sigma^-1 eps_k   (k = 0..N-1)
 * with Sigma = diag(v_std^2, omega_std^2).
 */
typedef struct ftk_mppi_config {
    size_t samples;           /**< sampled sequences K, >= 1 */
    size_t horizon;           /**< steps per sequence N, >= 1 */
    ftk_real step;            /**< model step h, s, > 0 */
    ftk_real temperature;     /**< softmin temperature, > 0 (units of the cost) */
    ftk_real gamma;           /**< control-cost weight, >= 0 */
    ftk_real v_std;           /**< speed noise, m/s, > 0 */
    ftk_real omega_std;       /**< turn-rate noise, rad/s, > 0 */
    ftk_real q[3];            /**< state weights (x, y: 1/m^2; heading: 1/rad^2), >= 0 */
    ftk_real r[2];            /**< control weights (s^2/m^2, s^2/rad^2), >= 0 */
} ftk_mppi_config;

/** Most rollout steps (samples x horizon) of one iteration (flatrack.core.limits.MAX_MPPI_ROLLOUT_STEPS,
 *  which bounds samples x horizon x iterations of a control step). */
#define FTK_MAX_MPPI_ROLLOUT_STEPS 5000000

/** Reals of ftk_mppi_iterate's workspace per step of the horizon, and for a horizon of n steps. */
#define FTK_MPPI_WORK_PER_STEP 4
#define FTK_MPPI_WORK(n) (FTK_MPPI_WORK_PER_STEP * (size_t)(n))

/** FTK_OK for a valid ftk_mppi_config (the ranges above, finite numbers, samples x horizon at most
 *  FTK_MAX_MPPI_ROLLOUT_STEPS), else FTK_ERR_NULL or FTK_ERR_RANGE. */
ftk_status ftk_mppi_config_check(const ftk_mppi_config *mcfg);

/**
 * A control sequence within the robot's limits, in place (MPPIController._clip): the speed bounds of
 * cfg (ftk_u_bounds) and +-omega_max, then, when a_max is finite, the change of speed bounded along
 * the sequence (a_max dt from v_prev for the first step, a_max h between steps), then the wheel
 * scaling of each step (ftk_limit_speed_state's). u: horizon rows (v m/s, omega rad/s).
 */
ftk_status ftk_mppi_clip(const ftk_config *cfg, const ftk_mppi_config *mcfg, ftk_real v_prev, ftk_real dt,
                         ftk_real *u);

/**
 * One MPPI iteration (MPPIController._optimise's loop body) on caller-provided memory: each sample i
 * is the clipped sequence U + noise_i (v_std, omega_std), rolled out from pose (x, y, theta) (m, m,
 * rad); its cost goes to costs[i]; the nominal sequence plan (horizon rows (v, omega), clipped, in and
 * out) moves to the clipped U + sum_i w_i eps_i, w_i = exp(-(S_i - min S) / temperature) / sum,
 * eps_i = sample i's controls - U.
 *
 * @param pose    3 reals: the measured pose (world frame)
 * @param v_prev  previous speed command, m/s (the first step's a_max bound)
 * @param dt      time since the previous command, s, > 0
 * @param ref     5 x (horizon + 1) reals, row by row: the reference's x, y (m), theta (rad, continuous
 *                with the measured heading), v (m/s), omega (rad/s) at t + k h, k = 0..horizon
 * @param samples samples x horizon x 2 reals: in, standard normal noise (speed, turn rate of each
 *                step); out, each sample's clipped controls (m/s, rad/s)
 * @param plan    horizon x 2 reals, in and out
 * @param costs   samples reals, out
 * @param work    FTK_MPPI_WORK(horizon) reals of workspace
 * @return FTK_ERR_NULL, FTK_ERR_RANGE (a bad configuration, dt), FTK_ERR_NONFINITE (a non-finite
 *         pose or cost; plan unchanged), else FTK_OK.
 */
ftk_status ftk_mppi_iterate(const ftk_config *cfg, const ftk_mppi_config *mcfg, const ftk_real *pose,
                            ftk_real v_prev, ftk_real dt, const ftk_real *ref, ftk_real *samples, ftk_real *plan,
                            ftk_real *costs, ftk_real *work);

#ifdef __cplusplus
}
#endif

#endif /* FTK_PEERS_API_H */
