"""The slave station: the slave controller of the configured bilateral scheme (by default the paper's
terminal sliding mode controller) on the slave robot's drive.

It tracks the newest master state received over Zenoh. A master state older than the watchdog
timeout (`safe_hold.watchdog_s`), or none at all, puts the slave into its safe hold (damping only,
blended in and out without a torque step, see `slave_station.safe_hold`); the drive stays enabled.

With `estimator.enabled` the slave identifies the environment online (`slave_station.env_estimator`)
and publishes the estimate as `wire.ImpedanceReport` every `REPORT_EVERY` cycles on its own key; a
master that adapts its target publishes that target the same way, and the controller uses the
newest one for its eq. 22.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from hil import wire
from hil.bilateral import ImpedanceModel
from hil.can402.client import Feedback
from hil.link import PeerLink
from hil.servo import ServoAxis
from hil.station import check_peer_controller, station_main
from netem.playout import playout_hook
from slave_station.config import SlaveStationConfig
from slave_station.env_estimator import EnvEstimator
from slave_station.safe_hold import SafeHold
from slave_station.schemes import make_slave_controller
from slave_station.world import RobotEnvironmentWorld

TRACE_COLUMNS = (
    "t", "x_s", "dx_s", "f_e", "u_s", "u_ctrl", "s_s", "t_m_rx", "x_m_rx", "dx_m_rx", "f_h_rx", "e_p", "e_f",
    "rx_age_ms", "rx_delay_ms", "hold_weight", "wave_rx", "est_m", "est_b", "est_k", "est_f0",
)  # fmt: skip
REPORT_EVERY = 10  # cycles between environment estimate reports
NO_ESTIMATE = (float("nan"),) * 4


class SlaveRole:
    role = "slave"
    trace_columns = TRACE_COLUMNS

    def __init__(self, config: SlaveStationConfig) -> None:
        self.config = config
        self.rate_hz = config.rate_hz
        self.scaling = config.slave_drive
        self.controller = make_slave_controller(config, 1.0 / config.rate_hz)
        self.controller_code = wire.CONTROLLER_CODES[config.controller]
        self.hold = SafeHold(config.safe_hold, 1.0 / config.rate_hz)
        self.watchdog_ns = int(config.safe_hold.watchdog_s * 1e9)
        # the drive saturates its target torque here (0x6072); the hold blends from what it applies
        self.max_force_n = config.slave_drive.rated_force_n * config.slave_drive.max_torque_permille / 1000.0
        self.first_data_t_s: float | None = None
        self.estimator = EnvEstimator(config.estimator, config.slave.target) if config.estimator.enabled else None
        self._t_prev: float | None = None
        self._cycles = 0

    def make_axis(self) -> ServoAxis:
        c = self.config
        world = RobotEnvironmentWorld(c.slave_robot, c.environment, wall_m=c.wall_m)
        return ServoAxis(world, c.slave_drive, c.force_noise_std_n, seed=c.seed + 1, max_substep_s=1.0 / c.rate_hz)

    def cycle(self, t_s: float, fb: Feedback, link: PeerLink, now_mono_ns: int) -> tuple[float, Sequence[float]]:
        rx = link.take()
        x_m = v_m = f_h = w_m = 0.0
        t_m = float("nan")
        age_ms = delay_ms = float("nan")
        fresh = False
        echo = (0, 0, 0)
        if rx is not None:
            msg = rx.msg
            t_m, x_m, v_m, f_h, w_m = msg.t_s, msg.x_m, msg.dx_m, msg.f_h, msg.wave
            age_ns = now_mono_ns - rx.recv_mono_ns
            age_ms = age_ns * 1e-6
            delay_ms = (rx.recv_time_ns - msg.send_time_ns) * 1e-6
            fresh = age_ns < self.watchdog_ns
            echo = (msg.seq, msg.send_time_ns, rx.recv_time_ns)
            if fresh and self.first_data_t_s is None:
                self.first_data_t_s = t_s
        x_s, v_s, f_e = fb.position_m, fb.velocity_mps, fb.force_n
        report = link.take_impedance()
        if report is None:
            cmd = self.controller.step(x_s, v_s, f_e, x_m, v_m, f_h, wave=w_m)
        else:  # the master's adapted target, for eq. 22 (only the paper's slave law takes it)
            r = report.msg
            target = ImpedanceModel(r.mass_kg, r.damping_nspm, r.stiffness_npm, r.offset_n)
            cmd = self.controller.step(x_s, v_s, f_e, x_m, v_m, f_h, wave=w_m, master_target=target)
        est_row = NO_ESTIMATE
        if self.estimator is not None:
            dt = 1.0 / self.rate_hz if self._t_prev is None else t_s - self._t_prev
            est = self.estimator.step(x_s, v_s, f_e, dt)
            est_row = (est.mass_kg, est.damping_nspm, est.stiffness_npm, est.offset_n)
            if self._cycles % REPORT_EVERY == 0:
                link.publish_impedance(wire.ImpedanceReport(t_s, *est_row))
        self._t_prev = t_s
        self._cycles += 1
        was_holding = self.hold.holding
        u_ctrl = min(self.max_force_n, max(-self.max_force_n, cmd.u_n))
        u = self.hold.torque(t_s, u_ctrl, v_s, fresh)
        if self.hold.holding != was_holding and self.first_data_t_s is not None:
            state = "safe hold (master data missing)" if self.hold.holding else "tracking (master data back)"
            sys.stderr.write(f"slave-station: {state} at t = {t_s:.3f} s\n")
        link.publish(wire.SlaveState(t_s, x_s, v_s, f_e, u, cmd.s, *echo, cmd.wave, self.controller_code))
        if rx is not None:  # after publishing: the master learns of the mismatch from this state too
            check_peer_controller(self.config.controller, "master", rx.msg.controller)
        row = (
            t_s, x_s, v_s, f_e, u, cmd.u_n, cmd.s, t_m, x_m, v_m, f_h, x_m - x_s, f_h - f_e,
            age_ms, delay_ms, self.hold.weight, w_m, *est_row,
        )  # fmt: skip
        return u, row

    def summary(self) -> dict[str, Any]:
        return {
            "watchdog_events": self.hold.events,
            "first_master_data_t_s": self.first_data_t_s,
        }


def main(argv: list[str] | None = None) -> int:
    return station_main("slave", SlaveStationConfig, SlaveRole, playout_hook, argv)
