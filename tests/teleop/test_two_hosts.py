"""Two hosts: the slave in one network namespace, netem and the master in another, over a veth pair; the
README's two-host recipe, secured (teleop certs, --tls-dir), as typed there, then `teleop report runA runB`.

Everything runs inside namespaces these tests create (unique names with the pid) and delete; the host's
interfaces are never touched. Skipped where namespaces cannot be made (not root, no iproute2).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from hil.config import to_toml
from teleop.cli import main
from teleop.scenario import Scenario
from tests.teleop.figures import assert_png_of_a_run_figure, assert_run_figures, capture, station_run_plotted
from tests.teleop.test_clock_offset import shifted_copy

PY = sys.executable
BIN = Path(PY).parent


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@contextlib.contextmanager
def netns_hosts(links: list[tuple[str, str]]) -> Iterator[dict[str, str]]:
    """Network namespaces joined by veth pairs, one /30 per (left, right) pair of `links`, loopback up in each.

    Yields {"<host>": namespace name, "<left>-<right>": address of right on that link, "<right>-<left>": of left};
    addresses are 10.251.N.x (N from the pid), only inside the namespaces. Skips the test where namespaces
    cannot be made; deletes them afterwards (which removes their veth ends)."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 (ip)")
    pid, n = os.getpid(), os.getpid() % 250
    hosts = sorted({h for pair in links for h in pair})
    names = {h: f"teleop{h}{pid}" for h in hosts}
    made: list[str] = []
    try:
        for h in hosts:
            if _ip("netns", "add", names[h]).returncode != 0:
                pytest.skip("cannot create a network namespace here")
            made.append(names[h])
        out = dict(names)
        for i, (left, right) in enumerate(links):
            lv, rv = f"v{left}{right}{pid % 100000}", f"v{right}{left}{pid % 100000}"
            la, ra = f"10.251.{n}.{4 * i + 1}", f"10.251.{n}.{4 * i + 2}"
            steps = [
                ("link", "add", lv, "netns", names[left], "type", "veth", "peer", "name", rv, "netns", names[right]),
                ("-n", names[left], "addr", "add", f"{la}/30", "dev", lv),
                ("-n", names[right], "addr", "add", f"{ra}/30", "dev", rv),
                ("-n", names[left], "link", "set", lv, "up"),
                ("-n", names[right], "link", "set", rv, "up"),
            ]
            for step in steps:
                r = _ip(*step)
                if r.returncode != 0:
                    pytest.skip(f"cannot build the veth link: {r.stderr.strip()}")
            out[f"{left}-{right}"], out[f"{right}-{left}"] = ra, la
        for ns in made:
            _ip("-n", ns, "link", "set", "lo", "up")
        yield out
    finally:
        for ns in made:
            _ip("netns", "del", ns)


@pytest.fixture
def two_hosts():
    """Host A (netem, master) and host B (slave), joined by a veth pair; yields (A, B, B's address)."""
    with netns_hosts([("A", "B")]) as h:
        yield h["A"], h["B"], h["A-B"]


def in_ns(ns: str, *argv: str) -> list[str]:
    return ["ip", "netns", "exec", ns, *argv]


def test_the_readme_secured_recipe_on_two_hosts_through_netem(two_hosts, tmp_path, monkeypatch):
    """README, "The stations on their own, and on two hosts": teleop certs, the directory on both hosts (here one
    directory both namespaces see), the slave listening on tls/0.0.0.0 with --tls-dir, netem on host A's loopback,
    the master through it with --tls-dir; T = 200 ms. Each station writes its own directory (runA/ on host A,
    runB/ on host B) and `teleop report runA runB` makes one run of them: both namespaces share the host's
    clock, so the offset estimated from the round trips must be 0 within its stated bound."""
    host_a, host_b, slave_address = two_hosts
    sc = Scenario(delay_ms=200.0, duration_s=6.0)
    (tmp_path / "scenario.toml").write_text(to_toml(sc))
    certs, run_a, run_b = tmp_path / "certs", tmp_path / "runA", tmp_path / "runB"
    r = subprocess.run([str(BIN / "teleop"), "certs", str(certs), "--host", slave_address], capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    common = ["--config", str(tmp_path / "scenario.toml"), "--expected-delay-ms", "200", "--peer-timeout", "30"]
    run_a.mkdir()
    logs = {name: (tmp_path / f"{name}.log").open("w") for name in ("slave", "netem", "master")}
    argv = {
        "slave": in_ns(host_b, PY, "-m", "slave_station", "--listen", "tls/0.0.0.0:7447", "--tls-dir", str(certs),
                       *common, "--out", str(run_b), "--duration", "6.7"),
        "netem": in_ns(host_a, PY, "-m", "netem", "proxy", "--listen", "tcp/127.0.0.1:7448", "--upstream",
                       f"tcp/{slave_address}:7447", "--delay-ms", "200",
                       "--stats-json", str(run_a / "netem_stats.json")),
        "master": in_ns(host_a, PY, "-m", "master_station", "--connect", "tls/127.0.0.1:7448", "--tls-dir",
                        str(certs), *common, "--out", str(run_a), "--duration", "6"),
    }  # fmt: skip
    procs: dict[str, subprocess.Popen] = {}
    try:
        for name in ("slave", "netem", "master"):
            procs[name] = subprocess.Popen(argv[name], stdout=logs[name], stderr=subprocess.STDOUT)
        codes = {name: procs[name].wait(90) for name in ("master", "slave")}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
                p.wait(20)
    log = {name: (tmp_path / f"{name}.log").read_text() for name in logs}
    assert codes == {"master": 0, "slave": 0}, log
    one = tmp_path / "one"
    figures = capture(monkeypatch)  # the report's figures, kept
    assert main(["report", str(run_a), str(run_b), "--config", str(tmp_path / "scenario.toml"), "--out", str(one)]) == 0
    m = json.loads((one / "metrics.json").read_text())
    assert m["stable"], m.get("unstable_reason")
    # one clock: the true offset is 0; the bound is half the round trip (2 T and the link's own delay)
    assert abs(m["clock_offset_ms"]) <= m["clock_offset_uncertainty_ms"], m
    assert 200.0 <= m["clock_offset_uncertainty_ms"] < 210.0
    assert abs(m["clock_offset_ms"]) < 5.0  # netem's delays are symmetric: the estimate is far inside its bound
    assert m["netem"] and (one / "recording.rrd").stat().st_size > 10_000
    # the figures plot the stations' traces as the report wrote them, on the master's clock
    assert_run_figures(figures, station_run_plotted(one))
    for png in ("positions_forces.png", "errors.png", "control.png"):
        assert_png_of_a_run_figure(one / png)
    # the slave's clock 2.5 s ahead (a copy of the run): recovered within rounding, the same run measured
    a, b = shifted_copy(run_a, run_b, tmp_path, 2500.0)
    assert main(["report", str(b), str(a), "--config", str(tmp_path / "scenario.toml"), "--out", str(tmp_path / "sh"),
                 "--no-plots"]) == 0  # fmt: skip
    shifted = json.loads((tmp_path / "sh" / "metrics.json").read_text())
    assert shifted["clock_offset_ms"] == pytest.approx(m["clock_offset_ms"] + 2500.0, abs=1e-6)
    assert shifted["position_error_rms_m"] == pytest.approx(m["position_error_rms_m"], rel=1e-9)
    assert shifted["measured_delay_ms"]["p50"] == pytest.approx(m["measured_delay_ms"]["p50"], abs=1e-6)
    # one clock: never below T; above it the hosts' stacks and scheduling, measured up to 3.8 ms at p50 with
    # four processes and two namespaces on a loaded 2-core VM
    assert 200.0 <= m["measured_delay_ms"]["p50"] < 206.0
    assert m["position_error_rms_m"] < 5e-3
    assert m["counters"]["slave_drive_faults"] == 0
    for role in ("master", "slave"):
        sec = json.loads(((run_a if role == "master" else run_b) / f"{role}_summary.json").read_text())["link_security"]
        assert sec["mtls"] and sec["peer_cn"] == f"teleop-{'slave' if role == 'master' else 'master'}", sec
        assert not sec["insecure"] and sec["plain_outside_loopback"] == [], sec
