"""Property-based tests: random and mutated CAN frames into the emulated drive and into the drive client.

Whatever arrives, nothing raises, every frame is counted once (accepted or dropped by reason), the torque
the drive applies stays an integer within its torque limit, the client's feedback stays finite, and a
torque command on the bus is never the image of a NaN or an infinity. bench/fuzz.py runs 10,000 of each.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import struct
import threading

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.can402 import DriveClient, EmulatedDrive
from hil.can402.client import RX_OUTCOMES
from hil.can402.drive import FRAME_OUTCOMES, Cia402Drive
from hil.can402.protocol import NmtCommand, SdoAbort, State402
from hil.can402.sdo_client import MAX_UPLOAD_BYTES, SdoClient
from teleop.drive_cmd import build_axis

NODE = 5
# the COB-IDs a drive listens on (NMT, SYNC, SDO request, RPDO1-4, a consumer heartbeat) and a few others
DRIVE_IDS = [0x000, 0x080, 0x600 + NODE, 0x200 + NODE, 0x300 + NODE, 0x400 + NODE, 0x500 + NODE, 0x77F, 0x601]
# what a client listens on (TPDO1/2, SDO response, EMCY, heartbeat of its drive) and IDs nobody routes
CLIENT_IDS = [0x180 + NODE, 0x280 + NODE, 0x580 + NODE, 0x080 + NODE, 0x700 + NODE, 0x181, 0x7E5, 0x3FF]
# frames of the client's own kinds (NMT, SYNC, SDO request, RPDO1, heartbeat): never injected at the client,
# because on a shared bus they would reach the drive as well
CLIENT_TX_IDS = {0x000, 0x080, 0x600 + NODE, 0x200 + NODE, 0x77F}

_channels = itertools.count()


def frames(ids: list[int]) -> st.SearchStrategy[can.Message]:
    """Frames with COB-IDs mostly from ids, any length 0-8, random payloads; some remote, error, extended."""
    return st.builds(
        lambda cob, data, kind: can.Message(
            arbitration_id=cob if kind != "extended" else cob | 0x1000000, data=data,
            is_extended_id=kind == "extended", is_remote_frame=kind == "remote", is_error_frame=kind == "error",
            check=False,
        ),  # fmt: skip
        st.one_of(st.sampled_from(ids), st.integers(0, 0x7FF)),
        st.binary(min_size=0, max_size=8),
        st.sampled_from(["data"] * 12 + ["remote", "error", "extended"]),
    )


def mutated() -> st.SearchStrategy[can.Message]:
    """Valid-looking frames of the CST image (SDO requests, RPDO1, NMT) with bytes flipped or cut."""
    def sdo(command: int, index: int, sub: int, value: int) -> tuple[int, bytes]:
        return 0x600 + NODE, struct.pack("<BHBi", command, index, sub, value)

    base = st.sampled_from([
        (0x000, bytes([NmtCommand.START, NODE])), (0x000, bytes([NmtCommand.RESET_NODE, 0])), (0x080, b""),
        (0x200 + NODE, struct.pack("<Hh", 0x0F, 300)), (0x200 + NODE, struct.pack("<Hh", 0x02, -9)),
        sdo(0x2B, 0x6040, 0, 0x0F), sdo(0x23, 0x607D, 2, 7), sdo(0x21, 0x1008, 0, 40), sdo(0x2F, 0x1A00, 0, 9),
        sdo(0x23, 0x1400, 1, 0x205), sdo(0x2F, 0x605A, 0, 3), (0x600 + NODE, bytes([0x60]) + bytes(7)),
        (0x180 + NODE, struct.pack("<Hih", 0x0237, 1000, 5)), (0x280 + NODE, struct.pack("<ii", -5, 2**31 - 1)),
        (0x580 + NODE, struct.pack("<BHBi", 0x80, 0x6041, 0, 0x06010000)),
        (0x080 + NODE, struct.pack("<HB5x", 0x8612, 0x21)), (0x700 + NODE, b"\x05"),
    ])  # fmt: skip

    def mutate(frame: tuple[int, bytes], flips: list[tuple[int, int]], cut: int) -> can.Message:
        cob, data = frame
        buf = bytearray(data)
        for pos, value in flips:
            if buf:
                buf[pos % len(buf)] = value
        return can.Message(arbitration_id=cob, data=bytes(buf[: max(0, len(buf) - cut)]), is_extended_id=False)

    return st.builds(
        mutate, base, st.lists(st.tuples(st.integers(0, 7), st.integers(0, 255)), max_size=3), st.integers(0, 3)
    )


class _Node:
    """A Cia402Drive with no bus: frames in through handle(), out into a list."""

    def __init__(self) -> None:
        self.out: list[can.Message] = []
        self.drive = Cia402Drive(NODE, build_axis("slave"), self.out.append, deterministic=True)
        self.sdo = SdoClient(self._exchange)

    def _exchange(self, request: bytes) -> bytes:
        self.out.clear()
        self.drive.handle(can.Message(arbitration_id=0x600 + NODE, data=request, is_extended_id=False))
        return bytes(next(m.data for m in self.out if m.arbitration_id == 0x580 + NODE)).ljust(8, b"\0")

    def enable(self) -> None:
        """Operational, CST, operation enabled: the state where garbage matters most."""
        self.drive.handle(can.Message(arbitration_id=0, data=bytes([NmtCommand.START, NODE]), is_extended_id=False))
        self.sdo.write(0x6060, 0, 10, "b")
        for cw in (0x06, 0x07, 0x0F):
            self.sdo.write(0x6040, 0, cw, "H")
        assert self.drive.state == State402.OPERATION_ENABLED


def _check_drive(drive: Cia402Drive) -> None:
    axis = drive.axis
    limit = axis.scaling.max_torque_permille
    assert isinstance(axis.torque_permille, int) and -limit <= axis.torque_permille <= limit
    assert math.isfinite(axis.applied_force_n)
    s = axis.world.sense()
    assert math.isfinite(s.position_m) and math.isfinite(s.velocity_mps) and math.isfinite(s.force_n)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(frames(DRIVE_IDS), mutated()), min_size=1, max_size=60))
def test_drive_takes_any_frames(batch: list[can.Message]) -> None:
    node = _Node()
    node.enable()
    before = sum(node.drive.frame_counts.values())
    sync = can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)
    for k, msg in enumerate(batch):
        node.drive.handle(msg)  # never raises
        if k % 4 == 3:
            node.drive.handle(sync)
            _check_drive(node.drive)
        node.drive.poll()
    _check_drive(node.drive)
    counts = node.drive.frame_counts
    assert sum(counts.values()) - before == len(batch) + len(batch) // 4
    assert set(counts) == set(FRAME_OUTCOMES)


def _client_sends(msg: can.Message) -> bool:
    return msg.arbitration_id in CLIENT_TX_IDS and not msg.is_extended_id


class _ClientRig:
    """A DriveClient in operation enabled with its emulated drive on an inproc bus; an injector bus that puts
    frames on the client's side; an observer bus that sees everything (to count what the client received)."""

    def __init__(self) -> None:
        channel = f"can402-fuzz-{next(_channels)}"
        self.observer = can.Bus(channel=channel, interface="inproc", rx_queue_size=0)
        self.drive = EmulatedDrive(channel, NODE, build_axis("slave"), interface="inproc", deterministic=True)
        self.bus = can.Bus(channel=channel, interface="inproc", rx_queue_size=0)
        self.injector = can.Bus(channel=channel, interface="inproc")
        self.client = DriveClient(self.bus, NODE, self.drive.axis.scaling, feedback_timeout_s=1.0, sdo_timeout_s=2.0)
        self.client.setup()
        self.client.poll()
        self.observed = 0
        self.observe()
        self.observed = sum(self.client.rx_counts.values())  # what the client received from now on adds up

    def observe(self) -> list[can.Message]:
        """Frames since the last call, as the observer saw them; counts those the client received too."""
        out = []
        while (msg := self.observer.recv(0.0)) is not None:
            out.append(msg)
            if not _client_sends(msg):
                self.observed += 1
        return out

    def close(self) -> None:
        self.drive.close()
        for bus in (self.bus, self.injector, self.observer):
            bus.shutdown()


@pytest.fixture(scope="module")
def client_rig():
    escaped: list[threading.ExceptHookArgs] = []
    hook = threading.excepthook
    threading.excepthook = escaped.append
    rig = _ClientRig()
    yield rig
    rig.close()
    threading.excepthook = hook
    assert escaped == [], escaped
    assert rig.drive.host.handler_errors == 0


torques = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -0.0])
)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(st.lists(st.tuples(st.lists(st.one_of(frames(CLIENT_IDS), mutated()), max_size=6), torques), max_size=20))
def test_client_takes_any_frames_and_torque(client_rig: _ClientRig, cycles) -> None:
    rig, c = client_rig, client_rig.client
    limit = c.scaling.max_torque_permille
    for garbage, torque in cycles:
        for msg in garbage:
            if _client_sends(msg):
                continue
            rig.injector.send(msg)
        fb = c.sync()  # never raises
        for value in (fb.position_m, fb.velocity_mps, fb.force_n, fb.torque_n):
            assert math.isfinite(value)
        sent = c.send_torque(torque)
        assert -limit <= sent <= limit and (sent == 0 or math.isfinite(torque))
        for msg in rig.observe():
            if msg.arbitration_id == 0x200 + NODE:  # the RPDO on the bus
                command = struct.unpack_from("<h", msg.data, 2)[0]
                assert -limit <= command <= limit
        applied = rig.drive.axis.torque_permille
        assert -limit <= applied <= limit
    c.poll()
    rig.observe()
    assert sum(c.rx_counts.values()) == rig.observed
    assert set(c.rx_counts) == set(RX_OUTCOMES)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(min_size=0, max_size=8), min_size=1, max_size=12), st.sampled_from(["B", "H", "i", "I"]))
def test_sdo_client_takes_any_responses(responses: list[bytes], fmt: str) -> None:
    """A server answering garbage (short, wrong command, toggles, endless segments) ends every transfer in a
    value of the right type or an SdoAbort: never struct.error or IndexError out of DriveClient.setup()."""
    answers = itertools.cycle(responses)
    sdo = SdoClient(lambda request: next(answers))
    with contextlib.suppress(SdoAbort):
        assert isinstance(sdo.read(0x1000, 0, fmt), int)
    with contextlib.suppress(SdoAbort):
        sdo.write(0x6040, 0, 6, "H")
    with contextlib.suppress(SdoAbort):
        sdo.download(0x1008, 0, b"0123456789")  # segmented
    with contextlib.suppress(SdoAbort):
        assert len(sdo.upload(0x1008, 0)) <= MAX_UPLOAD_BYTES + 7
