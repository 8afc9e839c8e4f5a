"""The offline engine: master, delay line and slave in one process, in virtual time, deterministic.

Default timing is what the real-time stations do (DESIGN.md section 3): at each control period both
drives sample their sensors (quantised as by `hil.scaling`), latch the torque computed in the
previous period (one period of actuation delay, as CiA 402 CST latches at SYNC), the controllers
run, and the worlds advance with the latched torque held. The master's state reaches the slave
exactly round(T / dt) periods later. `paper` timing is the paper's idealisation: a fine step,
exact sensors and the torque applied at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from hil.can402.client import DriveClient
from hil.can402.host import EmulatedDrive
from hil.metrics import effort_metrics, instability, tracking_metrics
from hil.scaling import DriveScaling
from hil.servo import ServoAxis
from master_station.controller import MasterController
from master_station.operator import make_profile
from master_station.world import DeviceHandWorld
from slave_station.controller import SlaveController
from slave_station.world import RobotEnvironmentWorld
from teleop.scenario import Scenario

TRACE_COLUMNS = (
    "t", "x_m", "dx_m", "f_h", "x_s", "dx_s", "f_e", "u_m", "u_s", "s_m", "s_s", "e_p", "e_f",
    "x_m_delayed", "f_h_delayed",
)  # fmt: skip


@dataclass
class SimulationResult:
    scenario: Scenario
    trace: dict[str, np.ndarray]
    metrics: dict[str, Any]


def _worlds(sc: Scenario) -> tuple[DeviceHandWorld, RobotEnvironmentWorld]:
    return (
        DeviceHandWorld(sc.master_device, sc.hand, make_profile(sc.operator)),
        RobotEnvironmentWorld(sc.slave_robot, sc.environment),
    )


def simulate(sc: Scenario, through_can: bool = False) -> SimulationResult:
    """Run one scenario to its end (or to divergence) and compute its metrics.

    through_can: instead of driving the servo axes directly, run each side through the station's
    drive client and an emulated CiA 402 drive (deterministic mode) on an in-process CAN bus: the
    same timing, with every SYNC, TPDO and RPDO really exchanged.
    """
    dt = sc.control_period_s
    steps = int(round(sc.duration_s / dt))
    delay_steps = int(round(sc.delay_ms * 1e-3 / dt))
    master_world, slave_world = _worlds(sc)
    master = MasterController(sc.master, dt)
    slave = SlaveController(sc.slave)
    rows: list[tuple[float, ...]] = []
    # master states in flight: (x_m, dx_m, f_h) indexed by the period they were sent in
    sent: list[tuple[float, float, float]] = []
    at_rest = (0.0, 0.0, 0.0)
    reason: str | None = None
    closers: list = []
    if sc.paper:
        step_master, step_slave = _paper_sides(master_world, slave_world, dt)
    elif through_can:
        step_master, step_slave = _can_sides(sc, master_world, slave_world, dt, closers)
    else:
        step_master, step_slave = _sampled_sides(sc, master_world, slave_world, dt)
    try:
        for k in range(steps):
            t = k * dt
            xm, vm, fh, um, sm = step_master(master)
            sent.append((xm, vm, fh))
            xmd, vmd, fhd = sent[k - delay_steps] if k >= delay_steps else at_rest
            xs, vs, fe, us, ss = step_slave(slave, xmd, vmd, fhd)
            rows.append((t, xm, vm, fh, xs, vs, fe, um, us, sm, ss, xmd - xs, fhd - fe, xmd, fhd))
            if not (abs(xm) < 1e3 and abs(xs) < 1e3):
                reason = "position diverged beyond 1000 m"
                break
    except (FloatingPointError, OverflowError) as exc:
        reason = str(exc)
    finally:
        for close in reversed(closers):
            close()
    trace = _columns(rows)
    metrics = compute_metrics(sc, trace, reason)
    return SimulationResult(sc, trace, metrics)


def _sampled_sides(sc: Scenario, master_world: DeviceHandWorld, slave_world: RobotEnvironmentWorld, dt: float):
    """Per-period step functions for the default timing (quantised drives, one period of actuation delay)."""
    axis_m = ServoAxis(master_world, sc.master_drive, sc.force_noise_std_n, seed=sc.seed, max_substep_s=dt)
    axis_s = ServoAxis(slave_world, sc.slave_drive, sc.force_noise_std_n, seed=sc.seed + 1, max_substep_s=dt)
    pending = [0, 0]

    def side(axis: ServoAxis, scaling: DriveScaling, index: int):
        def sense_and_latch() -> tuple[float, float, float]:
            fb = axis.sample()
            axis.latch(pending[index])
            return (
                scaling.position_m(fb.position_counts),
                scaling.velocity_mps(fb.velocity_counts),
                scaling.force_n(fb.force_counts),
            )

        def command(u: float) -> None:
            pending[index] = scaling.torque_permille(u)
            axis.advance(dt)

        return sense_and_latch, command

    sense_m, command_m = side(axis_m, sc.master_drive, 0)
    sense_s, command_s = side(axis_s, sc.slave_drive, 1)

    def step_master(ctrl: MasterController):
        x, v, f = sense_m()
        c = ctrl.step(x, v, f)
        command_m(c.u_n)
        return x, v, f, c.u_n, c.s

    def step_slave(ctrl: SlaveController, xmd: float, vmd: float, fhd: float):
        x, v, f = sense_s()
        c = ctrl.step(x, v, f, xmd, vmd, fhd)
        command_s(c.u_n)
        return x, v, f, c.u_n, c.s

    return step_master, step_slave


def _can_sides(sc: Scenario, master_world: DeviceHandWorld, slave_world: RobotEnvironmentWorld, dt: float,
               closers: list):  # fmt: skip
    """Per-period step functions through DriveClient <-> emulated drive on an inproc CAN bus."""
    sides = []
    for name, world, scaling, seed in (
        ("master", master_world, sc.master_drive, sc.seed),
        ("slave", slave_world, sc.slave_drive, sc.seed + 1),
    ):
        channel = f"engine-{name}-{id(world):x}"
        axis = ServoAxis(world, scaling, sc.force_noise_std_n, seed=seed, max_substep_s=dt)
        drive = EmulatedDrive(channel, 1, axis, interface="inproc", deterministic=True, nominal_period_s=dt)
        bus = can.Bus(channel=channel, interface="inproc")
        client = DriveClient(bus, 1, scaling, cycle_period_s=dt)
        closers.extend([drive.close, bus.shutdown, client.shutdown])
        client.setup()
        sides.append(client)
    master_client, slave_client = sides

    def step_master(ctrl: MasterController):
        fb = master_client.sync()
        c = ctrl.step(fb.position_m, fb.velocity_mps, fb.force_n)
        master_client.send_torque(c.u_n)
        return fb.position_m, fb.velocity_mps, fb.force_n, c.u_n, c.s

    def step_slave(ctrl: SlaveController, xmd: float, vmd: float, fhd: float):
        fb = slave_client.sync()
        c = ctrl.step(fb.position_m, fb.velocity_mps, fb.force_n, xmd, vmd, fhd)
        slave_client.send_torque(c.u_n)
        return fb.position_m, fb.velocity_mps, fb.force_n, c.u_n, c.s

    return step_master, step_slave


def _paper_sides(master_world: DeviceHandWorld, slave_world: RobotEnvironmentWorld, dt: float):
    """Per-step functions for the paper's timing: exact sensors, torque applied at once."""

    def step_master(ctrl: MasterController):
        s = master_world.sense()
        c = ctrl.step(s.position_m, s.velocity_mps, s.force_n)
        master_world.advance(c.u_n, dt)
        return s.position_m, s.velocity_mps, s.force_n, c.u_n, c.s

    def step_slave(ctrl: SlaveController, xmd: float, vmd: float, fhd: float):
        s = slave_world.sense()
        c = ctrl.step(s.position_m, s.velocity_mps, s.force_n, xmd, vmd, fhd)
        slave_world.advance(c.u_n, dt)
        return s.position_m, s.velocity_mps, s.force_n, c.u_n, c.s

    return step_master, step_slave


def _columns(rows: list[tuple[float, ...]]) -> dict[str, np.ndarray]:
    matrix = np.asarray(rows, dtype=np.float64).reshape(-1, len(TRACE_COLUMNS))
    return {name: matrix[:, i] for i, name in enumerate(TRACE_COLUMNS)}


def compute_metrics(sc: Scenario, trace: dict[str, np.ndarray], reason: str | None) -> dict[str, Any]:
    """metrics.json of an offline run."""
    rate = 1.0 / sc.control_period_s
    reason = reason or instability({k: v for k, v in trace.items() if k != "t"})
    if reason is None and trace["t"].size < int(round(sc.duration_s * rate)):
        reason = "run ended early"
    metrics: dict[str, Any] = {
        "delay_ms": sc.delay_ms,
        "duration_s": sc.duration_s,
        "control_rate_hz": rate,
        "warmup_s": sc.warmup_s,
        "timing": "paper" if sc.paper else "sampled",
        "seed": sc.seed,
    }
    metrics.update(tracking_metrics(trace["t"], trace["e_p"], trace["e_f"], sc.delay_ms * 1e-3 + sc.warmup_s))
    metrics.update(effort_metrics("master", trace["u_m"], rate))
    metrics.update(effort_metrics("slave", trace["u_s"], rate))
    metrics["stable"] = reason is None and all(
        math.isfinite(v) for v in metrics.values() if isinstance(v, float)
    )
    if not metrics["stable"]:
        metrics["unstable_reason"] = reason or "non-finite metric"
    return metrics
