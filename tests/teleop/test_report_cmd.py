"""`teleop report RUN_DIR`: the paper's figures and report.md for a run, errors against delay for a sweep.
(A real-time run is reported in test_sweep_hil.py, on a case of a hil sweep.) `teleop report DIR_A DIR_B`: the
two stations' directories of a two-host run, here two stations on loopback, each with its own --out and the
scenario's duration_s (no --duration); across two network namespaces in test_two_hosts.py."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from hil.analysis.passivity import aligned_ports, passivity_metrics
from hil.config import to_toml
from hil.record.trace import read_trace
from master_station import station as master_station
from slave_station import station as slave_station
from teleop.cli import main
from teleop.scenario import Scenario
from tests.cli_run import check_one_line, run_in_process
from tests.conftest import free_port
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
from tests.teleop.test_clock_offset import shifted_copy

DEMO_KEYS = ("delay_ms", "duration_s", "position_error_rms_m", "force_error_rms_n", "passivity", "measured_delay_ms",
             "measured_delay_slave_to_master_ms", "loop", "counters", "stable", "recorded_s", "tracking_window_s")


def teleop(*args):
    return subprocess.run([sys.executable, "-m", "teleop", *args], capture_output=True, text=True, timeout=120)


def test_report_of_a_simulate_run(tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    assert main(["simulate", "--delay-ms", "100", "--duration", "2", "--no-plots", "--out", str(run)]) == 0
    capsys.readouterr()
    figures = capture(monkeypatch)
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
    assert_run_figures(figures, read_trace(run / "trace.arrows"))  # the figures plot the run's trace
    for png in ("positions_forces.png", "errors.png", "control.png"):
        assert_png_of_a_run_figure(run / png)
        assert f"]({png})" in report


def test_report_of_a_sweep(tmp_path, monkeypatch):
    sweep = tmp_path / "sw"
    assert main(["sweep", "--delays-ms", "0,100", "--param", "rate_hz=500,1000", "--duration", "2", "--workers", "1",
                 "--no-plots", "--out", str(sweep)]) == 0  # fmt: skip
    assert not (sweep / "position_error_vs_delay.png").exists()
    r = teleop("report", str(sweep))  # the console script, once
    assert r.returncode == 0, r.stderr
    report = (sweep / "report.md").read_text()
    assert "Mode: sim" in report and "swept: delay_ms, rate_hz" in report and "4 ok" in report
    rows = json.loads((sweep / "results.json").read_text())["rows"]
    for row in rows:
        assert f"| {row['case_id']} | ok | {row['delay_ms']:g} | {row['rate_hz']:g} |" in report
    # the figures made again here (on a copy), kept: the results' points; the console script's PNGs
    # are these figures pixel for pixel
    again = tmp_path / "again"
    shutil.copytree(sweep, again)
    figures = capture(monkeypatch)
    assert main(["report", str(again)]) == 0
    assert_sweep_figures(figures, rows, ["rate_hz"])
    for png in ("position_error_vs_delay.png", "force_error_vs_delay.png"):
        assert f"]({png})" in report
        assert_png(sweep / png, SWEEP_PNG_SHAPE)
        assert_same_png(sweep / png, again / png)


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


@pytest.fixture(scope="module")
def two_station_dirs(tmp_path_factory):
    """runA/ (master) and runB/ (slave) of two stations on loopback, each run for the scenario's duration_s."""
    tmp = tmp_path_factory.mktemp("two")
    (tmp / "scenario.toml").write_text(to_toml(Scenario(delay_ms=0.0, duration_s=2.5)))
    port = free_port()
    common = ["--config", str(tmp / "scenario.toml"), "--prefix", f"test/{port}", "--peer-timeout", "30"]
    argv = {
        "slave": ["-m", "slave_station", "--listen", f"tcp/127.0.0.1:{port}", "--out", str(tmp / "runB"), *common],
        "master": ["-m", "master_station", "--connect", f"tcp/127.0.0.1:{port}", "--out", str(tmp / "runA"), *common],
    }
    procs = {r: subprocess.Popen([sys.executable, *a], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for r, a in argv.items()}  # fmt: skip
    try:
        codes = {r: p.wait(90) for r, p in procs.items()}  # they stop by themselves: duration_s of the config
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    assert codes == {"slave": 0, "master": 0}, {r: p.stderr.read() for r, p in procs.items()}
    return tmp


def test_report_of_two_station_directories(two_station_dirs, tmp_path, capsys, monkeypatch):
    tmp = two_station_dirs
    for role, d in (("master", "runA"), ("slave", "runB")):
        last_t = read_trace(tmp / d / f"{role}_trace.arrows")["t"][-1]
        assert 2.45 <= last_t < 2.5, (role, last_t)  # the config's 2.5 s
    out = tmp_path / "one"
    # the slave's directory first, the scenario found by --config
    figures = capture(monkeypatch)
    assert main(["report", str(tmp / "runB"), str(tmp / "runA"), "--config", str(tmp / "scenario.toml"),
                 "--out", str(out)]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert f"teleop report: {out / 'report.md'}" in printed and "clock offset (slave - master)" in printed
    m = json.loads((out / "metrics.json").read_text())
    assert all(k in m for k in DEMO_KEYS), [k for k in DEMO_KEYS if k not in m]
    assert m["stable"] and not m["incomplete"] and m["duration_s"] == 2.5 and m["position_error_rms_m"] < 5e-3
    assert m["stations"] == {"master": str(tmp / "runA"), "slave": str(tmp / "runB")}
    # one host, one clock: the true offset is 0
    assert abs(m["clock_offset_ms"]) <= m["clock_offset_uncertainty_ms"] < 5.0, m
    assert m["clock_offset_round_trip_ms"] == pytest.approx(2 * m["clock_offset_uncertainty_ms"])
    assert (out / "recording.rrd").stat().st_size > 10_000
    for name in ("positions_forces.png", "errors.png", "control.png"):
        assert_png_of_a_run_figure(out / name)
    # what they plot: the stations' traces as written to --out (on the master's clock), the slave's time axis
    assert_run_figures(figures, station_run_plotted(out))
    report = (out / "report.md").read_text()
    assert "Two hosts (master: " in report and "| clock_offset_uncertainty_ms |" in report
    # the slave's clock 1234.5 ms ahead (a copy): recovered, and the run measures the same on the master's clock
    a, b = shifted_copy(tmp / "runA", tmp / "runB", tmp_path, 1234.5)
    assert main(["report", str(a), str(b), "--config", str(tmp / "scenario.toml"), "--out", str(tmp_path / "sh"),
                 "--no-plots", "--duration", "3"]) == 0  # fmt: skip
    shifted = json.loads((tmp_path / "sh" / "metrics.json").read_text())
    assert shifted["clock_offset_ms"] == pytest.approx(m["clock_offset_ms"] + 1234.5, abs=1e-6)
    assert shifted["clock_offset_uncertainty_ms"] == pytest.approx(m["clock_offset_uncertainty_ms"], abs=1e-6)
    assert shifted["duration_s"] == 3.0 and not (tmp_path / "sh" / "errors.png").exists()
    for key in ("position_error_rms_m", "force_error_rms_n"):
        assert shifted[key] == pytest.approx(m[key], rel=1e-9)
    # the energy: the same but for the rounding of the shifted unix seconds (0.24 us at 1.7e9 s, a few ulps
    # after two shifts). The slave's samples are interpolated at the master's, and the final energy is a small
    # difference of the energies in and out: a shift that small moves it measurably (once 1.4 %, 2.4e-6 J for
    # 0.24 us; those traces gave 9.5e-6 J for 1 us). The bound: the same traces with the slave's clock moved
    # by 1 us either way
    mt, st = read_trace(out / "master_trace.arrows"), read_trace(out / "slave_trace.arrows")

    def energy(shift_s: float) -> dict:
        ports = aligned_ports((mt["wall_time_s"], mt["f_h"], mt["dx_m"]),
                              (st["wall_time_s"] + shift_s, st["f_e"], st["dx_s"]))  # fmt: skip
        return passivity_metrics(*ports)

    assert energy(0.0)["energy_final_j"] == pytest.approx(m["passivity"]["energy_final_j"], rel=1e-9)
    for key in ("energy_min_j", "energy_final_j"):
        bound = max(abs(energy(d)[key] - m["passivity"][key]) for d in (-1e-6, 1e-6))
        assert abs(shifted["passivity"][key] - m["passivity"][key]) <= bound + 1e-12, (key, bound)
    for key in ("measured_delay_ms", "measured_delay_slave_to_master_ms"):
        assert shifted[key]["p50"] == pytest.approx(m[key]["p50"], abs=1e-6)


def test_bad_two_station_directories(two_station_dirs, tmp_path, capsys):
    tmp = two_station_dirs
    a, b, cfg = str(tmp / "runA"), str(tmp / "runB"), str(tmp / "scenario.toml")
    (tmp_path / "bad.toml").write_text("delay_ms = 'x'\n")
    for argv, match in (
        ([a, a, "--config", cfg], "both hold the master's trace"),
        ([a, str(tmp_path), "--config", cfg], "no station trace"),
        ([a, b], "give --config FILE"),
        ([a, b, "--config", str(tmp_path / "bad.toml")], "bad.toml"),
        ([a, b, "--config", cfg, "--out", a], "is a station's directory"),
        ([a], "one station's directory"),
        ([a, "--out", str(tmp_path / "x")], "--out is for two stations' directories"),
        ([a, b, a], "not 3"),
    ):
        assert main(["report", *argv]) == 2, argv
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and match in lines[0] and lines[0].startswith("teleop report: error:"), (argv, lines)


@pytest.mark.parametrize("duration", ["0", "-1", "'long'", "nan"])
def test_a_station_refuses_a_bad_duration_in_its_config(tmp_path, duration):
    (tmp_path / "s.toml").write_text(f"duration_s = {duration}\n")
    for main_ in (master_station.main, slave_station.main):
        code, stderr = run_in_process(main_, ["--config", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")])
        check_one_line(code, stderr, ["duration_s must be a positive number of seconds"])


def test_wrong_arguments(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["report"])
    assert exc.value.code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1
