"""Launchers killed outright (`kill -9`): `teleop demo`, `teleop sweep --mode sim` and `--mode hil` take their
processes with them (the stations stop as on SIGTERM: drive disabled, trace closed, summary written), the run
directory they leave is reported as incomplete, and a killed sweep is finished by `--resume OUT`."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psutil
import pytest

from hil.record.trace import read_trace, read_trace_closed
from teleop.child import TIED
from teleop.cli import main
from teleop.rundir import writing
from tests.cli_run import check_one_line
from tests.teleop.figures import assert_png_of_a_run_figure, assert_run_figures, capture, station_run_plotted

pytestmark = pytest.mark.skipif(not TIED, reason="children die with their launcher only where prctl is (Linux)")

GONE_WITHIN_S = 2.0  # after the kill, every process of the run has ended
# ... unless the machine runs more than 2 processes per core (1-minute load average): the stations' shutdown
# then waits for the CPU (measured: 2.0-2.4 s in 2 of 15 kills at load 9-10 on 2 cores), and 10 s still shows
# the signal at work (untied, they would run their 20 s)
OVERLOADED_GONE_WITHIN_S = 10.0


def gone_within_s() -> float:
    overloaded = os.getloadavg()[0] > 2 * (os.cpu_count() or 1)
    return OVERLOADED_GONE_WITHIN_S if overloaded else GONE_WITHIN_S


def wait_for(condition: Callable[[], Any], what: str, proc: subprocess.Popen, timeout_s: float = 90.0) -> Any:
    """Poll condition() until it is true (and return it); fail if the launcher exits first or at the deadline."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if proc.poll() is not None:
            out, err = proc.communicate(timeout=10)
            pytest.fail(f"the launcher exited ({proc.returncode}) before {what}:\n{out}\n{err}")
        if time.monotonic() > deadline:
            pytest.fail(f"no {what} within {timeout_s:g} s")
        time.sleep(0.02)


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "teleop", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip


def alive(p: psutil.Process) -> bool:
    try:
        return p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def kill_and_wait(proc: subprocess.Popen) -> tuple[list[list[str]], float]:
    """kill -9 the launcher; return the command lines of its processes (read from its process tree just
    before) and the time (s) until the last of them ended. Fails if one is alive `gone_within_s()` after."""
    children = psutil.Process(proc.pid).children(recursive=True)
    cmdlines = [c.cmdline() for c in children]
    within_s = gone_within_s()
    os.kill(proc.pid, signal.SIGKILL)
    t0 = time.monotonic()
    proc.wait()  # not communicate(): children that outlived it would hold its pipes open
    while any(alive(c) for c in children) and time.monotonic() - t0 < within_s:
        time.sleep(0.01)
    gone_s = time.monotonic() - t0
    left = [" ".join(cmd[:4]) for c, cmd in zip(children, cmdlines, strict=True) if alive(c)]
    for c in children:  # never leave one behind for the next test, whatever happened
        if alive(c):
            c.kill()
    assert not left, f"still alive {within_s:g} s after the launcher was killed: {left}"
    return cmdlines, gone_s


RUN_PROCESSES = ["master_station", "netem", "slave_station", "teleop.child"]  # by module; teleop.child: the tether


def stations_running(proc: subprocess.Popen, run_dir: Path) -> bool:
    """netem, both stations and the tether are children of the launcher, alive, the stations in their loop
    (drive enabled) with a batch of the slave's trace on disk."""
    modules = []
    for c in psutil.Process(proc.pid).children():
        with contextlib.suppress(psutil.Error):  # one that ended in between is not running
            modules += [c.cmdline()[2]] if alive(c) and len(c.cmdline()) > 2 else []
    if sorted(modules) != RUN_PROCESSES:
        return False
    logs = [run_dir / f"{role}.log" for role in ("master", "slave")]
    if not all(p.exists() and "drive enabled" in p.read_text() for p in logs):
        return False
    trace = run_dir / "slave_trace.arrows"
    try:
        return trace.exists() and read_trace(trace)["t"].size > 0
    except ValueError:  # the schema is not on disk yet
        return False


def check_stations_shut_down(run_dir: Path, duration_s: float) -> None:
    """Each station stopped as on SIGTERM, before its --duration: drive disabled (the summary is written after
    the drive's shutdown, which logs a line if the drive did not reach switch on disabled; a drive that a
    loaded host made fault during the run stays in fault, torque off), trace closed."""
    for role in ("master", "slave"):
        summary = json.loads((run_dir / f"{role}_summary.json").read_text())
        assert summary["exit_code"] == 0 and not summary["drive"]["lost"]
        assert "drive shutdown incomplete" not in (run_dir / f"{role}.log").read_text()
        trace, closed = read_trace_closed(run_dir / f"{role}_trace.arrows")
        assert closed and 0 < trace["t"][-1] < duration_s - 1.0, f"{role}: {trace['t'][-1]:.2f} s recorded"


def test_killed_demo_takes_its_processes_and_leaves_a_run_report_reads(tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    proc = start("demo", "--duration", "20", "--delay-ms", "50", "--no-plots", "--out", str(run))
    try:
        wait_for(lambda: stations_running(proc, run), "stations running", proc)
        code, err = main(["report", str(run)]), capsys.readouterr().err
        check_one_line(code, err, ["its launcher is still running"])
        children, gone_s = kill_and_wait(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert sorted(cmd[2] for cmd in children if len(cmd) > 2) == RUN_PROCESSES, children
    with capsys.disabled():  # the figure, with pytest -s
        print(f"demo: its {len(children)} processes ended {gone_s:.3f} s after kill -9")
    check_stations_shut_down(run, 20.0)
    assert json.loads((run / "netem_stats.json").read_text())["directions"]["up"]["bytes"] > 0  # netem stopped cleanly
    assert not (run / "metrics.json").exists()

    figures = capture(monkeypatch)  # the report's figures, kept
    assert main(["report", str(run)]) == 0
    out = capsys.readouterr().out
    assert "teleop report: incomplete run: its launcher ended before writing metrics.json (killed)" in out, out
    m = json.loads((run / "metrics.json").read_text())
    assert m["incomplete"] is True and m["interrupted"] is True
    assert m["incomplete_reason"].startswith("its launcher ended before writing metrics.json (killed); ")
    assert 0 < m["recorded_s"]["master"] < 19.0 and f"{m['recorded_s']['master']:.2f} s of 20 s recorded" in out
    assert set(m["loop"]) == {"master", "slave"} and "position_error_rms_m" in m  # measured on what was recorded
    assert "Incomplete: its launcher ended" in (run / "report.md").read_text()
    # the figures plot what the stations recorded before the kill
    assert_run_figures(figures, station_run_plotted(run))
    for png in ("positions_forces.png", "errors.png", "control.png"):
        assert_png_of_a_run_figure(run / png)


def results_rows(pattern: str, where: Path) -> list[dict[str, Any]]:
    for path in where.glob(pattern):
        try:
            return json.loads(path.read_text())["rows"]
        except (OSError, ValueError):
            pass
    return []


def test_killed_sim_sweep_leaves_no_worker_and_resume_out_finishes_it(tmp_path, capsys):
    out = tmp_path / "sw"
    proc = start("sweep", "--delays-ms", "0:1900:100", "--duration", "3", "--no-plots", "--out", str(out))
    try:
        wait_for(lambda: any(r["status"] == "ok" for r in results_rows("sw.tmp-*/results.json", tmp_path)),
                 "first case done", proc)  # fmt: skip
        code, err = main(["sweep", "--out", str(out), "--delays-ms", "0"]), capsys.readouterr().err
        check_one_line(code, err, ["another sweep is running into it"])
        children, gone_s = kill_and_wait(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    workers = [cmd for cmd in children if "spawn_main" in " ".join(cmd)]
    assert len(workers) == 2, children
    with capsys.disabled():  # the figure, with pytest -s
        print(f"sim sweep: its {len(children)} processes (workers, tracker) ended {gone_s:.3f} s after kill -9")
    (partial,) = tmp_path.glob("sw.tmp-*")
    done = sum(r["status"] == "ok" for r in results_rows("results.json", partial))
    assert 1 <= done < 20 and not out.exists()

    # the same --out again: one line saying where the partial results are and how to resume them
    code, err = main(["sweep", "--out", str(out), "--delays-ms", "0"]), capsys.readouterr().err
    check_one_line(code, err, [f"its partial results are in {partial}: resume them with `teleop sweep --resume {out}`"])

    r = subprocess.run([sys.executable, "-m", "teleop", "sweep", "--resume", str(out), "--no-plots"],
                       capture_output=True, text=True, timeout=180)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"resuming the partial sweep in {partial}" in r.stderr and f"{done} of 20 cases already done" in r.stderr
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [row["delay_ms"] for row in rows] == [100.0 * i for i in range(20)]  # every case exactly once
    assert all(row["status"] == "ok" for row in rows)
    assert sorted(p.name for p in (out / "cases").iterdir()) == sorted(row["case_id"] for row in rows)
    assert [p.name for p in tmp_path.iterdir()] == ["sw"], "no partial or temporary directory left"


def test_killed_hil_sweep_stops_its_stations_and_resume_reruns_the_case(tmp_path, capsys):
    out = tmp_path / "sw"
    proc = start("sweep", "--mode", "hil", "--delays-ms", "20", "--duration", "4", "--settle", "0.5", "--no-plots",
                 "--out", str(out))  # fmt: skip
    try:
        case = wait_for(lambda: next(iter(tmp_path.glob("sw.tmp-*/cases/*")), None), "case directory", proc)
        wait_for(lambda: stations_running(proc, case), "stations running", proc)
        children, gone_s = kill_and_wait(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert sorted(cmd[2] for cmd in children if len(cmd) > 2) == RUN_PROCESSES, children
    with capsys.disabled():  # the figure, with pytest -s
        print(f"hil sweep: its {len(children)} processes ended {gone_s:.3f} s after kill -9")
    check_stations_shut_down(case, 4.0)

    assert main(["report", str(case)]) == 0
    assert "incomplete run: its launcher ended before writing metrics.json" in capsys.readouterr().out
    assert json.loads((case / "metrics.json").read_text())["incomplete"] is True

    r = subprocess.run([sys.executable, "-m", "teleop", "sweep", "--resume", str(out), "--no-plots"],
                       capture_output=True, text=True, timeout=180)  # fmt: skip
    assert r.returncode in (0, 1), r.stdout + r.stderr  # 1: the case failed (a drive fault on a loaded host)
    (row,) = json.loads((out / "results.json").read_text())["rows"]
    assert row["case_id"] == case.name and row["status"] != "pending", r.stdout + r.stderr
    assert [p.name for p in (out / "cases").iterdir()] == [case.name]
    metrics = json.loads((out / "cases" / case.name / "metrics.json").read_text())
    assert "killed" not in metrics.get("incomplete_reason", "")  # rerun, not the killed run's directory
    assert [p.name for p in tmp_path.iterdir()] == ["sw"], "no partial or temporary directory left"


def test_the_tether_sends_one_sigterm_to_each_child_still_running():
    """However many threads the killed launcher had (each hands its children on as it ends): one SIGTERM, so
    that a station's handler runs once. A child that has ended is not signalled."""
    counter = (
        "import signal, sys, time\n"
        "n = []\n"
        "signal.signal(signal.SIGTERM, lambda *_: n.append(1))\n"
        "print('ready', flush=True)\n"
        "while not n: time.sleep(0.01)\n"
        # the test writes a line once the launcher is gone (every SIGTERM its threads' ends caused was sent
        # by then): the signals sent before the line are handled before the read returns
        "sys.stdin.readline()\n"
        "print(len(n), flush=True)\n"
    )
    launcher = (
        "import subprocess, sys, threading, time\n"
        "from teleop.child import popen_options\n"
        "for _ in range(8): threading.Thread(target=time.sleep, args=(60,), daemon=True).start()\n"
        "subprocess.run([sys.executable, '-c', 'pass'], **popen_options())\n"  # ended: must not be signalled
        f"c = subprocess.Popen([sys.executable, '-c', {counter!r}], stdout=sys.stdout, **popen_options())\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", launcher], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdin is not None and proc.stdout is not None and proc.stdout.readline() == "ready\n"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()  # reaped: all its threads have ended, and sent what they send as they end
        proc.stdin.write("done\n")
        proc.stdin.flush()
        assert proc.stdout.readline() == "1\n"  # the counter's: it got exactly one SIGTERM
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_child_whose_launcher_is_already_gone_exits_at_once():
    """A pool worker: the race closed, a launcher that died before the worker asked for the signal is seen
    by its pid."""
    code = "import os; from teleop.child import die_with_parent; die_with_parent(os.getppid() + 1); print('ran on')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and r.stdout == "", r.stdout + r.stderr


def make_partial(tmp_path: Path, capsys) -> tuple[Path, Path]:
    """A finished two-case sweep `sw` turned into what a killed one leaves: sw.tmp-XXXXXXXX, one case pending."""
    out = tmp_path / "sw"
    args = ["--delays-ms", "0,100", "--duration", "1.5", "--settle", "0.5", "--workers", "1", "--no-plots"]
    assert main(["sweep", *args, "--out", str(out)]) == 0
    partial = tmp_path / "sw.tmp-k1lled00"
    out.rename(partial)
    results = json.loads((partial / "results.json").read_text())
    results["rows"][1] = {"case_id": results["rows"][1]["case_id"], "status": "pending", "reason": None,
                          "delay_ms": 100.0}  # fmt: skip
    (partial / "results.json").write_text(json.dumps(results))
    capsys.readouterr()
    return out, partial


def test_resume_of_a_partial_named_by_itself_finishes_into_its_directory(tmp_path, capsys):
    out, partial = make_partial(tmp_path, capsys)
    assert main(["sweep", "--resume", str(partial), "--no-plots"]) == 0
    assert f"-> {out}" in capsys.readouterr().out
    assert [r["status"] for r in json.loads((out / "results.json").read_text())["rows"]] == ["ok", "ok"]
    assert [p.name for p in tmp_path.iterdir()] == ["sw"]


def test_two_partial_sweeps_are_named_not_guessed(tmp_path, capsys):
    out, partial = make_partial(tmp_path, capsys)
    other = tmp_path / "sw.tmp-k1lled01"
    shutil.copytree(partial, other)
    code, err = main(["sweep", "--resume", str(out)]), capsys.readouterr().err
    check_one_line(code, err, [f"2 partial sweeps ({partial}, {other}): resume one by its name"])


def test_a_run_directory_being_written_is_not_taken_by_another_demo(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    with writing(run):  # as a live demo holds it
        code, err = main(["demo", "--duration", "2", "--out", str(run)]), capsys.readouterr().err
    check_one_line(code, err, [f"--out {run}: another teleop process is writing it"])
    assert list(run.iterdir()) == []
