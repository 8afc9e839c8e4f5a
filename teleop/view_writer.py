"""An offline run's views (the Rerun recording, the PNG figures) written by a second process from its trace.

`teleop simulate` starts the writer before the engine runs: the writer imports Rerun and matplotlib (about
a second together) on the other core while the engine runs, then waits. Once the run directory holds
trace.arrows, `finish` tells it to write recording.rrd and the figures from that trace, and waits for it.
The writer reads its order on stdin: at end of file without it (its launcher was killed) it exits and writes
nothing; a launcher that fails or is interrupted before the order ends it (`cancel`).

Run as `python -m teleop.view_writer RUN_DIR TITLE [--no-plots]` by `ViewWriter` only.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import TracebackType

import numpy as np

WRITE = b"write\n"  # the order to write the views, once the trace is complete


class ViewWriterError(RuntimeError):
    """The writer process failed (its own message is on stderr)."""


def write_views(trace: dict[str, np.ndarray], out_dir: Path, title: str, plots: bool = True) -> None:
    """recording.rrd and, with plots, positions_forces.png, errors.png and control.png of an offline run."""
    from teleop.recording import write_simulation_recording  # Rerun

    write_simulation_recording(out_dir / "recording.rrd", out_dir.name, trace)
    if plots:
        from teleop.plots import run_figures  # matplotlib (half a second): only for the figures

        run_figures(trace, out_dir, title)


class ViewWriter:
    """The writer process of run directory out_dir, started now; a context manager that cancels it on exit
    unless `finish` ran."""

    def __init__(self, out_dir: Path, title: str, plots: bool = True) -> None:
        self.out_dir = out_dir
        args = [sys.executable, "-m", "teleop.view_writer", str(out_dir), title, *([] if plots else ["--no-plots"])]
        # a session of its own: Ctrl-C at the terminal is the launcher's, which cancels the writer
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self) -> int:
        """The writer's process id."""
        return self._proc.pid

    @property
    def returncode(self) -> int | None:
        """The writer's exit code once it has ended, else None."""
        return self._proc.poll()

    def finish(self) -> None:
        """Order the views written from out_dir/trace.arrows and wait for them; ViewWriterError if it failed."""
        self._proc.communicate(WRITE)  # a writer that ended already: communicate ignores the broken pipe
        if self._proc.returncode != 0:
            raise ViewWriterError(
                f"the recording and the figures were not written (the view writer's exit code: {self._proc.returncode})"
            )

    def cancel(self) -> None:
        """End the writer without views (before the order it has written nothing)."""
        if self._proc.poll() is None:
            self._proc.terminate()
            self._proc.communicate()

    def __enter__(self) -> ViewWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.cancel()


def main(argv: list[str] | None = None) -> int:
    """The writer process: import what the views need, wait for the order, write them."""
    argv = sys.argv[1:] if argv is None else argv
    out_dir, title, plots = Path(argv[0]), argv[1], "--no-plots" not in argv[2:]
    import teleop.recording  # noqa: F401  (Rerun: imported while the engine runs)
    from hil.record.trace import read_trace

    if plots:
        import teleop.plots  # noqa: F401  (matplotlib)
    if sys.stdin.buffer.readline() != WRITE:
        return 0  # cancelled: nothing to write
    try:
        write_views(read_trace(out_dir / "trace.arrows"), out_dir, title, plots)
    except (OSError, ValueError, RuntimeError) as exc:  # RuntimeError: Rerun's, for a file it cannot create
        sys.stderr.write(f"teleop simulate: error: cannot write the views of {out_dir}: {exc}\n")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
