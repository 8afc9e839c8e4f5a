"""`teleop demo` end to end: netem, slave and master as real processes on this host."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys

import psutil
import pytest
import rerun.chunk as rrc

from hil.record.trace import read_trace
from teleop.engine import simulate
from teleop.hil_metrics import hil_figures
from teleop.overruns import Overruns
from teleop.scenario import Scenario
from tests.scheduling import fifo_allowed
from tests.teleop.figures import assert_png_of_a_run_figure, assert_run_figures, capture, station_run_plotted
from tests.waiting import wait_for

LOOP_KEYS = {"rate_hz", "period_error_p50_us", "period_error_p99_us", "overruns", "cpu_percent"}


def demo(*args, timeout=180):
    return subprocess.run(
        [sys.executable, "-m", "teleop", "demo", *args], capture_output=True, text=True, timeout=timeout
    )


def test_demo_writes_a_complete_run_directory(tmp_path, monkeypatch):
    out = tmp_path / "run"
    r = demo("--delay-ms", "200", "--duration", "6", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "measured delay" in r.stdout and "late master reads" in r.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["stable"] is True and m["delay_ms"] == 200.0
    for key in ("position_error_rms_m", "force_error_rms_n", "master_chattering_rms_n", "slave_control_effort_rms_n"):
        assert key in m
    # the slave's measured one-way delay is the requested 200 ms plus the transport's fraction of a ms
    d = m["measured_delay_ms"]
    assert 200.0 <= d["p50"] < 205.0 and d["count"] > 3000  # every state received, not once per cycle
    assert 0.0 <= m["late_master_reads"]["fraction"] <= 1.0 and 0.0 <= m["late_slave_reads"]["fraction"] <= 1.0
    assert "late slave reads" in r.stdout
    assert set(m["loop"]) == {"master", "slave"}
    for role in ("master", "slave"):
        assert set(m["loop"][role]) >= LOOP_KEYS
    assert m["counters"]["slave_drive_faults"] == 0 and m["counters"]["master_drive_faults"] == 0
    master, slave = read_trace(out / "master_trace.arrows"), read_trace(out / "slave_trace.arrows")
    for role, trace in (("master", master), ("slave", slave)):
        loop = json.loads((out / f"{role}_summary.json").read_text())["loop"]
        # every cycle wrote one row, and cycles plus skipped deadlines are every deadline of the station's
        # time (1 kHz): those up to its last row, and those a last overrun skipped after it. A loaded machine
        # overruns and skips deadlines (unloaded: 5 %); a VM whose hypervisor took a quarter of its CPU
        # skipped 39 % (28 % of the cycles overran): at least half run.
        up_to_last_row = int(round(trace["t"][-1] * 1e3)) + 1
        deadlines = loop["cycles"] + loop["skipped_deadlines"]
        assert loop["cycles"] == trace["t"].size and deadlines >= up_to_last_row, (role, loop)
        assert loop["cycles"] > deadlines / 2, (role, loop)
        summary = json.loads((out / f"{role}_summary.json").read_text())
        # each reads the peer's state of one lag, fixed from the quantile of its first second's lags
        assert summary["steady_lag"]["quantile"] == 0.95 and summary["steady_lag"]["lag_periods"] is not None
        assert summary["steady_lag"]["margin_periods"] == 1
        scheduling = summary["scheduling"]
        expected = "SCHED_FIFO 50" if fifo_allowed() else "SCHED_OTHER (SCHED_FIFO refused"
        assert scheduling.startswith(expected) and m["scheduling"][role] == scheduling, (role, scheduling)
        # its other threads (the Zenoh sender, the trace writer, the drive's timers) one priority lower
        assert ("other threads SCHED_FIFO 49" in scheduling) is fifo_allowed(), (role, scheduling)
    # the proxy's threads at the stations' other threads' priority
    for d in json.loads((out / "netem_stats.json").read_text())["directions"].values():
        assert d["rt_priority"] == 49 and d["realtime"] is fifo_allowed()
    # the master runs the 6 s: 6000 deadlines, its last row no further from the end than its skipped deadlines
    master_loop = json.loads((out / "master_summary.json").read_text())["loop"]
    assert master_loop["cycles"] + master_loop["skipped_deadlines"] == 6000
    assert 6000 - int(round(master["t"][-1] * 1e3)) - 1 <= max(0, master_loop["skipped_deadlines"])
    # the engine's figure for the same case on a host that misses the deadlines these stations missed (their
    # measured overruns, replayed by `teleop.overruns` at random places: the worst of 4 draws), the default
    # discrete laws' 0.04 mm on a quiet host, more as overruns widen their layers. The stations' misses are not
    # random: a loaded host stalls a station for several ms at a time, and one at a pulse edge costs the most.
    # Measured 0.7-1.4x in three quiet runs of this 6 s test, 4.2x in a CI run whose stations overran 1.5-1.7 %
    # (0.365 mm against 0.056-0.094 mm for 8 draws; the trace writer's flush then still held the GIL for
    # 4-10 ms); 5x leaves room, a broken loop gives mm to cm
    overruns = Overruns.measured(m["loop"].values())
    ref = max(simulate(Scenario(delay_ms=200.0, duration_s=6.0, overruns=overruns, seed=seed)).metrics[
        "position_error_rms_m"] for seed in range(4))  # fmt: skip
    assert m["position_error_rms_m"] < 5.0 * ref, (m["position_error_rms_m"], ref, overruns)
    entities = {str(c.entity_path) for c in rrc.RrdReader(str(out / "recording.rrd")).stream()}
    assert {"/master/x_m", "/slave/x_s", "/errors/e_p", "/errors/e_f", "/master/u_m", "/slave/u_s"} <= entities
    for png in ("positions_forces.png", "errors.png", "control.png"):
        assert_png_of_a_run_figure(out / png)
    # what the figures plot: the run's figures made again from its files, kept
    again = tmp_path / "again"
    shutil.copytree(out, again)
    figures = capture(monkeypatch)
    hil_figures(again, Scenario(delay_ms=200.0, duration_s=6.0))
    assert_run_figures(figures, station_run_plotted(again))


def rows_on_disk(path) -> int:
    """Rows of a trace being written, in its complete batches (0 while it is not there yet)."""
    try:
        return read_trace(path)["t"].size
    except (ValueError, OSError):
        return 0


def test_ctrl_c_stops_everything_and_keeps_the_record(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "teleop", "demo", "--duration", "60", "--delay-ms", "50", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        # cycles have run: more than a second of the slave's trace on disk (flushed every 0.5 s), both
        # stations' loops running (the master's trace too)
        def cycles_run() -> bool:
            both = rows_on_disk(out / "slave_trace.arrows") > 1000 and rows_on_disk(out / "master_trace.arrows") > 0
            return both or p.poll() is not None

        wait_for(cycles_run, 120, "cycles of both stations on disk")
        assert p.poll() is None, p.communicate()
        children = psutil.Process(p.pid).children(recursive=True)
        assert len(children) >= 3
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, stdout + stderr
    assert "interrupted" in stdout
    gone, alive = psutil.wait_procs(children, timeout=5)
    assert not alive, f"left behind: {alive}"
    m = json.loads((out / "metrics.json").read_text())
    assert m["interrupted"] is True
    assert read_trace(out / "slave_trace.arrows")["t"].size > 1000
    assert json.loads((out / "slave_summary.json").read_text())["drive"]["faults"] == 0


def test_a_station_that_cannot_start_is_reported_in_one_line(tmp_path):
    r = demo("--duration", "5", "--start-timeout", "0.001", "--out", str(tmp_path / "run"), timeout=60)
    assert r.returncode == 1
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "failed" in lines[0] and "station exited" in lines[0], r.stderr


@pytest.mark.parametrize(("args", "match"), [(["--delay-ms", "x"], "--delay-ms"), (["--paper"], "--paper")])
def test_bad_arguments(tmp_path, args, match):
    r = demo(*args, "--out", str(tmp_path / "run"), timeout=60)
    assert r.returncode == 2 and match in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_demo_with_receive_side_playout(tmp_path):
    """The playout's stations, told to read the newest state (--steady-lag-quantile 0)."""
    out = tmp_path / "run"
    r = demo("--mechanism", "playout", "--delay-ms", "100", "--duration", "4", "--out", str(out), "--no-plots",
             "--steady-lag-quantile", "0")  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["stable"] and not (out / "netem_stats.json").exists()
    # playout releases at the sender's clock + T: the measured delay is T to within a fraction of a ms
    assert 100.0 <= m["measured_delay_ms"]["p50"] < 100.5
    assert m["playout"]["slave"]["counts"]["delivered"] > 2000
    for role in ("master", "slave"):
        assert "steady_lag" not in json.loads((out / f"{role}_summary.json").read_text())


def test_secured_demo_runs_over_mutual_tls_through_the_proxy(tmp_path, make_certs):
    """--tls-dir: the stations use mutual TLS and access control; the netem proxy forwards the TLS bytes, and
    the slave's certificate names 127.0.0.1, the proxy's address the master connects to."""
    out = tmp_path / "run"
    r = demo("--tls-dir", str(make_certs), "--delay-ms", "50", "--duration", "3", "--no-plots", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    # the secured link carried the run both ways (tracking quality is the plain demo test's: a loaded machine
    # can make a 3 s run unstable whatever the link)
    m = json.loads((out / "metrics.json").read_text())
    assert m["measured_delay_ms"]["p50"] >= 50.0
    s = json.loads((out / "slave_summary.json").read_text())
    assert s["link"]["accepted"] > 1000 and s["link"]["peer_restarts"] == 0 and s["link_security"]["mtls"]
    assert json.loads((out / "master_summary.json").read_text())["link"]["accepted"] > 1000
    assert json.loads((out / "netem_stats.json").read_text())["directions"]["up"]["bytes"] > 0
    r = demo("--tls-dir", str(tmp_path / "none"), "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        f"teleop demo: error: argument --tls-dir: {tmp_path / 'none' / 'ca.pem'} is missing "
        f"(make them: scripts/make_certs.sh {tmp_path / 'none'})"
    ]


def test_demo_runs_the_proxy_in_sched_fifo_and_the_stations_with_their_margin_when_asked(tmp_path):
    out = tmp_path / "run"
    r = demo("--netem-rt-priority", "10", "--steady-lag-margin", "3", "--delay-ms", "50", "--duration", "3",
             "--out", str(out), "--no-plots")  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    for role in ("master", "slave"):
        assert json.loads((out / f"{role}_summary.json").read_text())["steady_lag"]["margin_periods"] == 3
    directions = json.loads((out / "netem_stats.json").read_text())["directions"]
    for d in ("up", "down"):
        assert directions[d]["rt_priority"] == 10 and directions[d]["realtime"] is fifo_allowed()
        assert directions[d]["counts"]["planned"] > 1000  # it carried the run
    p50 = json.loads((out / "metrics.json").read_text())["measured_delay_ms"]["p50"]
    assert 50.0 <= p50 < 56.0  # one clock: never below T (as the two-host recipe's delay check)
