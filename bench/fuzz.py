"""Fuzz run: N random and mutated inputs into each receive path of the system; prints JSON.

Targets (N inputs each, default 10,000):
  master_rx / slave_rx: payloads published by a real Zenoh session on loopback into a station's PeerLink
    (the slave states a master receives, the master states a slave receives); every 20 inputs the role's
    own cycle (MasterRole / SlaveRole, controller and safe hold) runs on what the link kept. Publisher
    BLOCK + reliable, so nothing is shed on the way: every payload must show up in the inbox's counters.
  drive: CAN frames from a bus into an emulated drive (real time, inproc bus, DriveHost), a SYNC after
    every 4; the drive is set up again (DriveClient.setup) every 500 inputs so garbage keeps hitting an
    operational, enabled drive.
  client: CAN frames on a DriveClient's bus (its drive's TPDOs, EMCY, heartbeat and SDO response COB-IDs,
    and others) while it runs cycles, 4 frames per cycle, with a random torque command (NaN and infinities
    included) each cycle.
Per target: inputs, accepted, dropped by reason, unaccounted (inputs not in any counter), escaped
exceptions (threading.excepthook, drive handler errors, exceptions out of the call under test),
non_finite (values that reached a controller, a torque command, the bus or the feedback), rate (inputs/s).
The valid payloads carry the station's scheme id; for master_rx / slave_rx, peer_mismatch counts the cycles
whose newest state, mutated but well formed, named another scheme: the role raised PeerMismatch, the
designed reaction (a station zeroes its torque and stops, exit code 6), so it is not an escaped exception.
Run: PYTHONPATH=. .venv/bin/python bench/fuzz.py [--n 10000] [--seed 1] [--targets master_rx,slave_rx,drive,client]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import random
import socket
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import can
import zenoh

from hil.can402 import DriveClient, DriveError, EmulatedDrive
from hil.can402.client import Feedback
from hil.can402.protocol import NmtCommand, State402
from hil.net import wire
from hil.net.link import PeerLink
from hil.net.zenoh_session import open_session
from hil.runtime.station import PeerMismatch
from master_station.config import MasterStationConfig
from master_station.station import MasterRole
from slave_station.config import SlaveStationConfig
from slave_station.station import SlaveRole
from teleop.drive_cmd import build_axis

NODE = 5
DRIVE_IDS = [0x000, 0x080, 0x600 + NODE, 0x200 + NODE, 0x300 + NODE, 0x400 + NODE, 0x500 + NODE, 0x77F]
CLIENT_IDS = [0x180 + NODE, 0x280 + NODE, 0x580 + NODE, 0x080 + NODE, 0x700 + NODE, 0x181, 0x3FF]
CLIENT_TX_IDS = {0x000, 0x080, 0x600 + NODE, 0x200 + NODE, 0x77F}  # never injected at the client
_channels = itertools.count()


class Escapes:
    """Counts exceptions that escape a thread (threading.excepthook) while active."""

    def __init__(self) -> None:
        self.count = 0
        self.first: str | None = None

    def __enter__(self) -> Escapes:
        self._hook = threading.excepthook
        threading.excepthook = self._on
        return self

    def _on(self, args: threading.ExceptHookArgs) -> None:
        self.count += 1
        self.first = self.first or f"{args.exc_type.__name__}: {args.exc_value}"

    def __exit__(self, *exc: object) -> None:
        threading.excepthook = self._hook


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


# ---- Zenoh payloads into a station's receive path ---------------------------------------------------


def _valid_payload(rng: random.Random, peer: str, boot: int, seq: int, scheme: int) -> bytes:
    body = [rng.uniform(-1.0, 1.0) for _ in range(6)]
    msg: wire.MasterState | wire.SlaveState = (
        wire.MasterState(*body, controller=scheme) if peer == "master"
        else wire.SlaveState(*body, rng.randrange(1000), 0, 0, controller=scheme)
    )  # fmt: skip
    return wire.encode(msg, boot_id=boot, seq=seq, send_time_ns=time.time_ns())


def _mutate_payload(rng: random.Random, payload: bytes) -> bytes:
    data = bytearray(payload)
    kind = rng.randrange(6)
    if kind == 0:  # flip bytes
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(len(data))] = rng.randrange(256)
    elif kind == 1:  # truncate
        del data[rng.randrange(len(data)) :]
    elif kind == 2:  # extend
        data += bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
    elif kind == 3:  # a non-finite float in the body
        offset = wire.HEADER_SIZE + 8 * rng.randrange(6)
        data[offset : offset + 8] = struct.pack("<d", rng.choice([math.nan, math.inf, -math.inf]))
    elif kind == 4:  # another message type
        data[3] = rng.choice([wire.MSG_MASTER_STATE, wire.MSG_SLAVE_STATE, wire.MSG_IMPEDANCE, 0, 255])
    else:  # random bytes of a random length
        data = bytearray(rng.randbytes(rng.randrange(120)))
    return bytes(data)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fuzz_station_rx(role_name: str, n: int, seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    role: Any = MasterRole(MasterStationConfig()) if role_name == "master" else SlaveRole(SlaveStationConfig())
    peer = "slave" if role_name == "master" else "master"
    port = _free_port()
    prefix = f"bench/fuzz/{port}"
    station_session = open_session(listen=[f"tcp/127.0.0.1:{port}"])
    fuzzer_session = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    link = PeerLink(station_session, role_name, prefix=prefix)
    pub = fuzzer_session.declare_publisher(
        wire.state_key(prefix, peer), congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )  # fmt: skip
    deadline = time.monotonic() + 20.0
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    inbox = link.state_inbox
    boots = [rng.randrange(1, 2**32)]  # the sender's incarnations, the current one last
    seq = {boots[0]: 0}
    liveliness = fuzzer_session.liveliness()
    token = liveliness.declare_token(wire.alive_key(prefix, peer, boots[0]))  # as a real peer does
    while not link._peer_boot_seen(boots[0]) and time.monotonic() < deadline:
        time.sleep(0.01)
    non_finite = controller_calls = raised = mismatches = 0
    first_error: str | None = None
    fb = Feedback(0, 0.0, 0.0, 0.0, 0.0, 0x1237, State402.OPERATION_ENABLED, True)
    t0 = time.perf_counter()
    with Escapes() as escapes:
        for k in range(n):
            if rng.random() < 0.002:  # the sender restarts: a new boot_id (and token) retires the one before
                boots.append(rng.randrange(1, 2**32))
                seq[boots[-1]] = 0
                token.undeclare()
                token = liveliness.declare_token(wire.alive_key(prefix, peer, boots[-1]))
                while not link._peer_boot_seen(boots[-1]) and time.monotonic() < deadline + 60.0:
                    time.sleep(0.001)
            boot = boots[-1] if rng.random() < 0.97 or len(boots) == 1 else rng.choice(boots[:-1])  # or a replay
            seq[boot] = max(0, seq[boot] + rng.choice([1, 1, 1, 0, -1, 5]))
            payload = _valid_payload(rng, peer, boot, seq[boot], role.scheme_id)
            if rng.random() < 0.6:
                payload = _mutate_payload(rng, payload)
            pub.put(payload)
            if k % 20 == 19:
                got = link.take()
                if got is not None and not finite(*_floats(got.msg)):
                    non_finite += 1
                try:
                    torque, row = role.cycle(k * 1e-3, fb, link, time.monotonic_ns())
                    controller_calls += 1
                    if not math.isfinite(torque):
                        non_finite += 1
                except PeerMismatch:
                    mismatches += 1
                except Exception as exc:
                    raised += 1
                    first_error = first_error or f"{type(exc).__name__}: {exc}"
        while inbox.accepted + inbox.dropped_total < n and time.monotonic() < deadline + 60.0:
            time.sleep(0.01)
        seconds = time.perf_counter() - t0
    counted = inbox.accepted + inbox.dropped_total
    link.close()
    token.undeclare()
    pub.undeclare()
    fuzzer_session.close()
    station_session.close()
    return {
        "inputs": n,
        "accepted": inbox.accepted,
        "dropped": {r: c for r, c in inbox.dropped.items() if c},
        "unaccounted": n - counted,
        "escaped_exceptions": escapes.count + raised,
        "non_finite": non_finite,
        "controller_calls": controller_calls,
        "peer_mismatch": mismatches,
        "first_exception": first_error or escapes.first,
        "seconds": round(seconds, 3),
        "rate_per_s": round(n / seconds, 1),
    }


def _floats(msg: wire.Message) -> list[float]:
    values = (getattr(msg, f.name) for f in dataclasses.fields(msg))
    return [v for v in values if isinstance(v, float)]


# ---- CAN frames into the drive and into the client --------------------------------------------------


def _random_frame(rng: random.Random, ids: list[int]) -> can.Message:
    cob = rng.choice(ids) if rng.random() < 0.7 else rng.randrange(0x800)
    kind = rng.choices(["data", "remote", "error", "extended"], [12, 1, 1, 1])[0]
    return can.Message(
        arbitration_id=cob | (0x1000000 if kind == "extended" else 0), data=rng.randbytes(rng.randrange(9)),
        is_extended_id=kind == "extended", is_remote_frame=kind == "remote", is_error_frame=kind == "error",
        check=False,
    )  # fmt: skip


def _sdo(command: int, index: int, sub: int, value: int) -> tuple[int, bytes]:
    return 0x600 + NODE, struct.pack("<BHBi", command, index, sub, value)


TEMPLATES = [
    (0x000, bytes([NmtCommand.START, NODE])), (0x000, bytes([NmtCommand.ENTER_PRE_OPERATIONAL, 0])),
    (0x000, bytes([NmtCommand.RESET_COMMUNICATION, NODE])), (0x080, b""),
    (0x200 + NODE, struct.pack("<Hh", 0x0F, 300)), (0x200 + NODE, struct.pack("<Hh", 0x02, -9)),
    _sdo(0x2B, 0x6040, 0, 0x0F), _sdo(0x23, 0x607D, 2, 7), _sdo(0x21, 0x1008, 0, 40), _sdo(0x2F, 0x1A00, 0, 9),
    _sdo(0x23, 0x1400, 1, 0x205), _sdo(0x2F, 0x605A, 0, 3), _sdo(0x23, 0x6080, 0, 10), _sdo(0x40, 0x1008, 0, 0),
    (0x600 + NODE, bytes([0x60]) + bytes(7)), (0x77F, b"\x05"),
    (0x180 + NODE, struct.pack("<Hih", 0x0237, 1000, 5)), (0x280 + NODE, struct.pack("<ii", -5, 2**31 - 1)),
    (0x580 + NODE, struct.pack("<BHBi", 0x80, 0x6041, 0, 0x06010000)),
    (0x080 + NODE, struct.pack("<HB5x", 0x8612, 0x21)), (0x700 + NODE, b"\x05"),
]  # fmt: skip


def _mutated_frame(rng: random.Random) -> can.Message:
    cob, data = rng.choice(TEMPLATES)
    buf = bytearray(data)
    for _ in range(rng.randrange(4)):
        if buf:
            buf[rng.randrange(len(buf))] = rng.randrange(256)
    cut = rng.randrange(4)
    return can.Message(arbitration_id=cob, data=bytes(buf[: max(0, len(buf) - cut)]), is_extended_id=False)


def _frame(rng: random.Random, ids: list[int]) -> can.Message:
    return _random_frame(rng, ids) if rng.random() < 0.5 else _mutated_frame(rng)


def _client(bus: can.BusABC, drive: EmulatedDrive) -> DriveClient:
    return DriveClient(bus, NODE, drive.axis.scaling, feedback_timeout_s=0.5, sdo_timeout_s=1.0, state_timeout_s=1.0)


def fuzz_drive(n: int, seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    channel = f"bench-fuzz-drive-{next(_channels)}"
    drive = EmulatedDrive(channel, NODE, build_axis("slave"), interface="inproc")
    node, axis = drive.node, drive.axis
    setup_bus = can.Bus(channel=channel, interface="inproc")
    fuzzer = can.Bus(channel=channel, interface="inproc", rx_queue_size=1)
    sync = can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)
    limit = axis.scaling.max_torque_permille
    sent = unaccounted = non_finite = setups_failed = raised = enabled_phases = 0
    t0 = time.perf_counter()
    with Escapes() as escapes:
        k = 0
        while k < n:
            try:
                _client(setup_bus, drive).setup()
                enabled_phases += 1
            except (DriveError, can.CanError):
                setups_failed += 1  # garbage left the drive in a state setup() refuses: the next phase retries
            while setup_bus.recv(0.0) is not None:
                pass
            before = sum(node.frame_counts.values())
            phase = 0
            for _ in range(min(500, n - k)):
                try:
                    fuzzer.send(_frame(rng, DRIVE_IDS))
                    phase += 1
                    k += 1
                    if k % 4 == 0:
                        fuzzer.send(sync)
                        phase += 1
                except Exception:
                    raised += 1
                if not (-limit <= axis.torque_permille <= limit) or not finite(axis.applied_force_n):
                    non_finite += 1
            sent += phase
            unaccounted += phase - (sum(node.frame_counts.values()) - before)
        seconds = time.perf_counter() - t0
    s = axis.world.sense()
    non_finite += 0 if finite(s.position_m, s.velocity_mps, s.force_n) else 1
    counts = dict(node.frame_counts)
    handler_errors = drive.host.handler_errors
    drive.close()
    setup_bus.shutdown()
    fuzzer.shutdown()
    return {
        "inputs": n,
        "syncs_sent": sent - n,
        "accepted": counts.pop("accepted"),
        "dropped": {r: c for r, c in counts.items() if c},
        "unaccounted": unaccounted,
        "escaped_exceptions": escapes.count + handler_errors + raised,
        "non_finite": non_finite,
        "enabled_phases": enabled_phases,
        "setups_refused": setups_failed,
        "seconds": round(seconds, 3),
        "rate_per_s": round(n / seconds, 1),
    }


def fuzz_client(n: int, seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    channel = f"bench-fuzz-client-{next(_channels)}"
    observer = can.Bus(channel=channel, interface="inproc", rx_queue_size=0)
    drive = EmulatedDrive(channel, NODE, build_axis("slave"), interface="inproc", deterministic=True)
    bus = can.Bus(channel=channel, interface="inproc", rx_queue_size=0)
    injector = can.Bus(channel=channel, interface="inproc", rx_queue_size=1)
    client = _client(bus, drive)
    client.setup()
    client.poll()
    own = lambda m: m.arbitration_id in CLIENT_TX_IDS and not m.is_extended_id  # noqa: E731
    while observer.recv(0.0) is not None:
        pass
    rx_before = sum(client.rx_counts.values())
    limit = client.scaling.max_torque_permille
    received = injected = non_finite = raised = cycles = nonfinite_commands = bad_rpdo = 0
    t0 = time.perf_counter()
    with Escapes() as escapes:
        while injected < n:
            for _ in range(min(4, n - injected)):
                msg = _frame(rng, CLIENT_IDS)
                if own(msg):
                    continue
                injector.send(msg)
                injected += 1
            try:
                fb = client.sync()
                if not finite(fb.position_m, fb.velocity_mps, fb.force_n, fb.torque_n):
                    non_finite += 1
                torque = rng.choice([math.nan, math.inf, -math.inf, 1e308, rng.uniform(-200, 200)])
                nonfinite_commands += not math.isfinite(torque)
                command = client.send_torque(torque)
                if not -limit <= command <= limit or (command and not math.isfinite(torque)):
                    non_finite += 1
            except Exception:
                raised += 1
            cycles += 1
            while (seen := observer.recv(0.0)) is not None:
                received += not own(seen)
                if seen.arbitration_id == 0x200 + NODE and len(seen.data) >= 4:
                    bad_rpdo += not -limit <= struct.unpack_from("<h", seen.data, 2)[0] <= limit
        client.poll()
        while (seen := observer.recv(0.0)) is not None:
            received += not own(seen)
        seconds = time.perf_counter() - t0
    counts = {k: v for k, v in client.rx_counts.items()}
    total = sum(counts.values()) - rx_before
    handler_errors = drive.host.handler_errors
    drive.close()
    for b in (bus, injector, observer):
        b.shutdown()
    accepted = sum(counts.pop(k) for k in ("tpdo", "sdo_response", "emcy", "heartbeat"))
    return {
        "inputs": n,
        "frames_received": received,
        "accepted_total": accepted,
        "dropped": {r: c for r, c in counts.items() if c},
        "unaccounted": received - total,
        "escaped_exceptions": escapes.count + handler_errors + raised,
        "non_finite": non_finite + bad_rpdo,
        "cycles": cycles,
        "nonfinite_torque_commands": nonfinite_commands,
        "sent_as_zero": client.nonfinite_torque,
        "missed_feedback": client.missed_feedback,
        "seconds": round(seconds, 3),
        "rate_per_s": round(n / seconds, 1),
    }


TARGETS: dict[str, Callable[[int, int], dict[str, Any]]] = {
    "master_rx": lambda n, seed: fuzz_station_rx("master", n, seed),
    "slave_rx": lambda n, seed: fuzz_station_rx("slave", n, seed),
    "drive": fuzz_drive,
    "client": fuzz_client,
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=10_000, help="inputs per target (10000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--targets", default=",".join(TARGETS), help="comma-separated subset of " + ", ".join(TARGETS))
    args = p.parse_args()
    out: dict[str, Any] = {"n": args.n, "seed": args.seed}
    for name in args.targets.split(","):
        out[name] = TARGETS[name](args.n, args.seed)
    out["pass"] = all(
        out[t]["unaccounted"] == 0 and out[t]["escaped_exceptions"] == 0 and out[t]["non_finite"] == 0
        for t in args.targets.split(",")
    )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
