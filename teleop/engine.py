"""The offline engine: master, delay line and slave in one process, in virtual time, deterministic.

Default timing is what the real-time stations do (DESIGN.md section 3): at each control period both
drives sample their sensors (quantised as by `hil.scaling`), latch the torque computed in the
previous period (one period of actuation delay, as CiA 402 CST latches at SYNC), the controllers
run, and the worlds advance with the latched torque held. `paper` timing is the paper's idealisation:
a fine step, exact sensors and the torque applied at once.

Two delay lines (`hil.bilateral`): the master's sample (x_m, dx_m, f_h, wave) reaches the slave
exactly d = round(T / dt) periods later, and the slave's sample (x_s, dx_s, f_e, wave) reaches the
master d periods later too (at least one: within a period the master runs before the slave). Before
that, each side sees the other at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from hil.bilateral import MASTER_AT_REST, SLAVE_AT_REST, MasterSample, SlaveSample
from hil.can402.client import DriveClient
from hil.can402.host import EmulatedDrive
from hil.metrics import effort_metrics, instability, limit_cycle, saturation_metrics, tracking_metrics
from hil.passivity import channel_energy, passivity_metrics
from hil.scaling import DriveScaling
from hil.servo import ServoAxis
from hil.unknown_env_metrics import unknown_environment_metrics
from master_station.operator import make_profile
from master_station.schemes import MasterLaw, make_master_controller
from master_station.world import DeviceHandWorld
from slave_station.env_estimator import EnvEstimator
from slave_station.schemes import SlaveLaw, make_slave_controller
from slave_station.world import RobotEnvironmentWorld
from teleop.delay_stability import linear_stability_metrics
from teleop.scenario import Scenario

ROW_COLUMNS = (
    "t", "x_m", "dx_m", "f_h", "x_s", "dx_s", "f_e", "u_m", "u_s", "s_m", "s_s", "e_p", "e_f",
    "x_m_delayed", "f_h_delayed", "x_s_delayed", "f_e_delayed",
    "target_m", "target_b", "target_k", "target_f0", "est_m", "est_b", "est_k", "est_f0",
)  # fmt: skip
# target_*: the master's target impedance (kg, N s/m, N/m, N); est_*: the slave's environment estimate
# (NaN without an estimator); passivity_j: the channel's observed energy (hil.passivity), from the others
TRACE_COLUMNS = (*ROW_COLUMNS, "passivity_j")
NO_ESTIMATE = (math.nan,) * 4


@dataclass
class SimulationResult:
    scenario: Scenario
    trace: dict[str, np.ndarray]
    metrics: dict[str, Any]


def _worlds(sc: Scenario) -> tuple[DeviceHandWorld, RobotEnvironmentWorld]:
    return (
        DeviceHandWorld(sc.master_device, sc.hand, make_profile(sc.operator)),
        RobotEnvironmentWorld(sc.slave_robot, sc.environment, wall_m=sc.wall_m),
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
    master = make_master_controller(sc, dt)
    slave = make_slave_controller(sc, dt)
    estimator = EnvEstimator(sc.estimator, sc.slave.target) if sc.estimator.enabled else None
    back_steps = max(delay_steps, 1)
    rows: list[tuple[float, ...]] = []
    sent: list[MasterSample] = []  # master -> slave, indexed by the period they were sent in
    returned: list[SlaveSample] = []  # slave -> master, likewise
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
            sd = returned[k - back_steps] if k >= back_steps else SLAVE_AT_REST
            xm, vm, fh, cm = step_master(master, sd)
            sent.append(MasterSample(xm, vm, fh, cm.wave, getattr(master, "target_model", None)))
            md = sent[k - delay_steps] if k >= delay_steps else MASTER_AT_REST
            xs, vs, fe, cs = step_slave(slave, md)
            est = None if estimator is None else estimator.step(xs, vs, fe, dt)
            returned.append(SlaveSample(xs, vs, fe, cs.wave, est))
            rows.append((
                t, xm, vm, fh, xs, vs, fe, cm.u_n, cs.u_n, cm.s, cs.s, md.x_m - xs, md.f_h - fe,
                md.x_m, md.f_h, sd.x_s, sd.f_e, *_target_of(master),
                *(NO_ESTIMATE if est is None else (est.mass_kg, est.damping_nspm, est.stiffness_npm, est.offset_n)),
            ))  # fmt: skip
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


def _target_kw(md: MasterSample) -> dict[str, Any]:
    """The adapted master target for the slave controller, only when the master sends one."""
    return {} if md.target is None else {"master_target": md.target}


def _target_of(master: MasterLaw) -> tuple[float, float, float, float]:
    """The master's target impedance and offset now (NaN for a controller that renders none)."""
    t = getattr(master, "target", None)
    if t is None:
        return NO_ESTIMATE
    return t.mass_kg, t.damping_nspm, t.stiffness_npm, master.target_offset_n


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

    def step_master(ctrl: MasterLaw, sd: SlaveSample):
        x, v, f = sense_m()
        c = ctrl.step(x, v, f, slave=sd)
        command_m(c.u_n)
        return x, v, f, c

    def step_slave(ctrl: SlaveLaw, md: MasterSample):
        x, v, f = sense_s()
        c = ctrl.step(x, v, f, md.x_m, md.dx_m, md.f_h, wave=md.wave, **_target_kw(md))
        command_s(c.u_n)
        return x, v, f, c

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

    def step_master(ctrl: MasterLaw, sd: SlaveSample):
        fb = master_client.sync()
        c = ctrl.step(fb.position_m, fb.velocity_mps, fb.force_n, slave=sd)
        master_client.send_torque(c.u_n)
        return fb.position_m, fb.velocity_mps, fb.force_n, c

    def step_slave(ctrl: SlaveLaw, md: MasterSample):
        fb = slave_client.sync()
        c = ctrl.step(
            fb.position_m, fb.velocity_mps, fb.force_n, md.x_m, md.dx_m, md.f_h, wave=md.wave, **_target_kw(md)
        )
        slave_client.send_torque(c.u_n)
        return fb.position_m, fb.velocity_mps, fb.force_n, c

    return step_master, step_slave


def _paper_sides(master_world: DeviceHandWorld, slave_world: RobotEnvironmentWorld, dt: float):
    """Per-step functions for the paper's timing: exact sensors, torque applied at once."""

    def step_master(ctrl: MasterLaw, sd: SlaveSample):
        s = master_world.sense()
        c = ctrl.step(s.position_m, s.velocity_mps, s.force_n, slave=sd)
        master_world.advance(c.u_n, dt)
        return s.position_m, s.velocity_mps, s.force_n, c

    def step_slave(ctrl: SlaveLaw, md: MasterSample):
        s = slave_world.sense()
        c = ctrl.step(
            s.position_m, s.velocity_mps, s.force_n, md.x_m, md.dx_m, md.f_h, wave=md.wave, **_target_kw(md)
        )
        slave_world.advance(c.u_n, dt)
        return s.position_m, s.velocity_mps, s.force_n, c

    return step_master, step_slave


def _columns(rows: list[tuple[float, ...]]) -> dict[str, np.ndarray]:
    matrix = np.asarray(rows, dtype=np.float64).reshape(-1, len(ROW_COLUMNS))
    trace = {name: matrix[:, i] for i, name in enumerate(ROW_COLUMNS)}
    trace["passivity_j"] = channel_energy(trace["t"], trace["f_h"], trace["dx_m"], trace["f_e"], trace["dx_s"])
    return trace


def compute_metrics(sc: Scenario, trace: dict[str, np.ndarray], reason: str | None) -> dict[str, Any]:
    """metrics.json of an offline run."""
    rate = 1.0 / sc.control_period_s
    checked = {k: v for k, v in trace.items() if k != "t" and not k.startswith(("est_", "target_"))}
    reason = reason or instability(checked)
    if reason is None and trace["t"].size < int(round(sc.duration_s * rate)):
        reason = "run ended early"
    metrics: dict[str, Any] = {
        "delay_ms": sc.delay_ms,
        "duration_s": sc.duration_s,
        "control_rate_hz": rate,
        "warmup_s": sc.warmup_s,
        "timing": "paper" if sc.paper else "sampled",
        "controller": sc.controller,
        "seed": sc.seed,
    }
    start_s = sc.delay_ms * 1e-3 + sc.warmup_s
    metrics.update(tracking_metrics(trace["t"], trace["e_p"], trace["e_f"], start_s))
    metrics.update(effort_metrics("master", trace["u_m"], rate))
    metrics.update(effort_metrics("slave", trace["u_s"], rate))
    metrics["passivity"] = passivity_metrics(
        trace["t"], trace["f_h"], trace["dx_m"], trace["f_e"], trace["dx_s"], sc.delay_ms * 1e-3
    )
    unknown = sc.master.target != sc.environment or sc.wall_m is not None
    if unknown or sc.estimator.enabled or sc.master.adaptation.enabled:
        metrics["unknown_environment"] = unknown_environment_metrics(
            trace, sc.environment, sc.wall_m, sc.delay_ms * 1e-3 + sc.warmup_s, sc.delay_ms * 1e-3
        )
    if not sc.paper:  # the paper's timing has no drive, hence no torque limit
        window = trace["t"] >= start_s
        metrics.update(saturation_metrics("master", trace["u_m"][window], sc.master_drive.max_force_n))
        metrics.update(saturation_metrics("slave", trace["u_s"][window], sc.slave_drive.max_force_n))
        reason = reason or limit_cycle(metrics)
    metrics.update(linear_stability_metrics(sc))
    metrics["stable"] = reason is None and all(
        math.isfinite(v) for v in metrics.values() if isinstance(v, float)
    )
    if not metrics["stable"]:
        metrics["unstable_reason"] = reason or "non-finite metric"
    return metrics
