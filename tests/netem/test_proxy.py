"""The proxy in-process over raw sockets: delay, TCP order, outage, bound, UDP loss and duplication."""

from __future__ import annotations

import contextlib
import io
import socket
import threading
import time

import pytest

from hil.cli_errors import UsageError
from hil.net.errors import LinkConfigError
from netem.model import LinkParams, NetemModel
from netem.proxy import Proxy, parse_endpoint
from tests.netem.helpers import TcpSink, free_port
from tests.waiting import wait_for


def _tcp_proxy(upstream_port: int, params: LinkParams, **kw) -> tuple[Proxy, int]:
    port = free_port()
    model = NetemModel(params, log=None)
    pair = (parse_endpoint(f"tcp/127.0.0.1:{port}"), parse_endpoint(f"tcp/127.0.0.1:{upstream_port}"))
    proxy = Proxy(model, [pair], log=io.StringIO(), **kw)
    proxy.start()
    return proxy, port


def test_tcp_holds_each_chunk_for_t_and_keeps_order_under_jitter() -> None:
    sink = TcpSink()
    proxy, port = _tcp_proxy(sink.port, LinkParams(delay_ms=30.0, jitter_ms=10.0, distribution="pareto"))
    try:
        with socket.create_connection(("127.0.0.1", port)) as c:
            sent = bytearray()
            for i in range(300):
                chunk = i.to_bytes(4, "little") * 8
                c.sendall(chunk)
                sent += chunk
                time.sleep(0.0005)
            sink.wait_bytes(len(sent))
        assert sink.data() == bytes(sent)  # every byte, in order
        stats = proxy.stats()["directions"]["up"]
        assert stats["applied_delay"]["min_ms"] >= 30.0 - 4 * 10.0 * 0.58  # pareto lower bound ~ -1.73 sigma
        assert stats["applied_delay"]["p50_ms"] >= 25.0
    finally:
        proxy.stop()
        sink.close()


def test_tcp_applies_constant_delay_and_reports_it() -> None:
    sink = TcpSink()
    proxy, port = _tcp_proxy(sink.port, LinkParams(delay_ms=100.0))
    try:
        with socket.create_connection(("127.0.0.1", port)) as c:
            t0 = time.monotonic_ns()
            c.sendall(b"x" * 10)
            sink.wait_bytes(10)
        assert sink.chunks[0][0] - t0 >= 100_000_000

        def applied() -> dict:
            return proxy.stats()["directions"]["up"]["applied_delay"]

        # the hold is counted once the send has returned, which can be after the sink has the bytes
        wait_for(lambda: applied()["count"] >= 1, 10.0, "the release counted in the proxy's statistics")
        assert applied()["min_ms"] >= 100.0
    finally:
        proxy.stop()
        sink.close()


def test_runtime_change_takes_effect_on_a_live_connection() -> None:
    sink = TcpSink()
    proxy, port = _tcp_proxy(sink.port, LinkParams(delay_ms=400.0))
    try:
        with socket.create_connection(("127.0.0.1", port)) as c:
            c.sendall(b"a")
            sink.wait_bytes(1)
            proxy.model.apply({"delay_ms": 0.0}, source="test")  # in force when it returns (under the model's lock)
            t0 = time.monotonic_ns()
            c.sendall(b"b")
            sink.wait_bytes(2)
        assert sink.data() == b"ab"
        assert sink.chunks[-1][0] - t0 < 300_000_000  # no longer held for 400 ms
    finally:
        proxy.stop()
        sink.close()


def test_outage_holds_the_stream_then_releases_it() -> None:
    sink = TcpSink()
    proxy, port = _tcp_proxy(sink.port, LinkParams(delay_ms=0.0))
    try:
        with socket.create_connection(("127.0.0.1", port)) as c:
            c.sendall(b"before")
            sink.wait_bytes(6)
            n_before = len(sink.chunks)  # every chunk so far is of "before"
            proxy.model.apply({"outage_s": 0.5}, source="test")
            t0 = time.monotonic_ns()
            c.sendall(b"during")
            sink.wait_bytes(12)
        assert sink.data() == b"beforeduring"
        # held while the link was down: not a byte of "during" arrived within 400 ms of the send (the 0.5 s
        # outage began before it)
        assert min(t for t, _ in sink.chunks[n_before:]) - t0 >= 400_000_000
        assert proxy.stats()["directions"]["up"]["counts"]["outage_held"] >= 1
    finally:
        proxy.stop()
        sink.close()


def test_tcp_bound_holds_the_sender_back_and_counts() -> None:
    sink = TcpSink()
    # bound = 0.8 Mbit/s = 100 kB/s x (200 + 50) ms + 64 KiB = 25 kB + 64 KiB
    proxy, port = _tcp_proxy(sink.port, LinkParams(delay_ms=200.0), max_rate_mbps=0.8)
    try:
        payload = bytes(range(256)) * 4096  # 1 MiB
        with socket.create_connection(("127.0.0.1", port)) as c:
            c.sendall(payload)
            sink.wait_bytes(len(payload), timeout_s=60)
        up = proxy.stats()["directions"]["up"]
        assert sink.data() == payload
        assert up["bound_hits"] >= 1 and up["dropped_at_bound"] == 0
        assert up["bound_bytes"] == 25_000 + 65536
    finally:
        proxy.stop()
        sink.close()


def _udp_proxy(params: LinkParams, **kw):
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    server.settimeout(5.0)
    port = free_port(socket.SOCK_DGRAM)
    model = NetemModel(params, seed=42, log=None)
    pair = (parse_endpoint(f"udp/127.0.0.1:{port}"), parse_endpoint(f"udp/127.0.0.1:{server.getsockname()[1]}"))
    proxy = Proxy(model, [pair], log=io.StringIO(), **kw)
    proxy.start()
    return proxy, port, server


def test_udp_round_trip_with_delay_each_way() -> None:
    proxy, port, server = _udp_proxy(LinkParams(delay_ms=50.0))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(5.0)
    try:
        t0 = time.monotonic_ns()
        client.sendto(b"ping", ("127.0.0.1", port))
        data, addr = server.recvfrom(100)
        server.sendto(b"pong", addr)
        assert data == b"ping" and client.recvfrom(100)[0] == b"pong"
        assert time.monotonic_ns() - t0 >= 100_000_000
    finally:
        proxy.stop()
        client.close()
        server.close()


def test_udp_loss_and_duplication_are_applied_and_counted() -> None:
    proxy, port, server = _udp_proxy(LinkParams(delay_ms=1.0, loss_pct=20.0, duplicate_pct=10.0))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.settimeout(1.0)
    received: list[bytes] = []

    def read() -> None:
        with contextlib.suppress(TimeoutError):
            while True:
                received.append(server.recvfrom(100)[0])

    reader = threading.Thread(target=read)
    reader.start()
    try:
        for i in range(1000):
            client.sendto(i.to_bytes(4, "little"), ("127.0.0.1", port))
            if i % 10 == 0:
                time.sleep(0.001)
        reader.join()
        got = len(received)
        counts = proxy.stats()["directions"]["up"]["counts"]
        assert got == 1000 - counts["lost"] + counts["duplicated"]
        assert 140 < counts["lost"] < 260 and 40 < counts["duplicated"] < 130
    finally:
        proxy.stop()
        client.close()
        server.close()


def test_udp_bound_drops_and_counts() -> None:
    proxy, port, server = _udp_proxy(LinkParams(delay_ms=500.0), max_rate_mbps=0.001)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(300):  # bound: 125 B/s x 0.55 s + 64 KiB, about 131 datagrams of 500 B
            client.sendto(b"z" * 500, ("127.0.0.1", port))
            time.sleep(0.0002)  # paces the sender

        def dropped() -> bool:  # at least 100 dropped, and every hit of the bound a drop (UDP never blocks)
            up = proxy.stats()["directions"]["up"]
            return up["dropped_at_bound"] >= 100 and up["bound_hits"] == up["dropped_at_bound"]

        wait_for(dropped, 30, "100 datagrams dropped at the bound, each counted once as a bound hit")
    finally:
        proxy.stop()
        client.close()
        server.close()


@pytest.mark.parametrize("text", ["tcp/127.0.0.1", "tls/127.0.0.1:7447", "tcp/no.such.host.invalid:7447", "x"])
def test_bad_endpoints_are_link_config_errors(text: str) -> None:
    with pytest.raises(LinkConfigError):
        parse_endpoint(text)


def test_listening_on_a_busy_port_is_a_usage_error() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        pair = (parse_endpoint(f"tcp/127.0.0.1:{busy.getsockname()[1]}"), parse_endpoint("tcp/127.0.0.1:9"))
        with pytest.raises(UsageError, match="cannot listen"):
            Proxy(NetemModel(LinkParams(), log=None), [pair], log=io.StringIO())
