"""Interoperability: the `canopen` package as an independent master, loaded with the shipped EDS."""

from __future__ import annotations

import itertools
import time

import can
import canopen
import pytest

from hil.can402 import EDS_PATH, EmulatedDrive
from hil.can402.protocol import State402
from teleop.drive_cmd import build_axis

_n = itertools.count()


@pytest.fixture
def master():
    """A real-time emulated slave drive (node 6) and a canopen Network + BaseNode402 for it."""
    channel = f"can402-canopen-{next(_n)}"
    drive = EmulatedDrive(channel, 6, build_axis("slave"))
    bus = can.Bus(channel=channel, interface="virtual")
    network = canopen.Network(bus)
    network.connect()
    node = canopen.BaseNode402(6, str(EDS_PATH))
    # canopen's own wall-clock waits, widened for a loaded machine (they bound waits, not speed)
    node.TIMEOUT_SWITCH_STATE_FINAL = node.TIMEOUT_SWITCH_STATE_SINGLE = 5.0
    node.TIMEOUT_SWITCH_OP_MODE = node.TIMEOUT_CHECK_TPDO = 2.0
    network.add_node(node)
    try:
        yield network, node, drive
    finally:
        network.sync.stop()
        network.disconnect()
        bus.shutdown()
        drive.close()


def _wait(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def test_canopen_master_enables_cst_remaps_and_commands_torque(master) -> None:
    network, node, drive = master
    node.nmt.state = "PRE-OPERATIONAL"
    assert node.sdo["Device type"].raw == 0x00020192
    assert node.sdo["Manufacturer device name"].raw.startswith("teleop-hil")  # segmented upload
    # remap TPDO1 with the standard procedure (canopen disables, clears, maps, enables)
    node.tpdo.read()
    node.rpdo.read()
    tpdo = node.tpdo[1]
    tpdo.clear()
    tpdo.add_variable("Statusword")
    tpdo.add_variable("Position actual value")
    tpdo.add_variable("Modes of operation display")
    tpdo.trans_type = 1
    tpdo.enabled = True
    tpdo.save()
    assert drive.node.od.values[(0x1A00, 0)] == 3
    assert drive.node.od.values[(0x1A00, 3)] == 0x60610008
    node.setup_402_state_machine(read_pdos=True)
    rpdo = node.rpdo[1]  # controlword + target torque, applied at each SYNC
    rpdo["Controlword"].raw = 0
    rpdo["Target torque"].raw = 0
    rpdo.start(0.005)
    network.sync.start(0.005)
    node.nmt.state = "OPERATIONAL"
    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
    assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
    node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED"
    assert drive.node.state == State402.OPERATION_ENABLED
    start = node.tpdo[1]["Position actual value"].raw
    rpdo["Target torque"].raw = 400  # 40 % of 50 N = 20 N
    assert _wait(lambda: node.tpdo[1]["Position actual value"].raw - start > 1000)  # > 1 mm
    assert node.sdo["Torque actual value"].raw == 400
    node.state = "SWITCH ON DISABLED"
    assert drive.node.state == State402.SWITCH_ON_DISABLED
    rpdo.stop()


def test_canopen_master_sees_sdo_aborts(master) -> None:
    _, node, _ = master
    with pytest.raises(canopen.SdoAbortedError) as info:
        node.sdo["Statusword"].raw = 6
    assert info.value.code == 0x06010002
    with pytest.raises(canopen.SdoAbortedError) as info:
        node.sdo["Modes of operation"].raw = 1
    assert info.value.code == 0x06090030
    node.sdo["Max torque"].raw = 777
    assert node.sdo["Max torque"].raw == 777
