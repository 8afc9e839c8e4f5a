"""`teleop report RUN_DIR`: the paper's figures and report.md for a run, errors against delay for a sweep.
(A real-time run is reported in test_sweep_hil.py, on a case of a hil sweep.)"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from teleop.cli import main


def teleop(*args):
    return subprocess.run([sys.executable, "-m", "teleop", *args], capture_output=True, text=True, timeout=120)


def test_report_of_a_simulate_run(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["simulate", "--delay-ms", "100", "--duration", "2", "--no-plots", "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["report", str(run)]) == 0
    assert str(run / "report.md") in capsys.readouterr().out
    report = (run / "report.md").read_text()
    metrics = json.loads((run / "metrics.json").read_text())
    assert report.startswith("# Run run\n") and "offline engine, T = 100 ms" in report
    for key, value in metrics.items():  # every metric is in the table; a nested one by its dotted names
        if isinstance(value, dict):
            assert all(f"| {key}.{sub}" in report for sub in value), key
        else:
            assert f"| {key} |" in report
    assert f"| passivity.energy_min_j | {metrics['passivity']['energy_min_j']:.4g} |" in report
    negative = "true" if metrics["passivity"]["delay_aligned"]["negative"] else "false"
    assert f"| passivity.delay_aligned.negative | {negative} |" in report
    assert f"| position_error_rms_m | {metrics['position_error_rms_m']:.4g} |" in report
    for png in ("positions_forces.png", "errors.png", "control.png"):
        assert (run / png).stat().st_size > 10_000
        assert f"]({png})" in report


def test_report_of_a_sweep(tmp_path):
    sweep = tmp_path / "sw"
    assert main(["sweep", "--delays-ms", "0,100", "--param", "rate_hz=500,1000", "--duration", "2", "--workers", "1",
                 "--no-plots", "--out", str(sweep)]) == 0  # fmt: skip
    assert not (sweep / "position_error_vs_delay.png").exists()
    r = teleop("report", str(sweep))  # the console script, once
    assert r.returncode == 0, r.stderr
    report = (sweep / "report.md").read_text()
    assert "Mode: sim" in report and "swept: delay_ms, rate_hz" in report and "4 ok" in report
    for row in json.loads((sweep / "results.json").read_text())["rows"]:
        assert f"| {row['case_id']} | ok | {row['delay_ms']:g} | {row['rate_hz']:g} |" in report
    for png in ("position_error_vs_delay.png", "force_error_vs_delay.png"):
        assert (sweep / png).stat().st_size > 10_000 and f"]({png})" in report


def test_bad_run_directories(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "results.json").write_text("{not json")
    (tmp_path / "no_trace").mkdir()
    (tmp_path / "no_trace" / "metrics.json").write_text("{}")
    for name, match in (
        ("missing", "no such directory"),
        ("empty", "neither a run (metrics.json and a trace) nor a sweep (results.json)"),
        ("no_trace", "neither a run"),
        ("broken", "cannot read sweep results"),
    ):
        assert main(["report", str(tmp_path / name)]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and match in lines[0] and lines[0].startswith("teleop report: error:"), lines


@pytest.mark.parametrize("args", [[], ["a", "b"]])
def test_wrong_arguments(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["report", *args])
    assert exc.value.code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1
