"""The inproc bus: frames reach handlers in the sender's thread and queues otherwise; the drive client
brings an emulated drive up on it exactly as on `virtual`."""

from __future__ import annotations

import threading

import can

from hil.can402.client import DriveClient
from hil.can402.host import EmulatedDrive
from hil.can402.inproc import InProcessBus
from hil.device.scaling import DriveScaling
from hil.device.servo import ServoAxis
from hil.plant.robot_environment import RobotEnvironmentWorld
from hil.plant.world import Impedance
from tests.waiting import wait_for


def test_handler_runs_in_the_senders_thread_and_replies_are_queued_before_send_returns():
    a, b, c = InProcessBus("t1"), InProcessBus("t1"), InProcessBus("t1")
    seen = []

    def handler(msg):
        seen.append((msg.arbitration_id, threading.get_ident()))
        b.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))

    b.set_handler(handler)
    try:
        a.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
        assert seen == [(0x80, threading.get_ident())]
        reply = a.recv(0)  # already there: no waiting
        assert reply is not None and reply.arbitration_id == 0x181 and reply.data == b"\x01"
        # a bus without a handler sees both frames through its queue
        assert [c.recv(0).arbitration_id, c.recv(0).arbitration_id] == [0x80, 0x181]
        assert c.recv(0.01) is None
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_a_reader_blocked_in_recv_is_woken_by_a_frame_sent_while_it_waits():
    a, b = InProcessBus("t4"), InProcessBus("t4")
    got = []
    reader = threading.Thread(target=lambda: got.append(b.recv(30.0)))
    try:
        reader.start()
        wait_for(lambda: b._waiting == 1, 10.0, "the reader waiting in recv")
        a.send(can.Message(arbitration_id=0x181, data=b"\x02", is_extended_id=False))
        reader.join(10.0)  # woken by the frame, long before its 30 s timeout
        assert not reader.is_alive()
        assert got[0] is not None and got[0].arbitration_id == 0x181 and got[0].data == b"\x02"
        assert b._waiting == 0
    finally:
        for bus in (a, b):
            bus.shutdown()
        reader.join(10.0)


def test_a_handler_set_or_cleared_later_changes_how_the_bus_takes_frames():
    a, b = InProcessBus("t5"), InProcessBus("t5")
    seen = []
    try:
        b.set_handler(seen.append)
        a.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
        assert [m.arbitration_id for m in seen] == [0x80] and b.recv(0) is None
        b.set_handler(None)  # back to its queue
        a.send(can.Message(arbitration_id=0x81, data=b"", is_extended_id=False))
        assert len(seen) == 1 and b.recv(0).arbitration_id == 0x81
        c = InProcessBus("t5")  # a bus joining later gets the frames sent after it opened
        try:
            a.send(can.Message(arbitration_id=0x82, data=b"", is_extended_id=False))
            assert c.recv(0).arbitration_id == 0x82 and b.recv(0).arbitration_id == 0x82
        finally:
            c.shutdown()
        a.send(can.Message(arbitration_id=0x83, data=b"", is_extended_id=False))  # not to the closed bus
        assert b.recv(0).arbitration_id == 0x83 and c.recv(0) is None
    finally:
        for bus in (a, b):
            bus.shutdown()


def test_opened_through_python_can_by_interface_name():
    bus = can.Bus(interface="inproc", channel="t2")
    try:
        assert isinstance(bus, InProcessBus)
    finally:
        bus.shutdown()


def test_drive_client_runs_an_emulated_drive_on_inproc():
    scaling = DriveScaling(rated_force_n=50.0)
    axis = ServoAxis(RobotEnvironmentWorld(Impedance(5.0, 1.5), Impedance(1.0, 10.0, 50.0)), scaling)
    with EmulatedDrive("t3", 1, axis, interface="inproc", deterministic=True):
        bus = can.Bus(interface="inproc", channel="t3")
        client = DriveClient(bus, 1, scaling)
        try:
            client.setup()
            client.sync()
            client.send_torque(10.0)
            positions = []
            for _ in range(50):
                fb = client.sync()
                assert fb.complete
                positions.append(fb.position_m)
                client.send_torque(10.0)
            # the torque sent before SYNC k acts from SYNC k: its effect is seen from SYNC k + 1
            assert positions[0] == 0.0 and 0.0 < positions[1] < positions[-1]
            assert client.missed_feedback == 0
        finally:
            client.shutdown()
            bus.shutdown()
