"""hil_metrics on two stations' trace files: passivity on the wall clock, unknown-environment figures, runs cut
short."""

import json

import numpy as np
import pytest

from hil.config import with_overrides
from hil.record.trace import TraceWriter
from teleop.hil_metrics import hil_metrics, late_reads, nominal_errors
from teleop.scenario import Scenario


def _write(path, columns):
    with TraceWriter(path, list(columns)) as w:
        w.write_columns(columns)


def test_passivity_and_target_convergence_from_the_two_traces(tmp_path):
    n = 4000
    t = np.arange(n) * 1e-3
    v = 0.1 * np.cos(2 * np.pi * t)
    wall0 = 1.7e9
    master = {"t": t, "x_m": 0.1 * np.sin(2 * np.pi * t) / (2 * np.pi), "dx_m": v, "f_h": np.full(n, 2.0),
              "u_m": np.zeros(n), "target_m": np.ones(n), "target_b": np.full(n, 10.0),
              "target_k": np.where(t < 1.5, 50.0, 200.0), "target_f0": np.zeros(n), "wall_time_s": wall0 + t}
    ts = t[:-500]  # the slave started 0.3 s later (its own clock) and stopped earlier
    slave = {"t": ts, "x_s": np.zeros(ts.size), "dx_s": np.interp(ts + 0.3, t, v), "f_e": np.full(ts.size, 1.0),
             "u_s": np.zeros(ts.size), "e_p": np.zeros(ts.size), "e_f": np.where(ts < 1.2, 5.0, 0.5),
             "rx_age_ms": np.full(ts.size, 1.0), "wall_time_s": wall0 + 0.3 + ts}  # fmt: skip
    _write(tmp_path / "master_trace.arrows", master)
    _write(tmp_path / "slave_trace.arrows", slave)
    sc = with_overrides(Scenario(), {"delay_ms": 0.0, "warmup_s": 0.0, "environment.stiffness_npm": 200.0})
    m = hil_metrics(sc, tmp_path)
    p = m["passivity"]
    # over the interval both cover, [0.3, 3.799] s of the master's clock: int (2 - 1) v dt
    common = (t >= 0.3 - 1e-9) & (t <= 0.3 + ts[-1] + 1e-9)
    expected = np.trapezoid(v[common], t[common])
    assert p["energy_final_j"] == pytest.approx(expected, abs=1e-4)
    u = m["unknown_environment"]
    assert u["converged"] and u["time_to_converge_s"] == pytest.approx(1.5 - 0.3, abs=2e-3)  # on the slave's clock
    assert u["force_error_rms_before_n"] == pytest.approx(5.0) and u["force_error_rms_after_n"] == pytest.approx(0.5)


def test_a_killed_station_makes_the_run_incomplete_and_says_why(tmp_path):
    n = 2000
    t = np.arange(n) * 1e-3
    zeros = np.zeros(n)
    cols = {"t": t, "x_m": zeros, "dx_m": zeros, "f_h": zeros, "u_m": zeros, "x_s": zeros, "dx_s": zeros,
            "f_e": zeros, "u_s": zeros, "e_p": zeros, "e_f": zeros, "rx_age_ms": np.ones(n)}  # fmt: skip
    sc = with_overrides(Scenario(), {"duration_s": 10.0, "warmup_s": 0.0})
    _write(tmp_path / "master_trace.arrows", cols)
    (tmp_path / "master_summary.json").write_text(json.dumps({"exit_code": 0}))
    (tmp_path / "slave_summary.json").write_text(json.dumps({"exit_code": 0}))
    _write(tmp_path / "slave_trace.arrows", cols)
    m = hil_metrics(sc, tmp_path)
    assert m["incomplete"] is False and "incomplete_reason" not in m and m["recorded_s"]["slave"] == 1.999

    (tmp_path / "slave_summary.json").unlink()  # the slave killed outright: no summary, its trace never closed
    w = TraceWriter(tmp_path / "slave_trace.arrows", list(cols))
    w.write_columns({k: v[:1500] for k, v in cols.items()})
    m = hil_metrics(sc, tmp_path, "interrupted")
    assert m["incomplete"] is True and m["interrupted"] is True
    assert m["incomplete_reason"] == (
        "interrupted; the slave station was killed (no summary, its trace cut at t = 1.50 s); 2.00 s of 10 s recorded"
    )
    assert m["recorded_s"] == {"master": 1.999, "slave": 1.499}
    assert np.isfinite(m["position_error_rms_m"])  # measured on what was recorded


def test_the_window_starts_with_the_operators_motion(tmp_path):
    """The master's emulated operator starts at operator_start_s (master time): the window starts once the slave
    has the master's data from then on, plus the warmup, not at the slave's first data."""
    n = 3000
    t = np.arange(n) * 1e-3
    zeros = np.zeros(n)
    master = {"t": t, "x_m": zeros, "dx_m": zeros, "f_h": zeros, "u_m": zeros}
    e_p = np.where(t < 0.9, 0.01, 0.001)  # a start transient before the window
    slave = {"t": t, "x_s": -e_p, "dx_s": zeros, "f_e": zeros, "u_s": zeros, "e_p": e_p, "e_f": zeros,
             "rx_age_ms": np.ones(n), "t_m_rx": t - 0.0195}  # fmt: skip
    _write(tmp_path / "master_trace.arrows", master)
    _write(tmp_path / "slave_trace.arrows", slave)
    (tmp_path / "slave_summary.json").write_text(json.dumps({"exit_code": 0}))
    sc = with_overrides(Scenario(), {"duration_s": 3.0, "warmup_s": 0.5})
    (tmp_path / "master_summary.json").write_text(json.dumps({"exit_code": 0, "operator_start_s": 0.4}))
    m = hil_metrics(sc, tmp_path)
    assert m["tracking_window_s"][0] == pytest.approx(0.42 + 0.5) and m["operator_start_s"] == 0.4
    assert m["position_error_rms_m"] == pytest.approx(0.001)
    (tmp_path / "master_summary.json").write_text(json.dumps({"exit_code": 0}))  # no emulated operator
    m = hil_metrics(sc, tmp_path)
    assert m["tracking_window_s"][0] == pytest.approx(0.5) and m["operator_start_s"] is None


def test_a_cycle_that_read_an_older_state_is_measured_against_where_the_master_was(tmp_path):
    """The slave tracks x_m(t - T) exactly, T = 20 ms, but 5 % of its cycles read the state of the period before
    (a late state): against that state they show v dt = 0.1 mm of error, against the master's trace at t - T none."""
    n, v = 3000, 0.1  # m/s
    t = np.arange(n) * 1e-3
    master = {"t": t, "x_m": v * t, "dx_m": np.full(n, v), "f_h": 2.0 * t, "u_m": np.zeros(n)}
    older = (np.arange(n) % 20) == 7
    t_m = t - 0.020 - np.where(older, 1e-3, 0.0)
    x_s = v * (t - 0.020)
    slave = {"t": t, "x_s": x_s, "dx_s": np.full(n, v), "f_e": 2.0 * (t - 0.020), "u_s": np.zeros(n),
             "e_p": v * t_m - x_s, "e_f": 2.0 * t_m - 2.0 * (t - 0.020), "rx_age_ms": np.where(older, 1.5, 0.5),
             "t_m_rx": t_m}  # fmt: skip
    e_p, e_f = nominal_errors(master, slave, 1000.0)
    inside = t >= 0.020
    assert np.abs(e_p[inside]).max() < 1e-12 and np.abs(e_f[inside]).max() < 1e-12
    _write(tmp_path / "master_trace.arrows", master)
    _write(tmp_path / "slave_trace.arrows", slave)
    for role in ("master", "slave"):
        (tmp_path / f"{role}_summary.json").write_text(json.dumps({"exit_code": 0}))
    m = hil_metrics(with_overrides(Scenario(), {"duration_s": 3.0, "warmup_s": 0.5, "delay_ms": 20.0}), tmp_path)
    assert m["position_error_rms_m"] < 1e-12
    assert m["received_state_errors"]["position_error_rms_m"] == pytest.approx(v * 1e-3 * np.sqrt(0.05), rel=0.02)
    assert m["late_master_reads"]["fraction"] == pytest.approx(0.05, abs=0.002)  # 1 cycle of every 20
    assert m["late_master_reads"]["periods_max"] == 1
    assert m["late_slave_reads"] is None  # a master trace without t_s_rx (as before it was recorded)


def test_the_masters_late_reads_of_slave_states(tmp_path):
    """The master's trace has the slave time of the state it read (t_s_rx): its usual lag is T = 20 ms, and one
    cycle in ten read the state of two periods before."""
    n = 3000
    t = np.arange(n) * 1e-3
    zeros = np.zeros(n)
    older = (np.arange(n) % 10) == 3
    master = {"t": t, "x_m": zeros, "dx_m": zeros, "f_h": zeros, "u_m": zeros,
              "t_s_rx": np.where(t < 0.020, np.nan, t - 0.020 - np.where(older, 2e-3, 0.0))}  # fmt: skip
    slave = {"t": t, "x_s": zeros, "dx_s": zeros, "f_e": zeros, "u_s": zeros, "e_p": zeros, "e_f": zeros,
             "rx_age_ms": np.ones(n), "t_m_rx": t - 0.020}  # fmt: skip
    _write(tmp_path / "master_trace.arrows", master)
    _write(tmp_path / "slave_trace.arrows", slave)
    for role in ("master", "slave"):
        (tmp_path / f"{role}_summary.json").write_text(json.dumps({"exit_code": 0}))
    m = hil_metrics(with_overrides(Scenario(), {"duration_s": 3.0, "warmup_s": 0.5, "delay_ms": 20.0}), tmp_path)
    assert m["late_slave_reads"]["fraction"] == pytest.approx(0.1, abs=0.002)
    assert m["late_slave_reads"]["periods_max"] == 2
    assert m["late_master_reads"] == {"fraction": 0.0, "periods_max": 0}


def test_late_master_reads_count_the_periods_a_read_was_behind_the_usual_lag():
    t = np.arange(1000) * 1e-3
    behind = np.zeros(1000)
    behind[100:103] = [1e-3, 2e-3, 3e-3]  # three reads in a row of the same state: 1, 2, 3 periods late
    slave = {"t": t, "t_m_rx": np.where(t < 0.010, np.nan, t - 0.200 - behind)}
    everywhere = np.ones(1000, dtype=bool)
    late = late_reads(slave, "t_m_rx", 10.0, 1000.0, everywhere)
    assert late == {"fraction": pytest.approx(3 / 990), "periods_max": 3}
    assert late_reads(slave, "t_m_rx", 10.0, 1000.0, t < 0.010) is None  # no state read in that window
    assert late_reads({"t": t}, "t_m_rx", 10.0, 1000.0, everywhere) is None


def test_reads_after_the_master_stopped_are_not_late():
    """The master's trace ends at master time 0.5 s; the slave (lag 0.2 s) goes on reading its last state."""
    t = np.arange(1000) * 1e-3
    slave = {"t": t, "t_m_rx": np.minimum(t - 0.200, 0.5)}
    assert late_reads(slave, "t_m_rx", 0.5, 1000.0, t >= 0.2) == {"fraction": 0.0, "periods_max": 0}
