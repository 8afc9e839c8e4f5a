"""The offline engine: master, channel and slave in one process, in virtual time, deterministic.

It runs the stations' own code: each side's runtime (`hil.runtime.master`, `hil.runtime.slave`: the
scheme's law, the force clamp, the safe hold, the estimator and the report cadence) on a device
(`hil.device`), with the network modelled by two delay lines (`hil.runtime.delay_line`). The timing
is the device's:
- sampled (default), what the real-time stations do: at each control period both drives sample their
  sensors (quantised as by `hil.device.scaling`), latch the torque computed in the previous period
  (one period of actuation delay, as CiA 402 CST latches at SYNC), the laws run, and the worlds
  advance with the latched torque held (`hil.device.plant.SampledPlant`);
- through CAN: the same, with the station's drive client and an emulated CiA 402 drive in
  deterministic mode on an in-process bus, every SYNC, TPDO and RPDO really exchanged
  (`hil.device.cia402.Cia402Device`);
- paper: the paper's idealisation, a fine step, exact sensors and the force applied at once
  (`hil.device.plant.IdealPlant`).

The master's sample (x_m, dx_m, f_h, wave) reaches the slave exactly d = round(T / dt) periods later,
and the slave's sample (x_s, dx_s, f_e, wave) reaches the master d periods later too (at least one:
within a period the master runs before the slave); impedance reports travel the same way. Before
t = 0 the link was up and both sides at rest: until the first samples arrive each side sees the other
at rest, and the slave starts tracking, not in its safe hold. `outages` (s) model a channel that
carries nothing, both ways: the slave's watchdog then puts it in its safe hold, as a station's does.

`overruns` models a loaded host (`teleop.overruns`): in a period a side skips, it neither reads, steps nor writes
(no SYNC: its drive holds the latched torque, and the torque written last is latched a period later),
publishes nothing (the peer keeps the newest sample), and its next cycle sees the longer step, as a
station's cycle after an overrun does. The trace holds the side's last cycle's values over such a period.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.analysis.metrics import effort_metrics, instability, limit_cycle, saturation_metrics, tracking_metrics
from hil.analysis.passivity import channel_energy, passivity_metrics
from hil.analysis.unknown_environment import unknown_environment_metrics
from hil.control.scheme import MASTER_AT_REST, SLAVE_AT_REST, ImpedanceModel, MasterSample, SlaveSample
from hil.device.plant import IdealPlant, SampledPlant
from hil.device.protocol import Device
from hil.device.servo import ServoAxis
from hil.plant.device_hand import DeviceHandWorld
from hil.plant.operator import make_profile
from hil.plant.robot_environment import RobotEnvironmentWorld
from hil.runtime.delay_line import DelayLine
from hil.runtime.master import MasterRuntime
from hil.runtime.slave import SlaveRuntime
from teleop.delay_stability import linear_stability_metrics
from teleop.scenario import Scenario

ROW_COLUMNS = (
    "t", "x_m", "dx_m", "f_h", "x_s", "dx_s", "f_e", "u_m", "u_s", "s_m", "s_s", "e_p", "e_f",
    "x_m_delayed", "f_h_delayed", "x_s_delayed", "f_e_delayed",
    "target_m", "target_b", "target_k", "target_f0", "est_m", "est_b", "est_k", "est_f0", "hold_weight",
)  # fmt: skip
# u_m, u_s: the laws' commands (N, before the clamp and the hold); target_*: the master's target impedance
# (kg, N s/m, N/m, N); est_*: the slave's environment estimate (NaN without an estimator); hold_weight: 1
# tracking, 0 in the slave's safe hold; passivity_j: the channel's observed energy (hil.analysis.passivity)
TRACE_COLUMNS = (*ROW_COLUMNS, "passivity_j")
NO_MODEL = (math.nan,) * 4
# what each side's row holds in the loop, in order (the models are kept apart: an ImpedanceModel or None)
MASTER_COLUMNS = ("x_m", "dx_m", "f_h", "u_m", "s_m", "x_s_delayed", "f_e_delayed")
SLAVE_COLUMNS = ("x_s", "dx_s", "f_e", "u_s", "s_s", "e_p", "e_f", "x_m_delayed", "f_h_delayed", "hold_weight")
MODEL_COLUMNS = {prefix: tuple(f"{prefix}_{q}" for q in ("m", "b", "k", "f0")) for prefix in ("target", "est")}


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


def simulate(sc: Scenario, through_can: bool = False, outages: Sequence[tuple[float, float]] = ()) -> SimulationResult:
    """Run one scenario to its end (or to divergence) and compute its metrics.

    through_can: run each side through the station's drive client and an emulated CiA 402 drive
    (deterministic mode) on an in-process CAN bus instead of the sampled plant. outages: (start_s,
    duration_s) spans during which the channel carries nothing, either way.
    """
    if through_can and sc.overruns.fraction:
        raise ValueError("overruns: not through CAN (the emulated drives run on the SYNCs sent)")
    dt = sc.control_period_s
    steps = int(round(sc.duration_s / dt))
    delay_steps = int(round(sc.delay_ms * 1e-3 / dt))
    spans = [(int(round(a / dt)), int(round((a + d) / dt))) for a, d in outages]
    closers: list = []
    # per period, each side's row (its MASTER_COLUMNS, SLAVE_COLUMNS) and the model it records
    rows_m: list[tuple[float, ...]] = []
    rows_s: list[tuple[float, ...]] = []
    targets: list[ImpedanceModel | None] = []
    estimates: list[ImpedanceModel | None] = []
    reason: str | None = None
    try:
        master_dev, slave_dev = _devices(sc, dt, through_can, closers)
        scheme, params = sc.scheme, sc.params
        master = MasterRuntime(scheme, params, dt, master_dev.max_force_n)
        slave = SlaveRuntime(scheme, params, dt, sc.safe_hold, sc.estimator, slave_dev.max_force_n, start_held=False)
        to_slave: DelayLine[MasterSample, ImpedanceModel] = DelayLine(delay_steps, MASTER_AT_REST, spans)
        to_master: DelayLine[SlaveSample, ImpedanceModel] = DelayLine(max(delay_steps, 1), SLAVE_AT_REST, spans)
        watchdog_periods = sc.safe_hold.watchdog_s / dt
        runs_m, runs_s = (sc.overruns.schedule(steps, sc.seed, side) for side in (0, 1))
        row_m: tuple[float, ...] = ()
        row_s: tuple[float, ...] = ()
        target_m = estimate_s = None
        for k in range(steps):
            sd, estimate, _ = to_master.receive(k)
            if estimate is not None:
                sd = sd._replace(estimate=estimate)
            if runs_m[k]:
                fb = master_dev.read()
                xm, vm, fh = fb.position_m, fb.velocity_mps, fb.force_n
                ms = master.step(k, xm, vm, fh, sd)
                master_dev.write(ms.u_n)
                cm = ms.command
                to_slave.send(k, MasterSample(xm, vm, fh, cm.wave), ms.report)
                row_m = (xm, vm, fh, cm.u_n, cm.s, sd.x_s, sd.f_e)
                target_m = cm.target
            else:
                master_dev.hold()
                to_slave.skip(k)
            md, reported, age = to_slave.receive(k)
            if reported is not None:
                md = md._replace(target=reported)
            if runs_s[k]:
                fb = slave_dev.read()
                xs, vs, fe = fb.position_m, fb.velocity_mps, fb.force_n
                ss = slave.step(k, xs, vs, fe, md, age < watchdog_periods)
                slave_dev.write(ss.u_n)
                cs = ss.command
                to_master.send(k, SlaveSample(xs, vs, fe, cs.wave), ss.report)
                row_s = (xs, vs, fe, cs.u_n, cs.s, md.x_m - xs, md.f_h - fe, md.x_m, md.f_h, slave.hold.weight)
                estimate_s = ss.estimate
            else:
                slave_dev.hold()
                to_master.skip(k)
            rows_m.append(row_m)
            rows_s.append(row_s)
            targets.append(target_m)
            estimates.append(estimate_s)
            if not (abs(row_m[0]) < 1e3 and abs(row_s[0]) < 1e3):
                reason = "position diverged beyond 1000 m"
                break
    except (FloatingPointError, OverflowError) as exc:
        reason = str(exc)
    finally:
        for close in reversed(closers):
            close()
    trace = _columns(dt, rows_m, rows_s, targets, estimates)
    metrics = compute_metrics(sc, trace, reason)
    return SimulationResult(sc, trace, metrics)


def _devices(sc: Scenario, dt: float, through_can: bool, closers: list) -> tuple[Device, Device]:
    """The master's and the slave's device for the scenario's timing; their closers go to `closers`."""
    master_world, slave_world = _worlds(sc)
    if sc.paper:
        return IdealPlant(master_world, dt), IdealPlant(slave_world, dt)
    sides = (("master", master_world, sc.master_drive, sc.seed), ("slave", slave_world, sc.slave_drive, sc.seed + 1))
    if not through_can:
        return tuple(SampledPlant(w, scaling, dt, sc.force_noise_std_n, seed) for _, w, scaling, seed in sides)
    import can  # python-can and the CiA 402 stack: for this timing only

    from hil.can402.client import DriveClient
    from hil.can402.host import EmulatedDrive
    from hil.device.cia402 import Cia402Device

    devices = []
    for name, world, scaling, seed in sides:
        channel = f"engine-{name}-{id(world):x}"
        axis = ServoAxis(world, scaling, sc.force_noise_std_n, seed=seed, max_substep_s=dt)
        drive = EmulatedDrive(channel, 1, axis, interface="inproc", deterministic=True, nominal_period_s=dt)
        closers.append(drive.close)
        device = Cia402Device(DriveClient(can.Bus(channel=channel, interface="inproc"), 1, scaling, cycle_period_s=dt))
        closers.extend([device.close, device.disable])
        device.configure()
        devices.append(device)
    return devices[0], devices[1]


def _columns(
    dt: float,
    rows_m: list[tuple[float, ...]],
    rows_s: list[tuple[float, ...]],
    targets: list[ImpedanceModel | None],
    estimates: list[ImpedanceModel | None],
) -> dict[str, np.ndarray]:
    """The trace's columns (ROW_COLUMNS, then passivity_j) from each period's rows of both sides."""
    parts = {
        MASTER_COLUMNS: rows_m,
        SLAVE_COLUMNS: rows_s,
        MODEL_COLUMNS["target"]: [NO_MODEL if m is None else m for m in targets],
        MODEL_COLUMNS["est"]: [NO_MODEL if m is None else m for m in estimates],
    }
    columns = {"t": np.arange(len(rows_m)) * dt}
    for names, rows in parts.items():
        matrix = np.asarray(rows, dtype=np.float64).reshape(-1, len(names))
        columns.update((name, matrix[:, i]) for i, name in enumerate(names))
    trace = {name: columns[name] for name in ROW_COLUMNS}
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
    if sc.studies_environment:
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
