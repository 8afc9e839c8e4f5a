"""SYNC semantics: sample at SYNC, the torque sent before SYNC k acts from SYNC k; max torque."""

from __future__ import annotations

import math
import struct

import pytest

from hil.can402.protocol import NmtCommand, State402
from teleop.drive_cmd import build_axis


def test_torque_sent_before_sync_k_acts_from_sync_k(rig) -> None:
    c = rig.client()
    c.setup()
    k_step = 5
    feedback = []
    for k in range(10):
        feedback.append(c.sync())
        c.send_torque(25.0 if k + 1 == k_step else 0.0)  # sent before SYNC k_step only
    torques = [fb.torque_n for fb in feedback]
    positions = [fb.position_m for fb in feedback]
    # TPDO k reports the torque that acted up to SYNC k: the pulse shows at k_step + 1
    assert torques == [0.0] * (k_step + 1) + [25.0] + [0.0] * (10 - k_step - 2)
    assert positions[: k_step + 1] == [0.0] * (k_step + 1)
    assert positions[k_step + 1] > 0.0


def test_feedback_equals_offline_servo_axis(rig, reference_run) -> None:
    """Through CAN, cycle for cycle, the drive gives exactly what a ServoAxis driven offline gives."""
    c = rig.client()
    c.setup()
    commands = [40.0 * math.sin(0.05 * k) + (60.0 if 100 <= k < 130 else 0.0) for k in range(300)]
    got = []
    for u in commands:
        fb = c.sync()
        got.append((fb.position_m, fb.velocity_mps, fb.torque_n, fb.force_n))
        c.send_torque(u)
    expected = reference_run(build_axis("slave"), commands, 1e-3)
    sc = rig.scaling
    assert got == [
        (
            sc.position_m(r.position_counts),
            sc.velocity_mps(r.velocity_counts),
            sc.torque_n(r.torque_permille),
            sc.force_n(r.force_counts),
        )
        for r in expected
    ]
    assert c.missed_feedback == 0 and c.emcy_count == 0


def test_max_torque_enforced(rig) -> None:
    n = rig.node_id
    c = rig.client()
    c.setup()
    rig.sdo.write(0x6072, 0, 500, "H")
    c.sync()
    rig.send(0x200 + n, struct.pack("<Hh", 0x0F, 30000))  # far beyond 0x6072 (and the motor)
    c.sync()
    fb = c.sync()
    assert fb.torque_n == rig.scaling.torque_n(500)
    assert fb.statusword & 0x0800  # internal limit active
    c.send_torque(-2.0)
    c.sync()
    fb = c.sync()
    assert fb.torque_n == -2.0 and not fb.statusword & 0x0800


def test_torque_only_in_operation_enabled(rig) -> None:
    n = rig.node_id
    rig.send(0x000, bytes([NmtCommand.START, n]))
    rig.sdo.write(0x6060, 0, 10, "b")
    for cw in (0x06, 0x07):  # switched on, not enabled
        rig.sdo.write(0x6040, 0, cw, "H")
    for _ in range(3):
        rig.send(0x200 + n, struct.pack("<Hh", 0x07, 800))
        rig.send(0x080)
        _, position, torque = struct.unpack("<Hih", rig.expect(0x180 + n).data)
        assert (position, torque) == (0, 0)
    rig.sdo.write(0x6060, 0, 0, "b")  # no mode: enabled, but no torque either
    for _ in range(3):
        rig.send(0x200 + n, struct.pack("<Hh", 0x0F, 800))
        rig.send(0x080)
        statusword, position, torque = struct.unpack("<Hih", rig.expect(0x180 + n).data)
        assert (position, torque) == (0, 0)
    assert statusword & 0x6F == 0x27 and not statusword & 0x1000  # enabled, not following
    rig.sdo.write(0x6060, 0, 10, "b")
    for _ in range(2):
        rig.send(0x080)
        statusword, position, torque = struct.unpack("<Hih", rig.expect(0x180 + n).data)
    assert torque == 800 and position > 0 and statusword & 0x1000


def test_state_reported_each_cycle(rig) -> None:
    c = rig.client()
    c.setup()
    assert c.sync().state == State402.OPERATION_ENABLED


@pytest.mark.in_process_only
def test_deterministic_world_steps_are_exactly_the_period(rig) -> None:
    steps: list[float] = []
    world = rig.drive.axis.world
    original = world.advance
    world.advance = lambda force, dt: (steps.append(dt), original(force, dt))  # type: ignore[method-assign]
    c = rig.client()
    c.setup()
    for _ in range(50):
        c.sync()
        c.send_torque(3.0)
    assert len(steps) == 49 and set(steps) == {1e-3}
