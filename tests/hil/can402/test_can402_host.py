"""Hosting drives on a bus: one Notifier for several nodes, real-time timers and physics, logging."""

from __future__ import annotations

import struct
import time

import can
import pytest

from hil.can402 import DriveClient, DriveHost, EmulatedDrive
from hil.can402.decode import describe
from hil.can402.protocol import EmcyCode, NmtCommand, SdoAbort, State402
from hil.device.servo import ServoAxis
from teleop.drive_cmd import build_axis


def test_two_nodes_behind_one_notifier() -> None:
    bus = can.Bus(channel="can402-host-two", interface="virtual")
    station = can.Bus(channel="can402-host-two", interface="virtual")
    host = DriveHost(bus)
    try:
        host.add_drive(3, build_axis("master"), deterministic=True)
        host.add_drive(4, build_axis("slave"), deterministic=True)
        with pytest.raises(ValueError):
            host.add_drive(4, build_axis("slave"))
        station.send(can.Message(arbitration_id=0, data=bytes([NmtCommand.START, 0]), is_extended_id=False))
        station.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
        want = {0x183, 0x283, 0x184, 0x284}
        got = set()
        while not want <= got and (msg := station.recv(2.0)) is not None:
            got.add(msg.arbitration_id)
        assert want <= got
    finally:
        host.close()
        bus.shutdown()
        station.shutdown()


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_traffic_logged_in_python_can_formats(tmp_path, suffix: str) -> None:
    path = tmp_path / f"trace{suffix}"
    axis = build_axis("slave")
    with EmulatedDrive("can402-host-log", 5, axis, deterministic=True, log_path=path):
        bus = can.Bus(channel="can402-host-log", interface="virtual")
        try:
            c = DriveClient(bus, 5, axis.scaling, feedback_timeout_s=2.0)
            c.setup()
            for _ in range(10):
                c.sync()
                c.send_torque(1.0)
        finally:
            bus.shutdown()
    frames = list(can.LogReader(str(path)))
    ids = [m.arbitration_id for m in frames]
    assert ids.count(0x080) == 10 and ids.count(0x185) == 10 and ids.count(0x285) == 10
    assert ids.count(0x205) == 9  # the 10th command would go out with the next SYNC
    assert ids[0] == 0x705  # boot-up first
    assert all(len(m.data) == 8 for m in frames if m.arbitration_id == 0x185)


class RecordingWorld:
    """A world that records every integration step it is asked for (and delegates it)."""

    def __init__(self, world) -> None:
        self.world = world
        self.steps: list[float] = []

    @property
    def time_s(self) -> float:
        return self.world.time_s

    def advance(self, actuator_force_n: float, dt_s: float) -> None:
        self.steps.append(dt_s)
        self.world.advance(actuator_force_n, dt_s)

    def sense(self):
        return self.world.sense()


def test_real_time_drive_advances_by_elapsed_time_in_substeps() -> None:
    base = build_axis("slave")
    world = RecordingWorld(base.world)
    axis = ServoAxis(world, base.scaling, max_substep_s=1e-3)
    with EmulatedDrive("can402-host-rt", 5, axis) as drive:
        bus = can.Bus(channel="can402-host-rt", interface="virtual")
        try:
            sync = can.Message(arbitration_id=0x80, data=b"", is_extended_id=False)
            read = can.Message(arbitration_id=0x605, data=bytes([0x40, 0, 0x10, 0, 0, 0, 0, 0]), is_extended_id=False)
            bus.send(sync)
            bus.send(read)
            assert bus.recv(2.0) is not None  # the SDO answer: the first SYNC was handled before it
            assert world.steps == []  # the world's clock starts at the first SYNC
            start = drive.node._physics_s
            time.sleep(0.03)
            bus.send(sync)
            bus.send(read)
            assert bus.recv(2.0) is not None
            elapsed = drive.node._physics_s - start
        finally:
            bus.shutdown()
    # one settle: whole substeps of 1 ms, then one step of the 10 us quanta left
    full = int(elapsed / 1e-3 + 1e-9)
    assert full >= 30 and world.steps[:full] == [1e-3] * full
    assert len(world.steps) == full + (elapsed - full * 1e-3 > 1e-9)
    assert sum(world.steps) == pytest.approx(elapsed, rel=1e-9)
    assert base.world.time_s == pytest.approx(elapsed, rel=1e-9)


def test_real_time_heartbeat_production_and_loss_without_sync(make_rig) -> None:
    rig = make_rig(deterministic=False)
    n = rig.node_id
    rig.sdo.write(0x1017, 0, 20, "H")
    assert [bytes(rig.expect(0x700 + n).data) for _ in range(3)] == [b"\x7f"] * 3
    rig.sdo.write(0x1016, 1, 0x7F << 16 | 30, "I")
    rig.sdo.write(0x6060, 0, 10, "b")
    for cw in (0x06, 0x0F):
        rig.sdo.write(0x6040, 0, cw, "H")
    rig.send(0x77F, bytes([0x05]))  # one heartbeat starts the monitoring, then silence
    emcy = rig.expect(0x80 + n)
    assert struct.unpack_from("<H", emcy.data)[0] == EmcyCode.HEARTBEAT_LOSS
    deadline = time.monotonic() + 5.0  # a deadline, not a count of reads: inproc answers at once
    while rig.sdo.read(0x6041, 0, "H") & 0x4F != 0x08:  # the fault reaction completes on its own
        assert time.monotonic() < deadline
    if rig.drive is not None:
        assert rig.drive.state == State402.FAULT


def test_logged_traffic_decodes_in_canopen_terms(tmp_path) -> None:
    path = tmp_path / "trace.blf"
    axis = build_axis("slave")
    with EmulatedDrive("can402-host-decode", 5, axis, deterministic=True, log_path=path):
        bus = can.Bus(channel="can402-host-decode", interface="virtual")
        try:
            c = DriveClient(bus, 5, axis.scaling, feedback_timeout_s=2.0)
            c.setup()
            for _ in range(3):
                c.sync()
                c.send_torque(5.0)
            with pytest.raises(SdoAbort):
                c.sdo.read(0x5555, 0, "I")
            c.shutdown()
        finally:
            bus.shutdown()
    lines = [describe(m) for m in can.LogReader(str(path))]
    assert lines[0] == "heartbeat node 5 BOOT_UP"
    assert "NMT START node 5" in lines
    assert "RPDO1 node 5 controlword 15 target_torque 100" in lines
    # 0x1237: operation enabled (0x37), remote (bit 9), following the target torque (bit 12)
    tpdo1 = "TPDO1 node 5 statusword 4663 position 0 torque 0 (OPERATION_ENABLED)"
    assert any(line.startswith(tpdo1) for line in lines)
    assert "SDO response node 5 ABORT 0x5555:00 0x06020000 NO_OBJECT" in lines
    assert lines.count("SYNC") == 3
