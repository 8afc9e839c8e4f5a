"""Malformed traffic never crashes the node: it answers as a drive would and counts what it dropped."""

from __future__ import annotations

import struct

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.can402.protocol import EmcyCode, NmtCommand, SdoAbortCode, State402


def _malformed(rig) -> int:
    return rig.sdo.read(0x2100, 1, "I")


def _emcys(rig) -> list[int]:
    n = rig.node_id
    return [struct.unpack_from("<H", m.data)[0] for m in rig.drain() if m.arbitration_id == 0x80 + n]


def _operational_enabled(rig) -> None:
    rig.send(0x000, bytes([NmtCommand.START, rig.node_id]))
    rig.sdo.write(0x6060, 0, 10, "b")
    rig.sdo.write(0x6040, 0, 0x06, "H")
    rig.sdo.write(0x6040, 0, 0x0F, "H")


def test_rpdo_length_errors(rig) -> None:
    n = rig.node_id
    _operational_enabled(rig)
    rig.drain()
    rig.send(0x200 + n, b"\x0f\x00\x10")  # 3 bytes for a 4-byte RPDO: dropped
    rig.send(0x080)
    _, _, torque = struct.unpack("<Hih", rig.expect(0x180 + n).data)
    assert torque == 0
    rig.send(0x200 + n, struct.pack("<Hh", 0x0F, 100) + b"\xff\xff")  # too long: used, signalled
    rig.send(0x080)
    rig.send(0x080)
    rig.expect(0x180 + n)
    statusword, _, torque = struct.unpack("<Hih", rig.expect(0x180 + n).data)
    assert torque == 100 and statusword & 0x6F == 0x27
    assert _emcys(rig) == [EmcyCode.PDO_LENGTH, EmcyCode.PDO_LENGTH_EXCEEDED]
    assert _malformed(rig) == 2


def test_bad_nmt_sync_and_sdo_frames(rig) -> None:
    n = rig.node_id
    rig.send(0x000, bytes([NmtCommand.START]))  # 1 byte: dropped
    rig.send(0x000, bytes([0x55, n]))  # unknown command
    rig.send(0x080, b"\x01\x02")  # SYNC with 2 bytes
    assert rig.sdo_exchange(b"\x40\x00\x10") == struct.pack("<BHBI", 0x80, 0x1000, 0, SdoAbortCode.COMMAND_SPECIFIER)
    r = rig.sdo_exchange(bytes([0xE0]) + bytes(7))  # ccs 7
    assert r[0] == 0x80 and struct.unpack_from("<I", r, 4)[0] == SdoAbortCode.COMMAND_SPECIFIER
    r = rig.sdo_exchange(bytes([0x60]) + bytes(7))  # upload segment with no transfer
    assert struct.unpack_from("<I", r, 4)[0] == SdoAbortCode.COMMAND_SPECIFIER
    r = rig.sdo_exchange(bytes([0x00]) + bytes(7))  # download segment with no transfer
    assert struct.unpack_from("<I", r, 4)[0] == SdoAbortCode.COMMAND_SPECIFIER
    assert _malformed(rig) == 7
    assert rig.sdo.read(0x2100, 3, "I") == 0  # the bad SYNC was not counted as a SYNC
    rig.send(0x080)
    assert rig.sdo.read(0x2100, 3, "I") == 1
    assert rig.sdo.read(0x6041, 0, "H") & 0x4F == 0x40  # untouched


def test_frames_for_others_are_ignored_and_counted(rig) -> None:
    n = rig.node_id
    before = rig.sdo.read(0x2100, 2, "I")
    rig.send(0x123, b"\x01")
    rig.send(0x600 + n + 1, bytes(8))  # another node's SDO
    rig.bus.send(can.Message(arbitration_id=0x600 + n, data=bytes(8), is_extended_id=True))
    rig.bus.send(can.Message(arbitration_id=0x600 + n, is_remote_frame=True, dlc=8, is_extended_id=False))
    assert rig.sdo.read(0x2100, 2, "I") - before == 4
    assert _malformed(rig) == 0
    assert [m for m in rig.drain() if m.arbitration_id == 0x580 + n] == []


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    frames=st.lists(
        st.tuples(
            st.sampled_from([0x000, 0x080, 0x085, 0x185, 0x205, 0x305, 0x585, 0x605, 0x705, 0x77F, 0x7FF]),
            st.binary(max_size=8),
        ),
        max_size=40,
    )
)
def test_fuzzed_frames_never_break_the_node(rig, frames: list[tuple[int, bytes]]) -> None:
    n = rig.node_id
    for cob, data in frames:
        rig.send(cob, data)
    rig.send(0x000, bytes([NmtCommand.RESET_NODE, 0]))
    request = struct.pack("<BHB4x", 0x40, 0x1018, 2)
    expected = struct.pack("<BHBI", 0x43, 0x1018, 2, 0x402)
    rig.send(0x600 + n, request)
    while bytes(rig.expect(0x580 + n).data) != expected:
        pass  # answers to the fuzzed requests come first
    assert rig.sdo.read(0x6041, 0, "H") & 0x4F == 0x40
    rig._backlog.clear()
    if rig.drive is not None:
        assert rig.drive.state == State402.SWITCH_ON_DISABLED
