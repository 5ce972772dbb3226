"""A picture strip of a run on the MuJoCo plant, rendered offscreen.

:func:`render_strip` poses the scenario's MJCF robot at a few instants of a
result (axle midpoint and heading from the result, the settled robot's
height, roll and pitch), renders each with a camera following the robot,
the reference drawn in green and the path driven so far in red, and writes
them side by side as one PNG. Offscreen rendering needs OpenGL without a
display: ``MUJOCO_GL=egl`` (the default flatrack sets when there is no
``DISPLAY``; Debian packages ``libegl1`` and ``libegl-mesa0``) or
``MUJOCO_GL=osmesa`` (``libosmesa6``). Where neither works the strip is
skipped and a one-line note says why.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["render_strip"]

_TRAIL_POINTS = 120


def _frames(spec, result, times, size):
    import mujoco  # noqa: PLC0415

    from flatrack.simulation.mujoco_plant import _place  # noqa: PLC0415

    robot = spec.load()
    m = robot.model
    d = mujoco.MjData(m)
    width, height = size
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    renderer = mujoco.Renderer(m, height, width)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance = 7.0 * robot.track_width
    cam.elevation = -55.0
    cam.azimuth = 90.0
    ref = result.reference[:, 0, :]
    every = max(1, len(result.t) // _TRAIL_POINTS)
    images = []
    try:
        for t in times:
            k = int(np.searchsorted(result.t, t))
            k = min(k, len(result.t) - 1)
            mujoco.mj_copyData(d, m, robot.settled)
            _place(robot, d, float(result.x[k]), float(result.y[k]), float(result.theta[k]), 0.0, 0.0)
            cam.lookat[:] = (result.x[k], result.y[k], 0.0)
            renderer.update_scene(d, cam)
            _trail(renderer.scene, ref[::every], (0.1, 0.7, 0.1, 1.0), 0.15 * robot.rolling_radius)
            _trail(renderer.scene, np.column_stack([result.x, result.y])[:k + 1:every], (0.8, 0.1, 0.1, 1.0),
                   0.15 * robot.rolling_radius)
            images.append(renderer.render().copy())
    finally:
        renderer.close()
    return images


def _trail(scene, points, rgba, radius: float) -> None:
    import mujoco  # noqa: PLC0415

    for x, y in points:
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0.0, 0.0]),
                            np.array([x, y, radius]), np.eye(3).ravel(), np.array(rgba, np.float32))
        scene.ngeom += 1


def render_strip(result, path, frames: int = 5, size=(320, 240)):
    """Render ``frames`` instants of a MuJoCo run to ``path`` (PNG).

    Returns
    -------
    (Path or None, str or None)
        The file written, or None and a one-line note saying why not.
    """
    spec = result.scenario.plant
    if getattr(spec, "kind", None) != "mujoco":
        return None, "render: skipped (not a run on the mujoco plant)"
    times = np.linspace(result.t[0], result.t[-1], frames)
    try:
        images = _frames(spec, result, times, size)
    except Exception as exc:  # noqa: BLE001 - any OpenGL or platform failure only skips the picture
        reason = " ".join(str(exc).split())[:160] or type(exc).__name__
        return None, (f"render: skipped, offscreen OpenGL unavailable (MUJOCO_GL="
                      f"{os.environ.get('MUJOCO_GL', 'unset')}): {reason}")
    from flatrack.apps.plotting import new_figure, plain_text, save_figure  # noqa: PLC0415 (no pyplot: no backend chosen)

    fig, axes = new_figure((2.2 * frames, 2.2 * size[1] / size[0] + 0.4), 1, frames, squeeze=False)
    for ax, image, t in zip(axes[0], images, times):
        ax.imshow(image)
        ax.set_title(f"t = {t:.1f} s", fontsize=8)
        ax.axis("off")
    fig.suptitle(plain_text(f"{result.scenario.name} (reference green, path red)"), fontsize=9)
    return save_figure(fig, Path(path)), None
