"""SDO server: expedited and segmented transfers, and the abort codes a drive gives."""

from __future__ import annotations

import struct

import pytest

from hil.can402.protocol import NmtCommand, SdoAbort, SdoAbortCode

A = SdoAbortCode


def test_expedited_reads(rig) -> None:
    assert rig.sdo.read(0x1000, 0, "I") == 0x00020192
    assert rig.sdo.read(0x1018, 0, "B") == 4
    assert rig.sdo.read(0x1018, 2, "I") == 0x402
    assert rig.sdo.read(0x1014, 0, "I") == 0x80 + rig.node_id  # $NODEID resolved
    assert rig.sdo.read(0x6076, 0, "I") == round(rig.scaling.rated_force_n * 1000)
    assert rig.sdo.read(0x6502, 0, "I") == 0x200  # CST only


def test_segmented_upload_of_a_string(rig) -> None:
    assert rig.sdo.upload(0x1008, 0) == b"teleop-hil emulated CiA 402 linear servo drive"
    assert rig.sdo.upload(0x100A, 0) == b"0.1.0"


def test_expedited_write_read_back(rig) -> None:
    rig.sdo.write(0x6072, 0, 1234, "H")
    assert rig.sdo.read(0x6072, 0, "H") == 1234
    rig.sdo.write(0x1017, 0, 250, "H")
    assert rig.sdo.read(0x1017, 0, "H") == 250
    rig.sdo.write(0x6060, 0, 10, "b")
    assert rig.sdo.read(0x6061, 0, "b") == 10  # the mode display follows


def test_segmented_download(rig) -> None:
    """A 4-byte value sent as a segmented download (as some masters do) is accepted."""
    n = rig.node_id
    r = rig.sdo_exchange(struct.pack("<BHBI", 0x21, 0x1006, 0, 4))
    assert r[0] == 0x60
    r = rig.sdo_exchange(bytes([0x00 | (3 << 1) | 1]) + struct.pack("<I", 1000) + bytes(3))
    assert r[0] == 0x20
    assert rig.sdo.read(0x1006, 0, "I") == 1000
    assert n == rig.node_id


def _abort(rig, fn, *args) -> int:
    with pytest.raises(SdoAbort) as info:
        fn(*args)
    return info.value.code


@pytest.mark.parametrize(
    ("op", "args", "code"),
    [
        ("read", (0x5555, 0, "I"), A.NO_OBJECT),
        ("read", (0x1018, 9, "I"), A.NO_SUBINDEX),
        ("write", (0x6041, 0, 6, "H"), A.READ_ONLY),  # statusword
        ("write", (0x1000, 0, 0, "I"), A.READ_ONLY),
        ("write", (0x6040, 0, 6, "I"), A.LENGTH_HIGH),  # 4 bytes into a U16
        ("write", (0x1006, 0, 6, "H"), A.LENGTH_LOW),  # 2 bytes into a U32
        ("write", (0x6007, 0, 7, "h"), A.VALUE_HIGH),  # abort connection option 0..3
        ("write", (0x6007, 0, -1, "h"), A.VALUE_LOW),
        ("write", (0x6060, 0, 8, "b"), A.VALUE_INVALID),  # CSP: not supported
        ("write", (0x6060, 0, 4, "b"), A.VALUE_INVALID),  # profile torque: not supported
        ("write", (0x1600, 0, 9, "B"), A.VALUE_HIGH),
        ("write", (0x5555, 0, 0, "B"), A.NO_OBJECT),
    ],
)
def test_aborts(rig, op: str, args: tuple, code: int) -> None:
    assert _abort(rig, getattr(rig.sdo, op), *args) == code


def test_abort_carries_index_and_subindex(rig) -> None:
    r = rig.sdo_exchange(struct.pack("<BHB4x", 0x40, 0x1018, 7))
    assert r == struct.pack("<BHBI", 0x80, 0x1018, 7, A.NO_SUBINDEX)


def test_segmented_download_too_long_for_a_numeric_object(rig) -> None:
    assert _abort(rig, rig.sdo.download, 0x1006, 0, b"12345") == A.LENGTH_HIGH


def test_block_transfer_refused(rig) -> None:
    r = rig.sdo_exchange(struct.pack("<BHB4x", 0xA0, 0x1008, 0))  # block upload initiate
    assert r[0] == 0x80 and struct.unpack_from("<I", r, 4)[0] == A.COMMAND_SPECIFIER


def test_toggle_bit_error(rig) -> None:
    r = rig.sdo_exchange(struct.pack("<BHB4x", 0x40, 0x1008, 0))
    assert r[0] == 0x41
    r = rig.sdo_exchange(bytes([0x70]) + bytes(7))  # toggle 1 first: wrong
    assert r[0] == 0x80 and struct.unpack_from("<I", r, 4)[0] == A.TOGGLE_BIT


def test_refused_write_leaves_value(rig) -> None:
    before = rig.sdo.read(0x6007, 0, "h")
    _abort(rig, rig.sdo.write, 0x6007, 0, 9, "h")
    assert rig.sdo.read(0x6007, 0, "h") == before


def test_no_sdo_in_stopped(rig) -> None:
    n = rig.node_id
    rig.send(0x000, bytes([NmtCommand.STOP, n]))
    rig.send(0x600 + n, struct.pack("<BHB4x", 0x40, 0x1000, 0))
    rig.send(0x000, bytes([NmtCommand.ENTER_PRE_OPERATIONAL, n]))
    assert rig.sdo.read(0x1000, 0, "I") == 0x00020192  # the only answer is to the second request
    assert not [m for m in rig.drain() if m.arbitration_id == 0x580 + n]


def test_sdo_and_pdo_read_the_same_values(rig) -> None:
    n = rig.node_id
    c = rig.client()
    c.setup()
    for _ in range(20):
        c.sync()
        c.send_torque(20.0)
    fb = c.sync()
    assert rig.sdo.read(0x6064, 0, "i") == rig.scaling.position_counts(fb.position_m) != 0
    assert rig.sdo.read(0x606C, 0, "i") == rig.scaling.velocity_counts(fb.velocity_mps)
    assert rig.sdo.read(0x6077, 0, "h") == rig.scaling.torque_permille(fb.torque_n)
    assert rig.sdo.read(0x2401, 0, "i") == rig.scaling.force_counts(fb.force_n)
    assert rig.sdo.read(0x6041, 0, "H") == fb.statusword
    assert n == rig.node_id
