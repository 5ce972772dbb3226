"""The run results quoted in docs/ are those of the stored runs, and the stored runs are today's.

Every table of run results in the docs is a generated block (``scripts/update_docs.py``); here:
the blocks are what their stored run renders, a sample of each stored run reruns to the same
figures with today's code, and the prose around the tables restates no figure of a run.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import replace
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import update_docs  # noqa: E402

#: Reruns of the stored comparison: (suite, scenario, controller). The closed-form controllers
#: only (a second or less each), and well-conditioned runs only (a chaotic one, marked in the
#: stored run, gives other figures on another CPU): the paper's tracker, and runs the docs' prose
#: relies on (the LTV LQR on the circle and with a wrong wheel radius, a delayed loop).
RERUNS = (
    ("paper", 0, "flatness"),
    ("paper", 5, "ltv_lqr"),
    ("paper", 3, "ramsete"),
    ("stress", 4, "ltv_lqr"),
    ("stress", 6, "flatness"),
    ("turtlebot3", 3, "flatness a=1.2"),
)
#: A rerun is the same deterministic simulation; on another CPU numpy's SIMD kernels and libm
#: change the last bits (see scripts/gen_vectors.py CURRENT_TOL), which a closed loop carries
#: along but does not amplify by more than a few orders of magnitude over 20 s. 1e-6 relative is far
#: above that and far below the 3 significant digits the tables print; 1e-9 absolute (m, m/s^2,
#: m^2/s^3) for figures that are zero up to rounding (the steady state of an exact start).
RTOL, ATOL = 1e-6, 1e-9


def test_generated_blocks_are_what_the_stored_runs_render():
    assert update_docs.check() == []


def test_every_block_has_a_doc_and_a_stored_run():
    for name, block in update_docs.BLOCKS.items():
        assert (ROOT / block.doc).is_file(), name
        assert update_docs.load_source(block.source), name
        assert block.render().strip(), name


def test_check_names_a_stale_block(tmp_path, monkeypatch):
    doc = ROOT / "docs" / "compare.md"
    text = doc.read_text()
    stale = text.replace("| kanayama |", "| kanayama | 6.04 x |", 1)
    assert stale != text
    new, problems = update_docs.render_doc(doc, stale)
    assert problems == [] and new == text          # rendering restores the stored figures
    broken = text.replace("<!-- END GENERATED compare-paper-rms -->", "", 1)
    _, problems = update_docs.render_doc(doc, broken)
    assert any("compare-paper-rms" in p for p in problems)


def _stored(suite: str, scenario: str, controller: str) -> dict:
    return update_docs.load_source("compare")["suites"][suite]["figures"][scenario][controller]


@pytest.mark.parametrize(("suite", "index", "controller"), RERUNS)
def test_stored_comparison_is_todays(suite, index, controller):
    from flatrack.apps.compare import load_compare, run_one

    plan = load_compare(suite)
    scen = plan.scenarios[index]
    entry = next(c for c in plan.controllers if c.label == controller)
    scenario, dt = plan.loop_settings(scen.load())
    rows = [run_one(plan, scenario, dt, entry, seed)[0] for seed in plan.seeds]
    want = _stored(suite, scen.label, controller)
    assert not want["ill_conditioned"], f"{scen.label} / {controller} is chaotic: rerun a well-conditioned one"
    for field in update_docs.COMPARE_DETERMINISTIC:
        got = sorted(float(r[field]) for r in rows)[len(rows) // 2]
        assert math.isclose(got, want[field], rel_tol=RTOL, abs_tol=ATOL), \
            f"{suite} / {scen.label} / {controller}: {field} {got!r}, stored {want[field]!r}; " \
            f"rerun python scripts/update_docs.py --run compare"
    assert bool(any(r.get("failure") for r in rows)) == bool(want["failed"])


def _outside_blocks(text: str) -> str:
    return update_docs.MARKER.sub("", text)


#: A figure of a run quoted in prose: a decimal number with a unit of a result, or a ratio.
FIGURE = re.compile(r"(?<![\w.`^-])\d+(\.\d+)?(e-?\d+)? ?(m|mm|us|ms|m/s\^2|m\^2/s\^3|x)(?![\w/^])")


#: Figures of the scenarios, not of runs (the stress suite's actuator delay).
SCENARIO_FIGURES = {"100 ms"}


def test_compare_prose_restates_no_run_figure():
    text = (ROOT / "docs" / "compare.md").read_text()
    results = text[text.index("## Results"):]
    quoted = [m[0] for m in FIGURE.finditer(_outside_blocks(results)) if m[0] not in SCENARIO_FIGURES]
    assert quoted == [], f"docs/compare.md quotes run figures outside the generated tables: {quoted}"


def _figures(suite: str, scenario_index: int) -> dict:
    s = update_docs.load_source("compare")["suites"][suite]
    return s["figures"][s["scenarios"][scenario_index]]


def _rms(figs: dict) -> dict:
    return {c: r["rms_error_m"] for c, r in figs.items()}


def test_compare_prose_claims_hold_in_the_stored_run():
    """The qualitative statements of docs/compare.md's prose, against the stored run."""
    flatness = ("flatness", "flatness a=1.6", "flatness PID a=1.2", "flatness a=1.2")
    suites = update_docs.load_source("compare")["suites"]
    # "Where the paper's method loses": no flatness variant is the most accurate anywhere.
    for suite, s in suites.items():
        for scen in s["scenarios"]:
            rms = {c: r["rms_error_m"] for c, r in s["figures"][scen].items() if not r["failed"]}
            assert min(rms, key=rms.get) not in flatness, (suite, scen)
    # "Limits on the fast circle": each pose tracker is less accurate than the flatness tracker on
    # case 6 and spends a larger share of the run at a_max; only NMPC and MPPI do better.
    case6 = _figures("paper", 5)
    for ctl in ("kanayama", "ramsete", "ltv_lqr", "pure_pursuit"):
        assert case6[ctl]["rms_error_m"] > case6["flatness"]["rms_error_m"], ctl
        assert case6[ctl]["share_accel_limited"] > case6["flatness"]["share_accel_limited"], ctl
    better = {c for c, r in case6.items() if r["rms_error_m"] < min(case6["flatness"]["rms_error_m"],
                                                                    case6["flatness a=1.6"]["rms_error_m"])}
    assert better == {"nmpc", "mppi"}
    # "loses the circle with the paper's sensors" (chaotic: the verdict holds in the perturbed twin too)
    sensors = _figures("stress", 5)["kanayama"]
    assert sensors["failed"] and sensors["perturbed_failure"]
    # "With 100 ms of actuator delay Kanayama and the LTV LQR fail"; the flatness tracker reaches the reference.
    delay = _figures("stress", 6)
    assert {c for c, r in delay.items() if r["failed"]} == {"kanayama", "ltv_lqr"}
    assert delay["flatness"]["steady_state_mean_error_m"] < 1e-6
    # "A TurtleBot3 Burger": the faster flatness variant within a small margin (1.25x) of the most
    # accurate in every scenario, at less correction effort than it in all but the sinusoid.
    tb3 = suites["turtlebot3"]
    for i, scen in enumerate(tb3["scenarios"]):
        figs = _figures("turtlebot3", i)
        rms = {c: r["rms_error_m"] for c, r in figs.items() if not r["failed"]}
        best = min(rms, key=rms.get)
        assert rms["flatness a=1.2"] < 1.25 * rms[best], scen
        cheaper = figs["flatness a=1.2"]["correction_effort_m2_s3"] < figs[best]["correction_effort_m2_s3"]
        assert cheaper == (scen != "TB3 sinusoid"), scen
    # "Model mismatch ... the pose trackers correct it"
    radius = _rms(_figures("stress", 4))
    assert min(radius["flatness"], radius["flatness PID a=1.2"]) > 5 * max(radius["kanayama"], radius["ltv_lqr"])
    # "NMPC and MPPI ... do not find the turn-around of case 5"
    case5 = _figures("paper", 4)
    assert min(case5["nmpc"]["final_error_m"], case5["mppi"]["final_error_m"]) > 0.3
    # "At rest, at a cusp, at the wheel limits it converges, at a small multiple of the best RMS"
    for index in (0, 1, 3):
        rms = _rms(_figures("stress", index))
        assert rms["flatness"] < 3 * min(rms.values())


def _printed_close(got: float, printed: str) -> bool:
    """``got`` rounds to ``printed``: within half a unit of its last digit (and 1e-9 relative)."""
    mantissa, _, exponent = printed.lower().partition("e")
    digits = len(mantissa.split(".")[1]) if "." in mantissa else 0
    half = 0.5 * 10.0 ** (-digits) * 10.0 ** (int(exponent) if exponent else 0)
    return abs(got - float(printed)) <= half * (1 + 1e-9) + 1e-9 * abs(got)


PAPER = sorted((ROOT / "src" / "flatrack" / "scenarios" / "paper").glob("case*.toml"))


def test_stored_paper_summary_is_todays():
    """The report's summary (README's closed-form figure): every paper case rerun, to its printed digits."""
    import flatrack

    rows = update_docs.table_rows(update_docs.first_table(update_docs.paper_section("Summary")))
    assert len(rows) == len(PAPER) == 12
    for path, row in zip(PAPER, rows):
        m = flatrack.simulate(flatrack.load_scenario(path)).metrics
        assert path.name.startswith(f"case{row[0].split()[0]}_"), (path.name, row)
        for col, key in ((3, "max_deviation_m"), (4, "settling_time_s"), (5, "steady_state_mean_error_m")):
            if row[col] == "n/a":
                assert m[key] is None, (path.name, key)
            else:
                assert _printed_close(m[key], row[col]), f"{path.name}: {key} {m[key]!r}, stored {row[col]}"
        # Rounding noise of the ODE solver, not a figure to reproduce: both under the 1e-8 m tolerance.
        assert m["closed_form_max_abs_diff_m"] < 1e-8 and float(row[6]) < 1e-8
    assert update_docs.paper_closed_form_max() < 1e-8


def test_printed_close():
    assert _printed_close(0.22787, "0.2279") and not _printed_close(0.2278, "0.2279")
    assert _printed_close(2.2253e-08, "2.23e-08") and not _printed_close(2.24e-08, "2.23e-08")


#: MuJoCo's contact solver iterates to a tolerance, so a few-ulp difference of another CPU can
#: move a physics run by more than the kinematic simulators' rounding; 1e-3 relative is still
#: below the 3 significant digits the tables print, 1e-7 m absolute for steady errors near zero.
PHYSICS_RTOL, PHYSICS_ATOL = 1e-3, 1e-7


def test_stored_physics_run_is_todays():
    pytest.importorskip("mujoco")
    from flatrack.apps.physics_report import physics_gap

    got = physics_gap(cases=(4,), robots=("turtlebot3_burger",), radius_errors=(0.0,))[0]
    want = next(r for r in update_docs.load_source("physics")["feedback_0"]
                if (r["case"], r["robot"], r["radius_error"]) == (4, "turtlebot3_burger", 0.0))
    for plant in ("kinematic", "mujoco"):
        for field in update_docs.PHYSICS_FIELDS:
            g, w = got[plant].get(field), want[plant][field]
            if w is None:
                assert g is None or plant == "kinematic", (plant, field)
                continue
            assert math.isclose(g, w, rel_tol=PHYSICS_RTOL, abs_tol=PHYSICS_ATOL), \
                f"case 4 TurtleBot, {plant}: {field} {g!r}, stored {w!r}; rerun python scripts/update_docs.py --run physics"


def test_readme_figures_are_the_recorded_runs():
    """README.md's headline figures are a generated block (not a hand copy of bench/results.json)."""
    text = (ROOT / "README.md").read_text()
    assert "<!-- BEGIN GENERATED readme-figures" in text
    section = text[text.index("## Figures"):text.index("Details, spreads and the machine")]
    assert FIGURE.findall(update_docs.MARKER.sub("", section)) == []


def test_stored_observer_study_is_todays():
    """docs/robust.md section 2: the whole study reruns in seconds (the C sensor loop)."""
    stored = update_docs.load_source("observers")
    fresh = update_docs.run_observers(None)
    assert len(fresh["rows"]) == len(stored["rows"])
    for got, want in zip(fresh["rows"], stored["rows"]):
        name = f"order {want['order']}, {want['bandwidth']} rad/s"
        for key in ("disturbance_peak", "noise_h2_per_sqrt_s", "predicted_circle_m"):
            assert math.isclose(got[key], want[key], rel_tol=RTOL, abs_tol=ATOL), (name, key)
        for case, scales in want["measured"].items():
            for scale, value in scales.items():
                assert math.isclose(got["measured"][case][scale], value, rel_tol=RTOL, abs_tol=ATOL), \
                    f"{name}, {case} at {scale}: {got['measured'][case][scale]!r}, stored {value!r}; " \
                    f"rerun python scripts/update_docs.py --run observers"


def test_robust_prose_claims_hold_in_the_stored_run():
    rows = {(r["order"], r["bandwidth"]): r for r in update_docs.load_source("observers")["rows"]}
    circle = {k: r["measured"]["circle"]["1.05"] for k, r in rows.items()}
    assert min(circle, key=circle.get) == (2, 6.0)                   # the shipped circle observer
    pd = rows[(0, None)]["measured"]["polynomial"]
    # "Every observer fast enough for Criterion 2 (from about 2 rad/s) more than doubles the noise error"
    for key, r in rows.items():
        if key[0]:
            assert (r["disturbance_peak"] < 1.0) == (key[1] > 2.0), key
            if key[1] >= 2.0:
                assert r["measured"]["polynomial"]["1"] > 2 * pd["1"], key
    slow = rows[(1, 0.1)]                                             # ...the shipped slow one fails it
    assert slow["disturbance_peak"] > 1.0
    assert slow["measured"]["polynomial"]["1"] <= 1.2 * pd["1"] and slow["measured"]["polynomial"]["1.05"] < pd["1.05"]


def test_method_settling_times_are_the_reports():
    """docs/method.md quotes case 6's settling times (closed form, A and B): they are the report's."""
    rows = update_docs.table_rows(update_docs.first_table(update_docs.paper_section("Summary")))
    settling = {r[1]: r[4] for r in rows if r[0] == "6 Circle"}
    text = (ROOT / "docs" / "method.md").read_text()
    assert f"{settling['A']} s\nwith A, {settling['B']} s with B" in text


def test_kanayama_loses_the_circle_with_sensors_from_any_start():
    """The chaotic run of docs/compare.md: whatever the last bits, Kanayama loses case 6's circle with sensors."""
    from flatrack.apps.compare import load_compare, run_one

    plan = load_compare("stress")
    scen = plan.scenarios[5]
    entry = next(c for c in plan.controllers if c.label == "kanayama")
    scenario, dt = plan.loop_settings(scen.load())
    rms, failed = [], 0
    for k in range(3):
        moved = scenario if k == 0 else scenario.replace(
            initial=replace(scenario.initial, x=scenario.initial.x + k * update_docs.CONDITION_SHIFT_M))
        row = run_one(plan, moved, dt, entry, plan.seeds[0])[0]
        rms.append(row["rms_error_m"])
        failed += bool(row.get("failure"))
    assert failed == 3, rms                                           # it loses the circle every time
    assert max(rms) / min(rms) > 1 + update_docs.CONDITION_RTOL      # chaotic indeed


# ----------------------------------------------------------------------------- the stored Pareto run

#: Reruns of the stored Pareto run: (scenario index, family, scale). Closed-form laws in C (the stored
#: run's backend), well inside the limits' switching (no saturating point: there C and Python, and
#: two CPUs, part by more than RTOL, see flatrack.apps.compare), a second or less each.
PARETO_RERUNS = (
    (3, "flatness", 2.0 ** 0.5),
    (0, "kanayama", 0.5),
    (1, "ramsete", 2.0),
    (3, "ltv_lqr", 1.0),
    (4, "pure_pursuit", 2.0 ** -0.5),
    (2, "feedforward", 2.0),
)


def _pareto() -> dict:
    return update_docs.load_source("pareto")


def test_pareto_run_takes_its_controllers_from_the_suite():
    from flatrack.apps.compare import load_compare

    suite = load_compare(update_docs.PARETO_SUITE)
    names = [c.label for c in suite.controllers if c.label == c.name]
    plan = update_docs.pareto_plan()
    assert [c.label for c in plan.controllers] == [n for n in names if n not in update_docs.PARETO_LEFT_OUT]
    assert [c.label for c in update_docs.pareto_plan(include_all=True).controllers] == names
    stored = _pareto()
    assert stored["controllers"] == [c.label for c in plan.controllers]
    assert stored["scenarios"] == [s.label for s in plan.scenarios]
    assert stored["family"] == {"points": plan.pareto.points, "min_scale": plan.pareto.min_scale,
                                "max_scale": plan.pareto.max_scale}
    for scen, fams in stored["points"].items():
        assert sorted(fams) == sorted(stored["controllers"]), scen
        assert all(len(pts) == plan.pareto.points for pts in fams.values()), scen


def _close_scale(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9)


@pytest.mark.parametrize(("index", "family", "scale"), PARETO_RERUNS)
def test_stored_pareto_point_is_todays(index, family, scale):
    from flatrack.apps.compare import run_one

    plan = update_docs.pareto_plan()
    scen = plan.scenarios[index]
    entry = next(c for c in plan.all_controllers if (c.family or c.label) == family and _close_scale(c.scale, scale))
    scenario, dt = plan.loop_settings(scen.load())
    row = run_one(plan, scenario, dt, entry, plan.seeds[0])[0]
    want = next(p for p in _pareto()["points"][scen.label][family] if _close_scale(p["scale"], scale))
    assert not want["failed"] and not row.get("failure")
    for field in ("rms_error_m", "correction_effort_m2_s3", "peak_accel_m_s2"):
        assert math.isclose(float(row[field]), want[field], rel_tol=RTOL, abs_tol=ATOL), \
            f"{scen.label} / {family} x{scale:.3g}: {field} {row[field]!r}, stored {want[field]!r}; " \
            f"rerun python scripts/update_docs.py --run pareto"


def test_pareto_figures_are_linked_and_small():
    text = (ROOT / "docs" / "compare.md").read_text()
    from flatrack.apps.compare_report import _slug

    for scen in _pareto()["scenarios"]:
        name = f"img/pareto_{_slug(scen)}.png"
        assert f"]({name})" in text, name
        # Palette PNGs (update_docs.PARETO_IMG_COLORS): a repository keeps every version of them.
        assert (ROOT / "docs" / name).stat().st_size < 60_000, name


def test_pareto_prose_claims_hold_in_the_stored_run():
    """The statements under "Pareto fronts: who wins at which effort" in docs/compare.md."""
    from flatrack.apps.compare_report import PARETO_AXES, dominates, lowest_error_segments

    stored = _pareto()
    scenarios = stored["scenarios"]
    case5, case6 = scenarios[4], scenarios[5]
    effort, peak = PARETO_AXES[0][0], PARETO_AXES[1][0]
    leaders = update_docs.pareto_leaders(effort)
    # "At low effort ... the lowest in every case but ... case 5, where Ramsete's gentlest points are cheaper"
    assert leaders["flatness"]["cheapest"] == [s for s in scenarios if s != case5]
    assert leaders["ramsete"]["cheapest"] == [case5]
    assert leaders["flatness"]["somewhere"] == scenarios      # "it leads at some effort level in every case"
    # "At the largest correction efforts ... Kanayama, Ramsete or the exact feedforward, in every case but case 5"
    assert leaders["flatness"]["most accurate"] == [case5]
    assert {s for f in ("kanayama", "ramsete", "feedforward") for s in leaders[f]["most accurate"]} == \
        set(scenarios) - {case5}
    # "case 6: the flatness tracker's and the exact feedforward's fronts dominate every pose tracker's, both costs"
    for cost in (effort, peak):
        fr = update_docs._pareto_fronts(case6, cost)
        for law in ("flatness", "feedforward"):
            for peer in ("kanayama", "ramsete", "ltv_lqr", "pure_pursuit"):
                assert dominates(fr[law], fr[peer]), (cost, law, peer)
    # "their fronts interleave against peak acceleration in most cases": flatness, feedforward, flatness
    # (or the reverse) lead in turn somewhere on the axis.
    # README.md: "in most of the paper's cases ... lowest error at low correction effort and stiffer laws
    # (Kanayama, Ramsete) at high effort".
    assert len(leaders["flatness"]["cheapest"]) > len(scenarios) / 2
    assert len(leaders["kanayama"]["most accurate"] + leaders["ramsete"]["most accurate"]) > len(scenarios) / 2
    interleaved = 0
    for scen in scenarios:
        seq = [seg[2] for seg in lowest_error_segments(update_docs._pareto_fronts(scen, peak))
               if seg[2] in ("flatness", "feedforward")]
        interleaved += len(seq) >= 3
    assert interleaved > len(scenarios) / 2
