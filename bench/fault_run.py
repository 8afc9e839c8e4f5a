"""Injected faults: each scenario runs netem + slave + master (1 kHz, T = 200 ms), injects one fault
after the link has settled, and measures the stations' reaction from their traces and summaries.

Faults are injected at run time: netem changes through its control queryable (`netem set`: the
same model as a schedule file, but timed from the moment the stations run, not from netem's start)
and process control (kill -9, restart). Expectations and their reasons: docs/faults.md.

Per scenario (JSON on stdout, a Markdown table with --markdown FILE):
  reaction_ms: link faults: age of the newest master state at the first slave cycle of the fault's
    gap (the run of stale cycles with the oldest state), where the hold begins (watchdog 10 ms + at
    most one 1 ms cycle when the cycle runs on time); kill of the slave: from the kill to the master's "slave lost";
    drive heartbeat lost: from the drive's kill to the slave's detection;
  torque_step_n: the largest change that the blend in or out of the hold adds to the commanded torque in
    one 1 ms cycle (a row spanning skipped deadlines counts per ms; the laws' own changes pass), from the
    injection to the end, on the station that stays up (and on a restarted one), against
    TORQUE_STEP_LIMIT_N;
  hold_cycles: slave cycles with the hold blend active (weight < 1) after the injection;
  trace_lost: samples a killed process ran but never wrote (kill time - its last row) x rate, plus
    rows dropped by any trace queue;
  checks: each expectation, and pass = all of them.
Run: PYTHONPATH=. .venv/bin/python bench/fault_run.py [--scenarios a,b] [--out DIR] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.analysis.hold_transitions import blend_steps_per_ms
from hil.can402.client import DriveClient
from hil.config import to_toml
from hil.record.trace import read_trace
from hil.runtime.safe_hold import SafeHoldParams
from hil.runtime.station import DRIVE_HEARTBEAT_S, DRIVE_LOST_HEARTBEATS, EXIT_DRIVE_LOST
from netem.control import request
from teleop.demo_cmd import Processes, free_port
from teleop.scenario import Scenario

DELAY_MS = 200.0
RATE_HZ = 1000.0
WATCHDOG_MS = 10.0  # hil.runtime.safe_hold default watchdog_s
CYCLE_MS = 1000.0 / RATE_HZ
MASTER_SLAVE_TIMEOUT_MS = 100.0  # master_station.station MasterRole slave_timeout_s
HOLD = SafeHoldParams()
TORQUE_STEP_LIMIT_N = HOLD.max_rate_n_per_s / RATE_HZ + 1e-6  # per 1 ms cycle, in and out of the hold
RPDO_DEADLINE_MS = inspect.signature(DriveClient).parameters["rpdo_deadline_s"].default * 1e3
STALL_MARGIN_MS = 10.0
TRACE_TAIL_LIMIT_S = 1.0  # a killed process's trace: readable up to its last second
SETTLE_S = 3.0  # after both stations exchange data, before the fault
OBSERVE_S = 5.0  # after the fault (or the restart)
UDP_GROUP = "239.74.163.2"


@dataclass
class Run:
    """One scenario's processes, endpoints and run directory."""

    run_dir: Path
    udp: bool = False
    wrapper: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        proto = "udp" if self.udp else "tcp"
        self.slave_ep = f"{proto}/127.0.0.1:{free_port()}"
        self.proxy_ep = f"{proto}/127.0.0.1:{free_port()}"
        self.control_ep = f"tcp/127.0.0.1:{free_port()}"
        self.procs = Processes(self.run_dir)
        self.prefix = f"faults/{self.run_dir.name}"
        # the stations run until the bench stops them (a scenario's duration_s would stop them)
        sc = Scenario(delay_ms=DELAY_MS, rate_hz=RATE_HZ, duration_s=3600.0)
        (self.run_dir / "scenario.toml").write_text(to_toml(sc))
        self.kills: dict[str, float] = {}
        self.stopped_unix_s = float("inf")

    def _common(self, name: str) -> list[str]:
        return [
            "--config", str(self.run_dir / "scenario.toml"), "--out", str(self.run_dir / name),
            "--prefix", self.prefix, "--expected-delay-ms", f"{DELAY_MS}", "--peer-timeout", "60",
        ]  # fmt: skip

    def start_netem(self, name: str = "netem") -> None:
        ready = self.run_dir / f"{name}.ready"
        self.procs.start(name, [
            *self.wrapper, sys.executable, "-m", "netem", "proxy", "--listen", self.proxy_ep,
            "--upstream", self.slave_ep, "--delay-ms", f"{DELAY_MS}", "--control", self.control_ep,
            "--ready-file", str(ready), "--stats-json", str(self.run_dir / f"{name}_stats.json"),
        ])  # fmt: skip
        self._wait(lambda: ready.exists(), name, 30.0)

    def start_slave(self, name: str = "slave", extra: tuple[str, ...] = ()) -> None:
        self.procs.start(name, [
            *self.wrapper, sys.executable, "-m", "slave_station", "--listen", self.slave_ep,
            *self._common(name), *extra,
        ])  # fmt: skip

    def start_master(self, name: str = "master") -> None:
        self.procs.start(name, [
            *self.wrapper, sys.executable, "-m", "master_station", "--connect", self.proxy_ep, *self._common(name),
        ])  # fmt: skip

    def _wait(self, cond: Callable[[], bool], name: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if self.procs.failed() == name or self.procs.procs[name].poll() is not None:
                raise RuntimeError(f"{name} exited: {self.procs.last_line(name)}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"{name}: not ready after {timeout_s:g} s")
            time.sleep(0.05)

    def wait_linked(self, master: str = "master", timeout_s: float = 120.0) -> None:
        """Until the master logs slave data (states flow both ways), then SETTLE_S."""
        log = self.run_dir / f"{master}.log"
        self._wait(lambda: "slave data at" in log.read_text(errors="replace"), master, timeout_s)
        time.sleep(SETTLE_S)

    def set(self, change: dict[str, Any]) -> float:
        """Apply a netem change now; return its unix time (as netem logged it)."""
        return request(self.control_ep, "proxy", "set", change, timeout_s=20.0)["time_ns"] * 1e-9

    def kill(self, name: str) -> float:
        p = self.procs.procs[name]
        t = time.time()
        p.kill()
        p.wait()
        self.kills[name] = t
        return t

    def stop(self) -> None:
        self.stopped_unix_s = min(self.stopped_unix_s, time.time())
        names = [n for n in self.procs.procs if n.startswith("master")]
        names += [n for n in self.procs.procs if n.startswith("slave")]
        names += [n for n in self.procs.procs if n not in names]
        self.procs.stop(names)

    def trace(self, name: str) -> dict[str, np.ndarray] | None:
        role = "master" if name.startswith("master") else "slave"
        path = self.run_dir / name / f"{role}_trace.arrows"
        return read_trace(path) if path.exists() else None

    def summary(self, name: str) -> dict[str, Any]:
        role = "master" if name.startswith("master") else "slave"
        path = self.run_dir / name / f"{role}_summary.json"
        return json.loads(path.read_text()) if path.exists() else {}


# ---- measures -----------------------------------------------------------------------------------


def torque_step_n(tr: dict[str, np.ndarray], column: str, after_unix_s: float) -> float:
    """Largest |change| of `column` per 1 ms cycle in rows at or after after_unix_s."""
    sel = tr["wall_time_s"] >= after_unix_s - 0.01
    u, t = tr[column][sel], tr["t"][sel]
    if u.size < 2:
        return float("nan")
    periods = np.maximum(1.0, np.round(np.diff(t) * RATE_HZ))
    return float(np.max(np.abs(np.diff(u)) / periods))


def transition_step_n(tr: dict[str, np.ndarray], after_unix_s: float) -> float:
    """Largest change per 1 ms cycle that moving in or out of the hold adds to the slave's torque
    (`blend_steps_per_ms`: the laws' own changes pass through the blend), over the rows with the blend active
    and the row after each."""
    w = tr["hold_weight"]
    moving = (tr["wall_time_s"] >= after_unix_s) & (w > 0.0) & (w < 1.0)
    pairs = moving[:-1] | moving[1:]
    if not np.any(pairs):
        return 0.0
    return float(np.max(blend_steps_per_ms(tr, HOLD.damping_nspm)[pairs]))


def slave_hold(tr: dict[str, np.ndarray], after_unix_s: float, stop_unix_s: float) -> dict[str, Any]:
    """The slave's hold after the injection: reaction, cycles held, stale cycles not held, recovery
    (tracking at full weight in the last 2 s before the processes were stopped)."""
    after = tr["wall_time_s"] >= after_unix_s
    w, age = tr["hold_weight"], tr["rx_age_ms"]
    held = after & (w < 1.0)
    last_2s = (tr["wall_time_s"] > stop_unix_s - 2.0) & (tr["wall_time_s"] < stop_unix_s)
    # a cycle whose newest master state is at least the watchdog old must be holding (weight falling)
    stale_not_held = int(np.count_nonzero(after & (age >= WATCHDOG_MS) & (w >= 1.0)))
    out: dict[str, Any] = {
        "hold_cycles": int(np.count_nonzero(held)),
        "full_hold_cycles": int(np.count_nonzero(after & (w == 0.0))),
        "stale_cycles_not_held": stale_not_held,
        "reaction_ms": None,
        "injection_to_hold_ms": None,
        "resumed": bool(np.any(last_2s & (w == 1.0))),
        "longest_rx_age_ms": float(np.nanmax(age[after])) if np.any(after) else None,
    }
    # the fault's gap: the run of stale cycles with the oldest master state; its first cycle
    stale = after & (age >= WATCHDOG_MS)
    if np.any(stale):
        oldest = int(np.nanargmax(np.where(stale, age, -np.inf)))
        first = oldest  # (a gap the machine's load had opened before the injection counts from its start)
        while first > 0 and age[first - 1] >= WATCHDOG_MS:
            first -= 1
        out["reaction_ms"] = round(float(age[first]), 3)
        out["injection_to_hold_ms"] = round(float((tr["wall_time_s"][first] - after_unix_s) * 1e3), 1)
        out["reaction_cycle_late_ms"] = round(float(tr["period_error_us"][first]) * 1e-3, 3)
    return out


def tail_lost(tr: dict[str, np.ndarray] | None, killed_unix_s: float) -> dict[str, Any]:
    """A killed process's trace: readable? rows it ran but never wrote."""
    if tr is None or tr["t"].size == 0:
        return {"readable": False, "lost_samples": None, "lost_s": None}
    lost_s = max(0.0, killed_unix_s - float(tr["wall_time_s"][-1]))
    return {"readable": True, "rows": int(tr["t"].size), "lost_s": round(lost_s, 3),
            "lost_samples": int(round(lost_s * RATE_HZ))}  # fmt: skip


def drive_faults(run: Run, name: str) -> int:
    return int(run.summary(name).get("drive", {}).get("faults", -1))


def longest_cycle_gap_ms(run: Run, name: str) -> float | None:
    """Longest wall-clock interval between two cycles of a station (its drive got no RPDO meanwhile)."""
    tr = run.trace(name)
    return round(float(np.diff(tr["wall_time_s"]).max() * 1e3), 1) if tr is not None and tr["t"].size > 1 else None


def drive_ok(run: Run, name: str) -> bool:
    """No drive fault, unless the station itself stalled to the drive's RPDO deadline (its CAN link silent).

    A row is stamped at the end of its cycle and the RPDO goes out at the start, so two rows some ms
    less than the deadline apart can frame RPDOs the deadline apart: within STALL_MARGIN_MS counts."""
    gap = longest_cycle_gap_ms(run, name) or 0.0
    return drive_faults(run, name) == 0 or gap >= RPDO_DEADLINE_MS - STALL_MARGIN_MS


def dropped(run: Run, *names: str) -> int:
    return sum(int(run.summary(n).get("trace_dropped", 0) or 0) for n in names)


def link_fault_result(run: Run, t_inj: float, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Measures and checks common to the faults of the link (the slave holds, nothing faults)."""
    tr = run.trace("slave")
    assert tr is not None, "no slave trace"
    hold = slave_hold(tr, t_inj, run.stopped_unix_s)
    step = transition_step_n(tr, t_inj)
    before = {k: v[tr["wall_time_s"] < t_inj] for k, v in tr.items()}
    res = {
        **hold,
        "torque_step_n": round(step, 4),
        # for scale: the controller's own changes (transitions included) after and before the fault
        "torque_step_any_n": round(torque_step_n(tr, "u_s", t_inj), 4),
        "torque_step_any_before_n": round(torque_step_n(before, "u_s", t_inj - 2.0), 4),
        "slave_drive_faults": drive_faults(run, "slave"),
        "master_drive_faults": drive_faults(run, "master"),
        "longest_cycle_gap_ms": {n: longest_cycle_gap_ms(run, n) for n in ("slave", "master")},
        "watchdog_events": run.summary("slave").get("watchdog_events"),
        "trace_lost": dropped(run, "slave", "master"),
        **(extra or {}),
    }
    res["checks"] = {
        "every_stale_cycle_held": hold["stale_cycles_not_held"] == 0,
        "torque_step_le_limit": step <= TORQUE_STEP_LIMIT_N,
        "no_drive_fault_unless_stalled": drive_ok(run, "slave") and drive_ok(run, "master"),
        "resumed_tracking": hold["resumed"],
        "no_trace_rows_dropped": res["trace_lost"] == 0,
    }
    return res


# ---- scenarios ----------------------------------------------------------------------------------


def _linked(run: Run, slave_extra: tuple[str, ...] = ()) -> None:
    run.start_netem()
    run.start_slave(extra=slave_extra)
    run.start_master()
    run.wait_linked()


def scenario_baseline(run: Run) -> dict[str, Any]:
    """No fault: what the load alone does (holds from stalls of the machine, torque steps)."""
    _linked(run)
    t0 = time.time()
    time.sleep(OBSERVE_S)
    run.stop()
    return link_fault_result(run, t0)


def scenario_outage_1s(run: Run) -> dict[str, Any]:
    _linked(run)
    t = run.set({"outage_s": 1.0})
    time.sleep(OBSERVE_S)
    run.stop()
    res = link_fault_result(run, t)
    # the gap seen by the slave: the 1 s outage (TCP holds the stream and releases it after)
    res["checks"]["outage_seen"] = (res["longest_rx_age_ms"] or 0.0) >= 900.0
    return res


def scenario_loss_10pct(run: Run) -> dict[str, Any]:
    """10 % loss on a Zenoh UDP link through the proxy (a TCP link would only retransmit)."""
    _linked(run)
    counts0 = request(run.control_ep, "proxy", "stats", None, timeout_s=20.0)["directions"]["up"]["counts"]
    t = run.set({"loss_pct": 10.0})
    time.sleep(OBSERVE_S)
    run.stop()  # the master first, then the slave (it accepts what is in flight), then netem
    counts1 = json.loads((run.run_dir / "netem_stats.json").read_text())["directions"]["up"]["counts"]
    planned, lost = (counts1[k] - counts0[k] for k in ("planned", "lost"))
    # states: the master publishes one per cycle (its trace rows); the slave counts what it accepted
    m = run.trace("master")
    assert m is not None
    published = int(m["t"].size)
    published_in_window = int(np.count_nonzero(m["wall_time_s"] >= t))
    accepted = int(run.summary("slave")["link"]["accepted"])
    res = link_fault_result(run, t, {
        "netem_up_datagrams_lost_pct": round(100.0 * lost / planned, 1) if planned else None,
        "master_states_lost_in_window_pct": round(100.0 * (published - accepted) / published_in_window, 1),
    })  # fmt: skip
    # netem dropped 10 % of the datagrams, and at least that share of the states did not arrive
    # (a loaded machine loses a few more: Zenoh's DROP congestion control, socket buffers)
    res["checks"]["loss_is_real"] = bool(
        res["netem_up_datagrams_lost_pct"] is not None and 8.0 <= res["netem_up_datagrams_lost_pct"] <= 12.0
        and res["master_states_lost_in_window_pct"] >= res["netem_up_datagrams_lost_pct"] - 1.0
    )
    return res


def scenario_jitter_20ms(run: Run) -> dict[str, Any]:
    _linked(run)
    t = run.set({"jitter_ms": 20.0})
    time.sleep(OBSERVE_S)
    run.stop()
    return link_fault_result(run, t)


def scenario_delay_step(run: Run) -> dict[str, Any]:
    """200 ms -> 1000 ms mid-run: an 800 ms gap in arrivals, then states 1 s old."""
    _linked(run)
    t = run.set({"delay_ms": 1000.0})
    time.sleep(OBSERVE_S)
    run.stop()
    res = link_fault_result(run, t)
    tr = run.trace("slave")
    assert tr is not None
    late = tr["wall_time_s"] > t + 2.0
    res["rx_delay_after_ms"] = round(float(np.nanmedian(tr["rx_delay_ms"][late])), 1)
    res["checks"]["new_delay_measured"] = abs(res["rx_delay_after_ms"] - 1000.0) < 20.0
    return res


def scenario_kill_master(run: Run) -> dict[str, Any]:
    _linked(run)
    t = run.kill("master")
    time.sleep(1.0)
    run.start_master("master2")
    run.wait_linked("master2")
    time.sleep(OBSERVE_S - SETTLE_S)
    run.stop()
    res = link_fault_result(run, t)
    res.pop("master_drive_faults")
    res["master2_drive_faults"] = drive_faults(run, "master2")
    res["killed_trace"] = tail_lost(run.trace("master"), t)
    res["trace_lost"] = dropped(run, "slave", "master2") + (res["killed_trace"]["lost_samples"] or 0)
    res["peer_restarts"] = run.summary("slave").get("link", {}).get("peer_restarts")
    c = res["checks"]
    c["no_drive_fault_unless_stalled"] = drive_ok(run, "slave") and drive_ok(run, "master2")
    c.pop("no_trace_rows_dropped")
    c["killed_trace_readable_to_last_second"] = bool(
        res["killed_trace"]["readable"] and res["killed_trace"]["lost_s"] <= TRACE_TAIL_LIMIT_S
    )
    c["restart_accepted"] = (res["peer_restarts"] or 0) >= 1
    return res


def scenario_kill_slave(run: Run) -> dict[str, Any]:
    _linked(run)
    t = run.kill("slave")
    time.sleep(1.0)
    run.start_slave("slave2")
    t_restart = time.time()
    run.wait_linked()
    log = run.run_dir / "master.log"
    deadline = time.monotonic() + 120.0
    while log.read_text().count("slave data at") < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(OBSERVE_S - SETTLE_S)
    run.stop()
    m = run.trace("master")
    s2 = run.trace("slave2")
    assert m is not None
    # the loss the kill caused: the run of "slave not fresh" cycles that lasts until the restart
    lost = (m["wall_time_s"] >= t) & (m["wall_time_s"] < t_restart) & (m["slave_fresh"] == 0.0)
    reaction = None
    if lost.any():
        first = int(np.flatnonzero(lost)[-1])
        while first > 0 and lost[first - 1]:
            first -= 1
        reaction = float((m["wall_time_s"][first] - t) * 1e3)
    back = np.flatnonzero((m["wall_time_s"] >= t_restart) & (m["slave_fresh"] == 1.0))
    res: dict[str, Any] = {
        "reaction_ms": round(reaction, 1) if reaction is not None else None,
        "torque_step_n": round(transition_step_n(s2, 0.0), 4) if s2 is not None else None,
        # the master's law uses local signals only: its own changes, for scale
        "master_torque_step_n": round(torque_step_n(m, "u_m", t), 4),
        "master_torque_step_before_n": round(torque_step_n({k: v[m["wall_time_s"] < t] for k, v in m.items()}, "u_m",
                                                    t - 2.0), 4),  # fmt: skip
        "slave2_torque_step_n": round(transition_step_n(s2, 0.0), 4) if s2 is not None else None,
        "longest_cycle_gap_ms": {n: longest_cycle_gap_ms(run, n) for n in ("master", "slave2")},
        "hold_cycles": int(np.count_nonzero(s2["hold_weight"] < 1.0)) if s2 is not None else None,
        "master_drive_faults": drive_faults(run, "master"),
        "slave2_drive_faults": drive_faults(run, "slave2"),
        "slave_lost_events": run.summary("master").get("slave_lost_events"),
        "master_saw_slave_again_after_s": round(float(m["wall_time_s"][back[0]] - t_restart), 2) if back.size else None,
        "killed_trace": tail_lost(run.trace("slave"), t),
    }
    res["trace_lost"] = dropped(run, "master", "slave2") + (res["killed_trace"]["lost_samples"] or 0)
    res["checks"] = {
        "slave_loss_reported_within_T_plus_timeout": reaction is not None
        and reaction <= DELAY_MS + MASTER_SLAVE_TIMEOUT_MS + CYCLE_MS,
        "restarted_slave_torque_step_le_limit": (res["slave2_torque_step_n"] or 0.0) <= TORQUE_STEP_LIMIT_N,
        "no_drive_fault_unless_stalled": drive_ok(run, "master") and drive_ok(run, "slave2"),
        "resumed_with_restarted_slave": back.size > 0,
        "killed_trace_readable_to_last_second": bool(
            res["killed_trace"]["readable"] and res["killed_trace"]["lost_s"] <= TRACE_TAIL_LIMIT_S
        ),
    }
    return res


def scenario_netem_restart(run: Run) -> dict[str, Any]:
    """kill -9 of the proxy, a new one on the same endpoints 0.5 s later; the master reconnects."""
    _linked(run)
    t = run.kill("netem")
    time.sleep(0.5)
    run.start_netem("netem2")
    log = run.run_dir / "master.log"
    deadline = time.monotonic() + 120.0
    while log.read_text().count("slave data at") < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(OBSERVE_S)
    run.stop()
    res = link_fault_result(run, t)
    res["master_saw_slave_again"] = log.read_text().count("slave data at") >= 2
    res["checks"]["master_saw_slave_again"] = res["master_saw_slave_again"]
    return res


def scenario_drive_heartbeat_lost(run: Run) -> dict[str, Any]:
    """The slave's drive is a `teleop drive` process on udp_multicast (all processes in a loopback-only
    network namespace); kill -9 of it: its heartbeat and TPDOs stop."""
    channel = ["--can-interface", "udp_multicast", "--can-channel", UDP_GROUP]
    run.procs.start("drive", [*run.wrapper, sys.executable, "-m", "teleop", "drive", "--side", "slave",
                              "--interface", "udp_multicast", "--channel", UDP_GROUP, "--node-id", "1"])  # fmt: skip
    drive_log = run.run_dir / "drive.log"
    run._wait(lambda: "ready" in drive_log.read_text(errors="replace"), "drive", 120.0)
    _linked(run, slave_extra=("--external-drive", *channel))
    t = run.kill("drive")
    code = run.procs.procs["slave"].wait(30)
    time.sleep(0.5)
    run.stop()
    s = run.summary("slave")
    detected = s.get("drive_lost_unix_s")
    reaction = (detected - t) * 1e3 if detected is not None else None
    # detected at the first cycle after DRIVE_LOST_HEARTBEATS periods of silence (a late cycle later)
    late_ms = s.get("drive_lost_cycle_late_ms", 0.0)
    # ... checked at the end of sync(), after its wait for the TPDOs (0.8 of a period)
    silent_limit_ms = DRIVE_LOST_HEARTBEATS * DRIVE_HEARTBEAT_S * 1e3 + 1.8 * CYCLE_MS + late_ms
    m = run.trace("master")
    assert m is not None
    res: dict[str, Any] = {
        "reaction_ms": round(reaction, 1) if reaction is not None else None,
        "drive_silent_ms": s.get("drive_silent_ms"),
        "detection_cycle_late_ms": s.get("drive_lost_cycle_late_ms"),
        "slave_exit_code": code,
        "slave_summary_drive": s.get("drive"),
        "master_drive_faults": drive_faults(run, "master"),
        "master_reported_slave_lost": "slave lost" in (run.run_dir / "master.log").read_text(),
        "master_torque_step_n": round(torque_step_n(m, "u_m", t), 4),  # local law: for scale
        "torque_step_n": None,  # the slave's drive is gone
        "hold_cycles": None,
        "trace_lost": dropped(run, "master") + (s.get("trace_dropped") or 0),
    }
    res["checks"] = {
        "detected_within_3_heartbeats": (s.get("drive_silent_ms") or 1e9) <= silent_limit_ms,
        "slave_exit_code_5": code == EXIT_DRIVE_LOST,
        "drive_reported_lost": bool((s.get("drive") or {}).get("lost")),
        "master_reported_slave_lost": res["master_reported_slave_lost"],
        "no_master_drive_fault_unless_stalled": drive_ok(run, "master"),
    }
    return res


SCENARIOS: dict[str, tuple[Callable[[Run], dict[str, Any]], str]] = {
    "baseline": (scenario_baseline, "no fault (what the machine's load alone does)"),
    "outage_1s": (scenario_outage_1s, "link outage of 1 s, both directions (TCP: held, then released)"),
    "loss_10pct": (scenario_loss_10pct, "10 % loss, both directions, Zenoh over UDP through the proxy"),
    "jitter_20ms": (scenario_jitter_20ms, "jitter 20 ms std (normal), TCP keeps the order"),
    "delay_step_200_1000": (scenario_delay_step, "delay 200 ms -> 1000 ms mid-run"),
    "kill_master": (scenario_kill_master, "kill -9 of the master, restart 1 s later"),
    "kill_slave": (scenario_kill_slave, "kill -9 of the slave, restart 1 s later"),
    "netem_restart": (scenario_netem_restart, "kill -9 of the netem proxy, restart 0.5 s later"),
    "drive_heartbeat_lost": (scenario_drive_heartbeat_lost, "kill -9 of the slave's drive process (udp_multicast)"),
}


class Netns:
    """A loopback-only network namespace with the multicast route on lo (for python-can udp_multicast)."""

    def __init__(self) -> None:
        self.name = f"faults-{os.getpid()}"

    def __enter__(self) -> list[str]:
        if os.geteuid() != 0 or shutil.which("ip") is None:
            raise RuntimeError("needs root and iproute2 for a network namespace")
        for args in (("netns", "add", self.name), ("-n", self.name, "link", "set", "lo", "up"),
                     ("-n", self.name, "route", "add", "224.0.0.0/4", "dev", "lo")):  # fmt: skip
            r = subprocess.run(["ip", *args], capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")
        return ["ip", "netns", "exec", self.name]

    def __exit__(self, *exc: object) -> None:
        subprocess.run(["ip", "netns", "del", self.name], capture_output=True)


def run_scenario(name: str, root: Path) -> dict[str, Any]:
    func, what = SCENARIOS[name]
    run_dir = root / name
    run_dir.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()[0]
    try:
        if name == "drive_heartbeat_lost":
            with Netns() as wrapper:
                run = Run(run_dir, wrapper=wrapper)
                try:
                    result = func(run)
                finally:
                    run.stop()
        else:
            run = Run(run_dir, udp=name == "loss_10pct")
            try:
                result = func(run)
            finally:
                run.stop()
    except (RuntimeError, AssertionError, OSError) as exc:
        result = {"error": str(exc), "checks": {"ran": False}}
    result = {"scenario": name, "fault": what, **result, "load_avg_1min": [load_before, os.getloadavg()[0]]}
    result["pass"] = all(result["checks"].values())
    return result


def markdown(results: list[dict[str, Any]]) -> str:
    def f(v: Any, fmt: str = "{:g}") -> str:
        return "-" if v is None else fmt.format(v)

    rows = [
        "| scenario | fault | reaction (ms) | largest torque step (N/cycle) | cycles in safe hold | "
        "samples lost from trace | load (1 min) | result | failed checks |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        failed = ", ".join(k for k, ok in r["checks"].items() if not ok) or "-"
        rows.append(
            f"| {r['scenario']} | {r['fault']} | {f(r.get('reaction_ms'))} | {f(r.get('torque_step_n'), '{:.3f}')} | "
            f"{f(r.get('hold_cycles'))} | {f(r.get('trace_lost'))} | {r['load_avg_1min'][1]:.1f} | "
            f"{'pass' if r['pass'] else 'FAIL'} | {failed} |"
        )
    return "\n".join(rows) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help=f"comma-separated, of: {', '.join(SCENARIOS)}")
    ap.add_argument("--out", type=Path, help="keep the run directories here (default: a temporary one)")
    ap.add_argument("--markdown", type=Path, help="write the table here")
    ap.add_argument("--json", type=Path, help="also write the JSON here")
    args = ap.parse_args()
    names = [n.strip() for n in args.scenarios.split(",") if n.strip()]
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown or not names:
        sys.stderr.write(f"fault_run: error: --scenarios: unknown {', '.join(unknown) or '(empty)'}\n")
        return 2
    root = args.out or Path(tempfile.mkdtemp(prefix="fault-run-"))
    results = []
    for name in names:
        r = run_scenario(name, root)
        sys.stderr.write(f"fault_run: {name}: {'pass' if r['pass'] else 'FAIL'}\n")
        results.append(r)
    text = json.dumps({"delay_ms": DELAY_MS, "rate_hz": RATE_HZ, "torque_step_limit_n": TORQUE_STEP_LIMIT_N,
                       "runs": str(root), "results": results}, indent=1, default=float)  # fmt: skip
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")
    if args.markdown is not None:
        args.markdown.write_text(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
