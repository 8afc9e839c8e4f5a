"""What every station does whatever its role, with real station processes on loopback: the secured-link
options, and refusing a peer that runs another controller."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hil.control.scheme import scheme_id
from hil.net import wire
from hil.net.link_security import LinkSecurity
from hil.net.wire import MasterState
from hil.net.zenoh_session import open_session
from hil.runtime.station import PeerMismatch, check_peer_controller, parse_options
from tests.waiting import wait_for

PREFIX_ROOT = "test/secure-station"


@pytest.fixture(scope="module")
def certs(make_certs: Path) -> Path:
    (make_certs / "bad.pem").write_text("-----BEGIN CERTIFICATE-----\nnot base64\n-----END CERTIFICATE-----\n")
    return make_certs


def tls_args(certs: Path, name: str, peer: str) -> list[str]:
    return [
        "--tls-ca", str(certs / "ca.pem"), "--tls-cert", str(certs / f"{name}.pem"),
        "--tls-key", str(certs / f"{name}.key"), "--mtls", "--peer-cn", f"teleop-{peer}",
    ]  # fmt: skip


def test_station_pair_over_mtls_and_access_control_ignores_an_intruder(launcher, tmp_path: Path, certs: Path) -> None:
    """Slave and master over mTLS with access control, while a session with a valid certificate of another
    name publishes master states into the slave for the whole run: the stations run, exchange their
    states, and the slave never accepts one of the intruder's states."""
    port = launcher.free_port()
    ep = f"tls/127.0.0.1:{port}"
    prefix = f"{PREFIX_ROOT}/{port}"
    slave = launcher.start(
        "slave", "slave_station", "--listen", ep, *tls_args(certs, "slave", "master"), "--duration", "4",
        "--prefix", prefix, "--out", str(tmp_path / "s"),
    )  # fmt: skip
    intruder_sec = LinkSecurity(str(certs / "ca.pem"), str(certs / "intruder.pem"), str(certs / "intruder.key"), True)
    intruder = open_session(connect=[ep], security=intruder_sec)
    no_cert = open_session(connect=[ep], security=LinkSecurity(tls_ca=str(certs / "ca.pem")))
    deadline = time.monotonic() + 30
    while not list(intruder.info.peers_zid()) and time.monotonic() < deadline:
        time.sleep(0.05)
    intruder_links, no_cert_links = len(list(intruder.info.peers_zid())), len(list(no_cert.info.peers_zid()))
    no_cert.close()
    assert intruder_links == 1, "the intruder's certificate is valid: it has a link, but the link carries nothing"
    assert no_cert_links == 0, "a session without a certificate gets no link"
    stop = threading.Event()
    sent = [0]

    def intrude() -> None:
        pub = intruder.declare_publisher(wire.state_key(prefix, "master"))
        token = intruder.liveliness().declare_token(wire.alive_key(prefix, "master", 0xBAD))
        k = 0
        while not stop.wait(0.001):
            k += 1
            sent[0] = k
            pub.put(wire.encode(MasterState(0, 0.05, 0, 0, 0, 0), boot_id=0xBAD, seq=k, send_time_ns=time.time_ns()))
        token.undeclare()
        pub.undeclare()

    thread = threading.Thread(target=intrude)
    thread.start()
    try:
        # the intruder's token is declared and a thousand of its states have gone out on its link: had the
        # slave accepted them it would have seen a master. (No positive control on this path: the slave
        # publishes nothing before it sees a master. The check that holds is the summary's below: the intruder
        # publishes for the whole run, and the slave saw one peer appear, the master, and dropped nothing.)
        wait_for(lambda: sent[0] >= 1000, 60, "a thousand of the intruder's states sent")
        assert "master seen" not in launcher.log("slave")
        master = launcher.start(
            "master", "master_station", "--connect", ep, *tls_args(certs, "master", "slave"), "--duration", "3",
            "--prefix", prefix, "--out", str(tmp_path / "m"),
        )  # fmt: skip
        assert master.wait(60) == 0, launcher.log("master")
        assert slave.wait(60) == 0, launcher.log("slave")
    finally:
        stop.set()
        thread.join()
        intruder.close()
    s = json.loads((tmp_path / "s" / "slave_summary.json").read_text())
    m = json.loads((tmp_path / "m" / "master_summary.json").read_text())
    # only the master's incarnation was ever accepted, and its liveliness token was the only one seen
    assert s["link"]["accepted"] > 100 and s["link"]["peer_restarts"] == 0 and s["link"]["dropped_total"] == 0
    assert s["link"]["peer_appeared"] == 1
    assert m["link"]["accepted"] > 100 and m["link"]["peer_restarts"] == 0
    assert s["link_security"]["mtls"] and s["link_security"]["peer_cn"] == "teleop-master"


def test_a_station_that_never_sees_its_peer_says_whether_it_had_a_link(launcher, tmp_path: Path, certs: Path) -> None:
    """Against an mTLS listener with the intruder's certificate: a master without a certificate gets no link;
    a master with one gets a link, but its access control admits only teleop-slave."""
    ep = f"tls/127.0.0.1:{launcher.free_port()}"
    sec = LinkSecurity(str(certs / "ca.pem"), str(certs / "intruder.pem"), str(certs / "intruder.key"), True)
    listener = open_session(listen=[ep], security=sec)
    try:
        # long enough for the link to come up on a loaded machine
        common = ["--connect", ep, "--peer-timeout", "8", "--prefix", f"{PREFIX_ROOT}/{ep[-5:]}"]
        no_cert = launcher.start(
            "no_cert", "master_station", *common, "--tls-ca", str(certs / "ca.pem"), "--out", str(tmp_path / "a")
        )
        linked = launcher.start(
            "linked", "master_station", *common, *tls_args(certs, "master", "slave"), "--out", str(tmp_path / "b")
        )
        assert no_cert.wait(60) == 3 and linked.wait(60) == 3
    finally:
        listener.close()
    assert "not seen within 8 s: no Zenoh link" in launcher.log("no_cert")
    assert "not seen within 8 s: linked to 1 Zenoh peer(s) but none is the slave" in launcher.log("linked")


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--tls-ca", "/nonexistent/ca.pem"], "argument --tls-ca: cannot read /nonexistent/ca.pem: No such file"),
        (["--tls-cert", "{certs}/ca.key", "--tls-key", "{certs}/ca.key"], "--tls-cert: {certs}/ca.key holds no"),
        (["--tls-cert", "{certs}/master.pem", "--tls-key", "{certs}/master.pem"], "--tls-key: {certs}/master.pem"),
        (["--tls-cert", "{certs}/master.pem"], "--tls-cert and --tls-key go together"),
        (["--tls-cert", "{certs}/master.pem", "--tls-key", "{certs}/slave.key"], "key values mismatch"),
        (["--tls-ca", "{certs}/bad.pem"], "--tls-ca: {certs}/bad.pem is not a usable CA certificate"),
        (["--tls-ca", "{certs}/ca.pem", "--mtls"], "--mtls needs --tls-ca, --tls-cert and --tls-key"),
        (["--connect", "tls/127.0.0.1:9"], "--connect tls/127.0.0.1:9 needs --tls-ca"),
        (["--user", "alice"], "--password-file (or $TELEOP_ZENOH_PASSWORD) is missing"),
        (["--user", "alice", "--password-file", "/nonexistent"], "--password-file: cannot read /nonexistent"),
        (["--user-dictionary", "{certs}"], "--user-dictionary: cannot read"),
        (["--peer-user", "bob"], "--peer-user needs --user-dictionary"),
    ],
)
def test_bad_security_options_are_one_line_and_exit_2(capsys, certs, args, match):
    args = [a.format(certs=certs) for a in args]
    with pytest.raises(SystemExit) as exc:
        parse_options("master", args)
    assert exc.value.code == 2
    out = capsys.readouterr().err.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("master-station: error: ") and match.format(certs=certs) in out[0], out


def test_the_station_command_exits_2_on_a_key_it_cannot_read(launcher, tmp_path: Path, certs: Path) -> None:
    key = certs  # a directory: unreadable as a file, even for root (who can read a chmod 0 file)
    p = launcher.start(
        "bad", "slave_station", "--tls-ca", str(certs / "ca.pem"), "--tls-cert", str(certs / "slave.pem"),
        "--tls-key", str(key), "--listen", "tls/127.0.0.1:9", "--out", str(tmp_path / "o"),
    )  # fmt: skip
    assert p.wait(60) == 2
    out = launcher.log("bad").strip().splitlines()
    assert len(out) == 1 and f"--tls-key: cannot read {key}: Is a directory" in out[0], out


def test_check_peer_controller_names_both_schemes():
    check_peer_controller("wave", "slave", scheme_id("wave"))
    with pytest.raises(PeerMismatch, match=r"the slave runs controller 'pp', this station runs 'wave'"):
        check_peer_controller("wave", "slave", scheme_id("pp"))
    with pytest.raises(PeerMismatch, match=r"a scheme not installed here \(id 0x00000000\)"):
        check_peer_controller("paper", "master", 0)


def test_stations_with_different_controllers_refuse_each_other(launcher, tmp_path):
    port = launcher.free_port()
    common = ["--prefix", f"test/{port}", "--duration", "20"]
    slave = launcher.start(
        "slave", "slave_station", "--listen", f"tcp/127.0.0.1:{port}", "--controller", "pp",
        "--out", str(tmp_path / "s"), *common,
    )  # fmt: skip
    master = launcher.start(
        "master", "master_station", "--connect", f"tcp/127.0.0.1:{port}", "--controller", "wave",
        "--out", str(tmp_path / "m"), *common,
    )  # fmt: skip
    assert master.wait(30) == 6, launcher.log("master")
    assert slave.wait(30) == 6, launcher.log("slave")
    assert "the slave runs controller 'pp', this station runs 'wave'" in launcher.log("master")
    assert "the master runs controller 'wave', this station runs 'pp'" in launcher.log("slave")
    summary = json.loads((tmp_path / "m" / "master_summary.json").read_text())
    assert summary["exit_code"] == 6 and "peer_mismatch" in summary
    assert summary["drive"]["faults"] == 0


def test_the_control_thread_asks_for_sched_fifo_50_unless_told_otherwise(capsys):
    assert parse_options("master", [])[0].rt_priority == 50
    assert parse_options("slave", ["--rt-priority", "0"])[0].rt_priority == 0
    with pytest.raises(SystemExit) as exc:
        parse_options("slave", ["--rt-priority", "100"])
    assert exc.value.code == 2 and "--rt-priority: must be in 0..99, got 100" in capsys.readouterr().err


def test_the_steady_lag_margin_is_a_millisecond_of_periods_unless_told_otherwise(capsys):
    assert parse_options("master", [])[0].steady_lag_margin is None  # SteadyLag's default_margin
    assert parse_options("master", ["--steady-lag-margin", "3"])[0].steady_lag_margin == 3
    assert parse_options("slave", ["--steady-lag-margin", "0"])[0].steady_lag_margin == 0
    with pytest.raises(SystemExit) as exc:
        parse_options("slave", ["--steady-lag-margin", "-1"])
    assert exc.value.code == 2 and "--steady-lag-margin: must be in 0..100, got -1" in capsys.readouterr().err


def test_unknown_controller_option_is_one_line():
    r = subprocess.run([sys.executable, "-m", "master_station", "--controller", "pd"], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--controller" in r.stderr and "Traceback" not in r.stderr
