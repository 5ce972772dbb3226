"""``flatrack analyze SCENARIO.toml [--out DIR]``: the outer loops of a scenario, analysed.

For PD, PID and both with the disturbance observer (the scenario's own
``[controller] observer``, or ``--bandwidth``/``--order``, or order 1 at
``5 a``): Criterion 1 (the closed-loop poles), Criterion 2 (the disturbance
filter's peak gain), the transfer functions from a disturbance and from
position noise to the tracking error (python-control), and the predicted
steady-state error of a wheel-radius error at the reference's speed and path
rate. Writes ``DIR/analysis.json`` and the Bode plots ``DIR/bode_disturbance.png``
and ``DIR/bode_noise.png`` (see :mod:`flatrack.control.analysis`, docs/robust.md).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

__all__ = ["register", "handler", "reference_motion"]


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``analyze`` subcommand."""
    parser = subparsers.add_parser(
        "analyze", help="analyse the outer loops of a scenario (criteria, transfer functions, mismatch)",
        description="Criterion 1 and 2, the transfer functions from a disturbance and from position noise to "
                    "the tracking error, and the steady-state error of a wheel-radius error, for the PD, PID "
                    "and observer outer loops of a scenario; writes analysis.json and Bode plots.")
    parser.add_argument("scenario", help="scenario file (.toml)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default: analysis_<scenario name> here)")
    parser.add_argument("--delta", type=float, default=0.05,
                        help="relative wheel-radius error, true / nominal - 1 (default: %(default)s)")
    parser.add_argument("--bandwidth", type=float, default=None, metavar="W",
                        help="observer bandwidth omega_o, rad/s (default: the scenario's, or 5 a)")
    parser.add_argument("--order", type=int, choices=(1, 2), default=None,
                        help="observer order (default: the scenario's, or 1)")
    parser.add_argument("--no-plots", action="store_true", help="skip the Bode plots")
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    parser.set_defaults(func=handler)
    return parser


def reference_motion(scenario) -> tuple[float, float]:
    """Mean speed (m/s) and mean absolute path rate (rad/s) of the reference over the steady-state window."""
    import numpy as np  # noqa: PLC0415

    duration = scenario.simulation.duration
    window = scenario.metrics.steady_state_window or duration / 4.0
    t = np.linspace(max(duration - window, 0.0), duration, 401)
    d = scenario.trajectory.derivatives(t, 2)
    vx, vy, ax, ay = d[1, 0], d[1, 1], d[2, 0], d[2, 1]
    speed = np.hypot(vx, vy)
    rate = np.abs(vx * ay - vy * ax) / np.maximum(speed, 1e-9) ** 2
    return float(np.mean(speed)), float(np.mean(rate))


def _observer(scenario, args):
    """The observer to analyse: the options, else the scenario's, else order 1 at 5 a (a = kd / 2)."""
    from flatrack.apps.cli_common import check_option  # noqa: PLC0415
    from flatrack.control.observer import ObserverConfig  # noqa: PLC0415
    from flatrack.errors import FlatrackError  # noqa: PLC0415

    own = scenario.outer_loop if isinstance(scenario.outer_loop, ObserverConfig) else None
    # The options go through the checks of the scenario file's [controller.observer] keys.
    given = check_option("--bandwidth", "controller.observer.bandwidth", args.bandwidth)
    bandwidth = given if given is not None else (own.bandwidth if own else 5.0 * scenario.controller.gains.kd / 2.0)
    order = check_option("--order", "controller.observer.order", args.order)
    order = order if order is not None else (own.order if own else 1)
    try:
        return ObserverConfig(bandwidth, order)
    except ValueError as exc:
        raise FlatrackError(f"--bandwidth: {exc}") from None


def _poles_text(poles) -> str:
    out = []
    for p in sorted(poles, key=lambda z: (z.real, z.imag)):
        # Repeated roots are ill-conditioned: a split of 1e-3 |p| is rounding, not a pair.
        out.append(f"{p.real:.3g}" if abs(p.imag) < 1e-3 * max(1.0, abs(p)) else f"{p.real:.3g}{p.imag:+.3g}j")
    return ", ".join(out)


def _report(scenario, analyses, speed, rate, delta, noise) -> str:
    from flatrack.control.analysis import todays_formula  # noqa: PLC0415

    g = scenario.controller.gains
    lines = [f"{scenario.name}: outer loops per axis of p'' = a + d, y = p + n (docs/robust.md)",
             f"  wheel-radius error {delta:+.3g} at the reference's V = {speed:.3g} m/s, path rate "
             f"Omega = {rate:.3g} rad/s; today's formula kd V delta / kp = {todays_formula(g, speed, delta):.3g} m"]
    for a in analyses:
        tf = a.extra["transfer_functions"]
        lines += ["", f"{a.loop.name} ({a.loop.gains.describe()})",
                  f"  Criterion 1 (Hurwitz): {'holds' if a.hurwitz else 'FAILS'}; poles {_poles_text(a.poles)} 1/s",
                  f"  Criterion 2 (|W_f| < 1): {'holds' if a.criterion2 else 'FAILS'}; peak |E/D| = "
                  f"{a.disturbance_peak:.3g} s^2 at {_frequency(a)} (margin {a.disturbance_margin:.3g}); "
                  f"E/D(0) = {a.dc_disturbance:.3g} s^2",      # exact: a zero there is an exact zero
                  f"  E/D = {_tf_text(tf['disturbance'])}",
                  f"  E/N = {_tf_text(tf['noise'])}",
                  f"  noise: peak |E/N| = {a.noise_peak:.3g}, H2 norm {a.noise_h2:.3g} 1/sqrt(s)"
                  + (f"; raw fixes of {noise[0] * 100:g} cm at {noise[1]:g} Hz: about "
                     f"{a.noise_h2 * noise[0] / math.sqrt(noise[1]) * 100:.2g} cm std per axis" if noise else ""),
                  f"  predicted steady-state error of the wheel-radius error: {a.mismatch_error_m:.3g} m"]
    return "\n".join(lines)


def _frequency(a) -> str:
    return ("w -> 0" if a.disturbance_peak_frequency <= a.extra["frequencies"][0]
            else f"{a.disturbance_peak_frequency:.3g} rad/s")


def _tf_text(tf) -> str:
    import numpy as np  # noqa: PLC0415

    def poly(c):
        # The coefficients are exact (rounded once): only exact zeros are left out, never a small term.
        c = np.trim_zeros(np.asarray(c, float), "f")
        n = len(c) - 1
        terms = [f"{v:.4g}" + (f" s^{n - i}" if n - i > 1 else (" s" if n - i == 1 else ""))
                 for i, v in enumerate(c) if v != 0]
        return " + ".join(terms).replace("+ -", "- ") or "0"

    num, den = (np.asarray(x[0][0], float) for x in (tf.num, tf.den))
    return f"({poly(num)}) / ({poly(den)})"


def _plots(analyses, out: Path) -> list[Path]:
    from flatrack.extras import require  # noqa: PLC0415

    matplotlib = require("matplotlib", feature="a figure")
    matplotlib.use("Agg")
    import numpy as np  # noqa: PLC0415

    from flatrack.apps.plotting import plain_text, plt, save_figure  # noqa: PLC0415

    paths = []
    for column, name, label in ((0, "bode_disturbance.png", "|E/D| [s^2]"), (1, "bode_noise.png", "|E/N|")):
        fig, (mag, phase) = plt.subplots(2, 1, figsize=(7.0, 5.5), sharex=True)
        for a in analyses:
            # The analysis's own response (to RESPONSE_RTOL on the loop's grid), not a second evaluation.
            grid, resp = a.extra["frequencies"], a.extra["frequency_response"][column]
            mag.loglog(grid, np.abs(resp), lw=1.3, label=plain_text(a.loop.name))
            phase.semilogx(grid, np.degrees(np.unwrap(np.angle(resp))), lw=1.1)
        if column == 0:
            mag.axhline(1.0, color="k", ls=":", lw=0.8, label="Criterion 2 bound")
        mag.set_ylabel(plain_text(label))
        mag.grid(True, which="both", alpha=0.3)
        mag.legend(fontsize=7)
        mag.set_title("disturbance d -> tracking error e" if column == 0 else "position noise n -> tracking error e")
        phase.set_ylabel("phase [deg]")
        phase.set_xlabel("frequency [rad/s]")
        phase.grid(True, which="both", alpha=0.3)
        paths.append(save_figure(fig, out / name))
    return paths


def handler(args) -> int:
    """Run ``flatrack analyze``; returns the exit status."""
    from flatrack.api import load_scenario  # noqa: PLC0415
    from flatrack.apps.cli_common import prepare_out  # noqa: PLC0415
    from flatrack.control.analysis import analyse_loop, standard_loops, todays_formula  # noqa: PLC0415
    from flatrack.core.parameters import param  # noqa: PLC0415
    from flatrack.errors import FlatrackError  # noqa: PLC0415
    from flatrack.strict_json import write_json  # noqa: PLC0415

    scale = param("disturbances.wheel_radius_scale")      # --delta is that scale - 1: the file's range
    if not (math.isfinite(args.delta) and scale.contains(1.0 + args.delta)):
        raise FlatrackError(f"--delta: the relative wheel-radius error (disturbances.wheel_radius_scale - 1) must be "
                            f"in [{scale.lo - 1:g}, {scale.hi - 1:g}], got {args.delta:g}")
    scenario = load_scenario(args.scenario)
    speed, rate = reference_motion(scenario)
    loops = standard_loops(scenario.controller.gains, _observer(scenario, args))
    analyses = [analyse_loop(loop, delta=args.delta, speed=speed, path_rate=rate) for loop in loops]
    sens = scenario.sensing
    noise = None
    if sens is not None and not sens.sensors.ideal and sens.sensors.lps.enabled:
        noise = (sens.sensors.lps.noise_std, sens.sensors.lps.rate_hz)
    out = prepare_out(args.out if args.out else f"analysis_{Path(args.scenario).stem}")
    payload = {"scenario": scenario.name, "source": str(args.scenario), "wheel_radius_delta": args.delta,
               "reference_speed_m_s": speed, "reference_path_rate_rad_s": rate,
               "todays_formula_m": todays_formula(scenario.controller.gains, speed, args.delta),
               "loops": [a.as_dict() for a in analyses]}
    write_json(out / "analysis.json", payload)
    written = ["analysis.json"] + ([] if args.no_plots else [p.name for p in _plots(analyses, out)])
    if not args.quiet:
        print(_report(scenario, analyses, speed, rate, args.delta, noise))
        print(f"\nwrote {', '.join(written)} to {out}")
    return 0
