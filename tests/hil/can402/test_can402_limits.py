"""Software position limit (0x607D), max motor speed (0x6080) and the quick stop (0x605A) a real drive
reacts with: EMCY, statusword bits 7 / 10 / 11, braking without a torque step, recovery.

The slave-side drive is deterministic (1 ms per SYNC); the station's DriveClient configures the limits
from its DriveScaling, the canopen package does it by SDO as any CANopen master would.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import can
import canopen
import numpy as np
import pytest

from hil.can402 import EDS_PATH, DriveClient, EmulatedDrive
from hil.can402.protocol import SW_FOLLOWING, SW_INTERNAL_LIMIT, SW_TARGET_REACHED, SW_WARNING, EmcyCode, State402
from teleop.drive_cmd import build_axis

RATED_N = 50.0  # the slave-side drive: 1 per mille = 0.05 N
SLOPE_N_PER_CYCLE = 20000 * 1e-3 * RATED_N / 1000.0  # 0x6087 default: 20000 per mille/s at 1 ms per SYNC


def _client(rig, **limits: float | int | None) -> DriveClient:
    c = DriveClient(
        rig.bus, rig.node_id, dataclasses.replace(rig.scaling, **limits),
        feedback_timeout_s=2.0, sdo_timeout_s=5.0, state_timeout_s=5.0,
    )  # fmt: skip
    rig._clients.append(c)
    c.setup()
    return c


def _run(c: DriveClient, cycles: int, torque_n: float):
    out = []
    for _ in range(cycles):
        out.append(c.sync())
        c.send_torque(torque_n)
    return out


def _first(fbs, state: State402) -> int:
    return next(i for i, fb in enumerate(fbs) if fb.state == state)


def test_client_writes_the_limits(rig) -> None:
    _client(rig, position_min_m=-0.01, position_max_m=0.02, max_velocity_mps=0.3, quick_stop_option=2)
    assert rig.sdo.read(0x607D, 1, "i") == -10_000
    assert rig.sdo.read(0x607D, 2, "i") == 20_000
    assert rig.sdo.read(0x6080, 0, "I") == 300_000
    assert rig.sdo.read(0x605A, 0, "h") == 2


def test_no_limits_configured_means_0x607D_off(rig) -> None:
    rig.sdo.write(0x607D, 2, 5, "i")  # left by an earlier user: the client clears it
    c = _client(rig)
    assert (rig.sdo.read(0x607D, 1, "i"), rig.sdo.read(0x607D, 2, "i")) == (0, 0)
    fbs = _run(c, 200, 20.0)
    assert fbs[-1].position_m > 0.01 and all(fb.state == State402.OPERATION_ENABLED for fb in fbs)
    assert c.quick_stop_count == 0 and c.emcys == type(c.emcys)() and not fbs[-1].warning


@pytest.mark.in_process_only
def test_position_limit_quick_stops_without_torque_step_then_recovers(rig) -> None:
    c = _client(rig, position_max_m=0.005)
    fbs = _run(c, 1000, 40.0)
    k = _first(fbs, State402.QUICK_STOP_ACTIVE)
    assert all(fb.state == State402.OPERATION_ENABLED for fb in fbs[:k])
    assert fbs[k - 1].position_m <= 0.005 < fbs[k].position_m  # the SYNC that sampled past the limit
    trip = fbs[k]
    assert trip.warning and trip.internal_limit and not trip.statusword & SW_FOLLOWING
    assert [e.code for e in c.emcys] == [EmcyCode.POSITION_LIMIT]
    assert c.emcys[0].register & 0x21 == 0x21  # generic + device profile
    assert c.quick_stop_count == 1 and c.warning_events == 1
    # the drive brakes (0x605A = 6: quick stop ramp, stay): torque slews at 0x6087, no step
    torque = np.array([fb.torque_n for fb in fbs])
    steps = np.abs(np.diff(torque[k - 2 :]))
    assert steps.max() <= SLOPE_N_PER_CYCLE + RATED_N / 1000.0
    assert torque[k + 100] < 0.0  # it pushes back against the motion
    stopped = fbs[-1]
    assert stopped.state == State402.QUICK_STOP_ACTIVE and stopped.statusword & SW_TARGET_REACHED
    assert abs(stopped.velocity_mps) <= 0.001
    assert max(fb.position_m for fb in fbs) < 0.05  # it stopped within a few cm of the limit
    assert all(fb.state == State402.QUICK_STOP_ACTIVE for fb in fbs[k:])  # the controlword stayed 0x0F
    # recovery: re-enable; outside the range, torque out of the range is blocked, torque back into it acts
    c.enable()
    out = _run(c, 50, 40.0)
    assert all(fb.state == State402.OPERATION_ENABLED for fb in out[1:])
    assert all(fb.torque_n == 0.0 for fb in out) and out[-1].internal_limit
    back = _run(c, 2000, -20.0)
    inside = next(i for i, fb in enumerate(back) if fb.position_m <= 0.005)
    assert back[inside].torque_n == -20.0 or back[inside - 1].torque_n == -20.0
    assert not back[inside + 1].warning and not back[inside + 1].internal_limit
    assert [e.code for e in c.emcys] == [EmcyCode.POSITION_LIMIT, EmcyCode.NO_ERROR]
    assert c.fault_count == 0


def test_velocity_limit_quick_stops_and_brakes(rig) -> None:
    c = _client(rig, max_velocity_mps=0.02)
    fbs = _run(c, 1000, 40.0)
    k = _first(fbs, State402.QUICK_STOP_ACTIVE)
    assert abs(fbs[k].velocity_mps) > 0.02 >= abs(fbs[k - 1].velocity_mps)
    assert [e.code for e in c.emcys][:1] == [EmcyCode.VELOCITY_LIMIT]
    assert fbs[k].warning and fbs[k].internal_limit
    assert abs(fbs[-1].velocity_mps) <= 0.001 and fbs[-1].statusword & SW_TARGET_REACHED
    assert not fbs[-1].warning  # below the limit again
    assert c.emcys[-1].code == EmcyCode.NO_ERROR


@pytest.mark.parametrize(("option", "final"), [(0, State402.SWITCH_ON_DISABLED), (2, State402.SWITCH_ON_DISABLED)])
def test_quick_stop_option_disable_or_ramp_then_switch_on_disabled(rig, option: int, final: State402) -> None:
    c = _client(rig, position_max_m=0.005, quick_stop_option=option)
    fbs = _run(c, 800, 40.0)
    k = next(i for i, fb in enumerate(fbs) if fb.state != State402.OPERATION_ENABLED)
    assert fbs[-1].state == final and fbs[-1].torque_n == 0.0
    if option == 0:  # disable drive function: torque off at once
        assert fbs[k].state == State402.SWITCH_ON_DISABLED and fbs[k + 1].torque_n == 0.0
    else:  # ramp to a stop in quick stop active, then switch on disabled
        assert fbs[k].state == State402.QUICK_STOP_ACTIVE
        j = _first(fbs[k:], State402.SWITCH_ON_DISABLED) + k
        assert j > k + 10 and abs(fbs[j].velocity_mps) <= 0.001
    c.enable()
    assert _run(c, 3, -1.0)[-1].state == State402.OPERATION_ENABLED


def test_torque_limit_sets_internal_limit_bit(rig) -> None:
    c = _client(rig)
    rig.sdo.write(0x6072, 0, 100, "H")  # 5 N
    fbs = _run(c, 5, 20.0)
    assert fbs[-1].torque_n == 5.0 and fbs[-1].internal_limit and not fbs[-1].warning
    assert fbs[-1].statusword & SW_INTERNAL_LIMIT and c.limit_events == 1 and c.quick_stop_count == 0


def test_non_finite_torque_never_reaches_the_bus(rig) -> None:
    c = _client(rig)
    _run(c, 5, 10.0)
    for bad in (float("nan"), float("inf"), -float("inf")):
        assert c.send_torque(bad) == 0
        assert c.sync().complete
    assert c.sync().torque_n == 0.0 and c.nonfinite_torque == 3
    assert c.send_torque(1e300) == rig.scaling.max_torque_permille  # huge but finite: saturated


_n = itertools.count()


def test_canopen_master_configures_limits_and_sees_the_quick_stop() -> None:
    """An independent CANopen master (canopen) sets 0x607D by SDO, enables CST, pushes past the limit:
    EMCY 0x8612 arrives in its EMCY consumer, the drive reports quick stop active; disable voltage and
    the usual enable sequence recover."""
    channel = f"can402-limits-canopen-{next(_n)}"
    drive = EmulatedDrive(channel, 6, build_axis("slave"))
    bus = can.Bus(channel=channel, interface="virtual")
    network = canopen.Network(bus)
    network.connect()
    node = canopen.BaseNode402(6, str(EDS_PATH))
    node.TIMEOUT_SWITCH_STATE_FINAL = node.TIMEOUT_SWITCH_STATE_SINGLE = 5.0
    node.TIMEOUT_SWITCH_OP_MODE = node.TIMEOUT_CHECK_TPDO = 2.0
    network.add_node(node)
    try:
        node.nmt.state = "PRE-OPERATIONAL"
        limit = node.sdo["Software position limit"]
        limit["Min position limit"].raw = -2000
        limit["Max position limit"].raw = 3000  # 3 mm
        assert (limit["Min position limit"].raw, limit["Max position limit"].raw) == (-2000, 3000)
        assert drive.node.od.values[(0x607D, 2)] == 3000
        node.sdo["Quick stop option code"].raw = 6
        node.setup_402_state_machine(read_pdos=True)
        rpdo = node.rpdo[1]
        rpdo["Controlword"].raw = 0
        rpdo["Target torque"].raw = 0
        rpdo.start(0.005)
        network.sync.start(0.005)
        node.nmt.state = "OPERATIONAL"
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        node.state = "OPERATION ENABLED"
        rpdo["Target torque"].raw = 600  # 30 N
        assert _wait(lambda: drive.node.state == State402.QUICK_STOP_ACTIVE)
        assert _wait(lambda: any(e.code == EmcyCode.POSITION_LIMIT for e in node.emcy.log))
        statusword = node.sdo["Statusword"].raw
        assert statusword & SW_WARNING and statusword & SW_INTERNAL_LIMIT
        assert node.sdo["Error register"].raw & 0x20
        rpdo["Target torque"].raw = -200  # back into the range once enabled again
        node.state = "SWITCH ON DISABLED"
        node.state = "OPERATION ENABLED"
        assert _wait(lambda: drive.node.od.values[(0x6064, 0)] < 3000)
        assert _wait(lambda: not node.sdo["Statusword"].raw & SW_WARNING)
        assert drive.node.state == State402.OPERATION_ENABLED
        rpdo.stop()
    finally:
        network.sync.stop()
        network.disconnect()
        bus.shutdown()
        drive.close()


def _wait(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False
