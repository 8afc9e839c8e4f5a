"""PeerLink over real Zenoh sessions on loopback (explicit tcp/127.0.0.1 endpoints, no scouting)."""

from __future__ import annotations

import math
import socket
import struct
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import zenoh

from hil.net import wire
from hil.net.link import DROP_REASONS, DelayStats, Inbox, PeerLink
from hil.net.steady_lag import SteadyLag
from hil.net.wire import MasterState, SlaveState
from hil.net.zenoh_session import open_session
from tests.hil.net.helpers import subscribed

PREFIX = "teleop/test-link"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(cond: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def master_state(k: int) -> MasterState:
    return MasterState(k * 1e-3, 0.01 * k, 0.1, 1.0, 0.5, 0.0)


class Pair:
    """A listening slave-side session and a connecting master-side session, each with its link."""

    def __init__(self) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.slave_session = open_session(listen=[self.endpoint])
        self.slave = PeerLink(self.slave_session, "slave", prefix=PREFIX)
        self.master_session: zenoh.Session | None = None
        self.master: PeerLink | None = None
        self.start_master()

    def start_master(self) -> PeerLink:
        self.master_session = open_session(connect=[self.endpoint])
        self.master = PeerLink(self.master_session, "master", prefix=PREFIX)
        assert wait_for(lambda: self.slave.peer_alive and self.master.peer_alive), "peers never saw each other"
        return self.master

    def stop_master(self) -> None:
        assert self.master is not None and self.master_session is not None
        self.master.close()
        self.master_session.close()
        self.master = self.master_session = None

    def close(self) -> None:
        if self.master is not None:
            self.stop_master()
        self.slave.close()
        self.slave_session.close()


@pytest.fixture
def pair() -> Iterator[Pair]:
    p = Pair()
    try:
        yield p
    finally:
        p.close()


def test_delivery_both_ways_and_mailbox(pair: Pair) -> None:
    master, slave = pair.master, pair.slave
    assert master is not None and pair.master_session is not None
    assert wait_for(lambda: subscribed(pair.master_session, wire.state_key(PREFIX, "master")))
    assert wait_for(lambda: subscribed(pair.slave_session, wire.state_key(PREFIX, "slave")))
    assert slave.take() is None
    before_ns = time.time_ns()
    for k in range(1, 51):
        assert master.publish(master_state(k)) == k
        # paced by the sender's puts: a loaded machine that held the sender thread back would let it put a burst,
        # and Zenoh drops express messages beyond its queue (congestion control DROP), which this test does not test
        assert wait_for(lambda k=k: master.counters()["sent"] == k)
        time.sleep(0.001)
    assert wait_for(lambda: slave.state_inbox.accepted == 50)
    got = slave.take()
    assert got is not None and isinstance(got.msg, MasterState)
    assert got.msg.seq == 50 and got.msg.boot_id == master.boot_id
    assert got.msg.x_m == pytest.approx(0.5)
    # one host, one clock (time.time_ns() on both sides): sent after the loop began, received after it was
    # sent and before now
    assert before_ns <= got.msg.send_time_ns <= got.recv_time_ns <= time.time_ns()
    echo = SlaveState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, got.msg.seq, got.msg.send_time_ns, got.recv_time_ns)
    slave.publish(echo)
    assert wait_for(lambda: master.take() is not None)
    back = master.take()
    assert back is not None and isinstance(back.msg, SlaveState) and back.msg.echo_seq == 50
    delays = wire.echo_delays_ns(back.msg, back.recv_time_ns)
    assert delays is not None and delays[0] > 0
    assert slave.counters()["dropped_total"] == 0
    with pytest.raises(TypeError):
        master.publish(echo)


def test_every_drop_reason_is_counted(pair: Pair) -> None:
    slave = pair.slave
    assert pair.master_session is not None
    raw = pair.master_session.declare_publisher(wire.state_key(PREFIX, "master"))
    assert wait_for(lambda: raw.matching_status.matching)
    boot = 77
    token = pair.master_session.liveliness().declare_token(wire.alive_key(PREFIX, "master", boot))
    assert wait_for(lambda: slave._peer_boot_seen(boot))
    unknown = wire.encode(master_state(5), boot_id=78, seq=1, send_time_ns=0)  # no token: not an incarnation
    good = wire.encode(master_state(1), boot_id=boot, seq=10, send_time_ns=time.time_ns())
    bad_version = good[:2] + bytes([wire.WIRE_VERSION + 1]) + good[3:]
    non_finite = wire.encode(MasterState(0, math.nan, 0, 0, 0, 0), boot_id=boot, seq=11, send_time_ns=0)
    slave_on_master_key = wire.encode(SlaveState(0, 0, 0, 0, 0, 0), boot_id=boot, seq=12, send_time_ns=0)
    old = wire.encode(master_state(1), boot_id=boot, seq=9, send_time_ns=0)
    newer = wire.encode(master_state(2), boot_id=boot, seq=11, send_time_ns=0)
    for payload in (good, good[:-1], good[:5], b"", b"XX" + good[2:], bad_version, non_finite, slave_on_master_key):
        raw.put(payload)
    raw.put(good)  # repeated seq
    raw.put(old)  # old seq
    raw.put(newer)  # accepted
    raw.put(unknown)  # dropped, and boot 77 stays the master's incarnation
    raw.put(wire.encode(MasterState(0, 2e9, 0, 0, 0, 0), boot_id=boot, seq=12, send_time_ns=0))  # out of range
    expected = {
        "size": 3, "magic": 1, "version": 1, "type": 1, "non_finite": 1, "repeated_seq": 1, "old_seq": 1,
        "unknown_boot": 1, "out_of_range": 1,
    }  # fmt: skip
    assert wait_for(lambda: slave.state_inbox.accepted + slave.state_inbox.dropped_total == 13)
    raw.undeclare()
    token.undeclare()
    assert slave.state_inbox.accepted == 2
    assert slave.state_inbox.dropped == {r: expected.get(r, 0) for r in DROP_REASONS}
    got = slave.take()
    assert got is not None and got.msg.seq == 11 and got.msg.x_m == pytest.approx(0.02)


def test_peer_restart_is_accepted_and_stale_boot_dropped(pair: Pair) -> None:
    slave = pair.slave
    first = pair.master
    assert first is not None
    for k in range(1, 6):
        first.publish(master_state(k))
    assert wait_for(lambda: slave.state_inbox.accepted == 5)
    old_boot = first.boot_id
    pair.stop_master()
    assert wait_for(lambda: not slave.peer_alive)
    second = pair.start_master()
    assert second.boot_id != old_boot
    assert pair.master_session is not None
    # a sample published before the slave's subscriber is known would be lost
    assert wait_for(lambda: subscribed(pair.master_session, wire.state_key(PREFIX, "master")))
    second.publish(master_state(1))  # seq restarts at 1 under a new boot_id
    assert wait_for(lambda: slave.state_inbox.accepted == 6)
    got = slave.take()
    assert got is not None and got.msg.boot_id == second.boot_id and got.msg.seq == 1
    assert slave.state_inbox.peer_restarts == 1
    raw = pair.master_session.declare_publisher(wire.state_key(PREFIX, "master"))
    raw.put(wire.encode(master_state(9), boot_id=old_boot, seq=99, send_time_ns=0))  # late packet of the old process
    assert wait_for(lambda: slave.state_inbox.dropped["stale_boot"] == 1)
    raw.undeclare()
    assert slave.take() is got


def test_liveliness_appear_and_disappear(pair: Pair) -> None:
    slave = pair.slave
    assert slave.peer_seen and slave.peer_appeared == 1 and slave.peer_lost == 0
    pair.stop_master()
    assert wait_for(lambda: not slave.peer_alive)
    assert slave.peer_lost == 1
    pair.start_master()
    assert slave.peer_appeared == 2
    assert slave.counters()["peer_lost"] == 1


def test_intercept_hook_sits_before_validation(pair: Pair) -> None:
    """A playout-like hook: holds payloads (reading send time without decoding), then delivers."""
    held: list[tuple[bytes, int]] = []
    delivers: list[Callable[[bytes], None]] = []

    def intercept(deliver: Callable[[bytes], None]) -> Callable[[bytes, int], None]:
        delivers.append(deliver)

        def push(payload: bytes, received_ns: int) -> None:
            held.append((payload, received_ns))

        return push

    pair.stop_master()
    pair.master_session = open_session(connect=[pair.endpoint])
    pair.master = PeerLink(pair.master_session, "master", prefix=PREFIX, intercept=intercept)
    master = pair.master
    assert len(delivers) == 2  # one hook per received stream (state, impedance reports)
    assert wait_for(lambda: pair.slave.peer_alive and master.peer_alive)
    before_ns = time.time_ns()
    pair.slave.publish(SlaveState(0, 1, 0, 0, 0, 0))
    assert wait_for(lambda: len(held) == 1)
    assert master.take() is None
    payload, received_ns = held[0]
    assert before_ns <= wire.send_time_ns(payload) <= received_ns <= time.time_ns()  # one host, one clock
    delivers[0](payload)
    got = master.take()
    assert got is not None and isinstance(got.msg, SlaveState) and got.msg.x_s == 1.0


def test_inbox_rules_without_zenoh() -> None:
    inbox = Inbox(wire.MSG_MASTER_STATE)
    for boot, seq in ((1, 1), (1, 3), (2, 1), (1, 4), (2, 1), (3, 5), (2, 2), (3, 2)):
        inbox.deliver(wire.encode(master_state(seq), boot_id=boot, seq=seq, send_time_ns=0))
    assert inbox.accepted == 4  # (1,1) (1,3) (2,1) (3,5)
    assert inbox.peer_restarts == 2
    assert inbox.dropped["stale_boot"] == 2
    assert inbox.dropped["repeated_seq"] == 1
    assert inbox.dropped["old_seq"] == 1
    inbox.deliver(struct.pack("<2s", b"TW"))
    assert inbox.counters()["dropped_size"] == 1


def test_peer_prefix_reads_a_relayed_namespace() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    a = open_session(listen=[endpoint])
    b = open_session(connect=[endpoint])
    try:
        with PeerLink(a, "slave", prefix="teleop/s", peer_prefix="teleop/relayed") as slave:
            relay = b.declare_publisher(wire.state_key("teleop/relayed", "master"))
            token = b.liveliness().declare_token(wire.alive_key("teleop/relayed", "master", 5))
            assert wait_for(lambda: slave.peer_alive and relay.matching_status.matching)
            relay.put(wire.encode(master_state(3), boot_id=5, seq=1, send_time_ns=time.time_ns()))
            assert wait_for(lambda: slave.take() is not None)
            token.undeclare()
            relay.undeclare()
    finally:
        b.close()
        a.close()


def test_peer_alive_while_any_of_its_tokens_is(pair: Pair) -> None:
    """A restarted peer's token may appear before the old one's is gone: no false loss."""
    slave = pair.slave
    pair.stop_master()
    assert wait_for(lambda: not slave.peer_alive)
    other = open_session(connect=[pair.endpoint])
    try:
        old = other.liveliness().declare_token(wire.alive_key(PREFIX, "master", 1))
        assert wait_for(lambda: slave.peer_alive)
        new = other.liveliness().declare_token(wire.alive_key(PREFIX, "master", 2))
        # the link's own set of the peer's tokens (what peer_alive is computed from): both present, then
        # only the new one, each waited for rather than slept on
        tokens = slave._peer_tokens
        both = {wire.alive_key(PREFIX, "master", 1), wire.alive_key(PREFIX, "master", 2)}
        assert wait_for(lambda: tokens == both), f"the new token never reached the slave: {tokens}"
        old.undeclare()
        assert wait_for(lambda: tokens == {wire.alive_key(PREFIX, "master", 2)}), f"the old token stayed: {tokens}"
        assert slave.peer_alive and slave.peer_lost == 1
        new.undeclare()
        assert wait_for(lambda: not slave.peer_alive)
        assert slave.peer_lost == 2 and slave.peer_appeared == 2
    finally:
        other.close()


def test_delay_stats_percentiles_within_half_a_bin_and_memory_bounded() -> None:
    """A soak delivers millions of states: the statistics keep bins, not every value."""
    rng = np.random.default_rng(1)
    values = np.concatenate([0.2 + 0.02 * rng.standard_normal(200_000), [-0.001, 1.5]])
    stats = DelayStats()
    for v in values:
        stats.add(float(v))
    s = stats.summary_ms()
    assert s["count"] == values.size
    assert s["min"] == pytest.approx(-1.0) and s["max"] == pytest.approx(1500.0)
    for q, key in ((50, "p50"), (99, "p99")):
        assert abs(s[key] - np.percentile(values, q, method="inverted_cdf") * 1e3) <= 0.0051
    assert len(stats._bins) < 30_000  # 10 us bins over the spread, whatever the count
    assert DelayStats().summary_ms() == {"count": 0}


def test_impedance_reports_reach_the_peer(pair: Pair) -> None:
    """The slave's environment estimate on its own key: taken by the master, newest first, validated."""
    assert wait_for(lambda: pair.slave.peer_alive and pair.master.peer_alive)
    assert pair.master.take_impedance() is None
    for k in (100.0, 200.0):
        pair.slave.publish_impedance(wire.ImpedanceReport(0.5, 1.0, 10.0, k, -3.0))
        assert wait_for(lambda k=k: (r := pair.master.take_impedance()) is not None and r.msg.stiffness_npm == k)
    assert pair.master.take() is None  # a separate stream: no state was published
    assert pair.slave.take_impedance() is None


def test_take_for_reads_the_state_of_the_steady_lag(pair: Pair) -> None:
    """The slave's reader fixes its lag from its first read (window 1), then takes the master's state of period
    k - L out of the inbox's recent states while newer ones are in."""
    master, slave = pair.master, pair.slave
    assert master is not None and pair.master_session is not None
    slave.steady_lag = SteadyLag(1e-3, quantile=0.5, window=1, margin=0)
    assert slave.take_for(0) is None
    assert wait_for(lambda: subscribed(pair.master_session, wire.state_key(PREFIX, "master")))
    master.publish(master_state(10))
    assert wait_for(lambda: slave.state_inbox.accepted == 1)
    newest, used = slave.take_for(12)  # lag 2 periods: L = 2
    assert used is newest and slave.steady_lag.lag_periods == 2
    for k in range(11, 15):
        master.publish(master_state(k))
        assert wait_for(lambda k=k: master.counters()["sent"] == k - 9)  # paced, as above
    assert wait_for(lambda: slave.state_inbox.accepted == 5)
    newest, used = slave.take_for(14)  # the state of period 12, though 14's is in
    assert newest.msg.t_s == pytest.approx(14e-3) and used.msg.t_s == pytest.approx(12e-3)
    assert slave.steady_lag.stats()["older_than_newest_fraction"] == pytest.approx(0.5)


class PolledPair:
    """A polled slave link and a master link on loopback, with a plain subscriber of the slave's session that
    counts the master states reaching it (`arrived`)."""

    def __init__(self) -> None:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.slave_session = open_session(listen=[endpoint])
        self.master_session = open_session(connect=[endpoint])
        self.arrived: list[int] = []
        self.probe = self.slave_session.declare_subscriber(
            wire.state_key(PREFIX, "master"), lambda s: self.arrived.append(1)
        )
        self.slave = PeerLink(self.slave_session, "slave", prefix=PREFIX, polled=True)
        self.master = PeerLink(self.master_session, "master", prefix=PREFIX)
        assert wait_for(lambda: self.slave.peer_alive and self.master.peer_alive)
        assert wait_for(lambda: subscribed(self.master_session, wire.state_key(PREFIX, "master")))

    def close(self) -> None:
        self.probe.undeclare()
        self.master.close()
        self.slave.close()
        self.master_session.close()
        self.slave_session.close()


@pytest.fixture
def polled() -> Iterator[PolledPair]:
    p = PolledPair()
    try:
        yield p
    finally:
        p.close()


def test_a_polled_link_delivers_at_its_polls_only(polled: PolledPair) -> None:
    """A polled slave link: states that reached its session (a plain subscriber of the same session counts them)
    stay out of the inbox until poll(), which hands them over in order, stamped at the poll; take_for polls."""
    slave, master, arrived = polled.slave, polled.master, polled.arrived
    for k in range(1, 21):
        master.publish(master_state(k))
        assert wait_for(lambda k=k: master.counters()["sent"] == k)  # paced, as above
    assert wait_for(lambda: len(arrived) == 20)
    assert slave.state_inbox.accepted == 0 and slave.state_inbox.newest is None
    before_ns = time.time_ns()
    assert slave.poll() == 20 and slave.poll() == 0
    assert slave.state_inbox.accepted == 20 and slave.state_inbox.dropped_total == 0
    newest = slave.state_inbox.newest
    assert newest is not None and newest.msg.seq == 20 and newest.recv_time_ns >= before_ns
    assert [r.msg.seq for r in slave.state_inbox.recent] == list(range(5, 21))  # in order, the last RECENT
    master.publish(master_state(21))
    assert wait_for(lambda: len(arrived) == 21)
    taken = slave.take_for(21)
    assert taken is not None and taken[0].msg.seq == 21
    assert master.poll() == 0  # a link that is not polled: delivered as they come, nothing to poll


def test_a_polled_link_takes_in_what_a_peer_sent_before_it_stopped(polled: PolledPair) -> None:
    """The master publishes one state and closes (its token goes); the polled slave, polling only after it saw
    the token go, still accepts that state: its incarnation's token was seen. (A peer that stops at once after
    a mismatch sends just such a last state.)"""
    slave, master = polled.slave, polled.master
    master.publish(master_state(1))
    assert wait_for(lambda: len(polled.arrived) == 1)
    master.close()
    assert wait_for(lambda: not slave.peer_alive and slave.peer_lost == 1)
    assert slave.poll() == 1
    assert slave.state_inbox.accepted == 1 and slave.state_inbox.dropped["unknown_boot"] == 0
