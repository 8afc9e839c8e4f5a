"""`teleop sweep --draws N`: Monte Carlo over the true plants. The draws lie inside the bounds and are
reproducible from the seed; a sweep's summary (fraction stable, worst case) and its figure agree with its
results rows; resume completes a partial draws sweep without rerunning finished cases; bad input is one line."""

from __future__ import annotations

import json
import shutil
from collections import Counter

import numpy as np
import pytest

from hil.config import from_mapping, to_mapping
from hil.control.sliding import Bounds
from teleop.cli import main
from teleop.draws import DrawRanges, draw_plants, drawn_names, plant_ranges, summarize
from teleop.scenario import Scenario
from teleop.sweep import GridError, build_cases
from tests.cli_run import check_one_line, run_in_process
from tests.teleop.figures import capture

# pf (direct force reflection) at 100 ms is unstable for some of these plants and stable for others (seed 0)
SWEEP = ["--controller", "pf", "--delays-ms", "0,100", "--draws", "3", "--duration", "2", "--workers", "1"]


def _base() -> Scenario:
    """The defaults with a [draws] table and paper bounds of their own (the robot's mass degenerate)."""
    return from_mapping(Scenario, {
        "draws": {"hand": {"mass_kg": {"min": 0.2, "max": 2.0}},
                  "environment": {"stiffness_npm": {"min": 0, "max": 0}}},
        "controllers": {"paper": {"master": {"mass_bounds": {"min": 0.05, "max": 0.5}},
                                  "slave": {"mass_bounds": {"min": 4, "max": 4}}}},
    })  # fmt: skip


def test_draws_lie_inside_the_bounds_and_are_reproducible_from_the_seed():
    base = _base()
    cases = build_cases("sim", base, [0.0, 200.0], {"controller": ["paper", "pp"]}, draws=40)
    assert len(cases) == 40 * 2 * 2 and len({c.case_id for c in cases}) == len(cases)
    assert [c.params["draw"] for c in cases] == sorted(c.params["draw"] for c in cases)  # the draw varies slowest
    ranges = plant_ranges(base)
    assert ranges["master_device"]["mass_kg"] == Bounds(0.05, 0.5)
    assert ranges["slave_robot"]["damping_nspm"] == Bounds(1.0, 3.0)  # the paper's slave bounds, by default
    assert ranges["hand"]["mass_kg"] == Bounds(0.2, 2.0) and ranges["hand"]["stiffness_npm"] == Bounds(1.5, 4.5)
    for case in cases:
        sc = case.scenario
        assert sc.draws is None  # a case is a plain scenario
        assert set(case.drawn) == set(drawn_names())
        for plant, fields in ranges.items():
            for name, b in fields.items():
                value = getattr(getattr(sc, plant), name)
                assert b.min <= value <= b.max, (plant, name, value, b)
                assert case.drawn[f"{plant}.{name}"] == value
        assert sc.slave_robot.mass_kg == 4.0 and sc.environment.stiffness_npm == 0.0  # degenerate ranges
        assert sc.master_device.stiffness_npm == base.master_device.stiffness_npm  # not drawn: kept
    # every grid point meets the same plants in draw i (common random numbers); the draws differ
    by_draw: dict[int, set] = {}
    for c in cases:
        by_draw.setdefault(c.params["draw"], set()).add(tuple(sorted(c.drawn.items())))
    assert all(len(plants) == 1 for plants in by_draw.values())
    assert len({next(iter(p)) for p in by_draw.values()}) == 40
    # spread over the range, not stuck at one end
    masses = np.array([c.drawn["hand.mass_kg"] for c in cases if c.params["delay_ms"] == 0 and c.params["controller"]
                       == "paper"])  # fmt: skip
    assert masses.min() < 0.6 and masses.max() > 1.6
    # reproducible: the same cases again, and a draw rebuilt on its own from (seed, index)
    again = build_cases("sim", base, [0.0, 200.0], {"controller": ["paper", "pp"]}, draws=40)
    assert [(c.case_id, to_mapping(c.scenario)) for c in again] == [(c.case_id, to_mapping(c.scenario)) for c in cases]
    sc5 = base.replace(controller="pp", delay_ms=200.0)
    five = next(c for c in cases if c.params == {"delay_ms": 200.0, "draw": 5, "controller": "pp"})
    assert draw_plants(sc5, 5)[0] == five.scenario
    other_seed = build_cases("sim", base.replace(seed=1), [0.0], {}, draws=3)
    assert [c.drawn for c in other_seed] != [c.drawn for c in cases[:12:4]]


def test_degenerate_and_default_ranges():
    sc, values = draw_plants(Scenario(), 0)
    assert values["slave_robot.mass_kg"] == 5.0  # the paper's robot mass bounds are 5..5
    assert 0.1 <= values["master_device.mass_kg"] <= 0.9 and 0.1 <= values["master_device.damping_nspm"] <= 1.1
    assert 25.0 <= values["environment.stiffness_npm"] <= 75.0 and 0.5 <= values["hand.damping_nspm"] <= 1.5
    assert DrawRanges().environment.damping_nspm == Bounds(5.0, 15.0)  # +-50 % around Table I's 10 N s/m


def test_summary_counts_only_the_draws_that_ran():
    e_p, e_f = "position_error_rms_m", "force_error_rms_n"
    rows = [
        {"case_id": "a", "status": "ok", "delay_ms": 0.0, "draw": 0, e_p: 0.1, e_f: 3},
        {"case_id": "b", "status": "ok", "delay_ms": 0.0, "draw": 1, e_p: 0.3, e_f: 1},
        {"case_id": "c", "status": "unstable", "delay_ms": 0.0, "draw": 2, e_p: 9.0},
        {"case_id": "d", "status": "failed", "delay_ms": 0.0, "draw": 3},
        {"case_id": "e", "status": "pending", "delay_ms": 5.0, "draw": 0},
    ]  # fmt: skip
    first, second = summarize(rows, ["delay_ms"])
    assert first["stable_fraction"] == pytest.approx(2 / 3) and first["unstable_draws"] == [2]
    assert (first["draws"], first["ran"], first["not_run"]) == (4, 3, 1)
    assert (first["worst_position_error_rms_m"], first["worst_position_error_rms_m_draw"]) == (0.3, 1)
    assert (first["worst_force_error_rms_n"], first["worst_force_error_rms_n_case"]) == (3, "a")
    assert second["stable_fraction"] is None and second["worst_position_error_rms_m"] is None


@pytest.fixture(scope="module")
def draws_sweep(tmp_path_factory):
    """The 3-draw x 2-delay sweep, run once in this process: (directory, figures kept)."""
    out = tmp_path_factory.mktemp("draws") / "sw"
    with pytest.MonkeyPatch.context() as mp:
        figures = capture(mp)
        code, err = run_in_process(main, ["sweep", *SWEEP, "--out", str(out)])
    assert code == 0, err
    return out, figures


def test_summary_and_figure_agree_with_the_results(draws_sweep):
    out, figures = draws_sweep
    results = json.loads((out / "results.json").read_text())
    rows = results["rows"]
    assert results["parameters"] == ["delay_ms", "draw", "controller"]
    assert len(rows) == 6 and {r["status"] for r in rows} == {"ok", "unstable"}  # a mix, so the fraction says something
    base = from_mapping(Scenario, {})
    for r in rows:  # each row carries its draw and the plant drawn, which the draw index gives back
        sc = base.replace(controller="pf", delay_ms=r["delay_ms"], duration_s=2.0)
        assert {n: r[n] for n in drawn_names()} == draw_plants(sc, r["draw"])[1]
        case = json.loads((out / "cases" / r["case_id"] / "scenario.json").read_text())
        assert case["hand"]["mass_kg"] == r["hand.mass_kg"] and "draws" not in case
    data = json.loads((out / "draws.json").read_text())
    assert data["parameters"] == ["delay_ms", "controller"] and data["seed"] == 0
    assert len(data["summary"]) == 2
    for s in data["summary"]:
        mine = [r for r in rows if r["delay_ms"] == s["delay_ms"]]
        ok = [r for r in mine if r["status"] == "ok"]
        assert s["stable_fraction"] == len(ok) / len(mine) and s["draws"] == 3
        assert s["unstable_draws"] == sorted(r["draw"] for r in mine if r["status"] == "unstable")
        for metric in ("position_error_rms_m", "force_error_rms_n"):
            worst = max(ok, key=lambda r: r[metric], default=None)
            assert s[f"worst_{metric}"] == (worst[metric] if worst else None)
            assert s[f"worst_{metric}_draw"] == (worst["draw"] if worst else None)
    md = (out / "draws.md").read_text()
    assert md.count("\n| ") == 3 and "fraction stable" in md  # header and one line per grid point
    # the figure: at each delay, the stable draws' values as points and the unstable ones as red marks
    assert (out / "draws_spread.png").stat().st_size > 10_000
    axes = figures["draws_spread.png"].axes
    assert len(axes) == 2
    delays = sorted({r["delay_ms"] for r in rows})
    for ax, metric in zip(axes, ("position_error_rms_m", "force_error_rms_n"), strict=True):
        stable = [c for c in ax.collections if str(c.get_gid()).startswith("stable|")]
        unstable = [c for c in ax.collections if str(c.get_gid()).startswith("unstable|")]
        assert [c.get_gid() for c in stable] == ["stable|controller=pf"]
        points = np.asarray(stable[0].get_offsets()).reshape(-1, 2)
        marks = np.asarray(unstable[0].get_offsets()).reshape(-1, 2)
        for i, d in enumerate(delays):
            at = np.abs(points[:, 0] - i) < 0.5
            want = sorted(r[metric] for r in rows if r["delay_ms"] == d and r["status"] == "ok")
            assert sorted(points[at, 1]) == want, (metric, d)
            n_unstable = sum(r["delay_ms"] == d and r["status"] == "unstable" for r in rows)
            assert int(np.sum(np.abs(marks[:, 0] - i) < 0.5)) == n_unstable, (metric, d)
    assert [t.get_text() for t in axes[1].get_xticklabels()] == ["0", "100"]


def test_resume_of_a_partial_draws_sweep_runs_only_the_cases_not_done(draws_sweep, tmp_path):
    done, _ = draws_sweep
    out = tmp_path / "sw"
    shutil.copytree(done, out)
    results = json.loads((out / "results.json").read_text())
    first = {r["case_id"]: dict(r) for r in results["rows"]}
    # as a killed sweep leaves it: two cases not run (one with a partial directory), one failed
    for i, status in ((1, "pending"), (4, "pending"), (5, "failed")):
        row = results["rows"][i]
        results["rows"][i] = {k: row[k] for k in ("case_id", "delay_ms", "draw", "controller")} | {
            "status": status, "reason": "worker failed" if status == "failed" else None}
    shutil.rmtree(out / "cases" / results["rows"][1]["case_id"])
    (out / "results.json").write_text(json.dumps(results))
    (out / "draws.json").unlink()
    kept = {r["case_id"]: (out / "cases" / r["case_id"] / "metrics.json").stat().st_ino
            for r in results["rows"] if r["status"] in ("ok", "unstable")}  # fmt: skip
    code, err = run_in_process(main, ["sweep", "--resume", str(out), "--workers", "1", "--no-plots"])
    assert code == 0, err
    assert "3 of 6 cases already done" in err and "3/3" in err
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [r["case_id"] for r in rows] == list(first)
    assert [{**r, "code_version": None} for r in rows] == [{**r, "code_version": None} for r in first.values()]
    for case_id, inode in kept.items():  # carried over as hard links, not rerun
        assert (out / "cases" / case_id / "metrics.json").stat().st_ino == inode
    assert json.loads((out / "draws.json").read_text()) == json.loads((done / "draws.json").read_text())


def test_resume_refuses_draws_flag(draws_sweep, capsys):
    code, err = run_in_process(main, ["sweep", "--resume", str(draws_sweep[0]), "--draws", "2"])
    check_one_line(code, err, ["drop --draws"])


@pytest.mark.parametrize(
    ("args", "config", "match"),
    [
        (["--draws", "0"], None, "--draws: must be > 0"),
        (["--draws", "x"], None, "--draws: not an integer"),
        (["--draws", "2", "--mode", "hil"], None, "--draws: draws the offline engine's plants"),
        (["--draws", "2", "--param", "hand.mass_kg=1,2"], None, "--param hand.mass_kg: --draws draws the true plants"),
        (["--param", "draws.hand.mass_kg.max=3"], None, "the [draws] ranges act only with --draws"),
        (["--draws", "2", "--map", "delay_ms,controller", "--controller", "pp,pf"], None, "--map: not with --draws"),
        (["--draws", "2"], "[draws.hand.mass_kg]\nmin = 2.0\nmax = 1.0\n", "draws.hand.mass_kg: min 2.0 > max 1.0"),
        (["--draws", "2"], "[draws.hand]\nmass_kg = {min = 0, max = 1}\n", "draws.hand.mass_kg: must be > 0"),
        (["--draws", "2"], "[draws.environment]\nstiffnes_npm = {min = 1, max = 2}\n",
         "draws.environment.stiffnes_npm: unknown key"),
        (["--draws", "2"], "[draws]\nhands = {}\n", "draws.hands: unknown key (known: environment, hand)"),
    ],
)  # fmt: skip
def test_bad_draws_input_is_one_line_and_exit_2(tmp_path, args, config, match):
    if config is not None:
        path = tmp_path / "c.toml"
        path.write_text(config)
        args = [*args, "--config", str(path)]
    out = tmp_path / "sw"
    code, err = run_in_process(main, ["sweep", "--delays-ms", "0", "--duration", "2", *args, "--out", str(out)])
    check_one_line(code, err, [match])
    assert not out.exists()


def test_grid_error_for_a_swept_plant_with_draws():
    with pytest.raises(GridError, match="sweep them or draw them"):
        build_cases("sim", Scenario(), [0.0], {"environment.stiffness_npm": [10.0]}, draws=2)
    # without --draws a plant is swept as any field
    assert len(build_cases("sim", Scenario(), [0.0], {"environment.stiffness_npm": [10.0, 20.0]})) == 2


def test_a_config_with_draws_leaves_ordinary_cases_as_they_were():
    """A [draws] table does not enter the cases of a sweep without --draws (same ids as without it)."""
    plain = build_cases("sim", Scenario(), [0.0, 100.0], {})
    with_table = build_cases("sim", _base().replace(controllers=Scenario().controllers), [0.0, 100.0], {})
    assert [c.case_id for c in plain] == [c.case_id for c in with_table]
    assert Counter(c.scenario.draws for c in with_table) == Counter({None: 2})


def test_report_of_a_draws_sweep(draws_sweep, tmp_path):
    out = tmp_path / "sw"
    shutil.copytree(draws_sweep[0], out)
    (out / "draws_spread.png").unlink()
    code, err = run_in_process(main, ["report", str(out)])
    assert code == 0, err
    report = (out / "report.md").read_text()
    assert "![draws spread](draws_spread.png)" in report and "| fraction stable |" in report
    assert (out / "draws_spread.png").is_file() and not (out / "position_error_vs_delay.png").exists()


def test_draws_table_of_the_config_is_kept_for_resume(tmp_path):
    """The [draws] ranges of --config are stored with the base scenario: a resume rebuilds the same cases."""
    config = tmp_path / "c.toml"
    config.write_text("[draws.hand]\nmass_kg = { min = 2.0, max = 2.0 }\n")
    out = tmp_path / "sw"
    code, err = run_in_process(main, ["sweep", "--delays-ms", "0", "--draws", "2", "--duration", "2", "--workers",
                                      "1", "--no-plots", "--config", str(config), "--out", str(out)])  # fmt: skip
    assert code == 0, err
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [r["hand.mass_kg"] for r in rows] == [2.0, 2.0]  # degenerate: that value; the others drawn
    assert rows[0]["hand.damping_nspm"] != rows[1]["hand.damping_nspm"]
    assert "[draws.hand.mass_kg]" in (out / "scenario.toml").read_text()
    code, err = run_in_process(main, ["sweep", "--resume", str(out), "--no-plots"])
    assert code == 0 and "2 of 2 cases already done" in err, err
    again = json.loads((out / "results.json").read_text())["rows"]
    assert [r["case_id"] for r in again] == [r["case_id"] for r in rows]
