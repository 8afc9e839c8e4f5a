"""Zenoh puts from a thread of their own, so that a station's control thread only queues its messages.

An express put writes to the socket in the calling thread: measured on a loaded 2-core machine, 50 to 170 us
per put at 1 kHz, most of a station's cycle. `Sender.send` queues the payload (about 1 us) and a sender
thread puts it at once, in order, with the GIL released during the put (zenoh-python's put does), so the
message leaves tens of microseconds later, well within the period: no period of latency is added.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable

PutFn = Callable[[bytes], object]
_STOP = object()


class Sender:
    """Puts queued (put, payload) pairs in order on a daemon thread.

    At most max_pending payloads wait: a sender stalled that long (a blocked socket) drops new ones, counted
    in `dropped`, rather than growing without bound (a newer state supersedes an older one anyway). A put
    that raises is counted in `failed` (its text kept in `last_error`); the thread goes on.
    """

    def __init__(self, name: str = "zenoh-sender", max_pending: int = 1000) -> None:
        self.max_pending = max_pending
        self.sent = 0
        self.dropped = 0
        self.failed = 0
        self.last_error: str | None = None
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def send(self, put: PutFn, payload: bytes) -> bool:
        """Queue payload for put (e.g. a Zenoh publisher's put); False (and counted) if dropped."""
        if self._closed or self._queue.qsize() >= self.max_pending:
            self.dropped += 1
            return False
        self._queue.put((put, payload))
        return True

    def _run(self) -> None:
        get = self._queue.get
        while (item := get()) is not _STOP:
            put, payload = item  # type: ignore[misc]
            try:
                put(payload)
                self.sent += 1
            except Exception as exc:  # a closed publisher, a session going down: counted, not fatal
                self.failed += 1
                self.last_error = str(exc)

    def close(self, timeout_s: float = 2.0) -> None:
        """Put what is queued, then stop the thread (idempotent; waits at most timeout_s s)."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(timeout_s)

    def counters(self) -> dict[str, int]:
        return {"sent": self.sent, "send_dropped": self.dropped, "send_failed": self.failed}
