"""Live Rerun logging: both stations of a demo stream into one recording of a real Rerun gRPC server."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest
import rerun.chunk as rrc

from hil.record.rerun_log import TIMELINE
from hil.record.trace import read_trace
from tests.waiting import wait_for

ENTITIES = ("/master/x_m", "/master/u_m", "/slave/x_s", "/slave/u_s", "/errors/e_p", "/errors/e_f")


def group_alive(pgid: int) -> bool:
    """Whether a process of the process group pgid still runs."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
    except OSError:
        return False
    return True


def rows_of(path: Path) -> dict[str, int]:
    """Rows per entity of a recording (one the server is still writing may end in a partial chunk)."""
    rows: dict[str, int] = {}
    for chunk in rrc.RrdReader(str(path)).stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def logged(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """An entity's (timestamps in ns, values) in a recording, by time."""
    times, values = [], []
    for chunk in rrc.RrdReader(str(path)).stream():
        if str(chunk.entity_path) == entity:
            batch = chunk.to_record_batch()
            times.append(batch.column(TIMELINE).cast(pa.int64()).to_numpy())
            values.append(pc.list_flatten(batch.column("Scalars:scalars")).to_numpy())
    t, v = np.concatenate(times), np.concatenate(values)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def saved(path: Path, min_rows: float) -> bool:
    try:
        rows = rows_of(path)
    except Exception:  # noqa: BLE001 - a file cut mid-chunk: not yet
        return False
    return all(e in rows for e in ENTITIES) and rows["/master/x_m"] > min_rows


# the server's --save writes the stream as it comes, without the footer of a file written whole: its reader says so
@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_both_stations_stream_one_decimated_recording_to_a_viewer(launcher, tmp_path):
    rerun = Path(sys.executable).with_name("rerun")
    if not rerun.exists() and shutil.which("rerun") is None:
        pytest.skip("the rerun executable of rerun-sdk is not installed")
    port = launcher.free_port()
    live = tmp_path / "live.rrd"
    # a headless Rerun server that saves what it receives: what a viewer on another host would get
    # its own process group: the `rerun` script runs the native server as a child, which a signal to the script
    # alone would leave running
    server = subprocess.Popen(
        [str(rerun) if rerun.exists() else "rerun", "--bind", "127.0.0.1", "--port", str(port), "--save", str(live)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        wait_for(lambda: server.poll() is not None or listening(port), 30.0, f"the Rerun server listening on {port}")
        assert server.poll() is None, "the Rerun server exited"
        out = tmp_path / "run"
        r = subprocess.run(
            [sys.executable, "-m", "teleop", "demo", "--delay-ms", "50", "--duration", "4", "--out", str(out),
             "--no-plots", "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert r.returncode == 0, r.stdout + r.stderr
        # the server saves as it receives: wait for the decimated stream in its file (see the bound below)
        n = read_trace(out / "master_trace.arrows")["t"].size
        wait_for(lambda: saved(live, 0.05 * n), 30.0, f"the live stream of {n} rows saved by the server")
    finally:
        os.killpg(server.pid, signal.SIGINT)
        try:  # a server slow to stop must not hide the demo's own failure; the saved file is checked below
            server.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
        try:  # the native server stops on the group's SIGINT too; what is left of the group is killed
            wait_for(lambda: not group_alive(server.pid), 10.0, "the Rerun server's processes gone")
        except AssertionError:
            os.killpg(server.pid, signal.SIGKILL)
    reader = rrc.RrdReader(str(live))
    assert {rec.recording_id for rec in reader.recordings()} == {out.name}
    rows = rows_of(live)
    for entity in ENTITIES:
        assert entity in rows, sorted(rows)
    # decimated to 100 Hz for the live view: about a tenth of the 1 kHz trace
    assert 0.05 * n < rows["/master/x_m"] < 0.2 * n
    # what the viewer got is the stations' traces: every tenth row (the stations' 1 kHz decimated to the live
    # 100 Hz, from each one's first row), at its wall time, the value the trace holds, none other
    traces = {role: read_trace(out / f"{role}_trace.arrows") for role in ("master", "slave")}
    for entity in ENTITIES:
        role = "slave" if entity.startswith("/errors/") else entity.split("/")[1]
        trace = traces[role]
        column = trace[entity.rsplit("/", 1)[1]][::10]
        keep = np.isfinite(column)
        want_t, want_v = trace["wall_time_s"][::10][keep], column[keep]
        got_t, got_v = logged(live, entity)
        assert got_t.size > 0.5 * want_t.size, (entity, got_t.size, want_t.size)  # most of it, the bound above
        i = np.searchsorted(want_t * 1e9, got_t)  # each logged sample is one of the trace's rows, 1 us apart
        i = np.clip(i, 1, want_t.size - 1)
        i -= np.abs(want_t[i - 1] * 1e9 - got_t) < np.abs(want_t[i] * 1e9 - got_t)
        assert np.all(np.abs(want_t[i] * 1e9 - got_t) < 1e3), entity
        np.testing.assert_array_equal(got_v, want_v[i], err_msg=entity)
        assert np.unique(i).size == i.size, entity  # each row once
