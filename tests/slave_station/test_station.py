"""The slave station as a real process against a real master process over Zenoh on loopback."""

from __future__ import annotations

import json
import signal
import struct
import time

import numpy as np
import pytest

from hil.analysis.hold_transitions import blend_steps_per_ms
from hil.net import wire
from hil.net.zenoh_session import open_session
from hil.record.trace import read_trace
from hil.runtime.safe_hold import SafeHoldParams
from tests.waiting import wait_for as wait_until

HOLD = SafeHoldParams()  # the blend moves the torque at most max_rate_n_per_s, 1 N per ms, reached when it acts


def wait_for(path, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not path.exists() or path.stat().st_size == 0:
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} did not appear")
        time.sleep(0.05)


def rows(path) -> dict[str, np.ndarray]:
    """The complete batches of a trace being written (none yet: empty columns)."""
    try:
        return read_trace(path)
    except (ValueError, OSError):  # not there yet, or its schema not yet on disk
        return {"t": np.empty(0), "rx_age_ms": np.empty(0)}


def test_watchdog_holds_then_resumes_after_master_restart(launcher, tmp_path):
    """Kill -9 the master mid-run: the slave goes to safe hold within the watchdog timeout, keeps its drive
    enabled, and resumes when a restarted master sends again. The killed master's trace is readable."""
    port = launcher.free_port()
    prefix = f"test/{port}"
    common = ["--prefix", prefix]
    slave = launcher.start(
        "slave", "slave_station", "--listen", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path / "s"), *common
    )  # runs until stopped: a slow start of a master on a loaded machine must not outlast it
    m1 = launcher.start(
        "m1", "master_station", "--connect", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path / "m1"), *common
    )
    # the first master runs a while before it is killed: the slave tracks it (a fresh master state on disk)
    # and the master's own trace has a second on disk (flushed every 0.5 s), for its readability below
    wait_until(lambda: np.any(rows(tmp_path / "s" / "slave_trace.arrows")["rx_age_ms"] < 10.0), 60,
               "the slave tracking the first master")  # fmt: skip
    wait_until(lambda: rows(tmp_path / "m1" / "master_trace.arrows")["t"].size >= 1000, 60,
               "a second of the first master's trace on disk")  # fmt: skip
    m1.kill()
    m1.wait()
    # the slave spends longer than its watchdog timeout without a master: it says it holds, and its trace
    # shows the newest master state older than 500 ms (the gap the checks below look for)
    wait_until(lambda: "safe hold (master data missing)" in launcher.log("slave"), 60, "the slave's safe hold")
    wait_until(lambda: np.nanmax(rows(tmp_path / "s" / "slave_trace.arrows")["rx_age_ms"], initial=0.0) > 500.0,
               60, "the slave's trace showing a master state 500 ms old")  # fmt: skip
    m2 = launcher.start(
        "m2", "master_station", "--connect", f"tcp/127.0.0.1:{port}", "--duration", "3",
        "--out", str(tmp_path / "m2"), *common,
    )  # fmt: skip
    assert m2.wait(60) == 0, launcher.log("m2")
    slave.send_signal(signal.SIGTERM)
    assert slave.wait(30) == 0, launcher.log("slave")

    summary = json.loads((tmp_path / "s" / "slave_summary.json").read_text())
    assert summary["drive"]["faults"] == 0 and summary["drive"]["emcy"] == [], summary["drive"]
    assert summary["watchdog_events"] >= 1
    assert summary["link"]["peer_restarts"] >= 1

    tr = read_trace(tmp_path / "s" / "slave_trace.arrows")
    assert np.all(np.isfinite(tr["u_s"]))
    # the gap left by the killed master: the newest master state ages past the watchdog timeout
    age = tr["rx_age_ms"]
    gap = np.flatnonzero(age > 500.0)
    assert gap.size > 0, "no gap seen"
    first = gap[0]
    t, w = tr["t"], tr["hold_weight"]
    t_last = t[first] - age[first] * 1e-3  # when the last master state before the kill arrived
    after_kill = t > t_last
    # holding (weight falling) within one cycle after the 10 ms timeout, fully held after the 100 ms ramp
    assert np.all(w[after_kill & (age > 11.0) & (age < 500.0)] < 1.0)
    assert np.all(w[after_kill & (age > 10.0 + 100.0 + 5.0) & (age < 500.0)] == 0.0)
    window = (t > t_last - 0.01) & (t < t_last + 0.2)
    # no torque step entering the hold
    steps = blend_steps_per_ms(tr, HOLD.damping_nspm)[window[1:]]
    assert steps.max() <= 1.0 + 1e-6, f"torque step of {steps.max():.3f} N per ms entering the hold"
    # resumed with the second master: tracking again (full weight) for a while after the gap
    assert np.count_nonzero(w[first:] == 1.0) > 1000
    # the killed master's trace is readable up to its last second
    m1_trace = read_trace(tmp_path / "m1" / "master_trace.arrows")
    last_master_t = np.nanmax(tr["t_m_rx"][:first])
    assert m1_trace["t"][-1] >= last_master_t - 1.0


def test_malformed_and_replayed_messages_are_dropped_and_counted(launcher, tmp_path):
    port, intruder_port = launcher.free_port(), launcher.free_port()
    prefix = f"test/{port}"
    common = ["--prefix", prefix]
    key = wire.state_key(prefix, "master")
    captured: list[bytes] = []
    # the intruder is a peer that both stations' network reaches: it hears the master, talks to the slave
    session = open_session(listen=[f"tcp/127.0.0.1:{intruder_port}"], connect=[f"tcp/127.0.0.1:{port}"])
    sub = session.declare_subscriber(key, lambda s: captured.append(bytes(s.payload.to_bytes())))
    slave = launcher.start(
        "slave", "slave_station", "--listen", f"tcp/127.0.0.1:{port}", "--duration", "6",
        "--out", str(tmp_path / "s"), *common,
    )  # fmt: skip
    master = launcher.start(
        "master", "master_station", "--connect", f"tcp/127.0.0.1:{port}",
        "--connect", f"tcp/127.0.0.1:{intruder_port}", "--duration", "5", "--out", str(tmp_path / "m"), *common,
    )  # fmt: skip
    try:
        wait_for(tmp_path / "m" / "master_trace.arrows")
        # the intruder's own link to the slave (it dialled before the slave listened: Zenoh retries later);
        # without it nothing it publishes reaches the slave (the master, a peer, does not forward)
        deadline = time.monotonic() + 30.0
        while len(list(session.info.peers_zid())) < 2:
            assert time.monotonic() < deadline, "the intruder never linked to both stations"
            time.sleep(0.05)
        wait_until(lambda: len(captured) > 200, 30.0, "200 of the master's states captured by the intruder")
        sub.undeclare()
        good = captured[:100]
        pub = session.declare_publisher(key)
        n = 100
        for payload in good:
            pub.put(payload)  # replayed: old sequence numbers
            pub.put(payload[:-3])  # wrong size
            pub.put(payload[:2] + bytes([99]) + payload[3:])  # wrong version
            pub.put(payload[:32] + struct.pack("<d", float("nan")) + payload[40:])  # non-finite x_m
            time.sleep(0.002)
        pub.undeclare()
    finally:
        session.close()
    assert master.wait(30) == 0, launcher.log("master")
    assert slave.wait(30) == 0, launcher.log("slave")
    link = json.loads((tmp_path / "s" / "slave_summary.json").read_text())["link"]
    assert link["dropped_size"] >= n
    assert link["dropped_version"] >= n
    assert link["dropped_non_finite"] >= n
    assert link["dropped_old_seq"] + link["dropped_repeated_seq"] >= n
    tr = read_trace(tmp_path / "s" / "slave_trace.arrows")
    for col in ("x_m_rx", "f_h_rx", "u_s"):
        assert np.all(np.isfinite(tr[col])), col


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--listen", "tcp/localhost"], "cannot parse endpoint"),
        (["--rate", "-1"], "--rate: must be > 0"),
        (["--node-id", "200"], "--node-id"),
        (["--config", "/nonexistent.toml"], "cannot read config"),
        (["--external-drive"], "--external-drive needs --can-channel"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(launcher, tmp_path, args, match):
    p = launcher.start("bad", "slave_station", *args, "--out", str(tmp_path / "o"))
    assert p.wait(30) == 2
    out = launcher.log("bad").strip().splitlines()
    assert len(out) == 1 and match in out[0], out


def test_a_one_second_outage_is_held_and_left_without_a_torque_step(launcher, tmp_path):
    """netem takes the link down for 1 s (`netem set --outage-s 1` through its control queryable):
    every cycle with a stale master state holds, the slave is fully held during the gap, tracks again
    after it, its torque moves at most 1 N per 1 ms cycle in and out of the hold, and no drive faults."""
    from netem.control import request

    slave_port, proxy_port, control_port = launcher.free_port(), launcher.free_port(), launcher.free_port()
    common = ["--prefix", f"test/{slave_port}", "--expected-delay-ms", "50"]
    launcher.start(
        "netem", "netem", "proxy", "--listen", f"tcp/127.0.0.1:{proxy_port}", "--upstream",
        f"tcp/127.0.0.1:{slave_port}", "--delay-ms", "50", "--control", f"tcp/127.0.0.1:{control_port}",
        "--ready-file", str(tmp_path / "netem.ready"),
    )  # fmt: skip
    wait_for(tmp_path / "netem.ready")
    slave = launcher.start(
        "slave", "slave_station", "--listen", f"tcp/127.0.0.1:{slave_port}", "--out", str(tmp_path / "s"), *common
    )
    master = launcher.start(
        "master", "master_station", "--connect", f"tcp/127.0.0.1:{proxy_port}", "--out", str(tmp_path / "m"), *common
    )
    wait_until(lambda: "slave data at" in launcher.log("master") or master.poll() is not None, 60,
               "the master receiving the slave's states")  # fmt: skip
    assert master.poll() is None, launcher.log("master")
    # the slave tracks (fresh master states, full weight) before the outage
    s_trace = tmp_path / "s" / "slave_trace.arrows"
    wait_until(lambda: np.any(rows(s_trace)["rx_age_ms"] < 10.0), 60, "the slave tracking before the outage")
    t_outage = request(f"tcp/127.0.0.1:{control_port}", "proxy", "set", {"outage_s": 1.0}, 20.0)["time_ns"] * 1e-9

    def resumed() -> bool:  # on disk: a cycle at full weight with a fresh master state, a second after the outage
        tr = rows(s_trace)
        if "hold_weight" not in tr:
            return False
        late = tr["wall_time_s"] > t_outage + 1.0
        return bool(np.any(late & (tr["hold_weight"] == 1.0) & (tr["rx_age_ms"] < 10.0)))

    wait_until(resumed, 60, "the slave tracking again after the outage")
    t_stop = time.time()
    for p in (master, slave):
        p.send_signal(signal.SIGTERM)
        assert p.wait(30) == 0, launcher.log("slave")

    summary = json.loads((tmp_path / "s" / "slave_summary.json").read_text())
    assert summary["drive"]["faults"] == 0 and summary["watchdog_events"] >= 1
    tr = read_trace(tmp_path / "s" / "slave_trace.arrows")
    after = tr["wall_time_s"] >= t_outage
    w, age = tr["hold_weight"], tr["rx_age_ms"]
    assert np.nanmax(age[after]) > 900.0, "the outage did not reach the slave"
    assert np.all(w[after & (age >= 10.0)] < 1.0), "a cycle with a stale master state did not hold"
    assert np.count_nonzero(after & (w == 0.0)) > 300, "never fully held"
    assert np.any((tr["wall_time_s"] > t_outage + 1.0) & (tr["wall_time_s"] < t_stop) & (w == 1.0)), "no resume"
    steps = blend_steps_per_ms(tr, HOLD.damping_nspm)[after[1:] & (w[1:] < 1.0)]
    assert steps.max() <= 1.0 + 1e-6, f"torque step of {steps.max():.3f} N per ms in or out of the hold"
