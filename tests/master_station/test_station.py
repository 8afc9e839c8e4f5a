"""The master station as a real process: it reports the loss of its slave, and logs to Rerun."""

from __future__ import annotations

import inspect
import json

import numpy as np
import rerun.chunk as rrc

from hil.can402.client import DriveClient
from hil.net import wire
from hil.record.trace import read_trace
from hil.runtime.safe_hold import SafeHoldParams
from master_station.config import MasterStationConfig
from master_station.station import MasterRole
from tests.waiting import wait_for

_DEFAULTS = inspect.signature(DriveClient).parameters
RPDO_DEADLINE_MS = _DEFAULTS["rpdo_deadline_s"].default * 1e3
HEARTBEAT_TIMEOUT_MS = _DEFAULTS["heartbeat_timeout_s"].default * 1e3  # the drive's consumer of our heartbeat
# a row is stamped at the end of its cycle and the RPDO goes out at the start: two rows a few ms less than
# the deadline apart can frame RPDOs the deadline apart (bench/fault_run.py's STALL_MARGIN_MS)
STALL_MARGIN_MS = 10.0
RPDO_TIMEOUT, HEARTBEAT_LOSS = "0x8250", "0x8130"  # the EMCYs of a stalled station


def test_master_reports_the_loss_of_the_slave_and_logs_to_rerun(launcher, tmp_path):
    port = launcher.free_port()
    common = ["--prefix", f"test/{port}", "--rerun-save"]
    slave = launcher.start(
        "slave", "slave_station", "--listen", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path / "s"), *common
    )
    master = launcher.start(
        "master", "master_station", "--connect", f"tcp/127.0.0.1:{port}", "--duration", "4",
        "--out", str(tmp_path / "m"), *common,
    )  # fmt: skip
    # the master has fresh slave data (its loop runs and the slave's states arrive): now the slave can be lost
    wait_for(lambda: "slave data at t =" in launcher.log("master"), 60, "the master receiving the slave's states")
    slave.kill()
    assert master.wait(60) == 0, launcher.log("master")
    summary = json.loads((tmp_path / "m" / "master_summary.json").read_text())
    assert summary["slave_lost_events"] >= 1
    assert "slave lost" in launcher.log("master")
    trace = read_trace(tmp_path / "m" / "master_trace.arrows")
    # no drive fault, unless the master's own loop stalled to its drive's RPDO deadline (100 ms without a
    # target torque: the drive faults, as a real one would; a loaded machine can stall a process that long).
    # Losing the slave is a link fault: it must not fault the drive (docs/faults.md)
    drive = summary["drive"]
    gap_ms = float(np.diff(trace["wall_time_s"]).max() * 1e3)
    if gap_ms < RPDO_DEADLINE_MS - STALL_MARGIN_MS:
        assert drive["faults"] == 0, (drive, gap_ms)
    else:  # the stall's fault, and only that one (the drive stays in fault); heartbeat loss if it was longer
        stall = {RPDO_TIMEOUT} | ({HEARTBEAT_LOSS} if gap_ms >= HEARTBEAT_TIMEOUT_MS - STALL_MARGIN_MS else set())
        assert set(drive["emcy"]) <= stall and drive["faults"] <= 1, (drive, gap_ms)
    # the master's Rerun file: one recording, the blueprint's columns, as many samples as the trace
    reader = rrc.RrdReader(str(tmp_path / "m" / "master.rrd"))
    assert [r.recording_id for r in reader.recordings()] == [f"test/{port}"]
    rows: dict[str, int] = {}
    for chunk in reader.stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    for column in ("x_m", "f_h", "u_m", "period_error_us"):
        assert rows[f"/master/{column}"] == trace["t"].size


def test_target_follows_the_slaves_estimate_over_zenoh(launcher, tmp_path):
    """Stiffer environment than the master assumes: the slave station identifies it and publishes the estimate,
    the master station receives it (through the 100 ms playout) and moves its target, which the slave receives."""
    import numpy as np

    cfg = tmp_path / "stiff.toml"
    cfg.write_text("[environment]\nmass_kg = 1.0\ndamping_nspm = 10.0\nstiffness_npm = 200.0\n"
                   "[estimator]\nenabled = true\n"
                   "[controllers.paper.master.adaptation]\nenabled = true\nstiffness_rate = 400.0\n")  # fmt: skip
    port = launcher.free_port()
    common = ["--prefix", f"test/{port}", "--config", str(cfg), "--playout-delay-ms", "100"]
    slave = launcher.start(
        "slave", "slave_station", "--listen", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path / "s"), *common
    )
    master = launcher.start(
        "master", "master_station", "--connect", f"tcp/127.0.0.1:{port}", "--duration", "5",
        "--out", str(tmp_path / "m"), *common,
    )  # fmt: skip
    assert master.wait(60) == 0, launcher.log("master")
    slave.terminate()
    slave.wait(30)
    mt = read_trace(tmp_path / "m" / "master_trace.arrows")
    st = read_trace(tmp_path / "s" / "slave_trace.arrows")
    assert np.all(np.isfinite(st["est_k"])) and st["est_k"][-1] > 150.0  # identified on the slave
    assert mt["target_k"][0] == 50.0 and mt["target_k"][-1] > 150.0  # followed on the master
    # the estimate moved first; the target followed no sooner than the playout delay later (wall clock)
    t_est = st["wall_time_s"][np.flatnonzero(st["est_k"] != 50.0)[0]]
    t_tgt = mt["wall_time_s"][np.flatnonzero(mt["target_k"] != 50.0)[0]]
    assert t_tgt - t_est >= 0.09


def test_the_emulated_operator_waits_until_the_slave_has_tracked_for_its_ramp():
    """The slave blends from its hold to its law over safe_hold.ramp_s after its first master data; the master's
    operator starts only with a slave state sent that long after it (both times on the slave's clock)."""
    role = MasterRole(MasterStationConfig(safe_hold=SafeHoldParams(ramp_s=0.1)))

    def state(send_ms: int, echo_seq: int = 0, echo_recv_ms: int = 0) -> wire.SlaveState:
        ms = 1_000_000
        return wire.SlaveState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, echo_seq, 0, echo_recv_ms * ms, send_time_ns=send_ms * ms)

    assert not role.slave_tracks(state(1000))  # no master data at the slave yet
    assert not role.slave_tracks(state(2000, echo_seq=3, echo_recv_ms=1950))  # its first, 50 ms before
    assert not role.slave_tracks(state(2049, echo_seq=9, echo_recv_ms=2048))  # 99 ms since the first
    assert role.slave_tracks(state(2050, echo_seq=10, echo_recv_ms=2049))  # 100 ms: blended in
