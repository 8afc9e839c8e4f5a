"""Live Rerun logging of a station, off the control thread.

A `RerunSink` is fed the station's trace rows by the trace writer thread (never by the control
thread). Every `batch_s` it sends what it has gathered as column batches (`send_columns`): all rows
to the file sink (`save_path`), and rows decimated to `live_hz` to the viewer (`connect_url`), so the
live view stays light. Both stations of a run use the same application id and recording id (by
default the run's key prefix), so their data merge into one recording, live or when their files are
opened together; rows are placed on the `wall_time` timeline (the stations' clocks: on two hosts,
synchronise them).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

if TYPE_CHECKING:
    from hil.record.trace import TraceWriter

APPLICATION_ID = "teleop-hil"
TIMELINE = "wall_time"

# the paper's Figs. 2-5, plus the measured delay and the loops' period error
PANELS = (
    ("Positions (m)", ["/master/x_m", "/slave/x_s"]),
    ("Forces (N)", ["/master/f_h", "/slave/f_e"]),
    ("Errors e_p (m), e_f (N)", ["/errors/e_p", "/errors/e_f"]),
    ("Control u_m, u_s (N)", ["/master/u_m", "/slave/u_s"]),
    ("Measured one-way delay (ms)", ["/master/rx_delay_ms", "/slave/rx_delay_ms"]),
    ("Loop period error (us)", ["/master/period_error_us", "/slave/period_error_us"]),
)
# unknown environment (target impedance following the slave's estimate) and the passivity observer
ENVIRONMENT_PANELS = (
    ("Stiffness K (N/m): master's target, slave's estimate", ["/master/target_k", "/slave/est_k"]),
    ("Damping B (N s/m): master's target, slave's estimate", ["/master/target_b", "/slave/est_b"]),
    ("Offset f_0 (N): master's target, slave's estimate", ["/master/target_f0", "/slave/est_f0"]),
    ("Channel energy (J): passivity observer", ["/passivity/energy_j"]),
)


def blueprint(panels: Sequence[tuple[str, list[str]]] = PANELS) -> rrb.Blueprint:
    """A grid of time series views, one per panel (name, entity paths)."""
    views = [rrb.TimeSeriesView(name=name, contents=contents) for name, contents in panels]
    return rrb.Blueprint(rrb.Grid(*views, grid_columns=2), collapse_panels=True)


def entity_path(role: str, column: str) -> str:
    """Where a trace column goes: the errors under /errors, everything else under /<role>."""
    return f"/errors/{column}" if column in ("e_p", "e_f") else f"/{role}/{column}"


class RerunSink:
    """A trace sink (append_rows / flush / close, like `hil.record.trace.TraceWriter`) that logs to Rerun.

    columns: the trace's column names; `wall_time_s` (s since the epoch) must be one of them.
    logged: the columns to send (default: those of the blueprint's panels that are in the trace, plus
    the slave's hold weight): few columns keep the writer thread's share of the GIL small.
    """

    def __init__(
        self,
        role: str,
        columns: Sequence[str],
        recording_id: str,
        *,
        save_path: Path | None = None,
        connect_url: str | None = None,
        live_hz: float = 100.0,
        rate_hz: float = 1000.0,
        batch_s: float = 0.25,
        logged: Sequence[str] | None = None,
    ) -> None:
        self.columns = list(columns)
        self._time_index = self.columns.index("wall_time_s")
        shown = {path for _, paths in (*PANELS, *ENVIRONMENT_PANELS) for path in paths} | {f"/{role}/hold_weight"}
        names = logged if logged is not None else [c for c in self.columns if entity_path(role, c) in shown]
        self._logged = [(self.columns.index(c), entity_path(role, c)) for c in names]
        self._blocks: list[np.ndarray] = []
        self._batch_s = batch_s
        self._last_send = time.monotonic()
        self._decimate = max(1, round(rate_hz / live_hz))
        self._phase = 0
        self._file: rr.RecordingStream | None = None
        self._live: rr.RecordingStream | None = None
        if save_path is not None:
            self._file = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
            self._file.save(str(save_path), default_blueprint=blueprint((*PANELS, *ENVIRONMENT_PANELS)))
        if connect_url is not None:
            self._live = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
            self._live.connect_grpc(connect_url, default_blueprint=blueprint((*PANELS, *ENVIRONMENT_PANELS)))
        self.rows_sent = 0

    def append_rows(self, rows: np.ndarray) -> None:
        """Buffer a block of rows (n x columns, float64), sent at the next flush (every `batch_s`)."""
        self._blocks.append(rows)
        if time.monotonic() - self._last_send >= self._batch_s:
            self.flush()

    def flush(self) -> None:
        self._last_send = time.monotonic()
        if not self._blocks:
            return
        data = np.concatenate(self._blocks)
        self._blocks = []
        if self._file is not None:
            self._send(self._file, data)
        if self._live is not None:
            start = (-self._phase) % self._decimate
            self._send(self._live, data[start :: self._decimate])
            self._phase = (self._phase + data.shape[0]) % self._decimate
        self.rows_sent += data.shape[0]

    def _send(self, rec: rr.RecordingStream, data: np.ndarray) -> None:
        if data.shape[0] == 0:
            return
        times = data[:, self._time_index]
        for index, entity in self._logged:
            values = data[:, index]
            keep = np.isfinite(values)
            if keep.any():
                rec.send_columns(
                    entity,
                    indexes=[rr.TimeColumn(TIMELINE, timestamp=times[keep])],
                    columns=rr.Scalars.columns(scalars=values[keep]),
                )

    def close(self) -> None:
        self.flush()
        for rec in (self._file, self._live):
            if rec is not None:
                rec.flush()
                rec.disconnect()


class TeeSink:
    """Feeds every block of rows to several sinks of the same columns (the trace file and a RerunSink)."""

    def __init__(self, *sinks: TraceWriter | RerunSink) -> None:
        self.sinks = sinks
        self.columns = sinks[0].columns

    def append_rows(self, rows: np.ndarray) -> None:
        for s in self.sinks:
            s.append_rows(rows)

    def flush(self) -> None:
        for s in self.sinks:
            s.flush()

    def close(self) -> None:
        for s in self.sinks:
            s.close()
