"""The delay proxy: TCP and UDP forwarding between two Zenoh endpoints, each direction held for its delay.

Direction `up` is from the client that connects to the proxy's listen endpoint towards the upstream
endpoint; `down` is the way back. TCP keeps order (release = max(draw, previous release)) and an
outage holds the stream until the link is back; UDP applies loss, duplication and may reorder.

Memory is bounded per direction of each TCP connection, and per direction for UDP: at most
max_rate x (delay + 4 jitter + 50 ms) + 64 KiB bytes are held. At the bound, TCP stops reading that
connection (backpressure, as a real link would) and UDP drops; both count.

Each TCP connection has its own release thread per direction and its own bound, so a connection whose
receiver is stuck (alive but not reading: its sends block) holds up only itself, not the connection
a restarted peer opens next. A client whose upstream cannot be reached is reset at once.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

from hil.cli_errors import UsageError
from hil.net.errors import LinkConfigError
from hil.net.zenoh_session import check_endpoint
from netem.model import Link, NetemModel
from netem.release import DEFAULT_SPIN_NS, ReleaseThread, set_realtime
from netem.stats import Window

_CHUNK = 65536
_POLL_S = 0.2
# UDP: kernel receive timestamps (Linux), so that a datagram's hold starts when it reached the socket,
# not when the reader thread woke up. Not for TCP: there the stamp of a coalesced segment can be older
# than some of its bytes (measured: released 0.4 ms early), so TCP holds start at the reader's wake-up.
_SO_TIMESTAMPING = 37
_SOF_RX_SOFTWARE = (1 << 3) | (1 << 4)
_ANC_BYTES = 128


@dataclass(frozen=True)
class Endpoint:
    """A resolved tcp/ or udp/ endpoint."""

    proto: str
    host: str
    port: int
    family: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.proto}/{host}:{self.port}"


def parse_endpoint(text: str) -> Endpoint:
    """Parse and resolve `tcp/HOST:PORT` or `udp/HOST:PORT`; LinkConfigError if it cannot be used."""
    check_endpoint(text)
    proto, _, rest = text.partition("/")
    if proto not in ("tcp", "udp"):
        raise LinkConfigError(f"endpoint {text!r}: the proxy forwards tcp/ and udp/ only")
    host, _, port = rest.split("#", 1)[0].rpartition(":")
    host = host.strip("[]")
    kind = socket.SOCK_STREAM if proto == "tcp" else socket.SOCK_DGRAM
    try:
        family, *_, addr = socket.getaddrinfo(host, int(port), type=kind)[0]
    except (socket.gaierror, UnicodeError) as exc:
        raise LinkConfigError(f"endpoint {text!r}: cannot resolve {host!r}: {exc}") from None
    return Endpoint(proto, addr[0], int(port), family)


def enable_rx_timestamps(sock: socket.socket) -> None:
    """Ask the kernel to stamp received data (ignored where unsupported)."""
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPING, _SOF_RX_SOFTWARE)


def recv_stamped(sock: socket.socket) -> tuple[bytes, Any, int]:
    """recvmsg on a datagram socket: (data, sender address, arrival time on time.monotonic_ns()).

    Arrival is the kernel's software RX stamp converted from CLOCK_REALTIME, or now if there is none.
    """
    data, ancillary, _, addr = sock.recvmsg(_CHUNK, _ANC_BYTES)
    mono_now = time.monotonic_ns()
    for level, kind, blob in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPING and len(blob) >= 16:
            sec, nsec = struct.unpack_from("qq", blob)
            if sec:
                return data, addr, min(mono_now, sec * 1_000_000_000 + nsec - time.time_ns() + mono_now)
    return data, addr, mono_now


class Budget:
    """Bytes held (received, not yet sent) on one flow: a TCP connection's direction, or UDP's."""

    def __init__(self) -> None:
        self.queued_bytes = 0
        self.closed = False
        self.space = threading.Condition()


class Direction:
    """One direction of the proxy: its link model, release thread (UDP), byte bound and statistics."""

    def __init__(self, name: str, link: Link, max_rate_bytes_s: float, spin_ns: int, rt_priority: int,
                 log: Any) -> None:
        self.name = name
        self.link = link
        self.spin_ns = spin_ns
        self.rt_priority = rt_priority
        self.lateness = Window()  # of every release in this direction, on any of its release threads
        self.release = ReleaseThread(f"netem-{name}", spin_ns, rt_priority, self.lateness)
        self._release_threads = [self.release]
        self.udp = Budget()
        self.hold = Window()  # actual hold (release - receive), ns
        self.max_rate_bytes_s = max_rate_bytes_s
        self.bytes = 0
        self.bound_hits = 0
        self.dropped_at_bound = 0
        self.send_errors = 0
        self._counts = threading.Lock()
        self._log = log
        self._said_full = False

    def release_thread(self) -> ReleaseThread:
        """A release thread of this direction for one TCP connection (its lateness goes to this direction's)."""
        thread = ReleaseThread(f"netem-tcp-{self.name}", self.spin_ns, self.rt_priority, self.lateness)
        self._release_threads.append(thread)
        return thread

    def bound_bytes(self) -> int:
        p = self.link.params
        return int(self.max_rate_bytes_s * (p.delay_ms + 4 * p.jitter_ms + 50.0) / 1e3) + _CHUNK

    def reserve(self, budget: Budget, n: int, block: bool) -> bool:
        """Account n bytes held on `budget`; at the bound wait for space (block) or refuse. Counts bound
        hits. False if refused, or if the budget was closed while waiting."""
        with budget.space:
            if budget.queued_bytes and budget.queued_bytes + n > self.bound_bytes():
                with self._counts:
                    self.bound_hits += 1
                    said, self._said_full = self._said_full, True
                if not said:
                    print(f"netem: {self.name}: buffer bound {self.bound_bytes()} B reached "
                          f"({'holding the sender back' if block else 'dropping'}); counted in stats",
                          file=self._log, flush=True)
                if not block:
                    with self._counts:
                        self.dropped_at_bound += 1
                    return False
                while budget.queued_bytes and budget.queued_bytes + n > self.bound_bytes() and not budget.closed:
                    budget.space.wait(_POLL_S)
            if budget.closed:
                return False
            budget.queued_bytes += n
            return True

    def released(self, budget: Budget, n: int, received_ns: int, sent: bool = True) -> None:
        """n bytes of `budget` left the proxy (sent, or failed to send: a send error)."""
        self.hold.add(time.monotonic_ns() - received_ns)
        with self._counts:
            if sent:
                self.bytes += n
            else:
                self.send_errors += 1
        with budget.space:
            budget.queued_bytes -= n
            budget.space.notify_all()

    def stats(self) -> dict[str, Any]:
        return {
            "params": self.link.params.as_dict(),
            "counts": dict(self.link.counts),
            "applied_delay": self.hold.summary_ms(),
            "release_lateness": self.lateness.summary_ms(),
            # SCHED_FIFO asked for (0: not) and whether a release thread got it (it needs CAP_SYS_NICE)
            "rt_priority": self.rt_priority,
            "realtime": any(r.realtime for r in self._release_threads),
            "bytes": self.bytes,
            "bound_bytes": self.bound_bytes(),
            "bound_hits": self.bound_hits,
            "dropped_at_bound": self.dropped_at_bound,
            "send_errors": self.send_errors,
        }


class _TcpConnection:
    """One accepted client and its upstream connection: per direction a pump (reader), a release thread and
    a bound of its own."""

    def __init__(self, client: socket.socket, upstream: socket.socket, up: Direction, down: Direction) -> None:
        self.socks = (client, upstream)
        self.closed = False
        self._shut = 0
        self._lock = threading.Lock()
        self._budgets = (Budget(), Budget())
        self._releases = (up.release_thread(), down.release_thread())
        for s in self.socks:
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for r in self._releases:
            r.start()
        flows = ((client, upstream, up), (upstream, client, down))
        for (src, dst, d), budget, release in zip(flows, self._budgets, self._releases, strict=True):
            threading.Thread(target=self._pump, args=(src, dst, d, budget, release), name=f"netem-tcp-{d.name}",
                             daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, d: Direction, budget: Budget,
              release: ReleaseThread) -> None:
        set_realtime(d.rt_priority - 1)
        last_ns = 0
        while True:
            try:
                data = src.recv(_CHUNK)
            except OSError:
                data = b""
            now = time.monotonic_ns()
            release_ns = max(d.link.plan(now, reliable=True)[0], last_ns)
            last_ns = release_ns
            if not data:
                release.schedule(release_ns, lambda: self._shutdown(dst))
                return
            if not d.reserve(budget, len(data), block=True):
                return  # closed while held back
            release.schedule(release_ns, lambda data=data, now=now: self._send(d, budget, dst, data, now))

    @staticmethod
    def _send(d: Direction, budget: Budget, dst: socket.socket, data: bytes, received_ns: int) -> None:
        try:
            dst.sendall(data)
        except OSError:
            d.released(budget, len(data), received_ns, sent=False)
        else:
            d.released(budget, len(data), received_ns)

    def _shutdown(self, dst: socket.socket) -> None:
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_WR)
        with self._lock:
            self._shut += 1
            done = self._shut == 2
        if done:
            self.close()

    def close(self) -> None:
        """Close both sockets (a send blocked on a stuck receiver fails), then stop the release threads."""
        self.closed = True
        for s in self.socks:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()
        for b in self._budgets:
            with b.space:
                b.closed = True
                b.space.notify_all()
        for r in self._releases:
            r.stop()


class _TcpForwarder:
    """Accepts clients on `listen` and connects each one to `upstream`."""

    def __init__(self, listen: Endpoint, upstream: Endpoint, up: Direction, down: Direction, log: Any) -> None:
        self.listen, self.upstream, self.up, self.down, self._log = listen, upstream, up, down, log
        self._sock = socket.socket(listen.family, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((listen.host, listen.port))
        except OSError as exc:
            self._sock.close()
            raise UsageError(f"cannot listen on {listen}: {exc.strerror}") from None
        self._sock.listen(16)
        self._sock.settimeout(_POLL_S)
        self._conns: list[_TcpConnection] = []
        self.accepted = 0  # clients connected to the upstream
        self.upstream_failed = 0  # clients reset: the upstream could not be reached
        self._failing = 0  # clients reset since the upstream was last reached
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="netem-tcp-accept", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _accept(self) -> None:
        said_accept_error = False
        while not self._stop.is_set():
            try:
                client, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError as exc:  # e.g. out of file descriptors: keep accepting once it passes
                if not said_accept_error:
                    said_accept_error = True
                    print(f"netem: accept on {self.listen} failed: {exc}; retrying", file=self._log, flush=True)
                self._stop.wait(_POLL_S)
                continue
            client.settimeout(None)
            try:
                upstream = socket.create_connection((self.upstream.host, self.upstream.port), timeout=5.0)
            except OSError as exc:
                self._reset(client, exc)
                continue
            upstream.settimeout(None)
            self.accepted += 1
            if self._failing:
                print(f"netem: upstream {self.upstream} reachable again ({self._failing} client(s) reset meanwhile)",
                      file=self._log, flush=True)
                self._failing = 0
            self._conns = [c for c in self._conns if not c.closed]
            try:
                self._conns.append(_TcpConnection(client, upstream, self.up, self.down))
            except (OSError, RuntimeError) as exc:  # a socket option or a thread: drop this client, go on
                print(f"netem: cannot forward a client to {self.upstream}: {exc}", file=self._log, flush=True)
                client.close()
                upstream.close()

    def _reset(self, client: socket.socket, exc: OSError) -> None:
        """Reset a client whose upstream cannot be reached (to it, the upstream refused); say so once per outage."""
        with contextlib.suppress(OSError):
            client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        client.close()
        self.upstream_failed += 1
        if self._failing == 0:
            print(f"netem: cannot connect to upstream {self.upstream}: {exc}; resetting its clients until it is "
                  "back (counted in stats)", file=self._log, flush=True)
        self._failing += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self._sock.close()
        for c in self._conns:
            c.close()


class _UdpForwarder:
    """Forwards datagrams: one upstream socket per client address (a NAT-like mapping)."""

    def __init__(self, listen: Endpoint, upstream: Endpoint, up: Direction, down: Direction) -> None:
        self.listen, self.upstream, self.up, self.down = listen, upstream, up, down
        self._sock = socket.socket(listen.family, socket.SOCK_DGRAM)
        try:
            self._sock.bind((listen.host, listen.port))
        except OSError as exc:
            self._sock.close()
            raise UsageError(f"cannot listen on {listen}: {exc.strerror}") from None
        enable_rx_timestamps(self._sock)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._sock, selectors.EVENT_READ, None)
        self._maps: dict[Any, socket.socket] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="netem-udp", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        set_realtime(self.up.rt_priority - 1)
        while not self._stop.is_set():
            for key, _ in self._sel.select(_POLL_S):
                client = key.data
                sock: socket.socket = key.fileobj  # type: ignore[assignment]
                try:
                    data, addr, now = recv_stamped(sock)
                except OSError:
                    continue
                if client is None:  # from a client, going up
                    out = self._maps.get(addr)
                    if out is None:
                        out = socket.socket(self.upstream.family, socket.SOCK_DGRAM)
                        out.connect((self.upstream.host, self.upstream.port))
                        enable_rx_timestamps(out)
                        self._maps[addr] = out
                        self._sel.register(out, selectors.EVENT_READ, addr)
                    self._forward(self.up, data, now, lambda b, s=out: s.send(b))
                else:  # from upstream, going down to `client`
                    self._forward(self.down, data, now, lambda b, c=client: self._sock.sendto(b, c))

    @staticmethod
    def _forward(d: Direction, data: bytes, now: int, send: Any) -> None:
        for release_ns in d.link.plan(now, reliable=False):
            if not d.reserve(d.udp, len(data), block=False):
                continue

            def action(data: bytes = data) -> None:
                try:
                    send(data)
                except OSError:
                    d.released(d.udp, len(data), now, sent=False)
                else:
                    d.released(d.udp, len(data), now)

            d.release.schedule(release_ns, action)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        for s in (self._sock, *self._maps.values()):
            s.close()
        self._sel.close()


class Proxy:
    """A delay proxy over (listen, upstream) endpoint pairs, sharing one model and two directions."""

    def __init__(
        self,
        model: NetemModel,
        pairs: list[tuple[Endpoint, Endpoint]],
        max_rate_mbps: float = 100.0,
        spin_ns: int = DEFAULT_SPIN_NS,
        rt_priority: int = 0,
        log: Any = sys.stderr,
    ) -> None:
        if set(model.links) != {"up", "down"}:
            raise ValueError("a proxy model needs directions 'up' and 'down'")
        rate = max_rate_mbps * 1e6 / 8
        self.model = model
        self.directions = {n: Direction(n, model.links[n], rate, spin_ns, rt_priority, log) for n in ("up", "down")}
        self.pairs = pairs
        self._forwarders: list[_TcpForwarder | _UdpForwarder] = []
        up, down = self.directions["up"], self.directions["down"]
        try:
            for listen, upstream in pairs:
                if listen.proto != upstream.proto:
                    raise UsageError(f"{listen} and {upstream}: listen and upstream must use the same protocol")
                if listen.proto == "tcp":
                    self._forwarders.append(_TcpForwarder(listen, upstream, up, down, log))
                else:
                    self._forwarders.append(_UdpForwarder(listen, upstream, up, down))
        except UsageError:
            self.stop()
            raise

    def start(self) -> None:
        for d in self.directions.values():
            d.release.start()
        for f in self._forwarders:
            f.start()

    def stop(self) -> None:
        for f in self._forwarders:
            f.stop()
        for d in self.directions.values():
            d.release.stop()

    def stats(self) -> dict[str, Any]:
        """What the proxy applied: per-direction parameters, counters, actual hold times; the change log."""
        tcp = [f for f in self._forwarders if isinstance(f, _TcpForwarder)]
        return {
            "pairs": [[str(a), str(b)] for a, b in self.pairs],
            "directions": {n: d.stats() for n, d in self.directions.items()},
            "tcp_clients": {
                "accepted": sum(f.accepted for f in tcp),
                "upstream_failed": sum(f.upstream_failed for f in tcp),
            },
            "changes": self.model.changes,
        }
