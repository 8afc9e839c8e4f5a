"""metrics.json and figures of a real-time run, from the stations' traces and summaries.

Tracking and transparency are those of the paper (eqs. 39, 40): e_p = x_m(t - T) - x_s and e_f = f_h(t - T) - f_e
on the slave's cycles, with x_m and f_h from the master's own trace at master time t - T, T the slave's usual lag
behind the master (`nominal_errors`). A cycle that read an older master state (one that came late, or that the
master never sent) is measured against where the master was, not against that state; the errors against the
states the slave read are kept too (`received_state_errors`: the trace's own e_p and e_f). Both are measured from the
slave's first fresh master data of the operator's motion + warmup until the end of the master's data. (A
master station's emulated operator starts with its first fresh slave data, at `operator_start_s` of its
summary, master time: both sides at rest and the link up, as in the offline engine, whose window starts at
T + warmup. The slave's time is about the master time of the data it uses, so the engine's figure for a
window [start, end] of the slave's is that of warmup start - operator_start_s and duration
end - operator_start_s + T.) Control effort and
chattering come from each station's own trace. The passivity observer takes the two stations'
ports on one time base (`wall_time_s`: the master's samples, the slave's interpolated; one host,
synchronised clocks, or two hosts' records put on one clock by `teleop report DIR_A DIR_B`); the
unknown-environment figures take the master's target on the slave's time base. Delays are the one-way
delays the receivers measured (receive time minus the sender's send time: exact on one host, clock offset
included across hosts unless the report removed it).

A run cut short is measured on what was recorded and marked incomplete, with the reason: its
launcher's (interrupted, failed, killed) and the stations' (killed: no summary, a trace never closed,
read up to its last whole batch), and how much of the run was recorded.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from hil.analysis.metrics import (
    REALTIME_SATURATION_LIMIT_FRACTION,
    effort_metrics,
    instability,
    limit_cycle,
    saturation_metrics,
    tracking_metrics,
)
from hil.analysis.passivity import aligned_ports, channel_energy, passivity_metrics
from hil.analysis.unknown_environment import unknown_environment_metrics
from hil.record.trace import read_trace_closed
from teleop.recording import write_recording
from teleop.scenario import Scenario

# what each station writes into the run directory
STATION_FILES = tuple(f"{role}_{kind}" for role in ("master", "slave") for kind in ("trace.arrows", "summary.json"))
LOOP_KEYS = (
    "rate_hz", "period_error_p50_us", "period_error_p99_us", "work_p50_us", "work_p99_us", "overruns", "cpu_percent",
    "cycles", "overrun_fraction", "skipped_deadlines",  # the last two: what the engine replays (`Overruns.measured`)
)  # fmt: skip


def _load(run_dir: Path, role: str) -> tuple[dict[str, np.ndarray] | None, dict[str, Any], str | None]:
    """A station's trace (None if it wrote none), its summary ({} if none) and, if the station did not end
    its run (killed), what shows it."""
    trace_path = run_dir / f"{role}_trace.arrows"
    summary_path = run_dir / f"{role}_summary.json"
    trace, closed = None, True
    if trace_path.exists() and trace_path.stat().st_size:
        trace, closed = read_trace_closed(trace_path)
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    cut = None if closed else f"its trace cut at t = {_recorded_s(trace):.2f} s"
    if summary:
        problem = None if cut is None else f"did not close its trace ({cut})"
    elif trace is None:
        problem = "left no summary and no trace (killed, or never started)"
    else:
        problem = "was killed (no summary" + (f", {cut})" if cut else ")")
    return trace, summary, problem


def _recorded_s(trace: dict[str, np.ndarray] | None) -> float:
    """The station's time of its last recorded cycle (s); 0 without one."""
    return float(trace["t"][-1]) if trace is not None and trace["t"].size else 0.0


def _tracking_window(
    slave: dict[str, np.ndarray], warmup_s: float, operator_start_s: float | None
) -> tuple[float, float]:
    """(start, end) in slave time: from the first fresh master data of the operator's motion (the master's data
    from operator_start_s on, master time; None: any) + warmup to the last fresh master data."""
    fresh = slave["rx_age_ms"] < 1e3 * 0.05
    fresh &= np.isfinite(slave["rx_age_ms"])
    if not fresh.any():
        return math.inf, math.inf
    t = slave["t"]
    moving = fresh if operator_start_s is None else fresh & (slave["t_m_rx"] >= operator_start_s)
    first = t[moving][0] if moving.any() else t[fresh][0]
    return float(first + warmup_s), float(t[fresh][-1])


def usual_lag_s(reader: dict[str, np.ndarray], rate_hz: float, rx_column: str) -> float | None:
    """A station's usual lag behind its peer's time (s): the median of its t - rx_column (the peer's time of the
    state read: t_m_rx on the slave, t_s_rx on the master) over the cycles that read a state, in whole periods;
    None if no cycle read one (or the trace has no such column)."""
    tm = reader.get(rx_column)
    if tm is None or not np.isfinite(tm).any():
        return None
    read = np.isfinite(tm)
    return float(np.round(np.median(reader["t"][read] - tm[read]) * rate_hz) / rate_hz)


def late_reads(
    reader: dict[str, np.ndarray], rx_column: str, peer_end_s: float, rate_hz: float, window: np.ndarray
) -> dict[str, Any] | None:
    """How often a station's cycles in `window` read a peer state older than its usual lag (one that came late,
    or that the peer never sent): their fraction of the cycles that read one, and the most periods by which a
    read was late. rx_column: the peer's time of the state read (`usual_lag_s`). Cycles due a state from after
    the peer's last one (peer_end_s, its time) do not count: the peer had stopped. The offline engine's delay
    line has none. None without peer states read."""
    lag = usual_lag_s(reader, rate_hz, rx_column)
    if lag is None:
        return None
    read = window & np.isfinite(reader[rx_column]) & (reader["t"] - lag <= peer_end_s + 0.5 / rate_hz)
    if not read.any():
        return None
    late_periods = np.round((reader["t"][read] - reader[rx_column][read] - lag) * rate_hz)
    return {"fraction": float(np.mean(late_periods > 0)), "periods_max": int(max(0.0, late_periods.max()))}


def nominal_errors(
    master: dict[str, np.ndarray], slave: dict[str, np.ndarray], rate_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """e_p (m) and e_f (N) on the slave's cycles against the master's trace at master time t - T, T the median of the
    slave's t - t_m_rx (its lag behind the master's time, in whole periods; the two stations' times, which need no
    common clock). Where the master's trace does not reach, the slave's own e_p and e_f (against the state read)."""
    if "t_m_rx" not in slave or not {"x_m", "f_h"} <= master.keys() or master["t"].size < 2:
        return slave["e_p"], slave["e_f"]
    lag = usual_lag_s(slave, rate_hz, "t_m_rx")
    if lag is None:
        return slave["e_p"], slave["e_f"]
    t, read = slave["t"], np.isfinite(slave["t_m_rx"])
    at = t - lag
    x_m = np.interp(at, master["t"], master["x_m"], left=np.nan, right=np.nan)
    f_h = np.interp(at, master["t"], master["f_h"], left=np.nan, right=np.nan)
    e_p, e_f = x_m - slave["x_s"], f_h - slave["f_e"]
    outside = ~(read & np.isfinite(x_m))
    e_p[outside], e_f[outside] = slave["e_p"][outside], slave["e_f"][outside]
    return e_p, e_f


def hil_metrics(sc: Scenario, run_dir: Path, ended: str = "completed") -> dict[str, Any]:
    """The run's metrics (the offline engine's keys plus delays, loop figures and counters). ended: how
    the launcher saw the run end ("completed", "interrupted", "failed: ...", or why it is not known)."""
    master, ms, master_problem = _load(run_dir, "master")
    slave, ss, slave_problem = _load(run_dir, "slave")
    m: dict[str, Any] = {
        "delay_ms": sc.delay_ms,
        "duration_s": sc.duration_s,
        "control_rate_hz": sc.rate_hz,
        "warmup_s": sc.warmup_s,
        "timing": "real-time",
        "controller": sc.controller,
        "seed": sc.seed,
        "interrupted": ended != "completed",
        "recorded_s": {"master": _recorded_s(master), "slave": _recorded_s(slave)},
    }
    problems = [] if ended == "completed" else [ended]
    problems += [f"the {role} station {p}" for role, p in (("master", master_problem), ("slave", slave_problem)) if p]
    m["incomplete"] = bool(problems)
    if problems:
        m["incomplete_reason"] = "; ".join([*problems, f"{_recorded_s(master):.2f} s of {sc.duration_s:g} s recorded"])
    reason = None
    if slave is None or master is None:
        reason = "no trace from the " + ("slave" if slave is None else "master")
    else:
        start, end = _tracking_window(slave, sc.warmup_s, ms.get("operator_start_s"))
        window = (slave["t"] >= start) & (slave["t"] <= end)
        e_p, e_f = nominal_errors(master, slave, sc.rate_hz)
        m.update(tracking_metrics(slave["t"][window], e_p[window], e_f[window], start))
        m["received_state_errors"] = tracking_metrics(slave["t"][window], slave["e_p"][window], slave["e_f"][window],
                                                      start)  # fmt: skip
        m["late_master_reads"] = late_reads(slave, "t_m_rx", float(master["t"][-1]), sc.rate_hz, window)
        master_window = (master["t"] >= start) & (master["t"] <= end)  # the clocks start together within a cycle
        m["late_slave_reads"] = late_reads(master, "t_s_rx", float(slave["t"][-1]), sc.rate_hz, master_window)
        m["tracking_window_s"] = [start, end]
        m["operator_start_s"] = ms.get("operator_start_s")
        m.update(effort_metrics("master", master["u_m"], sc.rate_hz))
        m.update(effort_metrics("slave", slave["u_s"], sc.rate_hz))
        sides = (("master", master, master_window, sc.master_drive, "u_m"),
                 ("slave", slave, window, sc.slave_drive, "u_s"))  # fmt: skip
        for side, tr, in_window, scaling, u in sides:
            m.update(saturation_metrics(side, tr[u][in_window], scaling.max_force_n))
        reason = instability({"x_m": master["x_m"], "x_s": slave["x_s"], "u_s": slave["u_s"], "u_m": master["u_m"]})
        reason = reason or limit_cycle(m, REALTIME_SATURATION_LIMIT_FRACTION)
        ports = _ports(master, slave)
        if ports is not None:
            m["passivity"] = passivity_metrics(*ports, delay_s=sc.delay_ms * 1e-3)
        on_slave = _environment_on_slave_time(master, slave)
        if on_slave is not None and sc.studies_environment:
            m["unknown_environment"] = unknown_environment_metrics(
                on_slave, sc.environment, sc.wall_m, start, sc.delay_ms * 1e-3
            )
        if reason is None and not window.any():
            reason = "no fresh master data reached the slave"
    m["measured_delay_ms"] = _delay(ss.get("measured_delay_master_to_slave_ms"))
    m["measured_delay_slave_to_master_ms"] = _delay(ms.get("measured_delay_slave_to_master_ms"))
    m["loop"] = {role: {k: s["loop"].get(k) for k in LOOP_KEYS} for role, s in (("master", ms), ("slave", ss))
                 if "loop" in s}  # fmt: skip
    m["scheduling"] = {role: s["scheduling"] for role, s in (("master", ms), ("slave", ss)) if "scheduling" in s}
    link_s, link_m = ss.get("link", {}), ms.get("link", {})
    m["counters"] = {
        "slave_watchdog_events": ss.get("watchdog_events"),
        "master_slave_lost_events": ms.get("slave_lost_events"),
        "slave_rx_dropped": link_s.get("dropped_total"),
        "master_rx_dropped": link_m.get("dropped_total"),
        "slave_rx_accepted": link_s.get("accepted"),
        "master_rx_accepted": link_m.get("accepted"),
        "slave_missed_feedback": ss.get("drive", {}).get("missed_feedback"),
        "master_missed_feedback": ms.get("drive", {}).get("missed_feedback"),
        "slave_drive_faults": ss.get("drive", {}).get("faults"),
        "master_drive_faults": ms.get("drive", {}).get("faults"),
        "slave_trace_dropped": ss.get("trace_dropped"),
        "master_trace_dropped": ms.get("trace_dropped"),
    }
    netem = run_dir / "netem_stats.json"
    if netem.exists():
        m["netem"] = json.loads(netem.read_text())
    if "playout" in ss or "playout" in ms:
        m["playout"] = {"slave": ss.get("playout"), "master": ms.get("playout")}
    m["stable"] = reason is None and all(
        math.isfinite(m.get(k, math.nan)) for k in ("position_error_rms_m", "force_error_rms_n")
    )
    if not m["stable"]:
        m["unstable_reason"] = reason or "non-finite metric"
    return m


def _ports(master: dict[str, np.ndarray], slave: dict[str, np.ndarray]) -> tuple[np.ndarray, ...] | None:
    """(t, f_h, v_m, f_e, v_s) on the master's wall-clock samples, or None without a common time base."""
    if "wall_time_s" not in master or "wall_time_s" not in slave:
        return None
    ports = aligned_ports((master["wall_time_s"], master["f_h"], master["dx_m"]),
                          (slave["wall_time_s"], slave["f_e"], slave["dx_s"]))  # fmt: skip
    return ports if ports[0].size >= 2 else None


def _environment_on_slave_time(master: dict[str, np.ndarray], slave: dict[str, np.ndarray]) -> dict | None:
    """The slave's trace with the master's target impedance (interpolated on the wall clock) added."""
    if "target_k" not in master or "wall_time_s" not in master or "wall_time_s" not in slave or master["t"].size < 2:
        return None
    out = {k: slave[k] for k in ("t", "x_s", "dx_s", "f_e", "e_f")}
    for f in ("m", "b", "k", "f0"):
        out[f"target_{f}"] = np.interp(slave["wall_time_s"], master["wall_time_s"], master[f"target_{f}"])
        if f"est_{f}" in slave:
            out[f"est_{f}"] = slave[f"est_{f}"]
    return out


def _delay(d: dict[str, Any] | None) -> dict[str, float]:
    if not d or not d.get("count"):
        return {}
    return {k: d[k] for k in ("p50", "p99", "max", "count")}


def hil_figures(run_dir: Path, sc: Scenario, plots: bool = True) -> None:
    """The paper's figures and the Rerun recording of a real-time run, on the slave's time axis
    (the master's trace is shifted by the difference of the loops' start times)."""
    master, ms, _ = _load(run_dir, "master")
    slave, ss, _ = _load(run_dir, "slave")
    if master is None or slave is None or master["t"].size < 2:
        return
    offset = ms.get("loop_start_unix_s", 0.0) - ss.get("loop_start_unix_s", 0.0)
    t = slave["t"]
    tm = master["t"] + offset
    series = {f"/master/{k}": (tm, master[k]) for k in ("x_m", "f_h", "u_m", "rx_delay_ms", "period_error_us")}
    series.update({f"/slave/{k}": (t, slave[k]) for k in ("x_s", "f_e", "u_s", "rx_delay_ms", "period_error_us")})
    e_p, e_f = nominal_errors(master, slave, sc.rate_hz)
    series.update({"/errors/e_p": (t, e_p), "/errors/e_f": (t, e_f)})
    series.update({f"/master/{k}": (tm, master[k]) for k in ("target_k", "target_b", "target_f0") if k in master})
    series.update({f"/slave/{k}": (t, slave[k]) for k in ("est_k", "est_b", "est_f0") if k in slave})
    ports = _ports(master, slave)
    if ports is not None:
        series["/passivity/energy_j"] = (ports[0] - ss.get("loop_start_unix_s", 0.0), channel_energy(*ports))
    write_recording(run_dir / "recording.rrd", run_dir.name, series)
    if not plots:
        return
    from teleop.plots import run_figures  # matplotlib (half a second): only for the figures

    combined = {
        "t": t,
        "x_m": np.interp(t, tm, master["x_m"], left=np.nan, right=np.nan),
        "f_h": np.interp(t, tm, master["f_h"], left=np.nan, right=np.nan),
        "u_m": np.interp(t, tm, master["u_m"], left=np.nan, right=np.nan),
        "x_s": slave["x_s"],
        "f_e": slave["f_e"],
        "u_s": slave["u_s"],
        "e_p": e_p,
        "e_f": e_f,
    }
    run_figures(combined, run_dir, f"real time, T = {sc.delay_ms:g} ms, {sc.rate_hz:g} Hz")
