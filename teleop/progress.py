"""A progress bar on stderr with an estimate of the time left (no dependency).

On a terminal it is one line that updates in place; otherwise (a log file, CI) it prints a line at
most every `every_s` seconds and always the last one. `ticking()` keeps it moving while an item
runs for long (a real-time sweep case takes its whole duration).
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Iterator
from typing import TextIO


def format_duration(seconds: float) -> str:
    """1 h 02 min, 3 min 05 s or 12 s."""
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"


class Progress:
    """Counts finished items out of `total`; the time left is the mean time per item so far times the rest."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None, every_s: float = 5.0) -> None:
        self.total = total
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.every_s = every_s
        self.done = 0
        self._t0 = time.monotonic()
        self._last_print = -float("inf")
        self._note = ""
        self._lock = threading.Lock()

    def line(self, note: str = "") -> str:
        elapsed = time.monotonic() - self._t0
        width = 24
        filled = width * self.done // self.total if self.total else width
        if self.done == self.total:
            left = "done"
        elif self.done:
            left = f"~{format_duration(elapsed / self.done * (self.total - self.done))} left"
        else:
            left = "estimating"
        text = f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}"
        text += f", {format_duration(elapsed)} elapsed, {left}"
        return f"{text} ({note})" if note else text

    def advance(self, note: str = "") -> None:
        """One more item is finished; `note` says which (shown at the end of the line)."""
        with self._lock:
            self.done += 1
            self._note = note
            self._show()

    def _show(self) -> None:
        now = time.monotonic()
        last = self.done == self.total
        if self.tty:
            self.stream.write("\r\x1b[2K" + self.line(self._note) + ("\n" if last else ""))
        elif last or now - self._last_print >= self.every_s:
            self.stream.write(self.line(self._note) + "\n")
        else:
            return
        self._last_print = now
        self.stream.flush()

    @contextlib.contextmanager
    def ticking(self, interval_s: float = 1.0) -> Iterator[None]:
        """Refresh the line (elapsed time) every interval_s from a background thread while inside."""
        stop = threading.Event()

        def tick() -> None:
            while not stop.wait(interval_s):
                with self._lock:
                    if self.done < self.total:
                        self._show()

        thread = threading.Thread(target=tick, name="progress", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()
