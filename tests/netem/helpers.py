"""Shared helpers for the netem tests: free loopback ports, a TCP sink, running `netem` as a process."""

from __future__ import annotations

import os
import random
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_port_block(count: int) -> int:
    """The first of `count` consecutive loopback ports free for TCP and UDP, below the kernel's ephemeral
    range (32768 and up), where the ports of outgoing connections (the bench's own among them) cannot land."""
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 32768 - count)
        try:
            for port in range(base, base + count):
                for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
                    with socket.socket(socket.AF_INET, kind) as s:
                        s.bind(("127.0.0.1", port))
        except OSError:
            continue
        return base
    raise RuntimeError(f"no {count} consecutive free ports below 32768")


def env() -> dict[str, str]:
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": str(REPO) + (os.pathsep + path if path else "")}


def netem(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "netem", *args], capture_output=True, text=True,
                          env=env(), cwd=REPO, timeout=timeout)


def start_netem(*args: str, prefix: tuple[str, ...] = ()) -> tuple[subprocess.Popen, str]:
    """Start a long-running `netem` command; return it and its first stdout line (the ready line)."""
    proc = subprocess.Popen([*prefix, sys.executable, "-m", "netem", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env(), cwd=REPO)
    assert proc.stdout is not None
    return proc, proc.stdout.readline().strip()


class TcpSink:
    """Accepts one connection on 127.0.0.1 and records (monotonic ns, bytes) of what arrives."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.chunks: list[tuple[int, bytes]] = []
        self.closed = threading.Event()
        self.conn: socket.socket | None = None
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        self.conn, _ = self.sock.accept()
        while True:
            data = self.conn.recv(65536)
            if not data:
                break
            self.chunks.append((time.monotonic_ns(), data))
        self.closed.set()

    def data(self) -> bytes:
        return b"".join(d for _, d in self.chunks)

    def wait_bytes(self, n: int, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while sum(len(d) for _, d in self.chunks) < n and time.monotonic() < deadline:
            time.sleep(0.005)

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.sock.close()
