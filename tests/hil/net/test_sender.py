"""The sender thread: in order, bounded, failures counted, everything queued sent on close."""

from __future__ import annotations

import threading

from hil.net.sender import Sender
from tests.waiting import wait_for


def test_payloads_go_out_in_order_and_close_sends_what_is_queued() -> None:
    got: list[bytes] = []
    sender = Sender()
    for i in range(500):
        assert sender.send(got.append, i.to_bytes(2, "little"))
    sender.close()
    assert got == [i.to_bytes(2, "little") for i in range(500)]
    assert sender.counters() == {"sent": 500, "send_dropped": 0, "send_failed": 0}


def test_a_stalled_put_drops_new_payloads_beyond_the_bound() -> None:
    release, entered = threading.Event(), threading.Event()
    got: list[bytes] = []

    def stalled(payload: bytes) -> None:
        entered.set()
        release.wait()
        got.append(payload)

    sender = Sender(max_pending=3)
    sender.send(stalled, b"first")
    wait_for(entered.is_set, 30, "the sender thread to take the first payload")
    assert [sender.send(got.append, bytes([i])) for i in range(5)] == [True, True, True, False, False]
    release.set()
    sender.close()
    assert got == [b"first", b"\x00", b"\x01", b"\x02"]
    assert (sender.sent, sender.dropped) == (4, 2)


def test_a_failing_put_is_counted_and_the_thread_goes_on() -> None:
    got: list[bytes] = []

    def closed_publisher(payload: bytes) -> None:
        raise RuntimeError("publisher undeclared")

    sender = Sender()
    sender.send(closed_publisher, b"a")
    sender.send(got.append, b"b")
    sender.close()
    assert got == [b"b"]
    assert (sender.failed, sender.last_error) == (1, "publisher undeclared")
    assert not sender.send(got.append, b"c") and sender.dropped == 1  # closed: nothing more goes out
