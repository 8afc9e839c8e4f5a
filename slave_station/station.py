"""The slave station: the slave controller of the configured bilateral scheme (by default the paper's
terminal sliding mode controller) on the slave robot's drive.

It tracks the newest master state received over Zenoh. A master state older than the watchdog
timeout (`safe_hold.watchdog_s`), or none at all, puts the slave into its safe hold (damping only,
blended in and out without a torque step, see `hil.runtime.safe_hold`); the drive stays enabled.

With `estimator.enabled` the slave identifies the environment online (`hil.control.env_estimator`)
and publishes the estimate as `wire.ImpedanceReport` every `hil.runtime.slave.REPORT_EVERY` periods on its own key; a
master that adapts its target publishes that target the same way, and the controller uses the
newest one for its eq. 22.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from hil.control import registry
from hil.control.scheme import MASTER_AT_REST, ImpedanceModel, MasterSample
from hil.device.protocol import Feedback
from hil.device.servo import ServoAxis
from hil.net import wire
from hil.net.link import PeerLink
from hil.plant.robot_environment import RobotEnvironmentWorld
from hil.runtime.slave import SlaveRuntime
from hil.runtime.station import check_peer_controller, station_main
from slave_station.config import SlaveStationConfig

if TYPE_CHECKING:
    from netem.playout import PlayoutHook

TRACE_COLUMNS = (
    "t", "x_s", "dx_s", "f_e", "u_s", "u_ctrl", "s_s", "t_m_rx", "x_m_rx", "dx_m_rx", "f_h_rx", "e_p", "e_f",
    "rx_age_ms", "rx_delay_ms", "hold_weight", "wave_rx", "est_m", "est_b", "est_k", "est_f0",
)  # fmt: skip
NO_ESTIMATE = (float("nan"),) * 4


class SlaveRole:
    role = "slave"
    trace_columns = TRACE_COLUMNS

    def __init__(self, config: SlaveStationConfig) -> None:
        self.config = config
        self.rate_hz = config.rate_hz
        self.scaling = config.slave_drive
        scheme = registry.get(config.controller)
        # the drive saturates its target torque at max_force_n (0x6072); the hold blends from what it applies
        self.runtime = SlaveRuntime(
            scheme, config.controllers.of(config.controller), 1.0 / config.rate_hz, config.safe_hold,
            config.estimator, config.slave_drive.max_force_n,
        )  # fmt: skip
        self.hold = self.runtime.hold
        self.scheme_id = scheme.wire_id
        self.watchdog_ns = int(config.safe_hold.watchdog_s * 1e9)
        self.first_data_t_s: float | None = None

    def make_axis(self) -> ServoAxis:
        c = self.config
        world = RobotEnvironmentWorld(c.slave_robot, c.environment, wall_m=c.wall_m)
        return ServoAxis(world, c.slave_drive, c.force_noise_std_n, seed=c.seed + 1, max_substep_s=1.0 / c.rate_hz)

    def cycle(self, k: int, fb: Feedback, link: PeerLink, now_mono_ns: int) -> tuple[float, Sequence[float]]:
        t_s = k * self.runtime.period_s
        x_s, v_s, f_e = fb.position_m, fb.velocity_mps, fb.force_n
        taken = link.take_for(k)
        rx, used = (None, None) if taken is None else taken
        if rx is not None and rx.msg.controller != self.scheme_id:
            # the master learns of the mismatch from this state too; the law never sees the foreign data
            link.publish(wire.SlaveState(t_s, x_s, v_s, f_e, 0.0, 0.0, 0, 0, 0, 0.0, self.scheme_id))
            check_peer_controller(self.config.controller, "master", rx.msg.controller)
        master = MASTER_AT_REST
        t_m = age_ms = delay_ms = float("nan")
        fresh = False
        echo = (0, 0, 0)
        report = link.take_impedance()
        target = None if report is None else _model(report.msg)  # the master's adapted target (eq. 22)
        if rx is not None and used is not None:  # used: the state of the steady lag (the newest, rx, without one)
            msg = used.msg
            t_m = msg.t_s
            master = MasterSample(msg.x_m, msg.dx_m, msg.f_h, msg.wave, target)
            age_ns = now_mono_ns - rx.recv_mono_ns
            age_ms = age_ns * 1e-6
            delay_ms = (used.recv_time_ns - msg.send_time_ns) * 1e-6
            fresh = age_ns < self.watchdog_ns
            echo = (rx.msg.seq, rx.msg.send_time_ns, rx.recv_time_ns)  # the newest: the transport's round trip
            if fresh and self.first_data_t_s is None:
                self.first_data_t_s = t_s
        elif target is not None:
            master = MasterSample(target=target)
        was_holding = self.hold.holding
        step = self.runtime.step(k, x_s, v_s, f_e, master, fresh)
        cmd = step.command
        if step.report is not None:
            r = step.report
            link.publish_impedance(wire.ImpedanceReport(t_s, r.mass_kg, r.damping_nspm, r.stiffness_npm, r.offset_n))
        if self.hold.holding != was_holding and self.first_data_t_s is not None:
            state = "safe hold (master data missing)" if self.hold.holding else "tracking (master data back)"
            sys.stderr.write(f"slave-station: {state} at t = {t_s:.3f} s\n")
        u = step.u_n
        link.publish(wire.SlaveState(t_s, x_s, v_s, f_e, u, cmd.s, *echo, cmd.wave, self.scheme_id))
        est = step.estimate
        est_row = NO_ESTIMATE if est is None else (est.mass_kg, est.damping_nspm, est.stiffness_npm, est.offset_n)
        row = (
            t_s, x_s, v_s, f_e, u, step.u_law_n, cmd.s, t_m, master.x_m, master.dx_m, master.f_h,
            master.x_m - x_s, master.f_h - f_e, age_ms, delay_ms, self.hold.weight, master.wave, *est_row,
        )  # fmt: skip
        return u, row

    def summary(self) -> dict[str, Any]:
        return {
            "watchdog_events": self.hold.events,
            "first_master_data_t_s": self.first_data_t_s,
        }


def _model(r: wire.ImpedanceReport) -> ImpedanceModel:
    return ImpedanceModel(r.mass_kg, r.damping_nspm, r.stiffness_npm, r.offset_n)


def _playout_hook(delay_ms: float | None) -> PlayoutHook | None:
    # here, not at module level: netem's playout imports numpy and pyarrow, which the parser (--help) does not need
    from netem.playout import playout_hook

    return playout_hook(delay_ms)


def main(argv: list[str] | None = None) -> int:
    return station_main("slave", SlaveStationConfig, SlaveRole, _playout_hook, argv)
