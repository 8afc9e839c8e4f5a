"""Playout buffer: release at send time + T, runtime change, loss, bound, offset estimate."""

from __future__ import annotations

import struct
import threading
import time

from netem.model import Link, LinkParams, NetemModel
from netem.playout import PlayoutBuffer

_H = struct.Struct("<Qq")


def _payload(seq: int, sent_ns: int) -> bytes:
    return _H.pack(seq, sent_ns).ljust(64, b"\0")


def _sent(payload: bytes) -> int:
    return _H.unpack_from(payload)[1]


class _Sink:
    def __init__(self) -> None:
        self.items: list[tuple[int, int, int]] = []  # (seq, sent, delivered wall ns)
        self.cond = threading.Condition()

    def __call__(self, payload: bytes) -> None:
        seq, sent = _H.unpack_from(payload)
        with self.cond:
            self.items.append((seq, sent, time.time_ns()))
            self.cond.notify_all()

    def wait(self, n: int, timeout_s: float = 20.0) -> None:
        with self.cond:
            self.cond.wait_for(lambda: len(self.items) >= n, timeout_s)


def test_releases_at_send_time_plus_t_in_order() -> None:
    sink = _Sink()
    buf = PlayoutBuffer(0.05, sink, _sent)
    buf.start()
    for seq in range(100):
        buf.push(_payload(seq, time.time_ns()))
        time.sleep(0.0005)
    sink.wait(100)
    buf.stop()
    assert [s for s, _, _ in sink.items] == list(range(100))
    assert all(out - sent >= 50_000_000 - 1_000_000 for _, sent, out in sink.items)  # never (much) early
    stats = buf.stats()
    assert stats["counts"]["delivered"] == 100 and stats["counts"]["late"] == 0


def test_sample_arriving_after_its_release_time_goes_out_at_once_and_counts_late() -> None:
    sink = _Sink()
    buf = PlayoutBuffer(0.01, sink, _sent)
    buf.start()
    buf.push(_payload(0, time.time_ns() - 1_000_000_000))
    sink.wait(1)
    buf.stop()
    assert len(sink.items) == 1 and buf.late == 1


def test_runtime_change_takes_effect_for_next_samples() -> None:
    model = NetemModel(LinkParams(delay_ms=30_000.0), directions=("rx",), log=None)
    sink = _Sink()
    buf = PlayoutBuffer(model.links["rx"], sink, _sent)
    buf.start()
    buf.push(_payload(0, time.time_ns()))  # held for 30 s
    model.apply({"delay_ms": 1.0}, source="test")
    buf.push(_payload(1, time.time_ns()))
    sink.wait(1)
    buf.stop()
    assert [s for s, _, _ in sink.items] == [1]


def test_loss_and_duplication_from_a_seeded_link() -> None:
    sink = _Sink()
    link = Link(LinkParams(delay_ms=0.0, loss_pct=20.0, duplicate_pct=10.0), seed=11)
    buf = PlayoutBuffer(link, sink, _sent, max_rate_hz=100_000.0)
    buf.start()
    now = time.time_ns()
    for seq in range(2000):
        buf.push(_payload(seq, now))
    expected = 2000 - link.counts["lost"] + link.counts["duplicated"]
    sink.wait(expected)
    buf.stop()
    assert len(sink.items) == expected
    assert 300 < link.counts["lost"] < 500 and 100 < link.counts["duplicated"] < 220


def test_memory_is_bounded_and_drops_are_counted() -> None:
    sink = _Sink()
    buf = PlayoutBuffer(10.0, sink, _sent, max_rate_hz=10.0)  # bound = 10 Hz x 10.05 s + 16 = 116
    buf.start()
    now = time.time_ns()
    for seq in range(500):
        buf.push(_payload(seq, now))
    stats = buf.stats()
    buf.stop()
    assert stats["bound_samples"] == 116
    assert stats["counts"]["held"] == 116 and buf.dropped_at_bound == 500 - 116


def test_outage_drops_unreliable_and_holds_reliable() -> None:
    for reliable, expect in ((False, 0), (True, 1)):
        sink = _Sink()
        link = Link(LinkParams(delay_ms=0.0))
        buf = PlayoutBuffer(link, sink, _sent, reliable=reliable)
        buf.start()
        link.outage(time.monotonic_ns(), 200_000_000)
        buf.push(_payload(0, time.time_ns()))
        time.sleep(0.05)
        assert sink.items == []  # nothing during the outage
        sink.wait(1, timeout_s=5.0 if reliable else 0.5)
        buf.stop()
        assert len(sink.items) == expect


def test_ordered_never_reorders_under_jitter() -> None:
    sink = _Sink()
    link = Link(LinkParams(delay_ms=5.0, jitter_ms=3.0, distribution="uniform"), seed=5)
    buf = PlayoutBuffer(link, sink, _sent, ordered=True)
    buf.start()
    for seq in range(300):
        buf.push(_payload(seq, time.time_ns()))
    sink.wait(300)
    buf.stop()
    assert [s for s, _, _ in sink.items] == list(range(300))


def test_clock_offset_estimate_is_min_transit() -> None:
    buf = PlayoutBuffer(0.0, lambda p: None, _sent)
    sent = time.time_ns()
    for extra_ms in (7, 5, 9):
        buf.push(_payload(0, sent), received_ns=sent + extra_ms * 1_000_000)
    assert buf.clock_offset_ns() == 5_000_000
    assert buf.stats()["clock_offset_estimate_ms"] == 5.0


def test_payload_without_a_readable_send_time_is_dropped_and_counted() -> None:
    sink = _Sink()
    buf = PlayoutBuffer(0.0, sink, _sent)
    buf.start()
    buf.push(b"short")
    buf.push(_payload(1, time.time_ns()))
    sink.wait(1)
    buf.stop()
    assert [s for s, _, _ in sink.items] == [1] and buf.malformed == 1


def test_hook_has_the_intercept_shape() -> None:
    from netem.playout import PlayoutHook

    sink = _Sink()
    hook = PlayoutHook(0.01, _sent)
    push = hook(sink)  # what PeerLink does with intercept(inbox.deliver)
    push(_payload(3, time.time_ns()), time.time_ns())
    sink.wait(1)
    hook.stop()
    assert [s for s, _, _ in sink.items] == [3] and hook.buffer is not None and hook.buffer.delivered == 1
