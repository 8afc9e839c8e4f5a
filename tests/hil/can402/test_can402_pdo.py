"""PDOs: the default CST image, remapping by the standard procedure, refused mappings."""

from __future__ import annotations

import struct

import pytest

from hil.can402.protocol import CW_ENABLE_OPERATION, CW_SHUTDOWN, NmtCommand, SdoAbort, SdoAbortCode

A = SdoAbortCode


def _start(rig) -> None:
    rig.send(0x000, bytes([NmtCommand.START, rig.node_id]))


def test_default_cst_image(rig) -> None:
    n = rig.node_id
    sdo = rig.sdo
    assert sdo.read(0x1400, 1, "I") == 0x200 + n and sdo.read(0x1400, 2, "B") == 1
    assert [sdo.read(0x1600, s, "I") for s in range(1, sdo.read(0x1600, 0, "B") + 1)] == [0x60400010, 0x60710010]
    assert [sdo.read(0x1A00, s, "I") for s in range(1, sdo.read(0x1A00, 0, "B") + 1)] == [
        0x60410010,
        0x60640020,
        0x60770010,
    ]
    assert [sdo.read(0x1A01, s, "I") for s in range(1, sdo.read(0x1A01, 0, "B") + 1)] == [0x606C0020, 0x24010020]
    for comm in (0x1401, 0x1402, 0x1403, 0x1802, 0x1803):
        assert sdo.read(comm, 1, "I") & 0x80000000  # disabled


def test_no_pdos_before_operational(rig) -> None:
    n = rig.node_id
    rig.send(0x080)
    rig.sdo.read(0x1000, 0, "I")
    _start(rig)
    rig.send(0x080)
    rig.expect(0x180 + n)
    rig.expect(0x280 + n)
    early = [m for m in rig.drain() if m.arbitration_id in (0x180 + n, 0x280 + n)]
    assert early == []  # the first SYNC (pre-operational) produced nothing


def _remap(sdo, comm: int, mapping: int, cob_id: int, entries: list[int]) -> None:
    sdo.write(comm, 1, cob_id | 0x80000000, "I")
    sdo.write(mapping, 0, 0, "B")
    for sub, e in enumerate(entries, start=1):
        sdo.write(mapping, sub, e, "I")
    sdo.write(mapping, 0, len(entries), "B")
    sdo.write(comm, 1, cob_id, "I")


def test_remap_tpdo_and_rpdo(rig) -> None:
    n = rig.node_id
    sdo = rig.sdo
    # TPDO1: statusword + mode display + error code; TPDO3 enabled with the force sensor
    _remap(sdo, 0x1800, 0x1A00, 0x180 + n, [0x60410010, 0x60610008, 0x603F0010])
    _remap(sdo, 0x1802, 0x1A02, 0x380 + n, [0x24010020])
    sdo.write(0x1802, 2, 2, "B")  # every second SYNC
    # RPDO2 (disabled by default) at a custom COB-ID: target torque then controlword
    _remap(sdo, 0x1401, 0x1601, 0x311, [0x60710010, 0x60400010])
    sdo.write(0x6060, 0, 10, "b")
    _start(rig)
    rig.send(0x311, struct.pack("<hH", 0, CW_SHUTDOWN))
    rig.send(0x080)
    t1 = rig.expect(0x180 + n)
    assert len(t1.data) == 5
    statusword, mode, error = struct.unpack("<HbH", t1.data)
    assert statusword & 0x6F == 0x21 and mode == 10 and error == 0
    rig.send(0x311, struct.pack("<hH", 0, CW_ENABLE_OPERATION))
    rig.send(0x080)
    assert struct.unpack("<HbH", rig.expect(0x180 + n).data)[0] & 0x6F == 0x27
    t3 = rig.expect(0x380 + n)  # sent at the second SYNC only
    assert len(t3.data) == 4
    rig.send(0x080)
    rig.expect(0x180 + n)
    sent = [m for m in rig.drain() if m.arbitration_id == 0x380 + n]
    assert sent == []


def _abort(fn, *args) -> int:
    with pytest.raises(SdoAbort) as info:
        fn(*args)
    return info.value.code


def test_refused_mappings(rig) -> None:
    n = rig.node_id
    sdo = rig.sdo
    assert _abort(sdo.write, 0x1A00, 0, 0, "B") == A.UNSUPPORTED_ACCESS  # PDO still valid
    assert _abort(sdo.write, 0x1A00, 1, 0x60640020, "I") == A.UNSUPPORTED_ACCESS
    assert _abort(sdo.write, 0x1800, 1, 0x190 + n, "I") == A.VALUE_INVALID  # new COB-ID while valid
    sdo.write(0x1800, 1, 0x80000180 + n, "I")
    assert _abort(sdo.write, 0x1A00, 1, 0x60640020, "I") == A.UNSUPPORTED_ACCESS  # sub0 not 0 yet
    sdo.write(0x1A00, 0, 0, "B")
    assert _abort(sdo.write, 0x1A00, 1, 0x10170010, "I") == A.NOT_MAPPABLE  # heartbeat time
    assert _abort(sdo.write, 0x1A00, 1, 0x60410020, "I") == A.NOT_MAPPABLE  # wrong length
    assert _abort(sdo.write, 0x1A00, 1, 0x55550010, "I") == A.NOT_MAPPABLE  # no such object
    for sub in (1, 2, 3):
        sdo.write(0x1A00, sub, 0x60640020, "I")
    assert _abort(sdo.write, 0x1A00, 0, 3, "B") == A.PDO_LENGTH  # 96 bits
    assert _abort(sdo.write, 0x1800, 2, 252, "B") == A.VALUE_INVALID  # RTR-only: not supported
    assert _abort(sdo.write, 0x1800, 1, 0x20000180 + n, "I") == A.VALUE_INVALID  # 29-bit
    assert _abort(sdo.write, 0x1800, 1, 0x701, "I") == A.VALUE_INVALID  # restricted COB-ID
    sdo.write(0x1401, 1, 0x80000300 + n, "I")
    sdo.write(0x1601, 0, 0, "B")
    assert _abort(sdo.write, 0x1601, 1, 0x60410010, "I") == A.NOT_MAPPABLE  # read-only in an RPDO
    assert _abort(sdo.write, 0x1601, 1, 0x10000020, "I") == A.NOT_MAPPABLE
    # a refused count leaves the PDO empty, and enabling an empty PDO is allowed
    sdo.write(0x1A00, 0, 2, "B")
    sdo.write(0x1800, 1, 0x180 + n, "I")
    _start(rig)
    rig.send(0x080)
    assert len(rig.expect(0x180 + n).data) == 8


def test_reset_communication_restores_default_mapping(rig) -> None:
    n = rig.node_id
    _remap(rig.sdo, 0x1800, 0x1A00, 0x180 + n, [0x60410010])
    rig.send(0x000, bytes([NmtCommand.RESET_COMMUNICATION, n]))
    assert rig.expect(0x700 + n).data == b"\x00"
    assert rig.sdo.read(0x1A00, 0, "B") == 3
