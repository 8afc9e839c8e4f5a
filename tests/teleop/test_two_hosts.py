"""Two hosts: the slave in one network namespace, netem and the master in another, over a veth pair."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from hil.config import to_toml
from teleop.demo_cmd import Topology, run_processes
from teleop.hil_metrics import hil_metrics
from teleop.scenario import Scenario


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    """hostA and hostB joined by a veth pair 10.251.N.1 <-> 10.251.N.2 (addresses only inside them)."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    n = os.getpid() % 250
    a, b = f"teleopA{os.getpid()}", f"teleopB{os.getpid()}"
    if _ip("netns", "add", a).returncode != 0:
        pytest.skip("cannot create a network namespace here")
    try:
        _ip("netns", "add", b)
        va, vb = f"vA{os.getpid() % 100000}", f"vB{os.getpid() % 100000}"
        steps = [
            ("link", "add", va, "netns", a, "type", "veth", "peer", "name", vb, "netns", b),
            ("-n", a, "link", "set", "lo", "up"),
            ("-n", b, "link", "set", "lo", "up"),
            ("-n", a, "addr", "add", f"10.251.{n}.1/30", "dev", va),
            ("-n", b, "addr", "add", f"10.251.{n}.2/30", "dev", vb),
            ("-n", a, "link", "set", va, "up"),
            ("-n", b, "link", "set", vb, "up"),
        ]
        for step in steps:
            r = _ip(*step)
            if r.returncode != 0:
                pytest.skip(f"cannot build the veth link: {r.stderr.strip()}")
        yield a, b, f"10.251.{n}.2"
    finally:
        _ip("netns", "del", a)
        _ip("netns", "del", b)


def test_master_and_slave_on_two_hosts_through_netem(two_hosts, tmp_path):
    host_a, host_b, slave_address = two_hosts
    sc = Scenario(delay_ms=100.0, duration_s=6.0)
    (tmp_path / "scenario.toml").write_text(to_toml(sc))
    topo = Topology(
        slave_listen=f"tcp/{slave_address}:7447",
        proxy_listen="tcp/127.0.0.1:7448",
        wrappers={
            "netem": ["ip", "netns", "exec", host_a],
            "master": ["ip", "netns", "exec", host_a],
            "slave": ["ip", "netns", "exec", host_b],
        },
    )
    status = run_processes(sc, tmp_path, 30.0, topo)
    assert status == "completed", status + (tmp_path / "slave.log").read_text()[-2000:]
    m = hil_metrics(sc, tmp_path)
    assert m["stable"], m.get("unstable_reason")
    assert m["measured_delay_ms"]["p50"] == pytest.approx(100.0, abs=2.0)
    assert m["position_error_rms_m"] < 5e-3
    assert m["counters"]["slave_drive_faults"] == 0
