"""Communication loss: consumer heartbeat and RPDO deadline -> EMCY -> 0x6007 reaction; recovery.

The drive is deterministic, so its timeouts are counted in SYNC periods (1 ms), not wall time.
"""

from __future__ import annotations

import time

import pytest

from hil.can402.protocol import NMT_ID, SW_FOLLOWING, EmcyCode, NmtCommand, State402


def _client(rig, **kwargs):
    kwargs = {"heartbeat_period_s": 0.01, "heartbeat_timeout_s": 0.05, "rpdo_deadline_s": 0.02, **kwargs}
    c = rig.client(**kwargs)
    c.setup()
    return c


def _run(c, cycles: int, torque_n: float | None = 1.0):
    out = []
    for _ in range(cycles):
        out.append(c.sync())
        if torque_n is not None:
            c.send_torque(torque_n)
    return out


def _first(feedback, state: State402) -> int:
    return next(i for i, fb in enumerate(feedback) if fb.state == state)


def test_heartbeat_loss_faults_then_recovers(rig) -> None:
    seen = []
    c = _client(rig, on_emcy=seen.append)
    assert all(fb.state == State402.OPERATION_ENABLED for fb in _run(c, 100))
    c.produce_heartbeat = False
    fbs = _run(c, 80)
    k = _first(fbs, State402.FAULT_REACTION_ACTIVE)
    # the last heartbeat was before SYNC 90 of the first run; 50 ms is 50 SYNCs later (+/- one)
    assert 39 <= k <= 42
    assert fbs[k + 1].state == State402.FAULT
    assert all(fb.state == State402.OPERATION_ENABLED for fb in fbs[:k])
    assert all(fb.torque_n == 0.0 for fb in fbs[k + 2 :])
    assert [e.code for e in seen] == [EmcyCode.HEARTBEAT_LOSS]
    assert seen[0].register & 0x11 == 0x11  # generic + communication
    assert c.fault_count == 1
    assert rig.sdo.read(0x603F, 0, "H") == EmcyCode.HEARTBEAT_LOSS
    c.produce_heartbeat = True
    c.enable()
    assert [e.code for e in seen][-1] == EmcyCode.NO_ERROR
    fbs = _run(c, 200)
    assert all(fb.state == State402.OPERATION_ENABLED for fb in fbs)
    assert fbs[-1].torque_n == 1.0
    assert [e.code for e in seen] == [EmcyCode.HEARTBEAT_LOSS, EmcyCode.NO_ERROR]


def test_rpdo_loss_faults_then_recovers(rig) -> None:
    c = _client(rig)
    _run(c, 50)
    fbs = _run(c, 40, torque_n=None)  # the station stops sending RPDOs
    k = _first(fbs, State402.FAULT_REACTION_ACTIVE)
    assert 19 <= k <= 22  # 20 ms deadline
    assert fbs[k + 1].state == State402.FAULT
    assert [e.code for e in c.emcys] == [EmcyCode.RPDO_TIMEOUT]
    c.enable()
    fbs = _run(c, 100)
    assert all(fb.state == State402.OPERATION_ENABLED for fb in fbs)
    assert c.emcy_count == 2 and c.fault_count == 1


@pytest.mark.parametrize(
    ("option", "state"),
    [(0, State402.OPERATION_ENABLED), (2, State402.SWITCH_ON_DISABLED), (3, State402.QUICK_STOP_ACTIVE)],
)
def test_abort_connection_option(rig, option: int, state: State402) -> None:
    c = _client(rig, abort_option=option)
    _run(c, 30)
    fbs = _run(c, 40, torque_n=None)
    assert [e.code for e in c.emcys] == [EmcyCode.RPDO_TIMEOUT]
    assert fbs[-1].state == state and c.fault_count == 0
    if state == State402.SWITCH_ON_DISABLED:
        assert fbs[-1].torque_n == 0.0
    if state == State402.QUICK_STOP_ACTIVE:  # braking (0x605A = 6), no longer following the target
        assert not fbs[-1].statusword & SW_FOLLOWING
        c.enable()
        assert _run(c, 5)[-1].state == State402.OPERATION_ENABLED


def test_no_monitoring_before_first_heartbeat_or_after_shutdown(rig) -> None:
    c = _client(rig)
    rig.sdo.read(0x1000, 0, "I")
    c.shutdown()
    rig.send(0x080)
    for _ in range(100):
        rig.send(0x080)
    rig.sdo.read(0x1000, 0, "I")
    assert [m for m in rig.drain() if m.arbitration_id == 0x80 + rig.node_id] == []
    assert c.state == State402.SWITCH_ON_DISABLED


def test_client_reports_a_drive_that_stops_heartbeat_and_pdos_not_one_that_still_answers(rig) -> None:
    """The station side's heartbeat consumer: a drive silent on both counts is lost; a missing heartbeat
    alone (what a stall of the station's own process looks like) is not."""
    c = _client(rig, drive_heartbeat_s=0.01, drive_lost_after_s=0.2, feedback_timeout_s=0.05)
    _run(c, 100)
    assert not c.drive_lost and c.last_drive_heartbeat_s is not None
    rig.sdo.write(0x1017, 0, 0, "H")  # producer heartbeat off; the drive still answers SYNC
    t_end = time.monotonic() + 0.4
    while time.monotonic() < t_end:
        _run(c, 1)
        time.sleep(0.005)
    assert not c.drive_lost
    rig.send(NMT_ID, bytes([NmtCommand.ENTER_PRE_OPERATIONAL, rig.node_id]))  # no PDOs any more
    deadline = time.monotonic() + 5.0
    while not c.drive_lost and time.monotonic() < deadline:
        _run(c, 1)
    assert c.drive_lost and c.missed_in_row >= 10
    c.shutdown()  # no SDO to a lost drive: returns at once, after the zero-torque RPDO
