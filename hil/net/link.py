"""A station's Zenoh link to its peer: publish own state, receive and validate the peer's.

Keys (see docs/wire.md): the station publishes `<prefix>/<role>/state` and `<prefix>/<role>/impedance`
and declares the liveliness token `<prefix>/<role>/alive/<boot_id>`; it subscribes to the same
keys of its peer (all of the peer's tokens: a restarted peer's new token can appear before the
killed one's expires, so the peer is alive while any of its tokens is). Both publishers are
express, priority REAL_TIME, congestion control DROP.

Every received payload goes through `Inbox.deliver`: strict wire decoding, then the sequence
rule per sender incarnation (boot_id): within one boot_id, seq must increase (else `old_seq` /
`repeated_seq`); a new boot_id is a restarted sender and is accepted, the previous one retired;
payloads from a retired boot_id are `stale_boot`. Accepted messages replace the inbox's `newest`
(a single reference assignment: the control thread reads it without a lock and never blocks) and join
its `recent` ones (the last RECENT), from which a `hil.net.steady_lag.SteadyLag` reader picks the state
of a steady lag (`PeerLink.take_for`).

Two rules keep one stray or corrupted payload from silencing the real sender (bench/fuzz.py found
both): a link accepts a new boot_id only once it has seen the peer's liveliness token for it (else
`unknown_boot`; a random boot_id would retire the real incarnation; a token gone since still counts, so
that a polled link takes in what a peer sent just before it stopped), and after RESYNC_AFTER
payloads of the current incarnation in a row were all `old_seq`, the next one is accepted and
becomes the sequence's new reference (`seq_resyncs`; a huge seq had raised the bar past the sender).

A receive-side hook (e.g. a netem playout buffer) can sit between Zenoh's callback and the
inbox: `intercept(deliver) -> push`, where Zenoh calls `push(payload, received_ns)` and the hook
later calls `deliver(payload)`. The link does not own the hook: close it after the link.

A link delivers in one of two ways. By default Zenoh calls the push from a Python thread of its own as
each sample arrives. A `polled` link (the stations') instead leaves the samples in a Zenoh ring channel
(no Python thread, no GIL) until the owner's control thread calls `poll()`, which `take_for` and `take` do:
the receiving thread then never takes the GIL from the control thread (at 2 kHz on two cores that
contention overran 2-6 % of the periods). A polled inbox's `recv_time_ns` is when the owner polled, the
start of the first period that found the sample, so its delays include that wait (under one period).
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hil.net import wire
from hil.net.sender import Sender

if TYPE_CHECKING:
    import zenoh

    from hil.net.steady_lag import SteadyLag

DeliverFn = Callable[[bytes], None]
PushFn = Callable[[bytes, int], None]
Intercept = Callable[[DeliverFn], PushFn]

LINK_REASONS = ("old_seq", "repeated_seq", "stale_boot", "unknown_boot")
DROP_REASONS: tuple[str, ...] = tuple(r.value for r in wire.Reason) + LINK_REASONS
_RETIRED_BOOTS = 8
RECENT = 16  # accepted states an inbox keeps for a steady-lag reader
RESYNC_AFTER = 50  # consecutive old_seq payloads of the current incarnation before the sequence re-syncs
POLL_CAPACITY = 4096  # samples a polled subscriber keeps between polls (the oldest go first)


def new_boot_id() -> int:
    """A random non-zero u32 naming one sender incarnation."""
    while True:
        boot = int.from_bytes(os.urandom(4), "little")
        if boot:
            return boot


def peer_of(role: str) -> str:
    """The other role: master <-> slave."""
    return {"master": "slave", "slave": "master"}[role]


@dataclass(frozen=True, slots=True)
class Received:
    """A validated message and when it was delivered to the inbox."""

    msg: wire.Message
    recv_time_ns: int  # time.time_ns() at delivery, or at the poll (sender's send_time_ns is on the same clock)
    recv_mono_ns: int  # time.monotonic_ns() at delivery, or at the poll (for ages and watchdogs)


class DelayStats:
    """One-way delays (s) of received messages (receive time minus the sender's send time), for
    count and min/p50/p99/max in ms over the whole run.

    Memory stays bounded on long runs: delays are counted in bins of `bin_s` (10 us; percentiles are
    the bin's centre, so within 5 us), min and max are exact.
    """

    def __init__(self, bin_s: float = 1e-5) -> None:
        self.bin_s = bin_s
        self._bins: dict[int, int] = {}
        self._count = 0
        self._min = math.inf
        self._max = -math.inf

    def add(self, delay_s: float) -> None:
        b = math.floor(delay_s / self.bin_s)
        self._bins[b] = self._bins.get(b, 0) + 1
        self._count += 1
        if delay_s < self._min:
            self._min = delay_s
        if delay_s > self._max:
            self._max = delay_s

    def _percentile_s(self, q: float) -> float:
        rank = max(1, math.ceil(q * self._count))
        seen = 0
        for b in sorted(self._bins):
            seen += self._bins[b]
            if seen >= rank:
                return min(self._max, max(self._min, (b + 0.5) * self.bin_s))
        return self._max

    def summary_ms(self) -> dict[str, float | int]:
        if not self._count:
            return {"count": 0}
        return {
            "count": self._count,
            "p50": self._percentile_s(0.50) * 1e3,
            "p99": self._percentile_s(0.99) * 1e3,
            "max": self._max * 1e3,
            "min": self._min * 1e3,
        }


class Inbox:
    """Validates payloads of one message type from one peer and keeps the newest valid one.

    boot_known(boot_id): whether a new boot_id may be accepted (None: any)."""

    def __init__(self, expected_type: int, boot_known: Callable[[int], bool] | None = None) -> None:
        self.expected_type = expected_type
        self._boot_known = boot_known
        self.newest: Received | None = None
        self.recent: deque[Received] = deque(maxlen=RECENT)  # oldest first
        self.accepted = 0
        self.peer_restarts = 0  # new boot_id seen after a first one
        self.seq_resyncs = 0  # sequence reference reset after RESYNC_AFTER old_seq in a row
        self._old_streak = 0
        self.delays = DelayStats()  # of every accepted message
        self.dropped: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self._boot: int | None = None
        self._last_seq = 0
        self._retired: deque[int] = deque(maxlen=_RETIRED_BOOTS)
        self._lock = threading.Lock()

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def deliver(self, payload: bytes) -> None:
        """Validate `payload`; count it as dropped (by reason) or make it the newest message."""
        try:
            msg = wire.decode(payload, self.expected_type)
        except wire.WireError as exc:
            with self._lock:
                self.dropped[exc.reason.value] += 1
            return
        with self._lock:
            reason = self._check_seq(msg.boot_id, msg.seq)
            if reason is not None:
                self.dropped[reason] += 1
                return
            self.accepted += 1
            received = Received(msg, time.time_ns(), time.monotonic_ns())
            self.delays.add((received.recv_time_ns - msg.send_time_ns) * 1e-9)
            self.recent.append(received)
            self.newest = received

    def _check_seq(self, boot: int, seq: int) -> str | None:
        if boot == self._boot:
            if seq < self._last_seq:
                self._old_streak += 1
                if self._old_streak <= RESYNC_AFTER:
                    return "old_seq"
                self.seq_resyncs += 1
            elif seq == self._last_seq:
                return "repeated_seq"
            self._old_streak = 0
        elif boot in self._retired:
            return "stale_boot"
        elif self._boot_known is not None and not self._boot_known(boot):
            return "unknown_boot"
        else:
            if self._boot is not None:
                self._retired.append(self._boot)
                self.peer_restarts += 1
            self._boot = boot
            self._old_streak = 0
        self._last_seq = seq
        return None

    def counters(self) -> dict[str, int]:
        """accepted, peer_restarts, seq_resyncs, dropped_total and one `dropped_<reason>` per reason."""
        out = {
            "accepted": self.accepted, "peer_restarts": self.peer_restarts, "seq_resyncs": self.seq_resyncs,
            "dropped_total": self.dropped_total,
        }  # fmt: skip
        out.update({f"dropped_{r}": n for r, n in self.dropped.items()})
        return out


class PeerLink:
    """One station's link: its publishers and token, and inboxes for its peer's state and impedance reports
    (`wire.ImpedanceReport`: the slave's environment estimate, the master's adapted target).

    Own keys are under `prefix`, the peer's under `peer_prefix` (default: the same; a relay that
    republishes under another prefix can be put in between).

    polled: keep received samples until `poll()` (see the module docstring); else delivered as they come.

    The session belongs to the caller: call `close()` on the link, then `session.close()`.
    """

    def __init__(
        self,
        session: zenoh.Session,
        role: str,
        *,
        prefix: str = wire.DEFAULT_PREFIX,
        peer_prefix: str | None = None,
        intercept: Intercept | None = None,
        boot_id: int | None = None,
        steady_lag: SteadyLag | None = None,
        polled: bool = False,
    ) -> None:
        import zenoh  # here, not at module level: the stations' parsers (peer_of) start without Zenoh

        self.role = role
        self.peer = peer_of(role)
        self.prefix = prefix
        self.peer_prefix = prefix if peer_prefix is None else peer_prefix
        self.boot_id = new_boot_id() if boot_id is None else boot_id
        own_type, peer_type = (
            (wire.MSG_MASTER_STATE, wire.MSG_SLAVE_STATE) if role == "master"
            else (wire.MSG_SLAVE_STATE, wire.MSG_MASTER_STATE)
        )  # fmt: skip
        self._own_type = own_type
        self.state_inbox = Inbox(peer_type, self._peer_boot_seen)
        self.steady_lag = steady_lag
        self.impedance_inbox = Inbox(wire.MSG_IMPEDANCE, self._peer_boot_seen)
        self.peer_alive = False
        self._peer_tokens: set[str] = set()
        self._peer_tokens_seen: set[str] = set()  # every token of the peer this link has seen (a few per restart)
        self.peer_appeared = 0  # liveliness token of the peer appeared (events)
        self.peer_lost = 0  # ... and disappeared
        self._state_seq = 0
        self._impedance_seq = 0
        qos = {
            "express": True,
            "priority": zenoh.Priority.REAL_TIME,
            "congestion_control": zenoh.CongestionControl.DROP,
        }
        self._closers: list[Callable[[], None]] = []
        self._polled: list[tuple[zenoh.Subscriber, PushFn]] = []
        self._sender = Sender(f"{role}-sender")
        self._state_pub = session.declare_publisher(wire.state_key(prefix, role), **qos)
        self._closers.append(self._state_pub.undeclare)
        self._impedance_pub = session.declare_publisher(wire.impedance_key(prefix, role), **qos)
        self._closers.append(self._impedance_pub.undeclare)
        for key, inbox in (
            (wire.state_key(self.peer_prefix, self.peer), self.state_inbox),
            (wire.impedance_key(self.peer_prefix, self.peer), self.impedance_inbox),
        ):
            push = _direct(inbox.deliver) if intercept is None else intercept(inbox.deliver)
            if polled:
                sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(POLL_CAPACITY))
                self._polled.append((sub, push))
            else:
                sub = session.declare_subscriber(key, _on_sample(push))
            self._closers.append(sub.undeclare)
        liveliness = session.liveliness()
        self._token = liveliness.declare_token(wire.alive_key(prefix, role, self.boot_id))
        self._closers.append(self._token.undeclare)
        alive_sub = liveliness.declare_subscriber(
            wire.alive_key(self.peer_prefix, self.peer), self._on_alive, history=True
        )
        self._closers.append(alive_sub.undeclare)
        self._closed = False

    def _peer_boot_seen(self, boot_id: int) -> bool:
        """The peer's liveliness token for this incarnation has been seen (it may be gone since)."""
        return wire.alive_key(self.peer_prefix, self.peer, boot_id) in self._peer_tokens_seen

    @property
    def peer_seen(self) -> bool:
        """The peer's liveliness token is present (the start-up condition for enabling a drive)."""
        return self.peer_alive

    def poll(self) -> int:
        """A polled link: hand every sample received since the last poll to its inbox (or hook), in order;
        return how many. Never blocks; 0 on a link that is not polled."""
        n = 0
        for sub, push in self._polled:
            while (sample := sub.try_recv()) is not None:
                push(sample.payload.to_bytes(), time.time_ns())
                n += 1
        return n

    def take(self) -> Received | None:
        """Newest valid peer state with its delivery times, or None (a polled link polls first); never blocks."""
        self.poll()
        return self.state_inbox.newest

    def take_for(self, k: int) -> tuple[Received, Received] | None:
        """The newest valid peer state and the one to use in control period k: the `steady_lag` reader's pick
        (the newest without a reader); None before the first state. A polled link polls first. Never blocks."""
        self.poll()
        newest = self.state_inbox.newest
        if newest is None:
            return None
        if self.steady_lag is None:
            return newest, newest
        return newest, self.steady_lag.pick(k, newest, self.state_inbox.recent)

    def publish(self, state: wire.MasterState | wire.SlaveState) -> int:
        """Publish own state stamped with boot_id, the next seq and time.time_ns(); return the seq.

        The put itself happens on the link's sender thread (`hil.net.sender`), tens of microseconds later."""
        if self._own_type != state.MSG_TYPE:
            raise TypeError(f"a {self.role} link cannot publish {type(state).__name__}")
        self._state_seq += 1
        payload = wire.encode(state, boot_id=self.boot_id, seq=self._state_seq, send_time_ns=time.time_ns())
        self._sender.send(self._state_pub.put, payload)
        return self._state_seq

    def publish_impedance(self, report: wire.ImpedanceReport) -> int:
        """Publish an impedance report (stamped like `publish`, sent in order with the states); return its seq."""
        self._impedance_seq += 1
        payload = wire.encode(report, boot_id=self.boot_id, seq=self._impedance_seq, send_time_ns=time.time_ns())
        self._sender.send(self._impedance_pub.put, payload)
        return self._impedance_seq

    def take_impedance(self) -> Received | None:
        """Newest valid impedance report of the peer, or None (a polled link: as of its last poll); never
        blocks."""
        return self.impedance_inbox.newest

    def counters(self) -> dict[str, int]:
        """Receive counters of the peer state (flat), liveliness events and the sender's counters."""
        out = self.state_inbox.counters()
        out.update(peer_appeared=self.peer_appeared, peer_lost=self.peer_lost, **self._sender.counters())
        return out

    def close(self) -> None:
        """Undeclare the token, subscribers and publishers (idempotent; the session stays open)."""
        if self._closed:
            return
        self._closed = True
        import zenoh  # here, not at module level: the stations' parsers (peer_of) start without Zenoh

        self._sender.close()  # first: what is queued goes out before the publishers go
        for undeclare in reversed(self._closers):
            with contextlib.suppress(zenoh.ZError):  # session closed first: its entities are gone
                undeclare()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        import zenoh  # here, not at module level: the stations' parsers (peer_of) start without Zenoh

        key = str(sample.key_expr)
        if sample.kind == zenoh.SampleKind.PUT:
            self._peer_tokens.add(key)
            self._peer_tokens_seen.add(key)
        else:
            self._peer_tokens.discard(key)
        alive = bool(self._peer_tokens)
        if alive != self.peer_alive:
            self.peer_alive = alive
            if alive:
                self.peer_appeared += 1
            else:
                self.peer_lost += 1

    def __enter__(self) -> PeerLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _direct(deliver: DeliverFn) -> PushFn:
    def push(payload: bytes, received_ns: int) -> None:
        deliver(payload)

    return push


def _on_sample(push: PushFn) -> Callable[[zenoh.Sample], None]:
    def on_sample(sample: zenoh.Sample) -> None:
        push(sample.payload.to_bytes(), time.time_ns())

    return on_sample
