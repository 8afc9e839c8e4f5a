"""Secured Zenoh links between real sessions on loopback: TLS, mutual TLS, user/password, access control.

A refused session still opens, so every check looks at the links (`info.peers_zid()`) or at what a
subscriber received, never at the return of `zenoh.open`. Certificates come from hil.net.certs (what `teleop
certs --test-identities` writes: no openssl), made once for the module. Also the rule of secure by default
(`check_exposure`): which links outside loopback a Zenoh config secures.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from hil.net import wire
from hil.net.errors import LinkConfigError
from hil.net.link import PeerLink
from hil.net.link_security import (
    LinkSecurity,
    check_dictionary,
    check_exposure,
    is_loopback_endpoint,
    read_password,
    read_pem,
)
from hil.net.wire import MasterState, SlaveState
from hil.net.zenoh_session import make_config, open_session
from tests.hil.net.helpers import Relay, subscribed
from tests.waiting import wait_for as wait_until

ROOT = Path(__file__).resolve().parents[3]
PREFIX = "teleop/test-secure"
MASTER_STATE = wire.state_key(PREFIX, "master")
N = 200
REFUSED_WAIT_S = 30.0  # deadline for the evidence of a refusal; a passing test sees it within a second


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hil.net.certs import write_identities

    out = tmp_path_factory.mktemp("certs")
    write_identities(out, test_identities=True)
    (out / "users.txt").write_text("teleop-master:m-pass\nteleop-slave:s-pass\nteleop-intruder:i-pass\n")
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(cond: Callable[[], bool], timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def links(session: zenoh.Session) -> int:
    return len(list(session.info.peers_zid()))


def tls_server(certs: Path, name: str) -> LinkSecurity:
    """Plain TLS: our certificate for listening, the CA for checking the listener we connect to."""
    return LinkSecurity(str(certs / "ca.pem"), str(certs / f"{name}.pem"), str(certs / f"{name}.key"))


def mtls(certs: Path, name: str, peer_cn: str | None = None) -> LinkSecurity:
    return LinkSecurity(
        tls_ca=str(certs / "ca.pem"), tls_cert=str(certs / f"{name}.pem"), tls_key=str(certs / f"{name}.key"),
        mtls=True, peer_cn=peer_cn,
    )  # fmt: skip


class Sessions:
    """Sessions opened by one test, all closed at its end."""

    def __init__(self) -> None:
        self.opened: list[zenoh.Session] = []
        self.links: list[PeerLink] = []
        self.relays: list[Relay] = []

    def open(self, role: str = "master", **kwargs) -> zenoh.Session:
        s = open_session(role=role, prefix=PREFIX, **kwargs)
        self.opened.append(s)
        return s

    def link(self, session: zenoh.Session, role: str) -> PeerLink:
        lk = PeerLink(session, role, prefix=PREFIX)
        self.links.append(lk)
        return lk

    def relay(self, endpoint: str) -> Relay:
        """A counting relay in front of the listener at `endpoint` (proto/host:port), closed at the end."""
        host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
        r = Relay(int(port), host)
        self.relays.append(r)
        return r

    def refused(self, ep: str, **kwargs) -> zenoh.Session:
        """Open a session that connects to the listener at `ep` through a relay; return it once the relay
        saw it try (bytes both ways) and be refused (the connection closed again): no fixed sleep."""
        relay = self.relay(ep)
        s = self.open(connect=[relay.endpoint(ep.split("/", 1)[0])], **kwargs)
        wait_until(lambda: relay.refused >= 1, REFUSED_WAIT_S, f"a refused handshake through the relay to {ep}")
        return s

    def end(self, session: zenoh.Session, *seen_by: zenoh.Session) -> None:
        """Close `session` and return once none of `seen_by` lists it as a peer any more: its link ended there.
        What it sent on that link (samples, token declarations and undeclarations) came before its close, in
        order on the one link, so by then each was delivered or dropped: a positive control for a check that
        none of it arrived."""
        zid = str(session.info.zid())
        session.close()
        self.opened.remove(session)
        for s in seen_by:
            wait_until(lambda s=s: zid not in {str(z) for z in s.info.peers_zid()}, 30, f"the link of {zid} ended")

    def close(self) -> None:
        for lk in self.links:
            lk.close()
        for s in reversed(self.opened):
            s.close()
        for r in self.relays:
            r.close()


@pytest.fixture
def sessions() -> Iterator[Sessions]:
    s = Sessions()
    try:
        yield s
    finally:
        s.close()


def test_tls_link_carries_the_peer_link(certs: Path, sessions: Sessions) -> None:
    ep = f"tls/127.0.0.1:{free_port()}"
    slave = sessions.link(sessions.open("slave", listen=[ep], security=tls_server(certs, "slave")), "slave")
    master_s = sessions.open(connect=[ep], security=LinkSecurity(tls_ca=str(certs / "ca.pem")))
    master = sessions.link(master_s, "master")
    assert wait_for(lambda: slave.peer_seen and master.peer_seen and subscribed(master_s, MASTER_STATE))
    for k in range(1, 21):
        master.publish(MasterState(k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0))
        time.sleep(0.001)  # paces the sender
    assert wait_for(lambda: slave.state_inbox.accepted > 0)  # the link drops under congestion: not all 20
    assert slave.state_inbox.dropped_total == 0


def test_tls_refuses_a_listener_signed_by_another_ca(certs: Path, sessions: Sessions) -> None:
    ep = f"tls/127.0.0.1:{free_port()}"
    listener = sessions.open("slave", listen=[ep], security=tls_server(certs, "rogue"))
    client = sessions.refused(ep, security=LinkSecurity(tls_ca=str(certs / "ca.pem")))
    assert links(client) == 0 and links(listener) == 0


def test_name_check_refuses_an_address_the_certificate_does_not_name(certs: Path, sessions: Sessions) -> None:
    """The certificates name 127.0.0.1, not 127.0.0.2 (also loopback): connecting there needs the name check off."""
    ep = f"tls/127.0.0.2:{free_port()}"
    listener = sessions.open("slave", listen=[ep], security=tls_server(certs, "slave"))
    checked = sessions.refused(ep, security=LinkSecurity(tls_ca=str(certs / "ca.pem")))
    assert links(checked) == 0
    unchecked = sessions.open(connect=[ep], security=LinkSecurity(tls_ca=str(certs / "ca.pem"), verify_name=False))
    assert wait_for(lambda: links(unchecked) == 1 and links(listener) == 1)


def test_mtls_gives_no_link_without_a_valid_client_certificate(certs: Path, sessions: Sessions) -> None:
    ep = f"tls/127.0.0.1:{free_port()}"
    listener = sessions.open("slave", listen=[ep], security=mtls(certs, "slave"))
    no_cert = sessions.refused(ep, security=LinkSecurity(tls_ca=str(certs / "ca.pem")))
    other_ca = sessions.refused(ep, security=mtls(certs, "rogue"))
    assert links(no_cert) == 0 and links(other_ca) == 0 and links(listener) == 0
    good = sessions.open(connect=[ep], security=mtls(certs, "master"))
    assert wait_for(lambda: links(good) == 1 and links(listener) == 1)


def test_user_password_gives_no_link_to_a_wrong_or_missing_password(certs: Path, sessions: Sessions) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    listener = sessions.open("slave", listen=[ep], security=LinkSecurity(user_dictionary=str(certs / "users.txt")))
    wrong = sessions.refused(ep, security=LinkSecurity(user="teleop-master", password="guess"))
    unknown = sessions.refused(ep, security=LinkSecurity(user="eve", password="m-pass"))
    none = sessions.refused(ep)
    assert links(wrong) == links(unknown) == links(none) == links(listener) == 0
    relay = sessions.relay(ep)  # the counter of refusals counts none for an accepted session
    right = sessions.open(
        connect=[relay.endpoint("tcp")], security=LinkSecurity(user="teleop-master", password="m-pass")
    )
    assert wait_for(lambda: links(right) == 1 and links(listener) == 1)
    assert relay.refused == 0


class RawCounter:
    """Counts the samples a session receives on a key (its own included), split by the sender's boot_id."""

    def __init__(self, session: zenoh.Session, key: str, legit_boot: int) -> None:
        self.legit = self.other = 0
        self._legit_boot = legit_boot
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if int.from_bytes(payload[4:8], "little") == self._legit_boot:
            self.legit += 1
        else:
            self.other += 1


def intrude(session: zenoh.Session, boot_id: int) -> None:
    """Publish N well-formed master and slave states and declare both roles' liveliness tokens."""
    liveliness = session.liveliness()
    tokens = [liveliness.declare_token(wire.alive_key(PREFIX, role, boot_id)) for role in ("master", "slave")]
    pubs = [session.declare_publisher(wire.state_key(PREFIX, role)) for role in ("master", "slave")]
    for k in range(1, N + 1):
        now = time.time_ns()
        pubs[0].put(wire.encode(MasterState(0, 9.0, 0, 0, 0, 0), boot_id=boot_id, seq=k, send_time_ns=now))
        pubs[1].put(wire.encode(SlaveState(0, 9.0, 0, 0, 0, 0), boot_id=boot_id, seq=k, send_time_ns=now))
        time.sleep(0.001)  # paces the sender
    # undeclared in order after the declarations, on the same link: a subscriber that would see the tokens
    # sees their declaration first (the tokens' watch below records both)
    for p in pubs:
        p.undeclare()
    for t in tokens:
        t.undeclare()


@pytest.mark.parametrize("intruder_cert", ["intruder", "slave"])
def test_access_control_delivers_nothing_from_an_intruder(certs: Path, sessions: Sessions, intruder_cert: str) -> None:
    """mTLS + access control on both stations; an intruder with a valid certificate of another name, or
    with the slave's own certificate, connects to the listening slave and publishes both roles' states:
    0 of N arrive, its liveliness tokens are not seen, it overhears nothing, while the master's and the
    slave's samples still arrive."""
    ep = f"tls/127.0.0.1:{free_port()}"
    slave_s = sessions.open("slave", listen=[ep], security=mtls(certs, "slave", peer_cn="teleop-master"))
    slave = sessions.link(slave_s, "slave")
    master_s = sessions.open("master", connect=[ep], security=mtls(certs, "master", peer_cn="teleop-slave"))
    master = sessions.link(master_s, "master")
    assert wait_for(
        lambda: slave.peer_seen and master.peer_seen and subscribed(master_s, MASTER_STATE)
        and subscribed(slave_s, wire.state_key(PREFIX, "slave"))
    )  # fmt: skip
    at_slave = RawCounter(slave_s, wire.state_key(PREFIX, "master"), master.boot_id)
    at_master = RawCounter(master_s, wire.state_key(PREFIX, "slave"), slave.boot_id)
    tokens: set[str] = set()  # every liveliness token of either role that reaches the slave or the master
    for s in (slave_s, master_s):
        for role in ("master", "slave"):
            s.liveliness().declare_subscriber(
                wire.alive_key(PREFIX, role), lambda t: tokens.add(str(t.key_expr)), history=True
            )
    intruder = sessions.open(connect=[ep], security=mtls(certs, intruder_cert))
    assert wait_for(lambda: links(intruder) == 1), "the intruder has a valid certificate: it must get a link"
    overheard = [RawCounter(intruder, wire.state_key(PREFIX, role), 0xBAD) for role in ("master", "slave")]
    intrude(intruder, boot_id=0xBAD)
    for k in range(1, N + 1):
        master.publish(MasterState(k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0))
        slave.publish(SlaveState(k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0))
        time.sleep(0.001)  # paces the sender
    # the stations' samples arrive at each other (the same puts would have routed them to the intruder)
    assert wait_for(lambda: at_slave.legit > 0 and at_master.legit > 0), (at_slave.legit, at_master.legit)
    assert all(c.other == 0 and c.legit == N for c in overheard)  # its own samples, nothing of the stations'
    sessions.end(intruder, slave_s, master_s)  # all it sent is in, or never will be
    assert at_slave.other == 0 and at_master.other == 0
    assert wire.alive_key(PREFIX, "master", master.boot_id) in tokens  # the watch works: it sees the master's
    assert not any(t.endswith("/alive/00000bad") for t in tokens), tokens
    assert slave.state_inbox.peer_restarts == 0 and slave.peer_appeared == 1 and slave.peer_lost == 0
    assert master.state_inbox.accepted > 0


def test_access_control_by_user_name_on_the_listener(certs: Path, sessions: Sessions) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    guarded = LinkSecurity(user_dictionary=str(certs / "users.txt"), peer_user="teleop-master")
    slave_s = sessions.open("slave", listen=[ep], security=guarded)
    slave = sessions.link(slave_s, "slave")
    master_s = sessions.open(connect=[ep], security=LinkSecurity(user="teleop-master", password="m-pass"))
    master = sessions.link(master_s, "master")
    assert wait_for(lambda: slave.peer_seen and subscribed(master_s, MASTER_STATE))
    at_slave = RawCounter(slave_s, wire.state_key(PREFIX, "master"), master.boot_id)
    intruder = sessions.open(connect=[ep], security=LinkSecurity(user="teleop-intruder", password="i-pass"))
    assert wait_for(lambda: links(intruder) == 1)
    intrude(intruder, boot_id=0xBAD)
    for k in range(1, 21):
        master.publish(MasterState(k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0))
        time.sleep(0.001)  # paces the sender
    assert wait_for(lambda: at_slave.legit > 0), (at_slave.legit, at_slave.other, slave.state_inbox.counters())
    sessions.end(intruder, slave_s)  # all it sent is in, or never will be
    assert at_slave.other == 0 and slave.state_inbox.peer_restarts == 0


def test_files_are_checked_with_one_line_errors(certs: Path, tmp_path: Path) -> None:
    assert read_pem("--tls-cert", str(certs / "master.pem"), "CERTIFICATE")
    with pytest.raises(LinkConfigError, match=r"--tls-cert: cannot read .*nope.pem: No such file"):
        read_pem("--tls-cert", str(tmp_path / "nope.pem"), "CERTIFICATE")
    with pytest.raises(LinkConfigError, match=r"--tls-key: .*master.pem holds no PEM private key"):
        read_pem("--tls-key", str(certs / "master.pem"), "PRIVATE KEY")
    (tmp_path / "bin").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(LinkConfigError, match="not a text file"):
        read_pem("--tls-ca", str(tmp_path / "bin"), "CERTIFICATE")
    (tmp_path / "dict").write_text("alice:pw\nbob\n")
    with pytest.raises(LinkConfigError, match="--user-dictionary: .* line 2 is not `user:password`"):
        check_dictionary(str(tmp_path / "dict"))
    (tmp_path / "pw").write_text("")
    with pytest.raises(LinkConfigError, match="--password-file: .* is empty"):
        read_password(str(tmp_path / "pw"))
    (tmp_path / "pw").write_text("s3cret\n")
    assert read_password(str(tmp_path / "pw")) == "s3cret"


@pytest.mark.parametrize(
    ("security", "match"),
    [
        (LinkSecurity(tls_cert="c.pem"), "--tls-cert and --tls-key go together"),
        (LinkSecurity(mtls=True, tls_ca="ca.pem"), "--mtls needs"),
        (LinkSecurity(tls_ca="ca.pem", peer_cn="x"), "--peer-cn needs --mtls"),
        (LinkSecurity(peer_user="x"), "--peer-user needs --user-dictionary"),
        (LinkSecurity("ca.pem", "c", "k", user_dictionary="d", peer_user="x"), "--peer-user needs --listen"),
        (LinkSecurity(user="x"), "--password-file .* is missing"),
        (LinkSecurity(), "--connect tls/127.0.0.1:1 needs --tls-ca"),
        (LinkSecurity(tls_ca="ca.pem"), "--listen tls/127.0.0.1:2 needs --tls-cert"),
    ],
)
def test_combinations_that_cannot_work_are_refused(security: LinkSecurity, match: str) -> None:
    with pytest.raises(LinkConfigError, match=match):
        listen = [] if "needs --listen" in match else ["tls/127.0.0.1:2"]
        security.check(listen, ["tls/127.0.0.1:1"], None)


def test_a_config_file_may_supply_mtls_and_the_dictionary() -> None:
    LinkSecurity(peer_cn="teleop-master", peer_user="teleop-master").check(["tls/127.0.0.1:2"], [], "file.json5")


EXAMPLES = ROOT / "examples" / "zenoh"


@pytest.fixture
def example_dir(certs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory laid out as the examples expect: certs/ and users.txt (plus a known intruder)."""
    (tmp_path / "certs").symlink_to(certs)
    (tmp_path / "users.txt").write_text((EXAMPLES / "users.txt").read_text() + "teleop-intruder:i-pass\n")
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize(
    ("slave_file", "master_file", "intruder"),
    [
        ("tls_slave.json5", "tls_master.json5", None),
        ("mtls_acl_slave.json5", "mtls_acl_master.json5", "mtls"),
        ("usrpwd_slave.json5", "usrpwd_master.json5", "usrpwd"),
    ],
)
def test_example_configs_link_the_stations_and_keep_intruders_out(
    example_dir: Path, certs: Path, sessions: Sessions, slave_file: str, master_file: str, intruder: str | None
) -> None:
    ep = f"{'tcp' if intruder == 'usrpwd' else 'tls'}/127.0.0.1:{free_port()}"
    slave_s = sessions.open("slave", listen=[ep], config_file=EXAMPLES / slave_file)
    slave = sessions.link(slave_s, "slave")
    master_s = sessions.open(connect=[ep], config_file=EXAMPLES / master_file)
    master = sessions.link(master_s, "master")
    assert wait_for(lambda: slave.peer_seen and master.peer_seen and subscribed(master_s, MASTER_STATE))
    if intruder is not None:
        at_slave = RawCounter(slave_s, wire.state_key(PREFIX, "master"), master.boot_id)
        # a valid identity that is not the master's: a certificate of another name, a known user of another name
        bad = mtls(certs, "intruder") if intruder == "mtls" else LinkSecurity(user="teleop-intruder", password="i-pass")
        other = sessions.open(connect=[ep], security=bad)
        assert wait_for(lambda: links(other) == 1)
        intrude(other, boot_id=0xBAD)
    for k in range(1, 21):
        master.publish(MasterState(k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0))
        time.sleep(0.001)  # paces the sender
    assert wait_for(lambda: slave.state_inbox.accepted > 0)
    if intruder is not None:
        assert wait_for(lambda: at_slave.legit > 0), at_slave.legit
        sessions.end(other, slave_s)  # all it sent is in, or never will be
        assert at_slave.other == 0
    assert slave.state_inbox.peer_restarts == 0 and slave.peer_appeared == 1


@pytest.mark.parametrize(
    ("endpoint", "loopback"),
    [
        ("tcp/127.0.0.1:7447", True), ("tcp/127.8.9.10:7447", True), ("tls/[::1]:7447", True),
        ("tcp/localhost:7447", True), ("tcp/[::ffff:127.0.0.1]:7447", True), ("unixsock-stream//tmp/z.sock", True),
        ("tcp/127.0.0.1:7447#iface=lo", True), ("tcp/0.0.0.0:7447", False), ("tcp/[::]:7447", False),
        ("tls/10.0.0.2:7447", False), ("udp/192.168.1.5:7447", False), ("tcp/slave.lab:7447", False),
        ("tcp/localhost.evil.org:7447", False),
    ],
)  # fmt: skip
def test_loopback_endpoints(endpoint: str, loopback: bool) -> None:
    assert is_loopback_endpoint(endpoint) is loopback


def _exposed(certs: Path, listen=(), connect=(), **kwargs) -> list[str]:
    sec = LinkSecurity(**{k: str(certs / v) if k in ("tls_ca", "tls_cert", "tls_key", "user_dictionary") else v
                          for k, v in kwargs.items()})  # fmt: skip
    return check_exposure(make_config(listen, connect, security=sec, role="slave"), insecure=True)


MTLS_ACL = {"tls_ca": "ca.pem", "tls_cert": "slave.pem", "tls_key": "slave.key", "mtls": True,
            "peer_cn": "teleop-master"}  # fmt: skip


def test_what_secures_a_link_outside_loopback(certs: Path) -> None:
    out = "10.0.0.2:7447"
    assert _exposed(certs, listen=[f"tcp/{out}"]) == [f"tcp/{out}"]
    assert _exposed(certs, listen=["tcp/127.0.0.1:7447"], connect=["tcp/[::1]:7448"]) == []
    assert _exposed(certs, listen=[f"tls/{out}"], **MTLS_ACL) == []
    assert _exposed(certs, connect=[f"tls/{out}"], **MTLS_ACL) == []
    assert _exposed(certs, listen=[f"tcp/{out}"], **MTLS_ACL) == [f"tcp/{out}"]  # mTLS is for tls/ endpoints only
    assert _exposed(certs, listen=[f"tls/{out}"], **{**MTLS_ACL, "peer_cn": None}) == [f"tls/{out}"]
    assert _exposed(certs, listen=[f"tcp/{out}"], user_dictionary="users.txt", peer_user="teleop-master") == []
    assert _exposed(certs, listen=[f"tcp/{out}"], user_dictionary="users.txt") == [f"tcp/{out}"]
    # a connecting station cannot check its listener by password: TLS and the CA do that
    assert _exposed(certs, connect=[f"tcp/{out}"], user="teleop-master", password="m") == [f"tcp/{out}"]
    assert _exposed(certs, connect=[f"tls/{out}"], user="teleop-master", password="m", tls_ca="ca.pem") == []
    with pytest.raises(LinkConfigError, match=r"^--listen tcp/0.0.0.0:7447 is outside loopback and not secured"):
        check_exposure(make_config(["tcp/0.0.0.0:7447"]))


def test_a_connecting_session_listens_nowhere_and_a_config_file_is_checked_too(tmp_path: Path) -> None:
    """Zenoh's default would listen on tcp/[::]:0 (every interface): make_config listens only where asked."""
    assert json.loads(make_config(connect=["tcp/127.0.0.1:7447"]).get_json("listen/endpoints")) == []
    assert check_exposure(make_config(connect=["tcp/127.0.0.1:7447"])) == []
    (tmp_path / "z.json5").write_text('{ listen: { endpoints: ["tcp/0.0.0.0:7447"] } }')
    assert check_exposure(make_config(config_file=tmp_path / "z.json5"), insecure=True) == ["tcp/0.0.0.0:7447"]
    (tmp_path / "s.json5").write_text("{ scouting: { multicast: { enabled: true } } }")
    with pytest.raises(LinkConfigError, match="multicast scouting reaches the whole network"):
        check_exposure(make_config(listen=["tcp/127.0.0.1:7447"], config_file=tmp_path / "s.json5"))
