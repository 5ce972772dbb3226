"""The ``[plant]`` table of a scenario: which simulated robot the controller drives.

::

    [plant]
    kind = "mujoco"                  # or "kinematic" (the default without the table)
    robot = "turtlebot3_burger"      # a shipped robot, or the user's own MJCF:
    # model = "robot.xml"            #   relative to the scenario file, with the names of
    # base = "base_link"             #   the base body (on a free joint),
    # left_joint = "wheel_left"      #   the two hinge wheel joints
    # right_joint = "wheel_right"
    # left_actuator = "servo_left"   #   and their wheel-speed servo actuators
    # right_actuator = "servo_right"
    timestep = 0.001                 # physics step, s (default: the model's own)
    wheel_speed_feedback = 0.0       # 0..1: the controller's use of the measured wheel speeds

The controller's wheel radius and track width stay those of ``[robot]``: a
mismatch with the MJCF is the user's choice and shows in the results. A model
that cannot be compiled, a name that is not in it, a joint that is not a
hinge, an actuator that is not a wheel-speed servo: one
:class:`~flatrack.errors.ScenarioError` naming the key. A mujoco plant runs in
sampled mode (``[simulation] mode`` defaults to ``"sampled"`` then; an explicit
``"continuous"`` is refused) or in the sensor loop.
"""

from __future__ import annotations

from dataclasses import replace

from flatrack.core.parameters import param
from flatrack.errors import ScenarioError
from flatrack.io.tables import Section

__all__ = ["parse_plant", "PLANT_KINDS"]

PLANT_KINDS = ("kinematic", "mujoco")
_NAME_KEYS = ("base", "left_joint", "right_joint", "left_actuator", "right_actuator")


def parse_plant(top: Section, controller, simulation, sensing):
    """Read ``[plant]``: ``(plant spec or None, controller, simulation)``, the last two updated.

    ``wheel_speed_feedback`` goes into the controller configuration; a mujoco plant
    without an explicit ``[simulation] mode`` runs sampled.
    """
    if not top.has("plant"):
        return None, controller, simulation
    sec = top.table("plant")
    kind = sec.string("kind", choices=PLANT_KINDS)
    feedback = param("plant.wheel_speed_feedback").read(sec)
    if feedback:
        controller = replace(controller, wheel_speed_feedback=feedback)
    if kind == "kinematic":
        sec.finish()
        return None, controller, simulation
    spec = _mujoco_spec(sec)
    sec.finish()
    explicit_mode = isinstance(top.data.get("simulation"), dict) and "mode" in top.data["simulation"]
    if not explicit_mode and sensing is None:
        simulation = replace(simulation, mode="sampled")
    if sensing is None and simulation.mode == "sampled":
        periods = round(simulation.duration * simulation.rate_hz)
        _load(sec, spec, lambda: spec.check_steps(1.0 / simulation.rate_hz, periods))  # before settling
        _check_period(sec, spec, 1.0 / simulation.rate_hz)
    else:
        _load(sec, spec, spec.load)
    return spec, controller, simulation


def _mujoco_spec(sec: Section):
    from flatrack.simulation.mujoco_plant import SHIPPED_ROBOTS, MujocoPlantSpec, RobotNames  # noqa: PLC0415

    timestep = param("plant.timestep").read(sec)
    if sec.has("robot") == sec.has("model"):
        raise sec.error("robot", "give exactly one of robot (a shipped robot: "
                                 f"{', '.join(SHIPPED_ROBOTS)}) or model (an MJCF file)")
    if sec.has("robot"):
        name = sec.string("robot", choices=tuple(SHIPPED_ROBOTS))
        for key in _NAME_KEYS:
            if sec.has(key):
                raise sec.error(key, f"the shipped robot {name!r} names its own elements; "
                                     "give names only with model")
        spec = MujocoPlantSpec.shipped(name, timestep)
    else:
        path = sec.path("model")
        names = RobotNames(*(sec.string(key) for key in _NAME_KEYS))
        spec = MujocoPlantSpec(str(path), names, None, timestep)
    return spec


def _load(sec: Section, spec, action):
    """``action()`` (loading or checking the model) and its result, its :class:`MujocoModelError` naming the
    ``[plant]`` key."""
    from flatrack.simulation.mujoco_plant import MujocoModelError  # noqa: PLC0415

    try:
        return action()
    except MujocoModelError as exc:
        raise sec.error(exc.key, str(exc)) from None


def _check_period(sec: Section, spec, period: float) -> None:
    step = _load(sec, spec, spec.load).model.opt.timestep
    n = round(period / step)
    if n < 1 or abs(n * step - period) > 1e-9 * period:
        raise ScenarioError(sec.source, sec.key("timestep"),
                            f"the control period 1 / rate_hz = {period:g} s must be a whole number of "
                            f"physics steps of {step:g} s")
