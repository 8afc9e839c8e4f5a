"""Traces: columnar, written incrementally so that a killed process loses at most one batch.

A trace is an Apache Arrow IPC stream (`.arrows`) of float64 columns. Rows come one by one or as blocks
(arrays of rows); they are buffered and written as one record batch every `flush_every_s` seconds of wall
time (or `batch_rows` rows). A flush is a few short C calls (a copy, one Arrow array per column), so a
writer thread does not hold the GIL for long at a time; a stream cut
short by a kill, between batches or in the middle of one, is still readable up to its last complete
batch (`read_trace` does that; `read_trace_closed` also tells whether the writer closed the stream).
The writer makes one empty batch when it opens: Arrow's first conversion in a process takes about 20 ms
with the GIL held, which at the first flush stalled a station's control thread that long.
pyarrow comes with rerun-sdk; any Arrow reader (pandas, polars, DuckDB, R, C++) opens the file.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa


class TraceWriter:
    """Append rows of floats to an Arrow IPC stream file, batch by batch."""

    def __init__(
        self,
        path: str | Path,
        columns: Sequence[str],
        flush_every_s: float = 0.5,
        batch_rows: int = 100_000,
    ) -> None:
        self.path = Path(path)
        self.columns = list(columns)
        self._schema = pa.schema([(c, pa.float64()) for c in self.columns])
        self._sink = pa.OSFile(str(self.path), "wb")
        self._writer = pa.ipc.new_stream(self._sink, self._schema)
        self._blocks: list[np.ndarray] = []
        self._pending = 0
        self._flush_every_s = flush_every_s
        self._batch_rows = batch_rows
        self._last_flush = time.monotonic()
        self.rows_written = 0
        self._batch(np.empty((len(self.columns), 0)))  # the slow first conversion, before the first row

    def append(self, row: Sequence[float]) -> None:
        """Buffer one row (one value per column, in column order)."""
        self.append_rows(np.asarray(row, dtype=np.float64).reshape(1, -1))

    def append_rows(self, rows: np.ndarray) -> None:
        """Buffer a block of rows (n x columns, float64; kept, not copied: the caller hands it over)."""
        if rows.ndim != 2 or rows.shape[1] != len(self.columns):
            raise ValueError(f"rows of {rows.shape[-1]} values for a trace of {len(self.columns)} columns")
        self._blocks.append(rows)
        self._pending += rows.shape[0]
        if self._pending >= self._batch_rows or time.monotonic() - self._last_flush >= self._flush_every_s:
            self.flush()

    def write_columns(self, data: dict[str, np.ndarray]) -> None:
        """Write whole columns at once as one batch (after flushing buffered rows)."""
        self.flush()
        arrays = [pa.array(np.asarray(data[c], dtype=np.float64)) for c in self.columns]
        self._writer.write_batch(pa.record_batch(arrays, schema=self._schema))
        self.rows_written += len(arrays[0]) if arrays else 0
        self._sink.flush()

    def flush(self) -> None:
        """Write the buffered rows as one record batch and push it to the OS."""
        self._last_flush = time.monotonic()
        if not self._blocks:
            return
        by_column = np.concatenate(self._blocks).T.copy()  # each column contiguous: Arrow takes it as is
        self._blocks, self._pending = [], 0
        self._writer.write_batch(self._batch(by_column))
        self._sink.flush()
        self.rows_written += by_column.shape[1]

    def _batch(self, by_column: np.ndarray) -> pa.RecordBatch:
        """The columns x n array by_column as a record batch."""
        return pa.record_batch([pa.array(column) for column in by_column], schema=self._schema)

    def close(self) -> None:
        self.flush()
        self._writer.close()
        self._sink.close()

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_trace(path: str | Path) -> dict[str, np.ndarray]:
    """Read a trace back as columns; a stream truncated by a kill yields its complete batches."""
    return read_trace_closed(path)[0]


def read_trace_closed(path: str | Path) -> tuple[dict[str, np.ndarray], bool]:
    """A trace's columns (its complete batches) and whether its writer closed it: the end-of-stream marker
    follows the last batch. False for a stream whose writer was killed, cut mid-batch or between batches."""
    batches = []
    with pa.OSFile(str(path), "rb") as source:
        try:
            reader = pa.ipc.open_stream(source)
        except pa.ArrowInvalid as exc:
            raise ValueError(f"{path}: not a trace ({exc})") from None
        schema = reader.schema
        end_of_batches = source.tell()
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:
                # the reader consumed the end-of-stream marker, or found the file's end right after a batch
                closed = source.tell() > end_of_batches
                break
            except (pa.ArrowInvalid, OSError):
                closed = False  # truncated tail: keep what was complete
                break
            end_of_batches = source.tell()
    table = pa.Table.from_batches(batches, schema=schema)
    return {name: table.column(name).to_numpy() for name in schema.names}, closed
