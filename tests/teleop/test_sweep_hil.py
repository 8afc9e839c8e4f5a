"""`teleop sweep --mode hil` end to end: netem and both stations restarted per case, as real processes."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections import Counter

import numpy as np
import rerun.chunk as rrc

from hil.record.trace import read_trace
from teleop.cli import main
from teleop.engine import simulate
from teleop.overruns import Overruns
from teleop.scenario import Scenario
from tests.teleop.figures import (
    SWEEP_PNG_SHAPE,
    assert_png,
    assert_png_of_a_run_figure,
    assert_run_figures,
    assert_same_png,
    assert_sweep_figures,
    capture,
    station_run_plotted,
)

OVERRUN_KEYS = ("overrun_fraction", "overruns", "skipped_deadlines")


def teleop(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "teleop", *args], capture_output=True, text=True, timeout=timeout)


def test_hil_sweep_reports_measured_delays_per_case(tmp_path, monkeypatch, capsys):
    out = tmp_path / "sw"
    r = teleop("sweep", "--mode", "hil", "--delays-ms", "0,200", "--duration", "3", "--settle", "0.5",
               "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 cases (2 ok)" in r.stdout
    results = json.loads((out / "results.json").read_text())
    assert results["mode"] == "hil"
    zero, two_hundred = results["rows"]
    assert zero["delay_ms"] == 0.0 and two_hundred["delay_ms"] == 200.0
    for row in (zero, two_hundred):
        assert row["status"] == "ok" and row["timing"] == "real-time" and row["warmup_s"] == 0.5
        assert row["measured_delay_ms.count"] > 1500
        for role in ("master", "slave"):
            assert row[f"loop.{role}.cycles"] > 1500 and f"loop.{role}.period_error_p99_us" in row
        assert row["counters.slave_drive_faults"] == 0 and row["counters.master_drive_faults"] == 0
        # the settle time is excluded: the tracking window starts 0.5 s after the first fresh master data
        start, end = row["tracking_window_s"]
        assert 0.5 <= start < 0.5 + 1.0 + row["delay_ms"] * 1e-3 and end > start + 1.5
        # against the offline engine on the same case and window (its window starts at T + warmup), on a host
        # that misses the deadlines these stations missed (`teleop.overruns`): 0.02-0.08 mm with the default
        # discrete laws, as the draws of the stalls vary over so short a window. Measured 0.5-2.0x on a VM
        # (three runs); 8x leaves room for a loaded host, a broken loop gives millimetres to centimetres
        delay_s, t_op = row["delay_ms"] * 1e-3, row["operator_start_s"]  # the emulated operator's start
        loops = [{k: row[f"loop.{role}.{k}"] for k in OVERRUN_KEYS} for role in ("master", "slave")]
        ref = simulate(Scenario(delay_ms=row["delay_ms"], duration_s=end - t_op + delay_s, warmup_s=start - t_op,
                                overruns=Overruns.measured(loops)))  # fmt: skip
        assert row["position_error_rms_m"] < 8.0 * ref.metrics["position_error_rms_m"], (row, ref.metrics)
    assert zero["measured_delay_ms.p50"] < 5.0
    assert 200.0 <= two_hundred["measured_delay_ms.p50"] < 205.0
    assert 200.0 <= two_hundred["measured_delay_slave_to_master_ms.p50"] < 205.0
    assert "measured delay p50 (ms)" in (out / "results.md").read_text()
    # the errors-against-delay figures made again here from results.json (`teleop report` on a copy), kept
    # open: the results' points; the sweep's PNGs are these figures pixel for pixel
    again = tmp_path / "again"
    shutil.copytree(out, again, ignore=shutil.ignore_patterns("cases"))
    figures = capture(monkeypatch)
    assert main(["report", str(again)]) == 0
    assert_sweep_figures(figures, results["rows"], [])
    for png in ("position_error_vs_delay.png", "force_error_vs_delay.png"):
        assert_png(out / png, SWEEP_PNG_SHAPE)
        assert_same_png(out / png, again / png)

    # each case is a run directory of the stations, with both stations in one recording
    case = out / "cases" / two_hundred["case_id"]
    master, slave = read_trace(case / "master_trace.arrows"), read_trace(case / "slave_trace.arrows")
    rows = Counter()
    for chunk in rrc.RrdReader(str(case / "recording.rrd")).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    expected = {f"/master/{k}": master[k] for k in ("x_m", "f_h", "u_m", "rx_delay_ms", "period_error_us")}
    expected.update({f"/slave/{k}": slave[k] for k in ("x_s", "f_e", "u_s", "rx_delay_ms", "period_error_us")})
    expected.update({f"/errors/{k}": slave[k] for k in ("e_p", "e_f")})
    for entity, values in expected.items():
        assert rows[entity] == int(np.isfinite(values).sum()) > 1000, entity

    # `teleop report` on a case (a real-time run) and on the sweep
    r = teleop("report", str(case))
    assert r.returncode == 0, r.stderr
    report = (case / "report.md").read_text()
    assert "real-time stations" in report and "measured_delay_ms.p50" in report
    # what the case's figures plot: made again here (`teleop report` on a copy), kept, against the
    # stations' traces; the console script's PNGs are these figures pixel for pixel
    case_again = tmp_path / "case_again"
    shutil.copytree(case, case_again)
    figures = capture(monkeypatch)
    assert main(["report", str(case_again)]) == 0
    capsys.readouterr()
    assert_run_figures(figures, station_run_plotted(case_again))
    for png in ("positions_forces.png", "errors.png", "control.png"):
        assert_png_of_a_run_figure(case / png)
        assert_same_png(case / png, case_again / png)
    r = teleop("report", str(out))
    assert r.returncode == 0, r.stderr
    assert two_hundred["case_id"] in (out / "report.md").read_text()
