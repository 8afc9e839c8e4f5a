"""`teleop sweep --mode sim` on the command line: outputs, recordings, resume, Ctrl-C and bad input."""

from __future__ import annotations

import csv
import json
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest
import rerun.chunk as rrc

from hil.config import load_toml
from hil.record.trace import read_trace
from teleop import plots
from teleop.cli import main
from teleop.scenario import Scenario
from teleop.sweep_results import flatten
from tests.teleop.figures import SWEEP_PNG_SHAPE, assert_png, assert_same_png, assert_sweep_figures, capture

EPS = "controllers.paper.slave.reaching.epsilon"  # a swept parameter of the paper's scheme
FAST = "controllers.paper.master.reaching.fast"

ENTITIES = {"/master/x_m", "/master/f_h", "/master/u_m", "/slave/x_s", "/slave/f_e", "/slave/u_s", "/errors/e_p",
            "/errors/e_f"}  # fmt: skip


def sweep(*args, timeout=180):
    return subprocess.run(
        [sys.executable, "-m", "teleop", "sweep", *args], capture_output=True, text=True, timeout=timeout
    )


def sweep_here(capsys, *args):
    """`teleop sweep ARGS` in this process (for the quick error cases): (exit code, stderr lines)."""
    try:
        code = main(["sweep", *args])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    return code, capsys.readouterr().err.strip().splitlines()


def cases_done(results_files) -> int:
    """Cases done in the first readable results.json (a sweep writes one at its start, all pending)."""
    for path in results_files:
        try:
            return sum(row["status"] in ("ok", "unstable") for row in json.loads(path.read_text())["rows"])
        except (OSError, ValueError):
            pass
    return 0


def test_grid_of_delays_and_parameters_writes_every_output(tmp_path, monkeypatch, capsys):
    out = tmp_path / "sw"
    r = sweep("--delays-ms", "0,100", "--param", f"{EPS}=0.2,0.3", "--param",
              f"{FAST}=false", "--duration", "2", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "4 cases (4 ok)" in r.stdout
    assert "4/4" in r.stderr and "done" in r.stderr  # the progress bar's last line
    spec = json.loads((out / "sweep.json").read_text())
    assert spec["mode"] == "sim" and spec["delays_ms"] == [0.0, 100.0] and spec["code_version"]
    assert spec["params"] == {EPS: [0.2, 0.3], FAST: [False]}
    assert load_toml(Scenario, out / "scenario.toml").duration_s == 2.0
    results = json.loads((out / "results.json").read_text())
    assert results["parameters"] == ["delay_ms", EPS, FAST]
    rows = results["rows"]
    with (out / "results.csv").open() as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(rows) == len(csv_rows) == 4
    for row, crow in zip(rows, csv_rows, strict=True):
        metrics = json.loads((out / "cases" / row["case_id"] / "metrics.json").read_text())
        case_sc = json.loads((out / "cases" / row["case_id"] / "scenario.json").read_text())
        assert case_sc["delay_ms"] == row["delay_ms"] == metrics["delay_ms"]
        assert case_sc["controllers"]["paper"]["slave"]["reaching"]["epsilon"] == row[EPS]
        assert row["status"] == "ok" and row["reason"] is None
        for key, value in flatten(metrics).items():  # every metric (nested ones with dotted names), in both files
            assert row[key] == value
            assert crow[key] == ("" if value is None else str(value).lower() if isinstance(value, bool) else str(value))
    # results.md: a row per case, with the swept values as given
    md = (out / "results.md").read_text().splitlines()
    assert md[0].startswith(f"| case | status | delay_ms | {EPS} | {FAST} |")
    assert len(md) == 6 and "| 0.3 | false |" in md[-1]
    assert not list(tmp_path.glob("sw.tmp-*")), "the temporary directory is renamed, not left behind"
    # what the figures plot: made again here from the results file (`teleop report`, in this process, on a
    # copy), kept: the results' points, and the sweep's PNGs are these figures pixel for pixel
    again = tmp_path / "again"
    shutil.copytree(out, again)
    figures = capture(monkeypatch)
    assert main(["report", str(again)]) == 0
    capsys.readouterr()
    assert_sweep_figures(figures, rows, [EPS, FAST])
    for png in ("position_error_vs_delay.png", "force_error_vs_delay.png"):
        assert_png(out / png, SWEEP_PNG_SHAPE)
        assert_same_png(out / png, again / png)


def test_keep_traces_gives_full_runs_with_a_recording_rerun_reads_back(tmp_path):
    out = tmp_path / "sw"
    r = sweep("--delays-ms", "0,200", "--duration", "1.5", "--keep-traces", "--no-plots", "--workers", "1",
              "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    for row in json.loads((out / "results.json").read_text())["rows"]:
        case = out / "cases" / row["case_id"]
        assert read_trace(case / "trace.arrows")["t"].size == 1500
        rows = Counter()
        for chunk in rrc.RrdReader(str(case / "recording.rrd")).stream():
            rows[str(chunk.entity_path)] += chunk.num_rows
        assert set(rows) >= ENTITIES
        assert all(rows[e] == 1500 for e in ENTITIES), rows
    assert not list(out.glob("*.png"))


def test_resume_runs_only_the_cases_not_done(tmp_path):
    out = tmp_path / "sw"
    r = sweep("--delays-ms", "0:300:100", "--duration", "2", "--no-plots", "--workers", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    results = json.loads((out / "results.json").read_text())
    first = {row["case_id"]: dict(row) for row in results["rows"]}
    # as if the sweep had stopped after two cases: one never run, one failed
    results["rows"][1] = {"case_id": results["rows"][1]["case_id"], "status": "pending", "reason": None,
                          "delay_ms": 100.0}  # fmt: skip
    results["rows"][3]["status"], results["rows"][3]["reason"] = "failed", "stations did not start"
    (out / "results.json").write_text(json.dumps(results))
    kept = out / "cases" / results["rows"][0]["case_id"] / "metrics.json"
    kept_inode = kept.stat().st_ino
    r = sweep("--resume", str(out), "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert "2 of 4 cases already done" in r.stderr and "2/2" in r.stderr
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [row["case_id"] for row in rows] == list(first)  # same cases, same ids, same order
    assert all(row["status"] == "ok" for row in rows)
    # the engine is deterministic: the rerun cases match (the code version may move on in between)
    assert [{**row, "code_version": None} for row in rows] == [{**row, "code_version": None} for row in first.values()]
    assert all(row["code_version"] for row in rows)
    assert (out / "cases" / rows[0]["case_id"] / "metrics.json").stat().st_ino == kept_inode  # not rerun
    assert not list(tmp_path.glob("sw.*")), "no temporary or old directory left behind"


def test_ctrl_c_keeps_the_cases_done_and_resume_finishes(tmp_path):
    out = tmp_path / "sw"
    # Ctrl-C in a terminal: SIGINT at its default in the sweep, even where the tests themselves run with it
    # ignored (a background job of a non-interactive shell, e.g. `bash .ci/run &`)
    p = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sweep", "--delays-ms", "0:700:100", "--duration", "6", "--workers", "1",
         "--no-plots", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not cases_done(tmp_path.glob("sw.tmp-*/results.json")) and time.monotonic() < deadline:
            time.sleep(0.02)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, stdout + stderr
    assert f"run the cases not done with: teleop sweep --resume {out}" in stdout
    statuses = Counter(row["status"] for row in json.loads((out / "results.json").read_text())["rows"])
    assert statuses["ok"] >= 1 and statuses["pending"] >= 1 and sum(statuses.values()) == 8
    r = sweep("--resume", str(out), "--no-plots", "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert f"{statuses['ok']} of 8 cases already done" in r.stderr
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [row["delay_ms"] for row in rows] == [100.0 * i for i in range(8)]
    assert all(row["status"] == "ok" for row in rows)


def test_unstable_cases_are_kept_with_their_reason(tmp_path):
    out = tmp_path / "sw"
    # the paper's continuous-time design with a 50 ms step diverges; with its 0.1 ms step it does not
    r = sweep("--paper", "--delays-ms", "200", "--param", "paper_step_s=0.0001,0.05", "--duration", "2",
              "--workers", "1", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr  # an unstable case is a result, not a failure
    assert "2 cases (1 ok, 1 unstable)" in r.stdout
    ok, unstable = json.loads((out / "results.json").read_text())["rows"]
    assert ok["status"] == "ok" and unstable["status"] == "unstable"
    metrics = json.loads((out / "cases" / unstable["case_id"] / "metrics.json").read_text())
    assert metrics["stable"] is False
    assert unstable["reason"] == metrics["unstable_reason"] == "position diverged beyond 1000 m"
    assert "| unstable | 200 | 0.05 |" in (out / "results.md").read_text()
    assert "position diverged beyond 1000 m" in (out / "results.csv").read_text()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--delays-ms", "0,abc"], "--delays-ms: not a number: 'abc'"),
        (["--delays-ms", "0:100"], "a range is start:stop:step"),
        (["--delays-ms=-5"], "delays must be >= 0"),
        (["--param", f"{EPS}x=0.1"], f"unknown parameter '{EPS}x'"),
        (["--param", "wobble=1"], "unknown parameter 'wobble'"),
        (["--param", f"{FAST}=maybe"], "expected true or false"),
        (["--param", "rate_hz"], "expected NAME=V1,V2"),
        (["--param", "rate_hz=-5"], "rate_hz: must be > 0"),
        (["--param", "seed=1", "--param", "seed=2"], "given twice"),
        (["--config", "/nonexistent/c.toml"], "cannot read config"),
        (["--duration", "0"], "--duration: must be > 0"),
        (["--duration", "2", "--delays-ms", "1000"], "leaves nothing to measure"),
        (["--mode", "hil", "--paper"], "--mode hil runs in real time"),
        (["--mode", "fast"], "invalid choice"),
        (["--rerun-connect", "rerun+http://127.0.0.1:9876/proxy"], "--rerun-connect: the live view is of the stations"),
        (["--resume", "/nonexistent/sweep"], "no such directory"),
        (["--map", "rate_hz,delay_ms"], "--map: 'rate_hz' is not swept"),
        (["--map", "delay_ms"], "--map: expected two different swept parameters"),
        (["--map-metric", "nothing"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, match):
    code, lines = sweep_here(capsys, *args, "--out", str(tmp_path / "sw"))
    assert code == 2 and len(lines) == 1 and match in lines[0], lines
    assert not (tmp_path / "sw").exists()


def test_resume_and_out_mistakes(tmp_path, capsys):
    not_a_sweep = tmp_path / "empty"
    not_a_sweep.mkdir()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x").write_text("")
    for args, match in (
        (["--resume", str(not_a_sweep)], "not a sweep directory"),
        (["--resume", str(not_a_sweep), "--delays-ms", "0"], "drop --delays-ms"),
        (["--out", str(busy), "--delays-ms", "0"], "exists and is not an empty directory"),
    ):
        code, lines = sweep_here(capsys, *args)
        assert code == 2 and len(lines) == 1 and match in lines[0], lines


def test_bad_input_from_the_console_script(tmp_path):
    r = sweep("--param", f"{EPS}x=0.1", "--out", str(tmp_path / "sw"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert f"unknown parameter '{EPS}x'" in r.stderr


def test_two_swept_parameters_give_a_stability_map(tmp_path, monkeypatch):
    out = tmp_path / "sw"
    r = sweep("--delays-ms", "0", "--param", "rate_hz=250,1000", "--param", f"{EPS}=0.05,0.2",
              "--duration", "1.5", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    png = out / "stability_map.png"
    assert_png(png)
    rows = json.loads((out / "results.json").read_text())["rows"]
    # the map made again here from the results file, kept: a cell per case at (rate_hz, epsilon) with its
    # position error written in, one panel (one delay); the sweep's PNG is this figure pixel for pixel
    kept: list = []  # the map's figure, kept by the class it is made of

    class KeptFigure(plots.Figure):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            kept.append(self)

    monkeypatch.setattr(plots, "Figure", KeptFigure)
    (tmp_path / "again").mkdir()
    plots.stability_map(rows, "rate_hz", EPS, ["delay_ms"], tmp_path / "again", "sim, 1.5 s per case")
    (ax,) = [a for a in kept[0].axes if a.patches]
    xs, ys = sorted({r["rate_hz"] for r in rows}), sorted({r[EPS] for r in rows})
    cell = {r["case_id"]: (xs.index(r["rate_hz"]), ys.index(r[EPS])) for r in rows}
    assert len(rows) == 4 and {r["status"] for r in rows} <= {"ok", "unstable"}
    ok = {cell[r["case_id"]]: f"{r['position_error_rms_m']:.2g}" for r in rows if r["status"] == "ok"}
    assert ok and {tuple(t.get_position()): t.get_text() for t in ax.texts} == ok  # stable: its value
    unstable = {cell[r["case_id"]] for r in rows if r["status"] == "unstable"}
    assert {(line.get_xdata()[0], line.get_ydata()[0]) for line in ax.get_lines()} == unstable  # a red X
    assert_same_png(png, tmp_path / "again" / "stability_map.png")
    assert all("passivity.energy_min_j" in row for row in rows)
