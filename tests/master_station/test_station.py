"""The master station as a real process: it reports the loss of its slave, and logs to Rerun."""

from __future__ import annotations

import json
import time

import rerun.chunk as rrc

from hil.record import read_trace


def wait_for(path, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not path.exists() or path.stat().st_size == 0:
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.05)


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
    wait_for(tmp_path / "s" / "slave_trace.arrows")
    time.sleep(2.0)
    slave.kill()
    assert master.wait(30) == 0, launcher.log("master")
    summary = json.loads((tmp_path / "m" / "master_summary.json").read_text())
    assert summary["slave_lost_events"] >= 1
    assert "slave lost" in launcher.log("master")
    assert summary["drive"]["faults"] == 0
    # the master's Rerun file: one recording, the blueprint's columns, as many samples as the trace
    trace = read_trace(tmp_path / "m" / "master_trace.arrows")
    reader = rrc.RrdReader(str(tmp_path / "m" / "master.rrd"))
    assert [r.recording_id for r in reader.recordings()] == [f"test/{port}"]
    rows: dict[str, int] = {}
    for chunk in reader.stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    for column in ("x_m", "f_h", "u_m", "period_error_us"):
        assert rows[f"/master/{column}"] == trace["t"].size
