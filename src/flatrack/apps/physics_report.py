"""The gap between the kinematic model and a physics engine, measured on the paper's cases.

Each paper case (controller A) is scaled to a shipped robot's limits
(:func:`scaled_case`: slowed down in time until its peak turn rate is a
fraction of the robot's and needs at most half that fraction of the wheel
speed, then shrunk in space until its peak speed and wheel speed are within
the fraction too; the gains are slowed with it, so the error dynamics keep their
shape in scaled time) and run sampled at 100 Hz on two plants: the kinematic
unicycle with the robot's published geometry, and the robot's MJCF on MuJoCo.
Both are run with the controller told the right wheel radius and a 5 % too
large one. :func:`physics_gap` returns the rows, :func:`paper_section` the
report section "On a physics engine" of ``flatrack paper``, and
``python -m flatrack.apps.physics_report`` prints the full table of
``docs/physics.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from flatrack.core.gains import Gains
from flatrack.core.law import Limits
from flatrack.core.robot import ROBOT_PRESETS, DifferentialDrive
from flatrack.core.trajectories import Trajectory
from flatrack.simulation.scenario import InitialState, SimulationSettings

__all__ = ["ScaledTrajectory", "RobotLimits", "ROBOT_FIGURES", "scaled_case", "physics_gap", "gap_table",
           "paper_section", "REPORT_CASES"]

#: Paper cases of the report section (one, to keep `flatrack paper` fast; all six are in docs/physics.md).
REPORT_CASES = (4,)
#: Share of each robot limit the scaled reference may use at its peak.
LIMIT_FRACTION = 0.8


class ScaledTrajectory(Trajectory):
    """``c p(t / k)``: a reference shrunk by ``c`` in space and slowed ``k`` times (k >= 1)."""

    def __init__(self, base: Trajectory, space: float, time: float):
        self.base, self.space, self.time = base, float(space), float(time)
        self.name = f"{base.name}, scaled x{self.space:.3g} in space, x{self.time:.3g} in time"
        self.max_order = base.max_order
        self.t_span = None if base.t_span is None else (base.t_span[0] * self.time, base.t_span[1] * self.time)
        self._factors: dict = {}

    def _derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        out = self.base.derivatives(t / self.time, order)
        key = (order, out.ndim)
        factors = self._factors.get(key)
        if factors is None:
            # c k^-j for derivative j, shaped to broadcast over the samples (a run asks every step).
            factors = self._factors[key] = (self.space * self.time ** -np.arange(order + 1, dtype=float)).reshape(
                (-1,) + (1,) * (out.ndim - 1))
        return out * factors


@dataclass(frozen=True)
class RobotLimits:
    """A shipped robot's published geometry and limits (m, m/s, rad/s; wheel speed: the motor's no-load speed)."""

    name: str
    wheel_radius: float
    track_width: float
    v_max: float
    omega_max: float
    wheel_speed_max: float


#: The figures of the shipped robots: their robot presets (flatrack.core.robot.ROBOT_PRESETS).
ROBOT_FIGURES = {name: RobotLimits(name, p.wheel_radius, p.track_width, p.v_max, p.omega_max, p.wheel_speed_max)
                 for name, p in ((n, ROBOT_PRESETS[n]) for n in ("turtlebot3_burger", "stretch2_base"))}


def _peaks(traj: Trajectory, duration: float) -> tuple[float, float]:
    t = np.linspace(0.0, duration, 4001)
    d = traj.derivatives(t, 2)
    speed = np.hypot(d[1, 0], d[1, 1])
    turn = np.abs(d[1, 0] * d[2, 1] - d[1, 1] * d[2, 0]) / np.maximum(speed ** 2, 1e-12)
    return float(np.max(speed)), float(np.max(turn))


def scaled_case(scenario, robot: str, *, radius_error: float = 0.0, plant=None, fraction: float = LIMIT_FRACTION):
    """The scenario scaled to ``robot``'s limits, sampled at 100 Hz on ``plant`` (None: kinematic).

    ``radius_error`` makes the controller's wheel radius ``(1 + radius_error)`` times the
    robot's published one. The controller gets the robot's speed, turn-rate and wheel-speed limits.
    """
    lim = ROBOT_FIGURES[robot]
    speed, turn = _peaks(scenario.trajectory, scenario.simulation.duration)
    # Slow enough that turning alone needs at most half the wheel-speed budget.
    k = max(1.0, turn / (fraction * lim.omega_max), turn * lim.track_width / (fraction * lim.wheel_speed_max *
                                                                              lim.wheel_radius))
    # Peak speed and peak wheel speed (taken at the peak turn rate, a bound) within the fraction.
    c = min(fraction * lim.v_max * k / speed,
            (fraction * lim.wheel_speed_max * lim.wheel_radius * k - 0.5 * turn * lim.track_width) / speed)
    if not c > 0:
        raise ValueError(f"{scenario.name}: cannot be scaled to {robot}'s wheel-speed limit")
    g = scenario.controller.gains
    ini = scenario.initial
    robot_model = DifferentialDrive(lim.wheel_radius * (1.0 + radius_error), lim.track_width)
    controller = replace(scenario.controller, gains=Gains(g.kp / k ** 2, g.kd / k, g.ki / k ** 3), robot=robot_model,
                         limits=Limits(v_max=lim.v_max, omega_max=lim.omega_max, wheel_speed_max=lim.wheel_speed_max))
    return scenario.replace(
        name=f"{scenario.name} on {robot}", trajectory=ScaledTrajectory(scenario.trajectory, c, k),
        initial=InitialState(c * ini.x, c * ini.y, ini.theta, c * ini.u / k), controller=controller,
        simulation=SimulationSettings(duration=scenario.simulation.duration * k, mode="sampled", rate_hz=100.0),
        plant=plant)


def _run(scenario, robot: str, radius_error: float, physics: bool, feedback: float = 0.0):
    from flatrack.simulation.mujoco_plant import MujocoPlantSpec  # noqa: PLC0415
    from flatrack.simulation.plants import KinematicUnicycle  # noqa: PLC0415
    from flatrack.simulation.sampled import simulate_sampled  # noqa: PLC0415

    spec = MujocoPlantSpec.shipped(robot) if physics else None
    sc = scaled_case(scenario, robot, radius_error=radius_error, plant=spec)
    if feedback:
        sc = sc.replace(controller=replace(sc.controller, wheel_speed_feedback=feedback))
    lim = ROBOT_FIGURES[robot]
    plant = None if physics else KinematicUnicycle(lim.wheel_radius, lim.track_width)
    return sc, simulate_sampled(sc, plant=plant)


def physics_gap(cases=REPORT_CASES, robots=tuple(ROBOT_FIGURES), radius_errors=(0.0, 0.05), say=None,
                feedback: float = 0.0) -> list[dict]:
    """Kinematic against MuJoCo on the scaled paper cases: one row per case, robot and radius error."""
    from flatrack.api import load_scenario  # noqa: PLC0415
    from flatrack.apps.paper_cases import PAPER_CASES, paper_scenario_path  # noqa: PLC0415

    rows = []
    for case in (c for c in PAPER_CASES if c.number in cases):
        base = load_scenario(paper_scenario_path(next(iter(case.files.values()))))
        for robot in robots:
            for err in radius_errors:
                if say:
                    say(f"physics engine: case {case.number} on {robot}, radius error {err:.0%}")
                sc, kin = _run(base, robot, err, False, feedback)
                _, phy = _run(base, robot, err, True, feedback)
                rows.append({"case": case.number, "title": case.title, "robot": robot, "radius_error": err,
                             "space": sc.trajectory.space, "time": sc.trajectory.time,
                             "duration_s": sc.simulation.duration, "kinematic": kin.metrics,
                             "mujoco": phy.metrics, "kinematic_result": kin, "mujoco_result": phy})
    return rows


def _mm(value) -> str:
    return "n/a" if value is None else f"{1000.0 * value:.3g}"


def gap_table(rows: list[dict]) -> list[str]:
    """Markdown table of :func:`physics_gap` rows (errors in mm)."""
    lines = ["| case | robot | scale (space, time) | r error | kinematic: RMS / steady [mm] | "
             "MuJoCo: RMS / steady [mm] | MuJoCo: max slip [mm/s], peak torque [N m], at limit [s] |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        k, p = r["kinematic"], r["mujoco"]
        lines.append(f"| {r['case']} {r['title']} | {r['robot']} | {r['space']:.3g}, {r['time']:.3g} | "
                     f"{r['radius_error']:.0%} | {_mm(k['rms_error_m'])} / {_mm(k['steady_state_mean_error_m'])} | "
                     f"{_mm(p['rms_error_m'])} / {_mm(p['steady_state_mean_error_m'])} | "
                     f"{1000 * p['physics_max_lateral_slip_m_s']:.3g}, {p['physics_max_wheel_torque_n_m']:.3g}, "
                     f"{p['physics_time_at_torque_limit_s']:.3g} |")
    return lines


def _figure(rows: list[dict], path: Path):
    from flatrack.apps.plotting import panel_row, plain_text, save_figure  # noqa: PLC0415

    robots = dict.fromkeys(r["robot"] for r in rows)
    fig, axes = panel_row((10, 3.6), len(robots), log_y=True)
    case = rows[0]["case"]
    for ax, robot in zip(axes, robots):
        for r in (r for r in rows if r["robot"] == robot and r["case"] == case):
            for plant, style in (("kinematic", "--"), ("mujoco", "-")):
                res = r[f"{plant}_result"]
                ax.semilogy(res.t, np.maximum(res.error_norm, 1e-7), style,
                            label=plain_text(f"{plant}, r error {r['radius_error']:.0%}"))
        ax.set_title(plain_text(f"case {case} on {robot}"))
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|e| [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def paper_section(figures: Path, say=None) -> str:
    """The report section "On a physics engine" (a few seconds: the cases of :data:`REPORT_CASES`)."""
    rows = physics_gap(say=say)
    figure = _figure(rows, Path(figures) / "physics_gap.png")
    lines = ["## On a physics engine", "",
             "The paper's cases (controller A) scaled to each shipped robot's limits (peak turn rate, speed "
             f"and wheel speed at most {LIMIT_FRACTION:.0%} of the robot's; the gains slowed with the time "
             "scale), sampled at 100 Hz, on the kinematic unicycle with the robot's published geometry and on "
             "its MJCF in MuJoCo (wheel contact and friction, caster, speed servos with the motors' torque-speed "
             "line, mass and inertia; 1 ms physics step). 'r error 5%': the controller's wheel radius is 5 % too "
             "large. Steady state: mean |e| over the last quarter. See docs/physics.md for all six cases and "
             "the modelling choices.", ""]
    lines += gap_table(rows)
    lines += ["", f"![physics_gap](figures/{Path(figure).name})", ""]
    return "\n".join(lines)


def main() -> None:  # pragma: no cover - documentation helper
    import argparse  # noqa: PLC0415

    parser = argparse.ArgumentParser(description="Print the kinematic-vs-MuJoCo table of docs/physics.md")
    parser.add_argument("--case", type=int, action="append", help="paper case (default: all six)")
    parser.add_argument("--feedback", type=float, default=0.0, help="wheel_speed_feedback of the controller")
    args = parser.parse_args()
    rows = physics_gap(cases=args.case or (1, 2, 3, 4, 5, 6), feedback=args.feedback)
    print("\n".join(gap_table(rows)))


if __name__ == "__main__":  # pragma: no cover
    main()
