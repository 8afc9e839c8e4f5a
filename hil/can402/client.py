"""The station-side client of one CiA 402 servo drive (real or emulated) on any python-can bus.

`setup()` configures the drive over SDO (CST mode, max torque, heartbeats, deadline, the 1 kHz
process image), starts it and walks the CiA 402 state machine to operation enabled. Each cycle,
`sync()` sends SYNC and waits for this cycle's TPDOs, and `send_torque()` sets the target torque the
drive applies at the next SYNC (one cycle of actuation delay: docs/architecture.md, "The control cycle
of a station"). Its RPDO goes on the bus right before that SYNC, so the drive handles both in one
wake-up; if send_torque() was not called in a cycle, no RPDO is sent (and the drive's RPDO deadline
monitoring sees it). The client reads the bus itself, in the caller's thread: EMCYs and heartbeats are
handled while it waits.
"""

from __future__ import annotations

import math
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import can

from hil.can402.pdo import Field, PdoLayout
from hil.can402.protocol import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    EMCY_BASE,
    HEARTBEAT_BASE,
    MODE_CST,
    NMT_ID,
    PDO_NOT_VALID,
    RPDO_BASES,
    SDO_RX_BASE,
    SDO_TX_BASE,
    SW_INTERNAL_LIMIT,
    SW_WARNING,
    SYNC_ID,
    TPDO_BASES,
    NmtCommand,
    NmtState,
    SdoAbort,
    SdoAbortCode,
    State402,
    decode_statusword,
)
from hil.can402.sdo_client import SdoClient
from hil.device.scaling import CLIENT_NODE_ID, STATION_HEARTBEAT_S, DriveScaling, ForceSensor

# The usual 1 kHz CST image (docs/architecture.md, "The CAN process image"); TPDO2 carries velocity and the
# scaling's force sensor.
RPDO1 = (Field(0x6040, 0, "H"), Field(0x6071, 0, "h"))
TPDO1 = (Field(0x6041, 0, "H"), Field(0x6064, 0, "i"), Field(0x6077, 0, "h"))
TPDO2_VELOCITY = Field(0x606C, 0, "i")
DRIVE_LOST_MISSED_CYCLES = 10  # with the heartbeat silent: SYNCs in a row the drive did not answer


# what became of each frame the client received (DriveClient.rx_counts): every frame is counted once
RX_OUTCOMES = (
    "tpdo", "sdo_response", "emcy", "heartbeat",
    "short_pdo", "short_emcy", "bad_heartbeat", "not_for_us", "not_data_frame",
)  # fmt: skip

# aborts meaning "this drive has no such object": optional objects are then skipped
_ABSENT = (SdoAbortCode.NO_OBJECT, SdoAbortCode.NO_SUBINDEX, SdoAbortCode.UNSUPPORTED_ACCESS, SdoAbortCode.READ_ONLY)


def force_field(sensor: ForceSensor) -> Field:
    """The PDO field of a force-sensor object."""
    return Field(sensor.index, sensor.subindex, sensor.fmt)


class DriveError(Exception):
    """The drive did not do what the client asked (timeout, refusal, unexpected state)."""


@dataclass(frozen=True)
class Emcy:
    """An emergency message: error code (e.g. 0x8130), error register, manufacturer bytes."""

    node_id: int
    code: int
    register: int
    data: bytes
    time_s: float  # time.monotonic() at reception


class Feedback(NamedTuple):
    """One cycle's feedback in SI units. complete is False when a TPDO did not arrive in time; the
    missing values are then the last ones received. (A NamedTuple: one is built every period, at a
    quarter of a frozen dataclass's cost.)"""

    cycle: int
    position_m: float
    velocity_mps: float
    force_n: float
    torque_n: float
    statusword: int
    state: State402 | None
    complete: bool

    @property
    def internal_limit(self) -> bool:
        """Statusword bit 11: a limit acts (torque clamped, outside 0x607D, above 0x6080)."""
        return bool(self.statusword & SW_INTERNAL_LIMIT)

    @property
    def warning(self) -> bool:
        """Statusword bit 7: outside the software position limit or above the max motor speed."""
        return bool(self.statusword & SW_WARNING)


class DriveClient:
    """Client of drive `node_id` on `bus`, converting with `scaling` (the drive's resolution).

    cycle_period_s: the SYNC period (s), written to 0x1006; heartbeat_period_s: how often (s) this
    client (node client_node_id) produces its heartbeat, counted in sync() calls so that logical-time
    runs stay deterministic, or, with heartbeat_clock (e.g. time.monotonic, for real-time stations,
    whose overruns skip cycles and would stretch a counted period), on that clock;
    heartbeat_timeout_s: the drive's consumer time for it (0x1016);
    drive_heartbeat_s: the drive's producer time (0x1017); rpdo_deadline_s: RPDO1 deadline (0x1400
    sub5); abort_option: 0x6007; feedback_timeout_s: how long sync() waits for the TPDOs. The force
    sensor is the object `scaling.force_sensor` names (in counts of scaling.force_resolution_n).
    on_emcy: called for each EMCY, in the thread that called the client. Setting produce_heartbeat
    False silences this client's heartbeat (to rehearse a lost station).
    drive_lost_after_s: heartbeat consumer on the drive (None: off): once a heartbeat of the drive
    has been received, sync() sets `drive_lost` (latched) when none came for this long (s, wall
    clock) and the drive has not answered the last DRIVE_LOST_MISSED_CYCLES SYNCs either (a stall of
    the caller's own process, which delays both clocks' evidence, is not a lost drive); the caller
    then stops commanding it (see shutdown()).
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        scaling: DriveScaling,
        *,
        cycle_period_s: float = 1e-3,
        client_node_id: int = CLIENT_NODE_ID,
        heartbeat_period_s: float = STATION_HEARTBEAT_S,
        heartbeat_timeout_s: float = 0.35,
        drive_heartbeat_s: float = 0.1,
        rpdo_deadline_s: float = 0.1,
        abort_option: int = 1,
        feedback_timeout_s: float | None = None,
        sdo_timeout_s: float = 0.5,
        state_timeout_s: float = 0.5,
        on_emcy: Callable[[Emcy], None] | None = None,
        drive_lost_after_s: float | None = None,
        heartbeat_clock: Callable[[], float] | None = None,
    ) -> None:
        if not 1 <= node_id <= 127 or not 1 <= client_node_id <= 127 or node_id == client_node_id:
            raise ValueError(f"node ids must be distinct and in 1..127, got {node_id}, {client_node_id}")
        if not cycle_period_s > 0:
            raise ValueError(f"cycle_period_s must be > 0, got {cycle_period_s}")
        self.bus = bus
        self.node_id = node_id
        self.scaling = scaling
        self.cycle_period_s = cycle_period_s
        self.client_node_id = client_node_id
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.drive_heartbeat_s = drive_heartbeat_s
        self.rpdo_deadline_s = rpdo_deadline_s
        self.abort_option = abort_option
        self.feedback_timeout_s = 0.8 * cycle_period_s if feedback_timeout_s is None else feedback_timeout_s
        self.sdo_timeout_s = sdo_timeout_s
        self.state_timeout_s = state_timeout_s
        self.on_emcy = on_emcy
        self.drive_lost_after_s = drive_lost_after_s
        self.drive_lost = False
        self.last_drive_heartbeat_s: float | None = None  # time.monotonic() of the newest heartbeat
        self._heartbeat_every = max(1, round(heartbeat_period_s / cycle_period_s))
        self._heartbeat_period_s = heartbeat_period_s
        self._heartbeat_clock = heartbeat_clock
        self._next_heartbeat_s = -float("inf")
        self.produce_heartbeat = True
        self.rpdo1 = PdoLayout(RPDO1)
        self.tpdo1 = PdoLayout(TPDO1)
        self.tpdo2 = PdoLayout((TPDO2_VELOCITY, force_field(scaling.force_sensor)))
        self._tpdo1_id = TPDO_BASES[0] + node_id
        self._tpdo2_id = TPDO_BASES[1] + node_id
        self.sdo = SdoClient(self._sdo_request)
        self.emcys: deque[Emcy] = deque(maxlen=1000)
        self.emcy_count = 0
        self.missed_feedback = 0  # cycles whose TPDOs did not all arrive in time
        self.missed_in_row = 0  # consecutive such cycles, up to now
        self.stale_frames = 0  # TPDOs that arrived after their cycle's timeout
        self.fault_count = 0  # entries into fault seen in the statusword
        self.quick_stop_count = 0  # entries into quick stop active seen in the statusword
        self.limit_events = 0  # rising edges of statusword bit 11 (internal limit active)
        self.warning_events = 0  # rising edges of statusword bit 7 (warning)
        self.nonfinite_torque = 0  # send_torque() calls with a NaN or infinite force (sent as 0 N)
        self.rx_counts: dict[str, int] = dict.fromkeys(RX_OUTCOMES, 0)
        self.drive_nmt_state: NmtState | None = None
        self.unsupported: list[tuple[int, int]] = []  # optional objects the drive refused in setup()
        self.cycle = 0
        self._sdo_response: bytes | None = None
        self._got: set[int] = set()
        self._raw1: tuple[int, int, int] = (0, 0, 0)
        self._raw2: tuple[int, int] = (0, 0)
        self._controlword = CW_DISABLE_VOLTAGE
        self._torque_permille = 0
        self._last_state: State402 | None = None
        self._last_statusword = 0
        self._closed = False
        self._rpdo_due = False
        self._late = True  # drain what came before the first cycle
        self._rpdo_msg = can.Message(arbitration_id=RPDO_BASES[0] + node_id, data=bytes(4), is_extended_id=False)
        self._sync_msg = can.Message(arbitration_id=SYNC_ID, data=b"", is_extended_id=False)
        self._heartbeat_msg = can.Message(
            arbitration_id=HEARTBEAT_BASE + client_node_id, data=bytes([NmtState.OPERATIONAL]), is_extended_id=False
        )

    # ---- bus reception ----------------------------------------------------------------------

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg, timeout=self.sdo_timeout_s)
        except can.CanError as exc:
            raise DriveError(f"node {self.node_id}: send failed: {exc}") from exc

    def _dispatch(self, msg: can.Message) -> None:
        outcome = self._take(msg)
        self.rx_counts[outcome] += 1

    def _take(self, msg: can.Message) -> str:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return "not_data_frame"
        cob = msg.arbitration_id
        data = msg.data
        if cob == self._tpdo2_id:
            if len(data) < self.tpdo2.size:
                return "short_pdo"
            self._raw2 = self.tpdo2.struct.unpack_from(data)  # type: ignore[assignment]
            self._got.add(cob)
            return "tpdo"
        if cob == self._tpdo1_id:
            if len(data) < self.tpdo1.size:
                return "short_pdo"
            self._raw1 = self.tpdo1.struct.unpack_from(data)  # type: ignore[assignment]
            self._got.add(cob)
            self._track_state(self._raw1[0])
            return "tpdo"
        if cob == SDO_TX_BASE + self.node_id:
            self._sdo_response = bytes(data).ljust(8, b"\0")
            return "sdo_response"
        if cob == EMCY_BASE + self.node_id:
            if len(data) < 3:
                return "short_emcy"
            code, register = struct.unpack_from("<HB", data)
            emcy = Emcy(self.node_id, code, register, bytes(data[3:]), time.monotonic())
            self.emcys.append(emcy)
            self.emcy_count += 1
            if self.on_emcy is not None:
                self.on_emcy(emcy)
            return "emcy"
        if cob == HEARTBEAT_BASE + self.node_id:
            if len(data) != 1:
                return "bad_heartbeat"
            self.last_drive_heartbeat_s = time.monotonic()
            try:
                self.drive_nmt_state = NmtState(data[0] & 0x7F)
            except ValueError:
                self.drive_nmt_state = None
                return "bad_heartbeat"
            return "heartbeat"
        return "not_for_us"

    def _track_state(self, statusword: int) -> None:
        state = decode_statusword(statusword)
        if state == State402.FAULT and self._last_state != State402.FAULT:
            self.fault_count += 1
        if state == State402.QUICK_STOP_ACTIVE and self._last_state != State402.QUICK_STOP_ACTIVE:
            self.quick_stop_count += 1
        rising = statusword & ~self._last_statusword
        if rising & SW_INTERNAL_LIMIT:
            self.limit_events += 1
        if rising & SW_WARNING:
            self.warning_events += 1
        self._last_state = state
        self._last_statusword = statusword

    def poll(self) -> None:
        """Handle every frame already received (EMCYs, heartbeats), without waiting."""
        while (msg := self.bus.recv(0.0)) is not None:
            self._dispatch(msg)

    def _wait(self, done: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not done():
            remaining = deadline - time.monotonic()
            msg = self.bus.recv(max(0.0, remaining))  # past the deadline, still take what is queued
            if msg is not None:
                self._dispatch(msg)
            elif remaining <= 0:
                return False
        return True

    # ---- SDO and NMT ------------------------------------------------------------------------

    def _sdo_request(self, data: bytes) -> bytes:
        self._sdo_response = None
        self._send(can.Message(arbitration_id=SDO_RX_BASE + self.node_id, data=data, is_extended_id=False))
        if not self._wait(lambda: self._sdo_response is not None, self.sdo_timeout_s):
            index, subindex = struct.unpack_from("<HB", data, 1)
            abort = struct.pack("<BHBI", 0x80, index, subindex, SdoAbortCode.TIMEOUT)
            self._send(can.Message(arbitration_id=SDO_RX_BASE + self.node_id, data=abort, is_extended_id=False))
            raise DriveError(f"node {self.node_id}: no SDO response for 0x{index:04X}:{subindex:02X}")
        assert self._sdo_response is not None
        return self._sdo_response

    def nmt(self, command: NmtCommand) -> None:
        """Send an NMT command to the drive."""
        self._send(can.Message(arbitration_id=NMT_ID, data=bytes([command, self.node_id]), is_extended_id=False))

    # ---- configuration and state machine ----------------------------------------------------

    def _map_pdo(self, comm: int, mapping: int, cob_id: int, fields: tuple[Field, ...], deadline_ms: int) -> None:
        """The standard remapping procedure: disable, clear, map, count, enable."""
        w = self.sdo.write
        w(comm, 1, cob_id | PDO_NOT_VALID, "I")
        w(comm, 2, 1, "B")  # synchronous, every SYNC
        if deadline_ms:
            self._optional(comm, 5, deadline_ms, "H")
        w(mapping, 0, 0, "B")
        for sub, f in enumerate(fields, start=1):
            w(mapping, sub, f.mapping, "I")
        w(mapping, 0, len(fields), "B")
        w(comm, 1, cob_id, "I")

    def _optional(self, index: int, subindex: int, value: int, fmt: str) -> None:
        """Write an object a drive may lack (monitoring, cycle period); record it in `unsupported`."""
        try:
            self.sdo.write(index, subindex, value, fmt)
        except SdoAbort as exc:
            if exc.code not in _ABSENT:
                raise
            self.unsupported.append((index, subindex))

    def _disable_pdo(self, comm: int) -> None:
        cob = self.sdo.read(comm, 1, "I")
        if not cob & PDO_NOT_VALID:
            self.sdo.write(comm, 1, cob | PDO_NOT_VALID, "I")

    def setup(self) -> None:
        """Configure the drive and bring it to operation enabled in CST with zero torque."""
        self.poll()
        self.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
        device_type = self.sdo.read(0x1000, 0, "I")
        if device_type & 0xFFFF != 402:
            raise DriveError(f"node {self.node_id} is not a CiA 402 drive (0x1000 = 0x{device_type:08X})")
        w = self.sdo.write
        n = self.node_id
        w(0x6071, 0, 0, "h")
        w(0x6060, 0, MODE_CST, "b")
        w(0x6072, 0, self.scaling.max_torque_permille, "H")
        self._set_limits()
        self._optional(0x6007, 0, self.abort_option, "h")
        self._optional(0x1006, 0, round(self.cycle_period_s * 1e6), "I")
        w(0x1017, 0, round(self.drive_heartbeat_s * 1000), "H")
        self._map_pdo(0x1400, 0x1600, RPDO_BASES[0] + n, RPDO1, round(self.rpdo_deadline_s * 1000))
        self._map_pdo(0x1800, 0x1A00, TPDO_BASES[0] + n, TPDO1, 0)
        self._map_pdo(0x1801, 0x1A01, TPDO_BASES[1] + n, self.tpdo2.fields, 0)
        for comm in (0x1401, 0x1402, 0x1403, 0x1802, 0x1803):
            self._disable_pdo(comm)
        self._optional(0x1016, 1, self.client_node_id << 16 | round(self.heartbeat_timeout_s * 1000), "I")
        self.nmt(NmtCommand.START)
        self.enable()
        self.last_drive_heartbeat_s = time.monotonic()  # its producer runs since 0x1017 was written

    def _set_limits(self) -> None:
        """0x607D software position limit, 0x6080 max motor speed, 0x605A quick stop option from the
        scaling; a drive without 0x607D or 0x6080 is refused when a limit is asked for."""
        sc = self.scaling
        low, high = sc.position_limit_counts()
        if (low, high) == (0, 0):
            self._optional(0x607D, 1, 0, "i")
            self._optional(0x607D, 2, 0, "i")
        else:
            self.sdo.write(0x607D, 1, low, "i")
            self.sdo.write(0x607D, 2, high, "i")
        if sc.max_velocity_mps is not None:
            self.sdo.write(0x6080, 0, max(1, sc.velocity_counts(sc.max_velocity_mps)), "I")
        self._optional(0x605A, 0, sc.quick_stop_option, "h")

    @property
    def state(self) -> State402 | None:
        """The drive's state, read now over SDO."""
        return decode_statusword(self.sdo.read(0x6041, 0, "H"))

    def _command(self, controlword: int, expected: State402) -> None:
        self.sdo.write(0x6040, 0, controlword, "H")
        deadline = time.monotonic() + self.state_timeout_s
        while (state := self.state) != expected:
            if time.monotonic() > deadline:
                raise DriveError(f"node {self.node_id}: controlword 0x{controlword:04X} gave {state}, not {expected}")

    def enable(self) -> None:
        """Walk the state machine to operation enabled (fault reset first if in fault), zero torque."""
        self._torque_permille = 0
        state = self.state
        if state in (State402.FAULT, State402.FAULT_REACTION_ACTIVE):
            self.sdo.write(0x6040, 0, CW_DISABLE_VOLTAGE, "H")
            self._command(CW_FAULT_RESET, State402.SWITCH_ON_DISABLED)
        elif state == State402.QUICK_STOP_ACTIVE:
            self._command(CW_DISABLE_VOLTAGE, State402.SWITCH_ON_DISABLED)
        self.sdo.write(0x6071, 0, 0, "h")
        self._command(CW_SHUTDOWN, State402.READY_TO_SWITCH_ON)
        self._command(CW_SWITCH_ON, State402.SWITCHED_ON)
        self._command(CW_ENABLE_OPERATION, State402.OPERATION_ENABLED)
        self._controlword = CW_ENABLE_OPERATION

    # ---- the cycle --------------------------------------------------------------------------

    def sync(self) -> Feedback:
        """Send SYNC and wait (up to feedback_timeout_s) for this cycle's TPDOs; return them in SI."""
        if self._late:  # TPDOs of a timed-out cycle may still come: drop them, not take them as ours
            while (msg := self.bus.recv(0.0)) is not None:
                if msg.arbitration_id in (self._tpdo1_id, self._tpdo2_id):
                    self.stale_frames += 1
                self._dispatch(msg)
        got = self._got
        got.clear()
        if self.produce_heartbeat and self._heartbeat_due():
            self._send(self._heartbeat_msg)
        if self._rpdo_due:
            self._send_rpdo()
        self._send(self._sync_msg)
        deadline = time.monotonic() + self.feedback_timeout_s
        recv, dispatch = self.bus.recv, self._dispatch
        while len(got) < 2:
            remaining = deadline - time.monotonic()
            msg = recv(max(0.0, remaining))  # past the deadline, still take what is already queued
            if msg is not None:
                dispatch(msg)
            elif remaining <= 0:
                break
        complete = len(got) == 2
        self._late = not complete
        if complete:
            self.missed_in_row = 0
        else:
            self.missed_feedback += 1
            self.missed_in_row += 1
            if (
                self.drive_lost_after_s is not None and self.last_drive_heartbeat_s is not None
                and self.missed_in_row >= DRIVE_LOST_MISSED_CYCLES
                and time.monotonic() - self.last_drive_heartbeat_s > self.drive_lost_after_s
            ):
                self.drive_lost = True
        sc = self.scaling
        statusword, position, torque = self._raw1
        velocity, force = self._raw2
        fb = Feedback(
            self.cycle, sc.position_m(position), sc.velocity_mps(velocity), sc.force_n(force), sc.torque_n(torque),
            statusword, decode_statusword(statusword), complete,
        )  # fmt: skip
        self.cycle += 1
        return fb

    def _heartbeat_due(self) -> bool:
        if self._heartbeat_clock is None:
            return self.cycle % self._heartbeat_every == 0
        now = self._heartbeat_clock()
        if now < self._next_heartbeat_s:
            return False
        self._next_heartbeat_s = now + self._heartbeat_period_s
        return True

    def send_torque(self, force_n: float) -> int:
        """Set the actuator force (N) for the next SYNC (RPDO1 goes out right before it in sync());
        returns the target torque in per mille, as sent. A NaN or infinite force is sent as 0 N (torque
        off, the state a drive falls back to) and counted in `nonfinite_torque`."""
        if not math.isfinite(force_n):
            self.nonfinite_torque += 1
            force_n = 0.0
        self._torque_permille = self.scaling.torque_permille(force_n)
        self._rpdo_due = True
        return self._torque_permille

    def _send_rpdo(self) -> None:
        self._rpdo_due = False
        self._rpdo_msg.data = bytearray(self.rpdo1.struct.pack(self._controlword, self._torque_permille))
        self._send(self._rpdo_msg)

    def shutdown(self) -> None:
        """Torque zero, then switch on disabled; stop the drive's monitoring of this client. Idempotent.

        A drive found in fault is left there (torque is off; the fault stays visible for diagnosis).
        A lost drive (drive_lost) gets the zero-torque, disable-voltage RPDO only: nobody answers SDOs."""
        if self._closed:
            return
        self._closed = True
        self._controlword = CW_DISABLE_VOLTAGE
        self._torque_permille = 0
        self._send_rpdo()
        if self.drive_lost:
            return
        self.sdo.write(0x6071, 0, 0, "h")
        self.sdo.write(0x6040, 0, CW_DISABLE_VOLTAGE, "H")
        if (0x1016, 1) not in self.unsupported:
            self.sdo.write(0x1016, 1, 0, "I")
        self.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
        state = self.state
        if state not in (State402.SWITCH_ON_DISABLED, State402.FAULT):
            raise DriveError(f"node {self.node_id} did not reach switch on disabled ({state})")
