"""One emulated CiA 402 servo drive: a CANopen node (NMT, SDO, PDO, SYNC, EMCY, heartbeat) around a
`ServoAxis`.

At each SYNC (docs/architecture.md, "The control cycle of a station") the drive advances the world by
the time since the last SYNC (real-time mode) or by the nominal period (deterministic mode), samples the
sensors, applies the synchronous RPDOs received before this SYNC, latches the target torque and sends
its synchronous TPDOs. The node does no I/O of its own: frames come in through `handle`, go out through `send`, and
`poll` runs its timers (heartbeat production, heartbeat and RPDO deadline monitoring). `DriveHost`
wires it to a bus. Not thread-safe: the host serialises calls.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can

from hil.can402 import pdo
from hil.can402.objects import (
    EDS_PATH,
    INTEGER8,
    INTEGER16,
    INTEGER32,
    UNSIGNED8,
    UNSIGNED16,
    UNSIGNED32,
    Entry,
    ObjectDictionary,
    Value,
    load_eds,
)
from hil.can402.protocol import (
    EMCY_BASE,
    HEARTBEAT_BASE,
    MODE_CST,
    MODE_NONE,
    NMT_ID,
    PDO_EXTENDED_FRAME,
    PDO_NOT_VALID,
    SDO_RX_BASE,
    SDO_TX_BASE,
    SW_FOLLOWING,
    SW_INTERNAL_LIMIT,
    SW_TARGET_REACHED,
    SW_WARNING,
    EmcyCode,
    NmtCommand,
    NmtState,
    SdoAbort,
    SdoAbortCode,
    State402,
)
from hil.can402.sdo_server import SdoServer
from hil.can402.statemachine import StateMachine
from hil.device.scaling import ForceSensor
from hil.device.servo import ServoAxis

CONTROLWORD = (0x6040, 0)
STATUSWORD = (0x6041, 0)
MODE = (0x6060, 0)
MODE_DISPLAY = (0x6061, 0)
TARGET_TORQUE = (0x6071, 0)
MAX_TORQUE = (0x6072, 0)
POSITION = (0x6064, 0)
VELOCITY = (0x606C, 0)
TORQUE_ACTUAL = (0x6077, 0)
FORCE_SENSOR = (0x2401, 0)  # the EDS's force sensor, INTEGER32
_FORCE_TYPES = {"i8": INTEGER8, "i16": INTEGER16, "i32": INTEGER32, "u8": UNSIGNED8, "u16": UNSIGNED16,
                "u32": UNSIGNED32}  # fmt: skip
ERROR_CODE = (0x603F, 0)
ERROR_REGISTER = (0x1001, 0)
POSITION_LIMIT_MIN = (0x607D, 1)
POSITION_LIMIT_MAX = (0x607D, 2)
MAX_MOTOR_SPEED = (0x6080, 0)
VELOCITY_WINDOW = (0x606D, 0)
QUICK_STOP_OPTION = (0x605A, 0)
PROFILE_DECELERATION = (0x6084, 0)
QUICK_STOP_DECELERATION = (0x6085, 0)
TORQUE_SLOPE = (0x6087, 0)
QUICK_STOP_GAIN = (0x2402, 1)
QUICK_STOP_INTEGRAL_TIME = (0x2402, 2)
MALFORMED = (0x2100, 1)
IGNORED = (0x2100, 2)
SYNCS = (0x2100, 3)

RPDO_COMM, RPDO_MAP, TPDO_COMM, TPDO_MAP = 0x1400, 0x1600, 0x1800, 0x1A00
N_PDO = 4
_SUPPORTED_MODES = (MODE_NONE, MODE_CST)
_RPDO_TYPES = (*range(241), 254, 255)
_TPDO_TYPES = (*range(241), 254, 255)
# CiA 301 restricted COB-IDs, refused for PDOs
_RESTRICTED = (
    {0x000}
    | set(range(0x001, 0x080))
    | set(range(0x101, 0x181))
    | set(range(0x581, 0x600))
    | set(range(0x601, 0x680))
    | set(range(0x6E0, 0x700))
    | set(range(0x701, 0x780))
    | set(range(0x780, 0x800))
)
_ERR_GENERIC, _ERR_COMMUNICATION, _ERR_PROFILE = 0x01, 0x10, 0x20
# what became of each received frame (Cia402Drive.frame_counts): every frame is counted once
FRAME_OUTCOMES = ("accepted", "malformed", "not_addressed", "own_echo", "wrong_nmt_state")
TIME_QUANTUM_S = 1e-5  # real-time mode: the world advances in whole multiples of this (s)
INTERNAL_SOFTWARE_ERROR = 0x6100


class ForceSensorError(ValueError):
    """The force sensor cannot be on the object the scaling names (it is another object of the EDS)."""


@dataclass
class _Rpdo:
    cob_id: int
    layout: pdo.PdoLayout
    synchronous: bool
    deadline_s: float  # 0: no deadline monitoring
    last_rx_s: float | None = None  # monitoring armed when not None
    pending: tuple[int, ...] | None = None


@dataclass
class _Tpdo:
    cob_id: int
    layout: pdo.PdoLayout
    trans_type: int
    event_s: float
    count: int = 0
    last: bytes | None = None
    next_event_s: float = 0.0


@dataclass
class _QuickStop:
    """The braking of one quick stop: velocity reference (increments/s) ramped to zero at decel_ips2
    (increments/s^2; inf: at once), the torque last commanded (per mille)."""

    option: int
    velocity_ref: float
    decel_ips2: float
    torque_permille: int
    integral_permille: float = 0.0
    stopped: bool = False


@dataclass
class _Consumer:
    node_id: int
    timeout_s: float
    last_rx_s: float | None = None


class Cia402Drive:
    """An emulated CiA 402 drive node driving one `ServoAxis` in cyclic synchronous torque mode.

    node_id: 1..127. send: puts one frame on the bus. deterministic: time is the SYNC count times
    nominal_period_s (s) instead of the monotonic clock, for reproducible runs. The force sensor goes on
    the object `axis.scaling.force_sensor` names (`_force_sensor`); ForceSensorError if it cannot.
    """

    def __init__(
        self,
        node_id: int,
        axis: ServoAxis,
        send: Callable[[can.Message], None],
        *,
        deterministic: bool = False,
        nominal_period_s: float = 1e-3,
        eds_path: Path = EDS_PATH,
    ) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"node_id must be in 1..127, got {node_id}")
        if not nominal_period_s > 0:
            raise ValueError(f"nominal_period_s must be > 0, got {nominal_period_s}")
        self.node_id = node_id
        self.axis = axis
        self._send = send
        self.deterministic = deterministic
        self.nominal_period_s = nominal_period_s
        self.od = ObjectDictionary(load_eds(node_id, eds_path))
        self.force_key = self._force_sensor(axis.scaling.force_sensor)
        self.sdo = SdoServer(self._sdo_read, self._sdo_write, self._count_malformed)
        self._t0 = time.monotonic()
        self._logical_s = 0.0
        self._syncs_counted = 0
        self._seen_sync = False
        self._physics_s: float | None = None
        self._substep_ticks = max(1, int(axis.max_substep_s / TIME_QUANTUM_S))
        self._substep_s = self._substep_ticks * TIME_QUANTUM_S
        self._fault_since_s = 0.0
        self._limited = False
        self.frame_counts: dict[str, int] = dict.fromkeys(FRAME_OUTCOMES, 0)
        self._power_up()

    def _force_sensor(self, sensor: ForceSensor) -> tuple[int, int]:
        """The object of the force sensor: the EDS's 0x2401 (i32), or one at an index the EDS lacks, added
        read-only and PDO-mappable with the sensor's type (after its sub0, for a sub-index), as the drive the
        scaling describes has it. 0x2401 then stays 0."""
        key = (sensor.index, sensor.subindex)
        where = f"0x{sensor.index:04X}:{sensor.subindex:02X}"
        if key == FORCE_SENSOR:
            if sensor.type != "i32":
                raise ForceSensorError(f"{where} is i32 on the emulated drive (its EDS), not {sensor.type}")
            return key
        if sensor.index in self.od.indices:
            raise ForceSensorError(
                f"{where}: 0x{sensor.index:04X} is another object of the emulated drive (its EDS); "
                "use 0x2401 (i32) or an index it does not have"
            )
        if sensor.subindex:
            self.od.add(Entry(sensor.index, 0, "Highest sub-index supported", UNSIGNED8, "const", sensor.subindex,
                              None, None, False))  # fmt: skip
        self.od.add(Entry(*key, "Force sensor input", _FORCE_TYPES[sensor.type], "ro", 0, None, None, True))
        return key

    # ---- time and lifecycle -------------------------------------------------------------------

    def now(self) -> float:
        """Drive time (s): logical in deterministic mode, monotonic since creation otherwise."""
        return self._logical_s if self.deterministic else time.monotonic() - self._t0

    def _power_up(self) -> None:
        """Power-up or reset node: all defaults, state machine restarted, torque off, boot-up."""
        self.od.reset(0x0000, 0xFFFF)
        self._apply_axis_constants()
        self.sm = StateMachine()
        self.axis.torque_enabled = False
        self.axis.latch(0)
        self._outside = 0  # +1 above the 0x607D max, -1 below the min, 0 inside (or limits off)
        self._overspeed = False  # |velocity| above 0x6080
        self._quick_stop: _QuickStop | None = None
        self._last_latch_s: float | None = None
        self._refresh_status()
        self._reset_communication()

    def _apply_axis_constants(self) -> None:
        sc = self.axis.scaling
        v = self.od.values
        v[(0x6076, 0)] = round(sc.rated_force_n * 1000.0)
        v[MAX_TORQUE] = sc.max_torque_permille
        v[(0x2400, 1)] = round(sc.increments_per_m)
        v[(0x2400, 2)] = round(sc.force_resolution_n * 1e6)

    def _reset_communication(self) -> None:
        self.od.reset(0x1000, 0x1FFF)
        self.nmt_state = NmtState.PRE_OPERATIONAL
        self._next_heartbeat_s = self.now()
        self._heartbeat_period_s = int(self.od.values[(0x1017, 0)]) / 1000.0
        self._rebuild()
        self._transmit(HEARTBEAT_BASE + self.node_id, b"\x00")  # boot-up

    def _rebuild(self) -> None:
        """Recompile PDOs, monitors and the COB-ID routing after a communication change."""
        v = self.od.values
        self._rpdos: list[_Rpdo | None] = []
        self._tpdos: list[_Tpdo | None] = []
        for i in range(N_PDO):
            cob = int(v[(RPDO_COMM + i, 1)])
            if cob & PDO_NOT_VALID:
                self._rpdos.append(None)
            else:
                self._rpdos.append(
                    _Rpdo(
                        cob & 0x7FF,
                        pdo.layout(self.od, RPDO_MAP + i, receive=True),
                        int(v[(RPDO_COMM + i, 2)]) <= 240,
                        int(v[(RPDO_COMM + i, 5)]) / 1000.0,
                    )
                )
            cob = int(v[(TPDO_COMM + i, 1)])
            if cob & PDO_NOT_VALID:
                self._tpdos.append(None)
            else:
                self._tpdos.append(
                    _Tpdo(
                        cob & 0x7FF,
                        pdo.layout(self.od, TPDO_MAP + i, receive=False),
                        int(v[(TPDO_COMM + i, 2)]),
                        int(v[(TPDO_COMM + i, 5)]) / 1000.0,
                        next_event_s=self.now(),
                    )
                )
        self._consumers: dict[int, _Consumer] = {}
        for sub in range(1, int(v[(0x1016, 0)]) + 1):
            entry = int(v[(0x1016, sub)])
            producer, ms = (entry >> 16) & 0x7F, entry & 0xFFFF
            if producer and ms:
                self._consumers[producer] = _Consumer(producer, ms / 1000.0)
        routes: dict[int, Callable[[bytes], str]] = {
            NMT_ID: self._on_nmt,
            int(v[(0x1005, 0)]) & 0x7FF: self._on_sync,
            SDO_RX_BASE + self.node_id: self._on_sdo,
        }
        for r in self._rpdos:
            if r is not None:
                routes[r.cob_id] = lambda data, r=r: self._on_rpdo(r, data)
        for c in self._consumers.values():
            routes[HEARTBEAT_BASE + c.node_id] = lambda data, c=c: self._on_heartbeat(c, data)
        self._routes = routes
        self.transmit_ids = frozenset(
            {EMCY_BASE + self.node_id, SDO_TX_BASE + self.node_id, HEARTBEAT_BASE + self.node_id}
            | {t.cob_id for t in self._tpdos if t is not None}
        )

    # ---- state observed by tests and hosts ------------------------------------------------------

    @property
    def state(self) -> State402:
        return self.sm.state

    @property
    def malformed_frames(self) -> int:
        """Frames dropped or refused as malformed (wrong DLC, PDO length, garbage SDO, bad NMT)."""
        return int(self.od.values[MALFORMED])

    @property
    def ignored_frames(self) -> int:
        """Frames on the bus that were not addressed to this node."""
        return int(self.od.values[IGNORED])

    def _count_malformed(self) -> None:
        self.od.values[MALFORMED] = (int(self.od.values[MALFORMED]) + 1) & 0xFFFFFFFF

    # ---- frame input --------------------------------------------------------------------------

    def handle(self, msg: can.Message) -> None:
        """Process one received frame; count its outcome in `frame_counts`."""
        outcome = self._handle(msg)
        self.frame_counts[outcome] += 1
        if outcome == "not_addressed":
            v = self.od.values
            v[IGNORED] = (int(v[IGNORED]) + 1) & 0xFFFFFFFF

    def _handle(self, msg: can.Message) -> str:
        cob_id = msg.arbitration_id
        if cob_id in self.transmit_ids and not msg.is_extended_id:
            return "own_echo"  # our own frame echoed back (udp_multicast does this)
        route = None
        if not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id):
            route = self._routes.get(cob_id)
        if route is None:
            return "not_addressed"
        return route(bytes(msg.data))

    def _transmit(self, cob_id: int, data: bytes) -> None:
        # positional (timestamp, arbitration_id, is_extended_id): half the time of keywords, several times a period
        self._send(can.Message(0.0, cob_id, False, data=data))

    def _on_nmt(self, data: bytes) -> str:
        if len(data) != 2:
            self._count_malformed()
            return "malformed"
        command, target = data[0], data[1]
        if target not in (0, self.node_id):
            return "not_addressed"
        if command not in tuple(NmtCommand):
            self._count_malformed()
            return "malformed"
        for r in self._rpdos:
            if r is not None:
                r.last_rx_s = None  # deadline monitoring restarts with the next RPDO
                r.pending = None
        if command == NmtCommand.START:
            self.nmt_state = NmtState.OPERATIONAL
        elif command == NmtCommand.STOP:
            self.nmt_state = NmtState.STOPPED
            self._connection_aborted(EmcyCode.COMMUNICATION)
        elif command == NmtCommand.ENTER_PRE_OPERATIONAL:
            self.nmt_state = NmtState.PRE_OPERATIONAL
        elif command == NmtCommand.RESET_NODE:
            self._settle(self.now())
            self._power_up()
        elif command == NmtCommand.RESET_COMMUNICATION:
            self._connection_aborted(EmcyCode.COMMUNICATION)
            self._reset_communication()
        return "accepted"

    def _on_sdo(self, data: bytes) -> str:
        if self.nmt_state == NmtState.STOPPED:
            return "wrong_nmt_state"
        before = self.malformed_frames
        response = self.sdo.handle(data)
        if response is not None:
            self._transmit(SDO_TX_BASE + self.node_id, response)
        return "malformed" if self.malformed_frames != before else "accepted"

    def _on_heartbeat(self, consumer: _Consumer, data: bytes) -> str:
        if len(data) != 1:
            self._count_malformed()
            return "malformed"
        consumer.last_rx_s = self.now()
        return "accepted"

    def _on_rpdo(self, rpdo: _Rpdo, data: bytes) -> str:
        if self.nmt_state != NmtState.OPERATIONAL:
            return "wrong_nmt_state"
        size = rpdo.layout.size
        if len(data) < size:
            self._count_malformed()
            self._emcy(EmcyCode.PDO_LENGTH)
            return "malformed"
        outcome = "accepted"
        if len(data) > size:  # CiA 301: use the first bytes, signal the excess
            self._count_malformed()
            self._emcy(EmcyCode.PDO_LENGTH_EXCEEDED)
            outcome = "malformed"
        values = rpdo.layout.struct.unpack_from(data)
        rpdo.last_rx_s = self.now()
        if rpdo.synchronous:
            rpdo.pending = values
        else:
            self._apply_rpdo(rpdo.layout, values)
            self._after_state_change()
        return outcome

    def _apply_rpdo(self, layout: pdo.PdoLayout, values: tuple[int, ...]) -> None:
        for key, value in zip(layout.keys, values, strict=True):
            try:
                self._write(key, value)
            except SdoAbort:
                self._count_malformed()  # e.g. an unsupported mode mapped into an RPDO

    def _on_sync(self, data: bytes) -> str:
        if len(data) > 1:
            self._count_malformed()
            return "malformed"
        v = self.od.values
        v[SYNCS] = (int(v[SYNCS]) + 1) & 0xFFFFFFFF
        if self.deterministic and self._seen_sync:
            self._syncs_counted += 1
            self._logical_s = self._syncs_counted * self.nominal_period_s
        self._seen_sync = True
        now = self.now()
        self._settle(now)
        self._run_timers(now)
        fb = self.axis.sample()
        v[POSITION] = fb.position_counts
        v[VELOCITY] = fb.velocity_counts
        v[TORQUE_ACTUAL] = fb.torque_permille
        v[self.force_key] = fb.force_counts
        self._check_limits(fb.position_counts, fb.velocity_counts)
        operational = self.nmt_state == NmtState.OPERATIONAL
        if operational:
            for r in self._rpdos:
                if r is not None and r.pending is not None:
                    self._apply_rpdo(r.layout, r.pending)
                    r.pending = None
        self._latch(now, fb.velocity_counts)
        if operational:
            for t in self._tpdos:
                if t is None:
                    continue
                if 1 <= t.trans_type <= 240:
                    t.count += 1
                    if t.count >= t.trans_type:
                        t.count = 0
                        self._send_tpdo(t)
                elif t.trans_type == 0:
                    payload = self._pack(t)
                    if payload != t.last:
                        self._send_tpdo(t, payload)
        return "accepted"

    # ---- torque, physics, state ---------------------------------------------------------------

    def _settle(self, now: float) -> None:
        """Advance the world to now with the torque held since the last settle.

        Deterministic: by exactly nominal_period_s per SYNC (as the offline engine does). Real time:
        by the elapsed time in whole TIME_QUANTUM_S (the remainder is carried to the next settle, so
        the world never drifts), as full substeps of max_substep_s and one step of the ticks left. At a
        steady rate that is one or two steps a SYNC, of a few distinct lengths (whole quanta), so the
        plant's per-step discretisation stays cached.
        """
        if self._physics_s is None:
            if self._seen_sync:
                self._physics_s = now  # the world's clock starts at the first SYNC
            return
        if self.deterministic:  # logical time moves only at SYNC, by one period: advance by exactly that
            if now > self._physics_s:
                self.axis.advance(self.nominal_period_s)
                self._physics_s = now
            return
        ticks = int((now - self._physics_s) / TIME_QUANTUM_S)
        if ticks <= 0:
            return
        self._physics_s += ticks * TIME_QUANTUM_S
        full, rest = divmod(ticks, self._substep_ticks)
        advance = self.axis.advance
        for _ in range(full):
            advance(self._substep_s)
        if rest:
            advance(rest * TIME_QUANTUM_S)

    def _torque_allowed(self) -> bool:
        """Torque on: following the target in operation enabled, braking in quick stop active (CST)."""
        return self.sm.state in (State402.OPERATION_ENABLED, State402.QUICK_STOP_ACTIVE) and (
            self.od.values[MODE] == MODE_CST
        )

    def _latch(self, now: float, velocity_counts: int) -> None:
        """Latch the torque at SYNC: in operation enabled the target (0x6071) limited by 0x6072, and zero
        when it pushes further out of the 0x607D range; in quick stop active the braking torque; else zero."""
        v = self.od.values
        dt = self.nominal_period_s if self._last_latch_s is None or self.deterministic else now - self._last_latch_s
        self._last_latch_s = now
        limit = min(int(v[MAX_TORQUE]), self.axis.scaling.max_torque_permille)
        enabled = self._torque_allowed()
        torque = 0
        self._limited = False
        if self.sm.state != State402.QUICK_STOP_ACTIVE:
            self._quick_stop = None
            target = int(v[TARGET_TORQUE])
            torque = max(-limit, min(limit, target))
            if self._outside * torque > 0:
                torque = 0  # outside the software limit: only torque back into the range acts
            self._limited = enabled and torque != target
        elif enabled:
            torque = self._braking_torque(dt, velocity_counts, limit)
        self.axis.torque_enabled = enabled
        self.axis.latch(torque if enabled else 0)
        if self.sm.state == State402.QUICK_STOP_ACTIVE and self._quick_stop is not None and self._quick_stop.stopped:
            self.sm.quick_stop_done(self._quick_stop.option)  # 0x605A 1-4: on to switch on disabled
            self._after_state_change()
        self._refresh_status()

    def _braking_torque(self, dt: float, velocity_counts: int, limit: int) -> int:
        """Quick stop (0x605A): a PI velocity loop (0x2402) follows a reference ramped to zero with the
        profile deceleration 0x6084 (options 1, 5) or the quick stop deceleration 0x6085 (2, 6), or set to
        zero at once (3, 4, 7, 8: at the torque limit), and then holds standstill; the torque moves by at
        most 0x6087 per second (no torque step on entry)."""
        v = self.od.values
        qs = self._quick_stop
        if qs is None:  # entering quick stop: start from the velocity and the torque acting now
            option = int(v[QUICK_STOP_OPTION])
            decel = {1: PROFILE_DECELERATION, 5: PROFILE_DECELERATION, 2: QUICK_STOP_DECELERATION,
                     6: QUICK_STOP_DECELERATION}.get(option)  # fmt: skip
            qs = _QuickStop(
                option,
                float(velocity_counts),
                float(v[decel]) if decel is not None else float("inf"),
                self.axis.torque_permille if self.axis.torque_enabled else 0,
            )
            self._quick_stop = qs
        step = qs.decel_ips2 * dt
        qs.velocity_ref = 0.0 if abs(qs.velocity_ref) <= step else qs.velocity_ref - step * (qs.velocity_ref > 0 or -1)
        gain_permille = int(v[QUICK_STOP_GAIN]) / int(v[(0x6076, 0)]) * 1000.0 / self.axis.scaling.increments_per_m
        error = qs.velocity_ref - velocity_counts
        integral = qs.integral_permille + gain_permille * error * dt / (int(v[QUICK_STOP_INTEGRAL_TIME]) * 1e-3)
        wanted = gain_permille * error + integral
        slope = int(v[TORQUE_SLOPE]) * dt
        bounded = max(-limit, qs.torque_permille - slope, min(limit, qs.torque_permille + slope, wanted))
        if bounded == wanted:  # integrate only while unsaturated (no windup)
            qs.integral_permille = integral
        qs.torque_permille = round(bounded)
        qs.stopped = qs.velocity_ref == 0.0 and abs(velocity_counts) <= int(v[VELOCITY_WINDOW])
        return qs.torque_permille

    def _check_limits(self, position_counts: int, velocity_counts: int) -> None:
        """At SYNC: crossing out of the 0x607D range or above 0x6080 gives an EMCY and, in operation
        enabled, a quick stop; coming back clears the error register's profile bit (EMCY 0x0000)."""
        v = self.od.values
        low, high = int(v[POSITION_LIMIT_MIN]), int(v[POSITION_LIMIT_MAX])
        outside = 0
        if low or high:  # 0 / 0: no software position limit (CiA 402)
            outside = 1 if position_counts > high else -1 if position_counts < low else 0
        overspeed = abs(velocity_counts) > int(v[MAX_MOTOR_SPEED])
        was_limited = bool(self._outside) or self._overspeed
        if outside and not self._outside:
            self._limit_reached(EmcyCode.POSITION_LIMIT)
        if overspeed and not self._overspeed:
            self._limit_reached(EmcyCode.VELOCITY_LIMIT)
        self._outside, self._overspeed = outside, overspeed
        if was_limited and not (outside or overspeed):
            register = int(v[ERROR_REGISTER]) & ~_ERR_PROFILE
            v[ERROR_REGISTER] = 0 if register == _ERR_GENERIC else register
            if v[ERROR_REGISTER] == 0:
                self._emcy(EmcyCode.NO_ERROR)

    def _limit_reached(self, code: int) -> None:
        v = self.od.values
        v[ERROR_REGISTER] = int(v[ERROR_REGISTER]) | _ERR_GENERIC | _ERR_PROFILE
        self._emcy(code)
        if self.sm.state == State402.OPERATION_ENABLED:
            self.sm.quick_stop(int(v[QUICK_STOP_OPTION]))
            self._after_state_change()

    def _after_state_change(self) -> None:
        """Outside SYNC: torque off at once if no longer allowed (torque on waits for SYNC)."""
        if self.axis.torque_enabled and not self._torque_allowed():
            self._settle(self.now())
            self.axis.torque_enabled = False
            self._limited = False
        self._refresh_status()

    def _refresh_status(self) -> None:
        v = self.od.values
        limit = bool(self._outside) or self._overspeed
        qs = self._quick_stop
        following = self.axis.torque_enabled and self.sm.state == State402.OPERATION_ENABLED
        v[STATUSWORD] = (
            self.sm.statusword_bits
            | (SW_WARNING if limit else 0)
            | (SW_INTERNAL_LIMIT if self._limited or limit else 0)
            | (SW_TARGET_REACHED if qs is not None and qs.stopped else 0)
            | (SW_FOLLOWING if following else 0)
        )
        v[MODE_DISPLAY] = v[MODE]

    def _fault(self, code: int) -> None:
        v = self.od.values
        v[ERROR_CODE] = code
        self.sm.fault()
        self._fault_since_s = self.now()
        self._after_state_change()

    def _connection_aborted(self, code: int) -> None:
        """In operation enabled, the reaction 0x6007 selects: 0 none, 1 fault, 2 disable voltage,
        3 quick stop."""
        if self.sm.state != State402.OPERATION_ENABLED:
            return
        option = int(self.od.values[(0x6007, 0)])
        if option == 1:
            self._fault(code)
        elif option == 2:
            self.sm.disable_voltage()
        elif option == 3:
            self.sm.quick_stop(int(self.od.values[(0x605A, 0)]))
        self._after_state_change()

    def _communication_loss(self, code: int) -> None:
        v = self.od.values
        v[ERROR_REGISTER] = int(v[ERROR_REGISTER]) | _ERR_GENERIC | _ERR_COMMUNICATION
        self._emcy(code)
        self._connection_aborted(code)

    def internal_error(self) -> None:
        """A handler raised (a bug, or the plant failed): EMCY 0x6100 and fault, as a drive would."""
        v = self.od.values
        v[ERROR_REGISTER] = int(v[ERROR_REGISTER]) | _ERR_GENERIC
        self.axis.torque_enabled = False
        self._emcy(INTERNAL_SOFTWARE_ERROR)
        self._fault(INTERNAL_SOFTWARE_ERROR)

    def _emcy(self, code: int) -> None:
        if self.nmt_state == NmtState.STOPPED:
            return
        v = self.od.values
        history = [int(v[(0x1003, s)]) for s in range(1, 8)]
        for s, value in enumerate([code, *history], start=1):
            v[(0x1003, s)] = value
        v[(0x1003, 0)] = min(8, int(v[(0x1003, 0)]) + 1)
        self._transmit(EMCY_BASE + self.node_id, struct.pack("<HB5x", code, int(v[ERROR_REGISTER])))

    def _pack(self, t: _Tpdo) -> bytes:
        v = self.od.values
        return t.layout.struct.pack(*[v[k] for k in t.layout.keys])

    def _send_tpdo(self, t: _Tpdo, payload: bytes | None = None) -> None:
        t.last = payload if payload is not None else self._pack(t)
        self._transmit(t.cob_id, t.last)

    # ---- timers -------------------------------------------------------------------------------

    def poll(self) -> float:
        """Run due timers now; return the drive time (s) of the next timer due."""
        return self._run_timers(self.now())

    def _run_timers(self, now: float) -> float:
        next_due = now + 0.05
        operational = self.nmt_state == NmtState.OPERATIONAL
        if self.sm.state == State402.FAULT_REACTION_ACTIVE:
            if now - self._fault_since_s >= self.nominal_period_s:
                self.sm.fault_reaction_done()
                self._refresh_status()
            else:
                next_due = min(next_due, self._fault_since_s + self.nominal_period_s)
        for c in self._consumers.values():
            if c.last_rx_s is not None:
                if now - c.last_rx_s > c.timeout_s:
                    c.last_rx_s = None  # re-armed by the next heartbeat
                    self._communication_loss(EmcyCode.HEARTBEAT_LOSS)
                else:
                    next_due = min(next_due, c.last_rx_s + c.timeout_s)
        for r in self._rpdos:
            if r is not None and r.deadline_s > 0 and r.last_rx_s is not None and operational:
                if now - r.last_rx_s > r.deadline_s:
                    r.last_rx_s = None
                    self._communication_loss(EmcyCode.RPDO_TIMEOUT)
                else:
                    next_due = min(next_due, r.last_rx_s + r.deadline_s)
        period = self._heartbeat_period_s
        if period > 0:
            if now >= self._next_heartbeat_s:
                self._transmit(HEARTBEAT_BASE + self.node_id, bytes([self.nmt_state]))
                self._next_heartbeat_s = max(self._next_heartbeat_s + period, now)
            next_due = min(next_due, self._next_heartbeat_s)
        if operational:
            for t in self._tpdos:
                if t is not None and t.trans_type >= 254 and t.event_s > 0:
                    if now >= t.next_event_s:
                        self._send_tpdo(t)
                        t.next_event_s = max(t.next_event_s + t.event_s, now)
                    next_due = min(next_due, t.next_event_s)
        return next_due

    # ---- object access ------------------------------------------------------------------------

    def _sdo_read(self, index: int, subindex: int) -> bytes:
        e = self.od.entry(index, subindex)
        if not e.readable:
            raise SdoAbort(SdoAbortCode.WRITE_ONLY)
        return e.encode(self.od.values[(index, subindex)])

    def _sdo_write(self, index: int, subindex: int, data: bytes) -> None:
        e = self.od.entry(index, subindex)
        if not e.writable:
            raise SdoAbort(SdoAbortCode.READ_ONLY)
        value = e.decode(data)
        e.check_range(value)
        self._write((index, subindex), value)
        self._after_state_change()

    def _write(self, key: tuple[int, int], value: Value) -> None:
        """Store a value written by SDO or RPDO, with the object's own rules (SdoAbort to refuse)."""
        v = self.od.values
        if key == TARGET_TORQUE:  # the hot path: every cycle, any value is valid
            v[key] = value
            return
        index, sub = key
        if key == CONTROLWORD:
            v[key] = value
            before = self.sm.state
            self.sm.controlword(int(value), int(v[(0x605A, 0)]))
            if before == State402.FAULT and self.sm.state != State402.FAULT:
                self._clear_errors()
            return
        if key == MODE:
            if value not in _SUPPORTED_MODES:
                raise SdoAbort(SdoAbortCode.VALUE_INVALID)
        elif RPDO_COMM <= index < RPDO_COMM + N_PDO or TPDO_COMM <= index < TPDO_COMM + N_PDO:
            self._check_comm(index, sub, int(value))
        elif RPDO_MAP <= index < RPDO_MAP + N_PDO or TPDO_MAP <= index < TPDO_MAP + N_PDO:
            self._check_mapping(index, sub, int(value))
        elif index == 0x1005:
            if int(value) & (0x40000000 | PDO_EXTENDED_FRAME):
                raise SdoAbort(SdoAbortCode.VALUE_INVALID)  # this node is a SYNC consumer only
        elif index == 0x1016:
            producer = (int(value) >> 16) & 0xFF
            for s in range(1, int(v[(0x1016, 0)]) + 1):
                other = int(v[(0x1016, s)])
                if s != sub and producer and other & 0xFFFF and (other >> 16) & 0xFF == producer:
                    raise SdoAbort(SdoAbortCode.PARAMETER_INCOMPATIBLE)
        v[key] = value
        if index == 0x1017:
            self._heartbeat_period_s = int(value) / 1000.0
        elif 0x1000 <= index < 0x2000 and index not in (0x1003, 0x1006):
            self._rebuild()

    def _clear_errors(self) -> None:
        v = self.od.values
        v[ERROR_CODE] = 0
        v[ERROR_REGISTER] = 0
        self._emcy(EmcyCode.NO_ERROR)

    def _check_comm(self, index: int, sub: int, value: int) -> None:
        receive = index < TPDO_COMM
        if sub == 1:
            current = int(self.od.values[(index, 1)])
            if value & PDO_EXTENDED_FRAME:
                raise SdoAbort(SdoAbortCode.VALUE_INVALID)
            if not value & PDO_NOT_VALID:
                if not current & PDO_NOT_VALID and (current ^ value) & 0x7FF:
                    raise SdoAbort(SdoAbortCode.VALUE_INVALID)  # change the COB-ID of a valid PDO
                if value & 0x7FF in _RESTRICTED:
                    raise SdoAbort(SdoAbortCode.VALUE_INVALID)
        elif sub == 2 and value not in (_RPDO_TYPES if receive else _TPDO_TYPES):
            raise SdoAbort(SdoAbortCode.VALUE_INVALID)

    def _check_mapping(self, index: int, sub: int, value: int) -> None:
        receive = index < TPDO_MAP
        comm = (RPDO_COMM if receive else TPDO_COMM) + (index & 0xFF)
        if not int(self.od.values[(comm, 1)]) & PDO_NOT_VALID:
            raise SdoAbort(SdoAbortCode.UNSUPPORTED_ACCESS)  # disable the PDO first
        if sub == 0:
            pdo.check_count(self.od, index, value, receive)
        else:
            if int(self.od.values[(index, 0)]) != 0:
                raise SdoAbort(SdoAbortCode.UNSUPPORTED_ACCESS)  # set sub0 to 0 first
            if value:
                pdo.mapped_field(self.od, value, receive)
