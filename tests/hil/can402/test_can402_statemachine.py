"""CiA 402 state machine: every transition, in the pure state machine and through the bus."""

from __future__ import annotations

import struct

import pytest

from hil.can402.protocol import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    EmcyCode,
    NmtCommand,
    State402,
    decode_statusword,
)
from hil.can402.statemachine import StateMachine

S = State402

# (path of controlwords from switch on disabled, expected state, last transition number)
PATHS = [
    ([CW_SHUTDOWN], S.READY_TO_SWITCH_ON, 2),
    ([CW_SHUTDOWN, CW_SWITCH_ON], S.SWITCHED_ON, 3),
    ([CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION], S.OPERATION_ENABLED, 4),
    ([CW_SHUTDOWN, CW_ENABLE_OPERATION], S.OPERATION_ENABLED, 4),
    ([CW_SHUTDOWN, CW_ENABLE_OPERATION, CW_SWITCH_ON], S.SWITCHED_ON, 5),
    ([CW_SHUTDOWN, CW_SWITCH_ON, CW_SHUTDOWN], S.READY_TO_SWITCH_ON, 6),
    ([CW_SHUTDOWN, CW_DISABLE_VOLTAGE], S.SWITCH_ON_DISABLED, 7),
    ([CW_SHUTDOWN, CW_QUICK_STOP], S.SWITCH_ON_DISABLED, 7),
    ([CW_SHUTDOWN, CW_ENABLE_OPERATION, CW_SHUTDOWN], S.READY_TO_SWITCH_ON, 8),
    ([CW_SHUTDOWN, CW_ENABLE_OPERATION, CW_DISABLE_VOLTAGE], S.SWITCH_ON_DISABLED, 9),
    ([CW_SHUTDOWN, CW_SWITCH_ON, CW_DISABLE_VOLTAGE], S.SWITCH_ON_DISABLED, 10),
    ([CW_SHUTDOWN, CW_SWITCH_ON, CW_QUICK_STOP], S.SWITCH_ON_DISABLED, 10),
    ([CW_SHUTDOWN, CW_ENABLE_OPERATION, CW_QUICK_STOP], S.QUICK_STOP_ACTIVE, 11),
    ([CW_SHUTDOWN, CW_ENABLE_OPERATION, CW_QUICK_STOP, CW_DISABLE_VOLTAGE], S.SWITCH_ON_DISABLED, 12),
    ([CW_SHUTDOWN, CW_ENABLE_OPERATION, CW_QUICK_STOP, CW_ENABLE_OPERATION], S.OPERATION_ENABLED, 16),
]


@pytest.mark.parametrize(("path", "state", "number"), PATHS)
def test_pure_transitions(path: list[int], state: State402, number: int) -> None:
    sm = StateMachine()
    assert sm.state == S.SWITCH_ON_DISABLED and sm.transitions == [1]
    for cw in path:
        sm.controlword(cw)
    assert sm.state == state
    assert sm.transitions[-1] == number
    assert decode_statusword(sm.statusword_bits) == state


def test_pure_fault_transitions_and_reset_edge() -> None:
    sm = StateMachine()
    sm.controlword(CW_SHUTDOWN)
    sm.fault()
    assert sm.state == S.FAULT_REACTION_ACTIVE and sm.transitions[-1] == 13
    sm.controlword(CW_ENABLE_OPERATION)  # ignored during the fault reaction
    sm.fault_reaction_done()
    assert sm.state == S.FAULT and sm.transitions[-1] == 14
    sm.controlword(CW_FAULT_RESET | CW_SHUTDOWN)  # edge, but the command part is not applied
    assert sm.state == S.SWITCH_ON_DISABLED and sm.transitions[-1] == 15
    sm.fault()
    sm.fault_reaction_done()
    sm.controlword(CW_FAULT_RESET)  # bit 7 still high: no rising edge
    assert sm.state == S.FAULT
    sm.controlword(0)
    sm.controlword(CW_FAULT_RESET)
    assert sm.state == S.SWITCH_ON_DISABLED


def test_pure_quick_stop_option_leaving_quick_stop() -> None:
    """0x605A = 0 (disable drive function): 12 follows 11 at once; 1-4: 12 when the drive has stopped."""
    sm = StateMachine()
    for cw in (CW_SHUTDOWN, CW_ENABLE_OPERATION):
        sm.controlword(cw, quick_stop_option=0)
    sm.controlword(CW_QUICK_STOP, quick_stop_option=0)
    assert sm.state == S.SWITCH_ON_DISABLED and sm.transitions[-2:] == [11, 12]
    sm = StateMachine()
    for cw in (CW_SHUTDOWN, CW_ENABLE_OPERATION, CW_QUICK_STOP):
        sm.controlword(cw, quick_stop_option=2)
    assert sm.state == S.QUICK_STOP_ACTIVE
    sm.controlword(CW_ENABLE_OPERATION, quick_stop_option=2)  # 1-4 do not return to operation enabled
    assert sm.state == S.QUICK_STOP_ACTIVE
    sm.quick_stop_done(2)
    assert sm.state == S.SWITCH_ON_DISABLED and sm.transitions[-2:] == [11, 12]


def test_pure_internal_quick_stop_needs_a_new_enable_operation() -> None:
    """A quick stop the drive started itself (limit, 0x6007) is not ended by a controlword that stays at
    enable operation; a new enable operation command (after another command) ends it (16)."""
    sm = StateMachine()
    for cw in (CW_SHUTDOWN, CW_ENABLE_OPERATION):
        sm.controlword(cw)
    sm.quick_stop(6)
    sm.controlword(CW_ENABLE_OPERATION)
    assert sm.state == S.QUICK_STOP_ACTIVE
    sm.controlword(CW_QUICK_STOP)
    sm.controlword(CW_ENABLE_OPERATION)
    assert sm.state == S.OPERATION_ENABLED and sm.transitions[-1] == 16


def test_pure_commands_not_allowed_leave_state() -> None:
    sm = StateMachine()
    for cw in (CW_SWITCH_ON, CW_ENABLE_OPERATION, CW_QUICK_STOP, CW_DISABLE_VOLTAGE):
        sm.controlword(cw)
        assert sm.state == S.SWITCH_ON_DISABLED


def _cw(rig, value: int) -> State402 | None:
    rig.sdo.write(0x6040, 0, value, "H")
    return decode_statusword(rig.sdo.read(0x6041, 0, "H"))


@pytest.mark.parametrize(("path", "state", "number"), PATHS)
def test_transitions_over_sdo(rig, path: list[int], state: State402, number: int) -> None:
    assert decode_statusword(rig.sdo.read(0x6041, 0, "H")) == S.SWITCH_ON_DISABLED
    for cw in path:
        got = _cw(rig, cw)
    assert got == state
    if rig.drive is not None:
        assert rig.drive.sm.transitions[-1] == number


def test_transitions_over_rpdo_at_sync(rig) -> None:
    """Controlwords in RPDO1 act at the next SYNC; the TPDO of that SYNC reports the new state."""
    n = rig.node_id
    rig.send(0x000, bytes([NmtCommand.START, n]))
    rig.sdo.write(0x6060, 0, 10, "b")
    for cw, expected in [
        (CW_SHUTDOWN, S.READY_TO_SWITCH_ON),
        (CW_SWITCH_ON, S.SWITCHED_ON),
        (CW_ENABLE_OPERATION, S.OPERATION_ENABLED),
        (CW_QUICK_STOP, S.QUICK_STOP_ACTIVE),
        (CW_ENABLE_OPERATION, S.OPERATION_ENABLED),
        (CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    ]:
        rig.send(0x200 + n, struct.pack("<Hh", cw, 0))
        before = decode_statusword(rig.sdo.read(0x6041, 0, "H"))
        assert before != expected  # not applied before the SYNC
        rig.send(0x080)
        statusword = struct.unpack_from("<H", rig.expect(0x180 + n).data)[0]
        assert decode_statusword(statusword) == expected


def test_fault_reaction_fault_and_reset_over_the_bus(rig) -> None:
    """13, 14, 15: reset communication in operation enabled with 0x6007 = 1 faults the drive."""
    n = rig.node_id
    for cw in (CW_SHUTDOWN, CW_ENABLE_OPERATION):
        _cw(rig, cw)
    rig.send(0x000, bytes([NmtCommand.RESET_COMMUNICATION, n]))
    rig.expect(0x700 + n)  # boot-up
    assert decode_statusword(rig.sdo.read(0x6041, 0, "H")) == S.FAULT_REACTION_ACTIVE
    assert rig.sdo.read(0x603F, 0, "H") == EmcyCode.COMMUNICATION
    rig.send(0x080)  # the fault reaction completes within a SYNC period
    rig.send(0x080)
    rig.sdo.read(0x1000, 0, "I")
    assert decode_statusword(rig.sdo.read(0x6041, 0, "H")) == S.FAULT
    assert _cw(rig, CW_ENABLE_OPERATION) == S.FAULT  # no way out but fault reset
    rig.drain()
    assert _cw(rig, CW_FAULT_RESET) == S.SWITCH_ON_DISABLED
    emcy = rig.expect(0x080 + n)
    assert struct.unpack_from("<HB", emcy.data) == (EmcyCode.NO_ERROR, 0)
    assert rig.sdo.read(0x603F, 0, "H") == 0
    assert _cw(rig, CW_SHUTDOWN) == S.READY_TO_SWITCH_ON
