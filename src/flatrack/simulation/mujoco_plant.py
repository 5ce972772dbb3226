"""A physics plant on MuJoCo: wheel-ground contact and friction, motor servos, mass and inertia.

:class:`MujocoPlant` implements :class:`flatrack.simulation.plants.Plant` on an
MJCF robot: a base body on a free joint, two hinge wheel joints, each driven by a
wheel-speed servo actuator (its control is a wheel speed in rad/s). One
``MjData`` per robot; a batch steps them one after another, so robot ``i``
moves the same alone or in a batch, and a run is deterministic.

What the plant reports (:class:`~flatrack.simulation.plants.PlantState`) is
the state of the **axle midpoint**, the point the controllers track: the
midpoint of the two wheel joints' anchors (the axle) and the heading normal
to the line between them; ``v`` and ``omega`` are its mean speed along the
heading and mean turn rate over the step; the wheel speeds are the mean joint
speeds over the step (what encoders measure), signed so that positive drives
the robot forward, and the wheel angles count from the reset.

Each robot is first settled on the floor (wheels held) for ``settle_s``
seconds from the model's initial pose, then moved rigidly to the initial
posture with the initial wheel speeds; the rolling radius and track width it
then has (anchor height above the floor, distance between the anchors) are
what :attr:`Robot.rolling_radius` and :attr:`Robot.track_width` report.

Shipped robots (MJCF files in ``flatrack/robots/``, their figures, sources
and licences in each file's header): :data:`SHIPPED_ROBOTS`. Modelling
choices and their measured effect: ``docs/physics.md``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import ClassVar

import numpy as np

from flatrack.core import limits
from flatrack.core.parameters import param
from flatrack.core.robot import body_speeds
from flatrack.errors import FlatrackError
from flatrack.simulation.mjcf_files import MjcfFileError, read_mjcf
from flatrack.simulation.plants import PlantDiagnostics, PlantState

# Offscreen rendering needs an OpenGL platform chosen before MuJoCo loads; without a display
# the only candidates are EGL (GPU or Mesa) and OSMesa.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from flatrack._lazy import LazyModule  # noqa: E402

# Imported on first use, so that the public names of this module exist without the [physics] extra.
mujoco = LazyModule("mujoco", feature='[plant] kind = "mujoco"')

__all__ = ["MujocoPlant", "MujocoPlantSpec", "Robot", "RobotNames", "ShippedRobot", "SHIPPED_ROBOTS",
           "MujocoModelError", "robot_path", "DIAGNOSTIC_COLUMNS", "PHYSICS_METRIC_KEYS"]

#: Per-sample physics columns appended to ``trajectory.csv`` (values over the step ending at the sample).
DIAGNOSTIC_COLUMNS = ("lateral_slip", "wheel_torque_left", "wheel_torque_right", "torque_limited",
                      "wheel_speed_error_left", "wheel_speed_error_right")
#: Metrics added by a run on this plant.
PHYSICS_METRIC_KEYS = ("physics_max_lateral_slip_m_s", "physics_rms_lateral_slip_m_s",
                       "physics_max_wheel_torque_n_m", "physics_time_at_torque_limit_s",
                       "physics_rms_wheel_speed_error_rad_s", "physics_max_wheel_speed_error_rad_s")


#: Time each robot is settled on the floor (wheels held) before a run, s.
SETTLE_S = 0.3


class MujocoModelError(FlatrackError):
    """A robot model that the plant cannot use; ``key`` is the ``[plant]`` key at fault."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class RobotNames:
    """Names, in the MJCF, of the base body, the wheel joints and their speed-servo actuators."""

    base: str
    left_joint: str
    right_joint: str
    left_actuator: str
    right_actuator: str


@dataclass(frozen=True)
class ShippedRobot:
    """A robot shipped with flatrack: its MJCF file and element names (its geometry and limits are the
    robot preset of the same name, :data:`flatrack.core.robot.ROBOT_PRESETS`)."""

    file: str
    names: RobotNames
    description: str


#: Robots shipped in ``flatrack/robots/`` (``[plant] robot = NAME``).
SHIPPED_ROBOTS = {
    "turtlebot3_burger": ShippedRobot(
        "turtlebot3_burger.xml",
        RobotNames("base_link", "wheel_left_joint", "wheel_right_joint", "wheel_left_servo", "wheel_right_servo"),
        "ROBOTIS TurtleBot3 Burger (1.0 kg; XL430-W250 servos, 1.5 N m, 6.39 rad/s)"),
    "stretch2_base": ShippedRobot(
        "stretch2_base.xml",
        RobotNames("base_link", "joint_left_wheel", "joint_right_wheel", "left_wheel_servo", "right_wheel_servo"),
        "mobile base of the Hello Robot Stretch 2 (15.5 kg; 3 N m, 10 rad/s motors)"),
}


def robot_path(name: str) -> Path:
    """Path of a shipped robot's MJCF file."""
    if name not in SHIPPED_ROBOTS:
        raise FlatrackError(f"unknown robot {name!r}; shipped: {', '.join(SHIPPED_ROBOTS)}")
    return Path(str(resources.files("flatrack") / "robots" / SHIPPED_ROBOTS[name].file))


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


#: MuJoCo warnings kept per collection (the rest are counted): enough to name the first failure.
_KEPT_WARNINGS = 3
#: Gravity beyond this magnitude (m/s^2, 100 g) is named as a likely cause of an unstable model.
_GRAVITY_SUSPECT = 1e3


class collected_warnings:  # noqa: N801 (used as a function: ``with collected_warnings() as warnings``)
    """MuJoCo's warnings collected into a list (the first :data:`_KEPT_WARNINGS` texts) instead of printed
    on stdout and appended to ``MUJOCO_LOG.TXT`` in the working directory.

    A diverging model warns at every step (600 lines while settling a model at gravity 1e30); the
    plant checks the warning counters itself and raises one error naming the likely cause
    (:func:`unstable_message`). The previous handler is restored on exit. A class, not a generator:
    the plant enters one per control period (about 1 us against 5 us).
    """

    __slots__ = ("kept", "previous")

    def __init__(self):
        self.kept: list = []

    def __call__(self, message: str) -> None:
        if len(self.kept) < _KEPT_WARNINGS:
            self.kept.append(_one_line(message))

    def __enter__(self) -> list:
        self.previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self)
        return self.kept

    def __exit__(self, *exc) -> None:
        mujoco.set_mju_user_warning(self.previous)


@lru_cache(maxsize=1)
def _divergence_warnings() -> tuple:
    """Indices of MuJoCo's warnings of a NaN, Inf or huge position, velocity or acceleration."""
    w = mujoco.mjtWarning
    return int(w.mjWARN_BADQPOS), int(w.mjWARN_BADQVEL), int(w.mjWARN_BADQACC)


def unstable(d) -> bool:
    """Whether the physics of ``d`` diverged: MuJoCo flagged a NaN, Inf or huge position, velocity or
    acceleration (its checks run in every ``mj_step``; it then resets the state and carries on)."""
    number = d.warning.number
    qpos, qvel, qacc = _divergence_warnings()
    return bool(number[qpos] or number[qvel] or number[qacc])


def _suspects(m) -> tuple[str, list[str]]:
    """``(key, causes)``: the settings of model ``m`` that make a simulation diverge, and the ``[plant]`` key
    to name (``timestep`` when the step is the cause, else ``model``); no causes when none is suspect."""
    step, limit = float(m.opt.timestep), param("plant.timestep").hi
    gravity = float(np.linalg.norm(m.opt.gravity))
    causes, key = [], "model"
    if step > limit:
        causes.append(f"the timestep {step:g} s (a [plant] timestep may be at most {limit:g} s)")
        key = "timestep"
    if not gravity <= _GRAVITY_SUSPECT:
        causes.append(f"the gravity of {gravity:g} m/s^2 (<option gravity>)")
    if m.opt.integrator not in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
        causes.append('the integrator: wheel-speed servos need <option integrator="implicitfast"/>')
    return key, causes


def unstable_message(m, path: Path, when: str, warnings: list) -> tuple[str, str]:
    """``(key, message)`` of a model whose simulation went non-finite: what happened ``when`` and the
    ``[plant]`` setting that is the likely cause (:func:`_suspects`; without a suspect, the timestep)."""
    key, causes = _suspects(m)
    if not causes:
        key, causes = "timestep", [f"the timestep {float(m.opt.timestep):g} s: try a smaller [plant] timestep"]
    first = f" ({warnings[0]})" if warnings else ""
    return key, (f"the simulation of {path.name} went non-finite (unstable) {when}{first}; "
                 f"likely cause: {'; '.join(causes)}")


def compile_model(path: Path) -> mujoco.MjModel:
    """Compile an MJCF file, adding a floor plane at z = 0 if the model has no plane geom.

    The model and every file it references are read by :func:`~flatrack.simulation.mjcf_files.read_mjcf`
    (regular files within their caps, inside the model's folder) and MuJoCo compiles them from memory:
    it opens no file itself.
    """
    path = Path(path)
    try:
        source = read_mjcf(path)
    except MjcfFileError as exc:
        raise MujocoModelError("model", str(exc)) from None
    try:
        spec = mujoco.MjSpec.from_string(source.xml, assets=source.assets)
        if not any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.geoms):
            spec.worldbody.add_geom(name="flatrack_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
        return spec.compile()
    except (ValueError, RuntimeError, mujoco.FatalError) as exc:
        raise MujocoModelError("model", f"{path.name}: not a valid MJCF model "
                                        f"({source.explain(_one_line(exc))})") from None


def _find(m, objtype, name: str, key: str, what: str, path: Path) -> int:
    idx = mujoco.mj_name2id(m, objtype, name)
    if idx < 0:
        known = [mujoco.mj_id2name(m, objtype, i) for i in range(_count(m, objtype))]
        known = [k for k in known if k]
        listing = f" ({what}s: {', '.join(known[:12])}{', ...' if len(known) > 12 else ''})" if known else ""
        raise MujocoModelError(key, f"no {what} {name!r} in {path.name}{listing}")
    return idx


def _count(m, objtype) -> int:
    return {mujoco.mjtObj.mjOBJ_BODY: m.nbody, mujoco.mjtObj.mjOBJ_JOINT: m.njnt,
            mujoco.mjtObj.mjOBJ_ACTUATOR: m.nu}[objtype]


def _descends(m, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(m.body_parentid[body])
    return False


@dataclass(frozen=True, eq=False)
class Robot:
    """A compiled MJCF robot with the addresses the plant needs (see :meth:`load`).

    Attributes
    ----------
    model : mujoco.MjModel
    path : Path
    names : RobotNames
    mass : float
        Total mass of the base body's subtree, kg.
    rolling_radius, track_width : float
        Measured on the settled robot: height of the wheel anchors above the floor and
        distance between them, m.
    """

    model: object
    path: Path
    names: RobotNames
    base: int
    free_qpos: int
    free_qvel: int
    wheel_qpos: tuple
    wheel_qvel: tuple
    actuators: tuple
    joints: tuple
    sign: tuple
    gear: tuple
    damping: tuple
    force_max: tuple
    ctrl_range: tuple
    mass: float
    rolling_radius: float = 0.0
    track_width: float = 0.0
    settled: object = field(default=None, repr=False)
    settle_steps: int = 0   #: physics steps of the settle phase

    @classmethod
    def load(cls, path, names: RobotNames, timestep: float | None = None, settle_s: float = SETTLE_S) -> "Robot":
        """Compile ``path``, check the names (one :class:`MujocoModelError` naming the key) and settle it."""
        path = Path(path)
        m = compile_model(path)
        if timestep is not None:
            m.opt.timestep = timestep
        check_physics_steps(float(m.opt.timestep), _settle_steps(settle_s, float(m.opt.timestep)),
                            "[plant] timestep" if timestep is not None else f"<option timestep> of {path.name}")
        obj = mujoco.mjtObj
        base = _find(m, obj.mjOBJ_BODY, names.base, "base", "body", path)
        free = [j for j in range(m.njnt) if m.jnt_bodyid[j] == base and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if not free:
            raise MujocoModelError("base", f"body {names.base!r} in {path.name} has no free joint "
                                           f"(the base must move freely on the floor)")
        joints, actuators = [], []
        for side in ("left", "right"):
            key = f"{side}_joint"
            j = _find(m, obj.mjOBJ_JOINT, getattr(names, key), key, "joint", path)
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                kind = {0: "free", 1: "ball", 2: "slide"}.get(int(m.jnt_type[j]), "non-hinge")
                raise MujocoModelError(key, f"joint {getattr(names, key)!r} in {path.name} is a {kind} joint, "
                                            f"not a hinge")
            if not _descends(m, int(m.jnt_bodyid[j]), base):
                raise MujocoModelError(key, f"joint {getattr(names, key)!r} is not on a body of the base "
                                            f"{names.base!r}")
            joints.append(j)
            actuators.append(_servo(m, names, side, j, path))
        if joints[0] == joints[1]:
            raise MujocoModelError("right_joint", "left and right wheel joints are the same joint")
        robot = cls(model=m, path=path, names=names, base=base, free_qpos=int(m.jnt_qposadr[free[0]]),
                    free_qvel=int(m.jnt_dofadr[free[0]]), wheel_qpos=tuple(int(m.jnt_qposadr[j]) for j in joints),
                    wheel_qvel=tuple(int(m.jnt_dofadr[j]) for j in joints), actuators=tuple(actuators),
                    joints=tuple(joints), sign=(1.0, 1.0), gear=tuple(float(m.actuator_gear[a, 0]) for a in actuators),
                    damping=tuple(float(m.dof_damping[m.jnt_dofadr[j]]) for j in joints),
                    force_max=tuple(_force_bound(m, a) for a in actuators),
                    ctrl_range=tuple((float(m.actuator_ctrlrange[a, 0]), float(m.actuator_ctrlrange[a, 1]))
                                     if m.actuator_ctrllimited[a] else (-math.inf, math.inf) for a in actuators),
                    mass=float(m.body_subtreemass[base]))
        return robot._settle(settle_s)

    def _settle(self, settle_s: float) -> "Robot":
        """Settle on the floor with the wheels held; wheel signs and measured geometry from the result."""
        m = self.model
        d = mujoco.MjData(m)
        steps = _settle_steps(settle_s, m.opt.timestep)
        with collected_warnings() as warnings:
            mujoco.mj_forward(m, d)
            mujoco.mj_step(m, d, steps)
        object.__setattr__(self, "settle_steps", steps)
        if unstable(d) or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise MujocoModelError(*unstable_message(m, self.path, f"while settling on the floor for {settle_s:g} s",
                                                     warnings))
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        left, right = (d.xanchor[j].copy() for j in self.joints)
        lateral = left - right
        width = float(np.hypot(lateral[0], lateral[1]))
        if not width > 0:
            raise MujocoModelError("right_joint", "the two wheel joints have the same anchor: no axle")
        lateral /= np.linalg.norm(lateral)
        # A positive joint speed must drive forward: the axis must point to the robot's left.
        sign = tuple(1.0 if float(np.dot(d.xaxis[j], lateral)) > 0 else -1.0 for j in self.joints)
        if any(abs(float(np.dot(d.xaxis[j], lateral))) < 0.5 for j in self.joints):
            raise MujocoModelError("left_joint", "a wheel joint's axis is not along the axle "
                                                 "(the line between the two wheel joints)")
        radius = float(0.5 * (left[2] + right[2]))
        if not radius > 0:
            key, causes = _suspects(m)
            # A model that passed through the floor while settling is as broken as one that diverged.
            raise MujocoModelError(key, "the wheel joints are not above the floor (z = 0) after settling"
                                   + (f"; likely cause: {'; '.join(causes)}" if causes else ""))
        object.__setattr__(self, "sign", sign)
        object.__setattr__(self, "rolling_radius", radius)
        object.__setattr__(self, "track_width", width)
        object.__setattr__(self, "settled", d)
        return self


def _settle_steps(settle_s: float, timestep: float) -> int:
    """Physics steps of the settle phase (at least one)."""
    return max(1, int(round(settle_s / timestep)))


def check_physics_steps(timestep: float, settle: int, origin: str, per_period: int = 0, periods: int = 0) -> None:
    """Refuse a run whose physics step count exceeds the caps, before any of it is stepped.

    ``settle`` steps, then ``periods`` control periods of ``per_period`` steps of ``timestep`` s
    each; the caps are :data:`~flatrack.core.limits.MAX_PHYSICS_STEPS_PER_PERIOD` and
    :data:`~flatrack.core.limits.MAX_PHYSICS_STEPS_PER_RUN` (the settle phase included).
    ``origin`` says where the timestep comes from (``[plant] timestep`` or the MJCF's option).
    Raises :class:`MujocoModelError` (key ``timestep``) naming the counts.
    """
    text = limits.count_text
    if per_period > limits.MAX_PHYSICS_STEPS_PER_PERIOD:
        raise MujocoModelError("timestep", f"{origin} = {timestep:g} s makes {text(per_period)} physics steps per "
                               f"control period, over the cap of {text(limits.MAX_PHYSICS_STEPS_PER_PERIOD)}; "
                               f"use a larger timestep or a higher control rate")
    total = settle + per_period * periods
    if total > limits.MAX_PHYSICS_STEPS_PER_RUN:
        what = "to settle the robot" if not periods else "for the run (settling included)"
        raise MujocoModelError("timestep", f"{origin} = {timestep:g} s makes {text(total)} physics steps {what}, "
                               f"over the cap of {text(limits.MAX_PHYSICS_STEPS_PER_RUN)} per run; use a larger "
                               f"timestep or a shorter run")


def _servo(m, names: RobotNames, side: str, joint: int, path: Path) -> int:
    """The wheel's actuator, checked to be a speed servo on that joint (its control: rad/s)."""
    key = f"{side}_actuator"
    name = getattr(names, key)
    a = _find(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name, key, "actuator", path)
    if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or m.actuator_trnid[a, 0] != joint:
        raise MujocoModelError(key, f"actuator {name!r} does not drive joint {getattr(names, side + '_joint')!r}")
    gain, bias = m.actuator_gainprm[a], m.actuator_biasprm[a]
    damping = float(m.dof_damping[m.jnt_dofadr[joint]])
    gear = float(m.actuator_gear[a, 0])
    bound = param("plant.model.actuator_gear")
    if not bound.contains(abs(gear)):
        raise MujocoModelError(key, f"actuator {name!r} in {path.name}: gear {gear:g} must be in "
                                    f"{bound.range_text()} in magnitude")
    # Unloaded, the joint settles where gain * ctrl + bias * speed = damping * speed: at the
    # commanded speed only if the velocity bias is -(gain - damping / gear^2).
    speed_servo = (m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
                   and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE and m.actuator_dyntype[a] == 0
                   and gain[0] > 0 and bias[1] == 0 and gear != 0
                   and math.isclose(-bias[2], gain[0] - damping / gear ** 2, rel_tol=1e-6, abs_tol=1e-12))
    if not speed_servo:
        raise MujocoModelError(key, f"actuator {name!r} is not a wheel-speed servo (use <velocity kv=...>, or a "
                                    f"<general> with gainprm kv and biasprm 0 0 -(kv - joint damping))")
    return a


def _force_bound(m, a: int) -> float:
    if m.actuator_forcelimited[a]:
        lo, hi = m.actuator_forcerange[a]
        return float(min(-lo, hi))
    return math.inf


@lru_cache(maxsize=16)
def _load_cached(path: str, names: RobotNames, timestep: float | None, modified) -> Robot:
    return Robot.load(Path(path), names, timestep)



def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class _Track:
    """One robot's data and its last reported axle-midpoint pose and wheel angles."""

    __slots__ = ("data", "x", "y", "theta", "q0", "q", "rows")

    def __init__(self, data):
        self.data = data
        self.rows: list = []


class MujocoPlant:
    """The robot(s) of a :class:`Robot` model on MuJoCo (see the module docstring).

    Parameters
    ----------
    robot : Robot
        The compiled, checked and settled model.
    robots : int, optional
        Batch size; None for one robot (floats).

    Examples
    --------
    The shipped TurtleBot3 Burger driven straight at 5 rad/s per wheel for 1 s (100 steps of
    10 ms): it reaches ``5 x 0.0329 = 0.164 m/s`` within a few servo time constants. A scenario
    runs on it with ``scenario.replace(plant=MujocoPlantSpec.shipped("turtlebot3_burger"))``.

    >>> from types import SimpleNamespace
    >>> plant = MujocoPlantSpec.shipped("turtlebot3_burger").make()
    >>> state = plant.reset(0.0, 0.0, 0.0, 0.0, 0.0, dt=0.01, steps=100)
    >>> drive = SimpleNamespace(wheel_left=5.0, wheel_right=5.0)   # any object with wheel speeds, rad/s
    >>> for _ in range(100):
    ...     state = plant.advance(drive, 0.01)
    >>> print(f"x = {state.x:.2f} m, v = {state.v:.2f} m/s, theta = {abs(state.theta):.3f} rad")
    x = 0.16 m, v = 0.16 m/s, theta = 0.000 rad
    """

    def __init__(self, robot: Robot, robots: int | None = None):
        self.robot = robot
        self.robots = robots
        self._tracks: list[_Track] = []

    # ---------------------------------------------------------------- reset

    def reset(self, x, y, theta, wheel_left, wheel_right, *, dt: float, steps: int) -> PlantState:
        """Place the robot(s) at ``(x, y, theta)`` (m, m, rad) with wheel speeds in rad/s (see :class:`~flatrack.simulation.plants.Plant`)."""
        rob, m = self.robot, self.robot.model
        h = m.opt.timestep
        n = int(round(dt / h))
        if n < 1 or abs(n * h - dt) > 1e-9 * dt:
            raise FlatrackError(f"plant.timestep: the control period {dt:g} s is not a whole number of physics "
                                f"steps of {h:g} s")
        try:
            check_physics_steps(h, rob.settle_steps, "the physics timestep", n, int(steps))
        except MujocoModelError as exc:
            raise FlatrackError(f"plant.timestep: {exc}") from None
        self._substeps, self._dt, self._steps = n, dt, int(steps)
        # What every control period needs, unpacked once: actuators, control scale (gear x sign), control
        # range and the torque bounds of the servos.
        (gl, gr), (sl, sr) = rob.gear, rob.sign
        self._servo = (rob.actuators, (gl * sl, gr * sr), rob.ctrl_range, rob.force_max)
        batch = isinstance(x, np.ndarray)
        self._batch = batch
        size = len(x) if batch else 1
        pick = (lambda a, i: float(a[i])) if batch else (lambda a, i: float(a))
        self._tracks = []
        for i in range(size):
            d = mujoco.MjData(m)
            mujoco.mj_copyData(d, m, rob.settled)
            _place(rob, d, pick(x, i), pick(y, i), pick(theta, i), pick(wheel_left, i), pick(wheel_right, i))
            tr = _Track(d)
            tr.x, tr.y, tr.theta = pick(x, i), pick(y, i), pick(theta, i)
            tr.q0 = tuple(float(d.qpos[a]) for a in rob.wheel_qpos)
            tr.q = tr.q0
            self._tracks.append(tr)
        v, omega = body_speeds(np.asarray(wheel_left, float), np.asarray(wheel_right, float), rob.rolling_radius,
                               rob.track_width)
        zero = 0.0 * np.asarray(x, float) if batch else 0.0
        self.state = PlantState(x, y, theta, v if batch else float(v), omega if batch else float(omega),
                                wheel_left, wheel_right, zero, zero, np.zeros(size, bool) if batch else False)
        return self.state

    # ---------------------------------------------------------------- step

    def advance(self, command, dt: float) -> PlantState:
        """Apply the command's wheel speeds (rad/s) for ``dt`` seconds on the physics; the true state after."""
        if abs(dt - self._dt) > 1e-12 * self._dt:
            raise FlatrackError(f"MujocoPlant: reset for steps of {self._dt:g} s, advanced by {dt:g} s")
        with collected_warnings() as warnings:
            out = [self._advance_one(tr, _item(command.wheel_left, i), _item(command.wheel_right, i), warnings)
                   for i, tr in enumerate(self._tracks)]
        if self._batch:
            cols = [np.array(c) for c in zip(*out)]
            cols[-1] = cols[-1].astype(bool)
            self.state = PlantState(*cols)
        else:
            self.state = PlantState(*out[0])
        return self.state

    def _advance_one(self, tr: _Track, cmd_left: float, cmd_right: float, warnings: list):
        """Hold the wheel commands for one control period; the new state and the step's diagnostics.

        The servos' forces are read after every physics step (their sum gives the mean shaft torque,
        and a step counts as torque-limited when either force is at its bound), so the period is
        stepped one physics step at a time: ``mj_step`` itself is most of the cost (about 7 us a step
        for the shipped robots against about 1 us of this loop).
        """
        m, d = self.robot.model, tr.data
        (al, ar), (kl, kr), ((lo_l, hi_l), (lo_r, hi_r)), (fmax_l, fmax_r) = self._servo
        ctrl_l, ctrl_r = kl * cmd_left, kr * cmd_right
        clipped = not (lo_l <= ctrl_l <= hi_l and lo_r <= ctrl_r <= hi_r)
        ctrl = d.ctrl
        ctrl[al], ctrl[ar] = ctrl_l, ctrl_r
        force = d.actuator_force
        sum_l = sum_r = 0.0
        limited = 0
        step = mujoco.mj_step
        for _ in range(self._substeps):
            step(m, d)
            f_l, f_r = force[al], force[ar]
            sum_l += f_l
            sum_r += f_r
            if abs(f_l) >= fmax_l or abs(f_r) >= fmax_r:
                limited += 1
        if unstable(d):
            # MuJoCo resets a diverged state and carries on: the run would be meaningless.
            key, message = unstable_message(m, self.robot.path, "during the run", warnings)
            raise FlatrackError(f"plant.{key}: {message}")
        return self._measure(tr, cmd_left, cmd_right, sum_l, sum_r, limited, clipped)

    def _measure(self, tr: _Track, cmd_left, cmd_right, sum_l, sum_r, limited, clipped):
        rob, m, d = self.robot, self.robot.model, tr.data
        n, dt = self._substeps, self._dt
        mujoco.mj_kinematics(m, d)
        x, y, heading = _axle(rob, d)
        theta = tr.theta + _wrap(heading - tr.theta)
        qpos = d.qpos
        q = (float(qpos[rob.wheel_qpos[0]]), float(qpos[rob.wheel_qpos[1]]))
        (sl, sr), (gl, gr), (dl, dr) = rob.sign, rob.gear, rob.damping
        wl, wr = sl * (q[0] - tr.q[0]) / dt, sr * (q[1] - tr.q[1]) / dt
        mid = 0.5 * (theta + tr.theta)
        dx, dy = x - tr.x, y - tr.y
        c, s = math.cos(mid), math.sin(mid)
        v, lateral = (dx * c + dy * s) / dt, (dy * c - dx * s) / dt
        omega = (theta - tr.theta) / dt
        # Shaft torque: the servo's output through the gear less the back-EMF damping (forward sense).
        tq_l = sl * (gl * sum_l / n) - dl * wl
        tq_r = sr * (gr * sum_r / n) - dr * wr
        tr.rows.append((lateral, tq_l, tq_r, limited / n, cmd_left - wl, cmd_right - wr))
        tr.x, tr.y, tr.theta, tr.q = x, y, theta, q
        angle_l, angle_r = sl * (q[0] - tr.q0[0]), sr * (q[1] - tr.q0[1])
        return x, y, theta, v, omega, wl, wr, angle_l, angle_r, bool(clipped or limited)

    # ---------------------------------------------------------------- outputs

    def diagnostics(self) -> PlantDiagnostics:
        """Per-sample physics columns (:data:`DIAGNOSTIC_COLUMNS`), per-robot metrics and run info."""
        rows = self._steps + 1
        h = self.robot.model.opt.timestep
        columns = {name: np.full((rows, len(self._tracks)), np.nan) for name in DIAGNOSTIC_COLUMNS}
        metrics = []
        for i, tr in enumerate(self._tracks):
            data = np.array(tr.rows[:self._steps], float).reshape(-1, len(DIAGNOSTIC_COLUMNS))
            for j, name in enumerate(DIAGNOSTIC_COLUMNS):
                columns[name][1:1 + len(data), i] = data[:, j]
            metrics.append(_physics_metrics(data, self._dt))
        if not self._batch:
            columns = {k: v[:, 0] for k, v in columns.items()}
            metrics = metrics[0]
        rob = self.robot
        info = {"engine": f"MuJoCo {mujoco.__version__}", "model": str(rob.path), "timestep_s": h,
                "physics_steps_per_control_step": self._substeps, "mass_kg": rob.mass,
                "rolling_radius_m": rob.rolling_radius, "track_width_m": rob.track_width}
        return PlantDiagnostics(metrics=metrics, columns=columns, info=info)


def _physics_metrics(data: np.ndarray, dt: float) -> dict:
    if len(data) == 0:
        return dict.fromkeys(PHYSICS_METRIC_KEYS, 0.0)
    lateral, torque, limited = data[:, 0], data[:, 1:3], data[:, 3]
    err = data[:, 4:6]
    return {"physics_max_lateral_slip_m_s": float(np.max(np.abs(lateral))),
            "physics_rms_lateral_slip_m_s": float(np.sqrt(np.mean(lateral ** 2))),
            "physics_max_wheel_torque_n_m": float(np.max(np.abs(torque))),
            "physics_time_at_torque_limit_s": float(np.sum(limited) * dt),
            "physics_rms_wheel_speed_error_rad_s": float(np.sqrt(np.mean(err ** 2))),
            "physics_max_wheel_speed_error_rad_s": float(np.max(np.abs(err)))}


def _item(value, i: int) -> float:
    return float(value[i]) if isinstance(value, np.ndarray) else float(value)


def _axle(rob: Robot, d) -> tuple[float, float, float]:
    """Axle midpoint ``(x, y)`` (m) and heading (rad, wrapped) from the wheel joints' anchors."""
    left, right = d.xanchor[rob.joints[0]], d.xanchor[rob.joints[1]]
    lx, ly = left[0] - right[0], left[1] - right[1]
    return 0.5 * (left[0] + right[0]), 0.5 * (left[1] + right[1]), math.atan2(-lx, ly)


def _place(rob: Robot, d, x: float, y: float, theta: float, wheel_left: float, wheel_right: float) -> None:
    """Move the settled robot rigidly so its axle midpoint is at ``(x, y)`` heading ``theta``, moving."""
    m = rob.model
    mujoco.mj_kinematics(m, d)
    mx, my, heading = _axle(rob, d)
    turn = theta - heading
    c, s = math.cos(turn), math.sin(turn)
    p = d.qpos[rob.free_qpos:rob.free_qpos + 3]
    ox, oy = p[0] - mx, p[1] - my
    p[0], p[1] = x + c * ox - s * oy, y + s * ox + c * oy
    quat = d.qpos[rob.free_qpos + 3:rob.free_qpos + 7]
    new = np.empty(4)
    mujoco.mju_mulQuat(new, np.array([math.cos(0.5 * turn), 0.0, 0.0, math.sin(0.5 * turn)]), quat.copy())
    quat[:] = new
    d.qvel[:] = 0.0
    d.qacc_warmstart[:] = 0.0
    v, omega = body_speeds(wheel_left, wheel_right, rob.rolling_radius, rob.track_width)
    # The free joint's linear velocity is that of the body origin (world frame), its angular
    # velocity in the body frame.
    rx, ry = p[0] - x, p[1] - y
    fv = rob.free_qvel
    d.qvel[fv] = v * math.cos(theta) - omega * ry
    d.qvel[fv + 1] = v * math.sin(theta) + omega * rx
    local = np.empty(3)
    conj = np.empty(4)
    mujoco.mju_negQuat(conj, quat.copy())
    mujoco.mju_rotVecQuat(local, np.array([0.0, 0.0, omega]), conj)
    d.qvel[fv + 3:fv + 6] = local
    (sl, sr), (gl, gr) = rob.sign, rob.gear
    d.qvel[rob.wheel_qvel[0]], d.qvel[rob.wheel_qvel[1]] = sl * wheel_left, sr * wheel_right
    d.ctrl[:] = 0.0
    d.ctrl[rob.actuators[0]], d.ctrl[rob.actuators[1]] = gl * sl * wheel_left, gr * sr * wheel_right
    d.time = 0.0
    mujoco.mj_forward(m, d)


@dataclass(frozen=True)
class MujocoPlantSpec:
    """``[plant] kind = "mujoco"``: how to build a run's :class:`MujocoPlant`.

    Attributes
    ----------
    model : str
        Path of the MJCF file.
    names : RobotNames
    robot : str or None
        The shipped robot's name, when the model is one (:data:`SHIPPED_ROBOTS`).
    timestep : float or None
        Physics step, s (None: the model's own ``<option timestep>``).
    """

    kind: ClassVar[str] = "mujoco"
    model: str
    names: RobotNames
    robot: str | None = None
    timestep: float | None = None

    @classmethod
    def shipped(cls, name: str, timestep: float | None = None) -> "MujocoPlantSpec":
        """The spec of a shipped robot (:data:`SHIPPED_ROBOTS`)."""
        path = robot_path(name)
        return cls(str(path), SHIPPED_ROBOTS[name].names, name, timestep)

    def load(self) -> Robot:
        """The compiled, checked and settled robot (cached per process while the file is unchanged)."""
        try:
            modified = os.stat(self.model).st_mtime_ns
        except OSError:
            modified = None
        return _load_cached(str(self.model), self.names, self.timestep, modified)

    def check_steps(self, period: float, periods: int) -> None:
        """Refuse ``periods`` control periods of ``period`` s over the physics-step caps, before settling.

        The timestep is ``timestep`` or the MJCF's own (compiled, not settled); see
        :func:`check_physics_steps` (the settle phase included). Raises :class:`MujocoModelError`.
        """
        h = self.timestep if self.timestep is not None else float(compile_model(Path(self.model)).opt.timestep)
        origin = "[plant] timestep" if self.timestep is not None else f"<option timestep> of {Path(self.model).name}"
        n = round(period / h)
        check_physics_steps(h, _settle_steps(SETTLE_S, h), origin, n, periods)

    def make(self, scenario=None, *, robots: int | None = None, seeds=None) -> MujocoPlant:
        """A fresh plant (one robot, or a batch of ``robots``); the seeds are unused (no noise)."""
        return MujocoPlant(self.load(), robots)

    @property
    def label(self) -> str:
        """The shipped robot's name, else the MJCF file's name."""
        return self.robot or Path(self.model).name
