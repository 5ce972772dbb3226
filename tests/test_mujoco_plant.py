"""The MuJoCo plant: sanity of the shipped models, determinism, the closed loop on physics.

Oracles: the published figures of the robots (typed here from their sources, not read from the
package), the rolling-without-slip kinematics ``v = r (w_l + w_r) / 2``,
``omega = r (w_r - w_l) / d``, rest, and the closed-form steady error of a loop whose drive
falls short of its command.
"""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

# Through the plant module, which picks the offscreen OpenGL platform before MuJoCo loads.
pytest.importorskip("flatrack.simulation.mujoco_plant")

from flatrack.core import trajectories as tr  # noqa: E402
from flatrack.core.gains import Gains  # noqa: E402
from flatrack.core.law import ControllerConfig, Limits  # noqa: E402
from flatrack.core.robot import DifferentialDrive  # noqa: E402
from flatrack.simulation.mujoco_plant import MujocoPlantSpec  # noqa: E402
from flatrack.simulation.plants import KinematicUnicycle  # noqa: E402
from flatrack.simulation.sampled import simulate_sampled  # noqa: E402
from flatrack.simulation.scenario import InitialState, Scenario, SimulationSettings  # noqa: E402

# Published figures: ROBOTIS turtlebot3_burger.urdf and the XL430-W250 e-Manual (12 V).
TB3_MASS = 8.2573504e-01 + 0.114 + 0.005 + 2 * 2.8498940e-02
TB3_RADIUS, TB3_WIDTH, TB3_TRACK = 0.033, 0.018, 0.160
TB3_STALL_N_M, TB3_NO_LOAD_RAD_S = 1.5, 61.0 * 2.0 * math.pi / 60.0
# MuJoCo Menagerie hello_robot_stretch/stretch.xml: base 15 kg, wheels 0.15 kg, laser 0.24 kg.
STRETCH_MASS = 15.0 + 2 * 0.15 + 0.24
STRETCH_RADIUS, STRETCH_TRACK = 0.0508, 2 * 0.17035


def _hold(plant, wl, wr, seconds, dt=0.01):
    state = None
    for _ in range(int(round(seconds / dt))):
        state = plant.advance(SimpleNamespace(wheel_left=wl, wheel_right=wr), dt)
    return state


@pytest.mark.parametrize("name", ["turtlebot3_burger", "stretch2_base"])
def test_at_rest_the_robot_stays_at_rest(name):
    plant = MujocoPlantSpec.shipped(name).make()
    plant.reset(1.0, -2.0, 0.7, 0.0, 0.0, dt=0.01, steps=500)
    state = _hold(plant, 0.0, 0.0, 5.0)
    assert math.hypot(state.x - 1.0, state.y + 2.0) < 1e-6
    assert abs(state.theta - 0.7) < 1e-6
    assert abs(state.wheel_angle_left) < 1e-6 and abs(state.wheel_angle_right) < 1e-6


@pytest.mark.parametrize("name,radius,track", [("turtlebot3_burger", TB3_RADIUS, TB3_TRACK),
                                               ("stretch2_base", STRETCH_RADIUS, STRETCH_TRACK)])
def test_constant_wheel_speeds_give_the_rolling_kinematics(name, radius, track):
    plant = MujocoPlantSpec.shipped(name).make()
    wl, wr = 3.0, 4.0
    plant.reset(0.0, 0.0, 0.0, wl, wr, dt=0.01, steps=300)
    state = _hold(plant, wl, wr, 3.0)
    assert state.v == pytest.approx(radius * (wl + wr) / 2, rel=0.01)
    assert state.omega == pytest.approx(radius * (wr - wl) / track, rel=0.01)
    # The servos settle on the commanded speeds.
    assert state.wheel_left == pytest.approx(wl, rel=0.01) and state.wheel_right == pytest.approx(wr, rel=0.01)


def test_turtlebot_model_has_the_published_figures():
    robot = MujocoPlantSpec.shipped("turtlebot3_burger").load()
    m = robot.model
    assert robot.mass == pytest.approx(TB3_MASS, rel=1e-9)
    for side, y in (("left", 0.5 * TB3_TRACK), ("right", -0.5 * TB3_TRACK)):
        body = m.body(f"wheel_{side}_link")
        assert body.mass[0] == pytest.approx(2.8498940e-02)
        assert np.allclose(body.pos, [0.0, y, 0.023])
        assert m.geom(f"wheel_{side}_contact").size[0] == pytest.approx(TB3_RADIUS)
        visual = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body.id and m.geom_type[g] == 5]
        assert 2 * m.geom_size[visual[0], 1] == pytest.approx(TB3_WIDTH)
        servo = m.actuator(f"wheel_{side}_servo")
        assert servo.forcerange[1] == pytest.approx(TB3_STALL_N_M)
        assert servo.ctrlrange[1] == pytest.approx(TB3_NO_LOAD_RAD_S, rel=1e-4)
        # Back-EMF damping makes the torque vanish at the no-load speed.
        joint = m.joint(f"wheel_{side}_joint")
        assert m.dof_damping[joint.dofadr[0]] * TB3_NO_LOAD_RAD_S == pytest.approx(TB3_STALL_N_M, rel=1e-3)
    assert m.body("base_scan").mass[0] == pytest.approx(0.114)
    assert robot.track_width == pytest.approx(TB3_TRACK, abs=1e-9)
    assert robot.rolling_radius == pytest.approx(TB3_RADIUS, rel=0.005)


def test_heavy_base_model_has_the_published_figures():
    robot = MujocoPlantSpec.shipped("stretch2_base").load()
    m = robot.model
    assert robot.mass == pytest.approx(STRETCH_MASS, rel=1e-9)
    assert 15.0 <= robot.mass <= 20.0
    assert robot.track_width == pytest.approx(STRETCH_TRACK, abs=1e-9)
    assert m.geom("left_wheel_contact").size[0] == pytest.approx(STRETCH_RADIUS)
    servo = m.actuator("left_wheel_servo")
    assert servo.forcerange[1] == pytest.approx(3.0)
    assert m.dof_damping[m.joint("joint_left_wheel").dofadr[0]] == pytest.approx(0.3)


def _circle_scenario(duration=12.0, **controller):
    traj = tr.circle((0.0, 0.5), 0.5, 0.15, -math.pi / 2)
    cfg = ControllerConfig(Gains.double_root(1.0), DifferentialDrive(TB3_RADIUS, TB3_TRACK),
                           limits=Limits(v_max=0.22, omega_max=2.84), **controller)
    return Scenario("circle", traj, InitialState(0.0, -0.1, 0.0, 0.15), cfg,
                    SimulationSettings(duration=duration, mode="sampled", rate_hz=100.0),
                    plant=MujocoPlantSpec.shipped("turtlebot3_burger"))


def test_turtlebot_tracks_a_circle_within_2_mm_after_10_s():
    result = simulate_sampled(_circle_scenario())
    assert result.error_norm[0] == pytest.approx(0.1)
    assert np.max(result.error_norm[result.t >= 10.0]) < 2e-3
    assert result.info["plant"] == "MujocoPlant"
    assert result.metrics["physics_max_wheel_torque_n_m"] <= TB3_STALL_N_M * 2


def test_same_scenario_twice_gives_identical_csv(tmp_path):
    scenario = _circle_scenario(duration=3.0)
    for name in ("a.csv", "b.csv"):
        simulate_sampled(scenario).write_csv(tmp_path / name)
    first = (tmp_path / "a.csv").read_bytes()
    assert first == (tmp_path / "b.csv").read_bytes()
    header = first.split(b"\n", 1)[0].decode()
    for column in ("lateral_slip", "wheel_torque_left", "torque_limited", "wheel_speed_error_right"):
        assert column in header


def test_batch_robot_moves_as_alone():
    spec = MujocoPlantSpec.shipped("turtlebot3_burger")
    alone = spec.make()
    alone.reset(0.2, 0.0, 0.1, 2.0, 3.0, dt=0.01, steps=100)
    one = _hold(alone, 2.0, 3.0, 1.0)
    batch = spec.make(robots=2)
    batch.reset(np.array([0.0, 0.2]), np.zeros(2), np.array([0.0, 0.1]), np.full(2, 2.0), np.full(2, 3.0),
                dt=0.01, steps=100)
    both = _hold(batch, np.array([1.0, 2.0]), np.array([1.0, 3.0]), 1.0)
    assert both.x[1] == one.x and both.y[1] == one.y and both.theta[1] == one.theta


class _ShortDrive(KinematicUnicycle):
    """A drive whose wheels turn ``keep`` times as fast as commanded (a servo under load)."""

    keep = 0.95

    def advance(self, command, dt):
        short = SimpleNamespace(wheel_left=self.keep * command.wheel_left, wheel_right=self.keep * command.wheel_right)
        return super().advance(short, dt)


@pytest.mark.parametrize("feedback", [0.0, 1.0])
def test_wheel_speed_feedback_removes_the_bias_of_a_short_drive(feedback):
    speed = 0.2
    gains = Gains.double_root(1.0)
    robot = DifferentialDrive(0.05, 0.26)
    cfg = ControllerConfig(gains, robot, wheel_speed_feedback=feedback)
    sc = Scenario("line", tr.polynomial([0.0, speed], [0.0]), InitialState(0.0, 0.0, 0.0, speed), cfg,
                  SimulationSettings(duration=30.0, mode="sampled", rate_hz=100.0))
    result = simulate_sampled(sc, plant=_ShortDrive(robot.wheel_radius, robot.track_width))
    lag = result.error[-1, 0]
    if feedback:
        assert abs(lag) < 1e-4
    else:
        # p' = keep u, u' = -kd (u - V) - kp e: at rest in the moving frame e = -kd V (1/keep - 1) / kp.
        expected = -gains.kd * speed * (1.0 / _ShortDrive.keep - 1.0) / gains.kp
        assert lag == pytest.approx(expected, rel=0.02)


def test_feedback_is_validated():
    with pytest.raises(ValueError, match="wheel_speed_feedback"):
        replace(_circle_scenario().controller, wheel_speed_feedback=1.5)
