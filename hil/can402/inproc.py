"""`inproc`: an in-process python-can bus that delivers frames in the sender's thread.

python-can's `virtual` bus hands every frame to the receiving bus's queue, to be picked up by
another thread (a Notifier): at 1 kHz with four frames a cycle, those thread hand-offs cost about
0.25 ms of CPU per cycle and put 1-2 ms spikes on the SYNC-to-feedback latency under the GIL. On an
`inproc` channel a bus may instead register a *handler* (an emulated node): a frame sent by any other
bus is handed to it at once, in the sending thread, and the frames the node sends in reply are
queued for the other buses before `send` returns. A station's SYNC therefore returns with the
drive's TPDOs already waiting, without a thread switch, exactly as on a real bus where the drive
answers within the cycle.

Buses without a handler receive through a queue, as with `virtual`, so any python-can code (a
Notifier, `can.Logger`, the canopen package) works unchanged. The interface is registered with
python-can as `inproc` (entry point `can.interface`), so `can.Bus(interface="inproc", channel=C)`
opens it.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import can

Handler = Callable[[can.Message], None]

_channels: dict[Any, list[InProcessBus]] = {}
_channels_lock = threading.Lock()


def copy_message(msg: can.Message, timestamp: float, channel: Any, is_rx: bool = True) -> can.Message:
    """A copy of msg (the sender may reuse its Message) stamped `timestamp` (s), on `channel`.

    Positional arguments and a fresh bytearray (which Message keeps as it is): about half the time of the
    same call with keywords, and a station copies several frames every period."""
    return can.Message(
        timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, channel,
        msg.dlc, bytearray(msg.data), msg.is_fd, is_rx, msg.bitrate_switch, msg.error_state_indicator,
    )  # fmt: skip


class InProcessBus(can.BusABC):
    """A bus on channel `channel` (any hashable); see the module docstring.

    rx_queue_size: frames kept for a reader that does not keep up (oldest dropped, counted in
    `rx_overflows`); 0 for unbounded.
    """

    def __init__(self, channel: Any = "inproc-0", rx_queue_size: int = 10_000, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_id = channel
        self.channel_info = f"in-process bus channel {channel}"
        self._queue: deque[can.Message] = deque(maxlen=rx_queue_size or None)
        self._ready = threading.Condition(threading.Lock())
        self._waiting = 0  # readers blocked in _recv_internal (guarded by _ready)
        self._handler: Handler | None = None
        # the channel's other buses, split by how they take a frame (rebuilt when the channel changes)
        self._queued_peers: list[InProcessBus] = []
        self._handled_peers: list[InProcessBus] = []
        self.rx_overflows = 0
        self._open = True
        with _channels_lock:
            self._peers = _channels.setdefault(channel, [])
            self._peers.append(self)
            self._regroup()

    def _regroup(self) -> None:
        """Rebuild every bus of the channel's peer lists (with _channels_lock held)."""
        for bus in self._peers:
            others = [peer for peer in self._peers if peer is not bus]
            bus._queued_peers = [peer for peer in others if peer._handler is None]
            bus._handled_peers = [peer for peer in others if peer._handler is not None]

    def set_handler(self, handler: Handler | None) -> None:
        """Deliver frames from the other buses by calling handler(msg) in the sender's thread."""
        with _channels_lock:
            self._handler = handler
            self._regroup()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        now = time.time()
        # queued readers get the frame before any handler can answer it, as on a real bus
        for bus in self._queued_peers:
            bus._enqueue(copy_message(msg, now, self.channel_id))
        for bus in self._handled_peers:
            handler = bus._handler
            if handler is not None:
                handler(copy_message(msg, now, self.channel_id))

    def _enqueue(self, msg: can.Message) -> None:
        q = self._queue
        if q.maxlen is not None and len(q) == q.maxlen:
            self.rx_overflows += 1
        q.append(msg)
        # a reader counts itself waiting (under the lock) before it looks at the queue, so one that
        # looked before this append is counted here and woken; one that looks after it sees the frame
        if self._waiting:
            with self._ready:
                self._ready.notify()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        q = self._queue
        if q:
            return q.popleft(), False
        if timeout == 0:
            return None, False
        with self._ready:
            self._waiting += 1
            try:
                if not q and not self._ready.wait_for(lambda: bool(q) or not self._open, timeout):
                    return None, False
            finally:
                self._waiting -= 1
        return (q.popleft(), False) if q else (None, False)

    def shutdown(self) -> None:
        if not self._open:
            return
        self._open = False
        with self._ready:
            self._ready.notify_all()
        with _channels_lock:
            self._peers.remove(self)
            self._regroup()
            if not self._peers:
                _channels.pop(self.channel_id, None)
        super().shutdown()
