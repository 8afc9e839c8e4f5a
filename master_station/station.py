"""The master station: the master controller of the configured bilateral scheme (by default the paper's
sliding mode impedance controller) on the haptic device's drive.

The newest slave state received over Zenoh (at rest before the first) goes to the controller (the
paper's law, which uses only local signals, ignores it), to the record and to the delay measurement.
The master reports the loss of the slave (no slave state for `slave_timeout_s`, or its liveliness
token gone), counts it, and keeps running its controller on the newest slave state.

Unknown environment: the slave's environment estimate arrives as `wire.ImpedanceReport` on its own
key (through the same delay as the state) and goes to the controller with the slave sample; with
target adaptation on, the master publishes the target it renders the same way, every
`hil.runtime.master.REPORT_EVERY` periods, for the slave's eq. 22. The law, the clamp and the report
cadence are `hil.runtime.master.MasterRuntime`, the code the offline engine runs too.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from hil.control import registry
from hil.control.scheme import SLAVE_AT_REST, ImpedanceModel, SlaveSample
from hil.device.protocol import Feedback
from hil.device.servo import ServoAxis
from hil.net import wire
from hil.net.link import PeerLink
from hil.plant.device_hand import DeviceHandWorld
from hil.plant.operator import make_profile
from hil.runtime.master import MasterRuntime
from hil.runtime.station import check_peer_controller, station_main
from master_station.config import MasterStationConfig

if TYPE_CHECKING:
    from netem.playout import PlayoutHook

TRACE_COLUMNS = (
    "t", "x_m", "dx_m", "f_h", "u_m", "s_m", "t_s_rx", "x_s_rx", "f_e_rx", "rx_delay_ms", "slave_fresh", "wave_rx",
    "target_m", "target_b", "target_k", "target_f0",
)  # fmt: skip
NO_TARGET = (float("nan"),) * 4


class MasterRole:
    role = "master"
    trace_columns = TRACE_COLUMNS

    def __init__(self, config: MasterStationConfig, slave_timeout_s: float = 0.1) -> None:
        self.config = config
        self.rate_hz = config.rate_hz
        self.scaling = config.master_drive
        scheme = registry.get(config.controller)
        self.runtime = MasterRuntime(
            scheme, config.controllers.of(config.controller), 1.0 / config.rate_hz, config.master_drive.max_force_n
        )
        self.scheme_id = scheme.wire_id
        self.slave_timeout_ns = int(slave_timeout_s * 1e9)
        self.slave_lost_events = 0
        self._slave_fresh = False
        self._world: DeviceHandWorld | None = None
        self.operator_start_s: float | None = None
        self._slave_tracking_since_ns: int | None = None  # slave clock: its first master data echoed to us

    def make_axis(self) -> ServoAxis:
        """The emulated drive's axis: the device and the operator's hand, the operator waiting for the slave (its
        profile starts once the slave has tracked the master for its safe hold's ramp, as the offline engine's
        starts with the loop closed)."""
        c = self.config
        self._world = DeviceHandWorld(c.master_device, c.hand, make_profile(c.operator), operator_start_s=None)
        return ServoAxis(self._world, c.master_drive, c.force_noise_std_n, seed=c.seed, max_substep_s=1.0 / c.rate_hz)

    def cycle(self, k: int, fb: Feedback, link: PeerLink, now_mono_ns: int) -> tuple[float, Sequence[float]]:
        t_s = k * self.runtime.period_s
        taken = link.take_for(k)
        rx, used = (None, None) if taken is None else taken
        if rx is not None and rx.msg.controller != self.scheme_id:
            # the slave learns of the mismatch from this state too; the law never sees the foreign data
            x, v, f = fb.position_m, fb.velocity_mps, fb.force_n
            link.publish(wire.MasterState(t_s, x, v, f, 0.0, 0.0, 0.0, self.scheme_id))
            check_peer_controller(self.config.controller, "slave", rx.msg.controller)
        slave = SLAVE_AT_REST
        t_s_rx = x_s = f_e = delay_ms = float("nan")
        fresh = False
        report = link.take_impedance()
        estimate = None if report is None else _model(report.msg)
        if rx is not None and used is not None:  # used: the state of the steady lag (the newest, rx, without one)
            msg = used.msg
            slave = SlaveSample(msg.x_s, msg.dx_s, msg.f_e, msg.wave, estimate)
            t_s_rx, x_s, f_e = msg.t_s, msg.x_s, msg.f_e
            delay_ms = (used.recv_time_ns - msg.send_time_ns) * 1e-6
            fresh = now_mono_ns - rx.recv_mono_ns < self.slave_timeout_ns and link.peer_alive
            if fresh and self._world is not None and self.operator_start_s is None and self.slave_tracks(msg):
                self._world.start_operator()  # the loop is closed: the emulated operator begins
                self.operator_start_s = t_s
        elif estimate is not None:
            slave = SlaveSample(estimate=estimate)
        step = self.runtime.step(k, fb.position_m, fb.velocity_mps, fb.force_n, slave)
        cmd = step.command
        link.publish(wire.MasterState(
            t_s, fb.position_m, fb.velocity_mps, fb.force_n, step.u_n, cmd.s, cmd.wave, self.scheme_id
        ))  # fmt: skip
        if step.report is not None:
            r = step.report
            link.publish_impedance(wire.ImpedanceReport(t_s, r.mass_kg, r.damping_nspm, r.stiffness_npm, r.offset_n))
        if self._slave_fresh and not fresh:
            self.slave_lost_events += 1
            sys.stderr.write(f"master-station: slave lost at t = {t_s:.3f} s\n")
        elif fresh and not self._slave_fresh:
            sys.stderr.write(f"master-station: slave data at t = {t_s:.3f} s\n")
        self._slave_fresh = fresh
        tg = cmd.target
        rendered = NO_TARGET if tg is None else (tg.mass_kg, tg.damping_nspm, tg.stiffness_npm, tg.offset_n)
        row = (
            t_s, fb.position_m, fb.velocity_mps, fb.force_n, cmd.u_n, cmd.s, t_s_rx, x_s, f_e, delay_ms, float(fresh),
            slave.wave, *rendered,
        )  # fmt: skip
        return step.u_n, row

    def slave_tracks(self, msg: wire.SlaveState) -> bool:
        """Whether the slave, by the time it sent msg, had had master data for its safe hold's ramp (its blend
        from the hold to the law done). Both times are the slave's clock, so two hosts need no common one."""
        if self._slave_tracking_since_ns is None:
            if not msg.echo_seq:
                return False
            self._slave_tracking_since_ns = msg.echo_recv_time_ns
        return msg.send_time_ns - self._slave_tracking_since_ns >= self.config.safe_hold.ramp_s * 1e9

    def summary(self) -> dict[str, Any]:
        return {
            "slave_lost_events": self.slave_lost_events,
            # station time (s) the emulated operator's profile began at (None: no emulated drive, or the slave never
            # tracked)
            "operator_start_s": self.operator_start_s,
        }


def _model(r: wire.ImpedanceReport) -> ImpedanceModel:
    return ImpedanceModel(r.mass_kg, r.damping_nspm, r.stiffness_npm, r.offset_n)


def _playout_hook(delay_ms: float | None) -> PlayoutHook | None:
    # here, not at module level: netem's playout imports numpy and pyarrow, which the parser (--help) does not need
    from netem.playout import playout_hook

    return playout_hook(delay_ms)


def main(argv: list[str] | None = None) -> int:
    return station_main("master", MasterStationConfig, MasterRole, _playout_hook, argv)
