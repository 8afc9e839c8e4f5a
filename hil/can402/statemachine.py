"""The CiA 402 power drive state machine: controlword in, state and statusword out.

Transition numbers follow CiA 402 (IEC 61800-7-201). Pure logic: the drive decides when to call it.
"""

from __future__ import annotations

from hil.can402.protocol import SW_REMOTE, State402

S = State402

_STATUS_BITS = {
    S.NOT_READY_TO_SWITCH_ON: 0x00,
    S.SWITCH_ON_DISABLED: 0x40,
    S.READY_TO_SWITCH_ON: 0x31,
    S.SWITCHED_ON: 0x33,
    S.OPERATION_ENABLED: 0x37,
    S.QUICK_STOP_ACTIVE: 0x17,
    S.FAULT_REACTION_ACTIVE: 0x1F,
    S.FAULT: 0x08,
}

# quick stop option codes (0x605A) that leave the drive in quick stop active once stopped; 0 (disable
# drive function) goes to switch on disabled at once, 1-4 once the drive has stopped
_STAY_IN_QUICK_STOP = (5, 6, 7, 8)


def _command(controlword: int) -> str:
    """Decode a controlword's command (bits 0-3) the way CiA 402 table 'device control commands' does."""
    if not controlword & 0x02:
        return "disable_voltage"
    if not controlword & 0x04:
        return "quick_stop"
    if not controlword & 0x01:
        return "shutdown"
    return "enable_operation" if controlword & 0x08 else "switch_on"


class StateMachine:
    """CiA 402 device control. `transitions` records each transition number taken (for tests/logs)."""

    def __init__(self) -> None:
        self.state = S.NOT_READY_TO_SWITCH_ON
        self._last_controlword = 0
        self.transitions: list[int] = []
        self._go(S.SWITCH_ON_DISABLED, 1)  # self-test done: transition 1

    def _go(self, state: State402, number: int) -> None:
        self.state = state
        self.transitions.append(number)

    @property
    def statusword_bits(self) -> int:
        """Statusword bits 0-6 and 9 (remote) for the current state."""
        return _STATUS_BITS[self.state] | SW_REMOTE

    def controlword(self, value: int, quick_stop_option: int = 6) -> None:
        """Apply a controlword (0x6040)."""
        rising_reset = bool(value & 0x80) and not self._last_controlword & 0x80
        previous = _command(self._last_controlword)
        self._last_controlword = value
        st = self.state
        if st == S.FAULT:
            if rising_reset:
                self._go(S.SWITCH_ON_DISABLED, 15)
            return
        if st in (S.FAULT_REACTION_ACTIVE, S.NOT_READY_TO_SWITCH_ON):
            return
        cmd = _command(value)
        if st == S.SWITCH_ON_DISABLED:
            if cmd == "shutdown":
                self._go(S.READY_TO_SWITCH_ON, 2)
        elif st == S.READY_TO_SWITCH_ON:
            if cmd in ("switch_on", "enable_operation"):
                self._go(S.SWITCHED_ON, 3)
                if cmd == "enable_operation":
                    self._go(S.OPERATION_ENABLED, 4)
            elif cmd in ("disable_voltage", "quick_stop"):
                self._go(S.SWITCH_ON_DISABLED, 7)
        elif st == S.SWITCHED_ON:
            if cmd == "enable_operation":
                self._go(S.OPERATION_ENABLED, 4)
            elif cmd == "shutdown":
                self._go(S.READY_TO_SWITCH_ON, 6)
            elif cmd in ("disable_voltage", "quick_stop"):
                self._go(S.SWITCH_ON_DISABLED, 10)
        elif st == S.OPERATION_ENABLED:
            if cmd == "switch_on":
                self._go(S.SWITCHED_ON, 5)
            elif cmd == "shutdown":
                self._go(S.READY_TO_SWITCH_ON, 8)
            elif cmd == "disable_voltage":
                self._go(S.SWITCH_ON_DISABLED, 9)
            elif cmd == "quick_stop":
                self.quick_stop(quick_stop_option)
        elif st == S.QUICK_STOP_ACTIVE:
            if cmd == "disable_voltage":
                self._go(S.SWITCH_ON_DISABLED, 12)
            elif cmd == "enable_operation" and previous != cmd and quick_stop_option in _STAY_IN_QUICK_STOP:
                # only a new enable operation command: a controlword that stayed at enable operation while
                # the drive quick-stopped itself (limit, 0x6007) does not end the quick stop
                self._go(S.OPERATION_ENABLED, 16)

    def quick_stop(self, quick_stop_option: int) -> None:
        """Transition 11 from operation enabled; with 0x605A = 0 (disable drive function) 12 follows at once,
        with 1-4 when the drive reports the stop (`quick_stop_done`)."""
        if self.state != S.OPERATION_ENABLED:
            return
        self._go(S.QUICK_STOP_ACTIVE, 11)
        if quick_stop_option == 0:
            self._go(S.SWITCH_ON_DISABLED, 12)

    def quick_stop_done(self, quick_stop_option: int) -> None:
        """The quick stop has brought the drive to a stop: transition 12 unless 0x605A says stay (5-8)."""
        if self.state == S.QUICK_STOP_ACTIVE and quick_stop_option not in _STAY_IN_QUICK_STOP:
            self._go(S.SWITCH_ON_DISABLED, 12)

    def disable_voltage(self) -> None:
        """Go to switch on disabled as a disable voltage command would (transitions 7, 9, 10, 12)."""
        numbers = {S.READY_TO_SWITCH_ON: 7, S.OPERATION_ENABLED: 9, S.SWITCHED_ON: 10, S.QUICK_STOP_ACTIVE: 12}
        number = numbers.get(self.state)
        if number is not None:
            self._go(S.SWITCH_ON_DISABLED, number)

    def fault(self) -> None:
        """A fault occurred: transition 13 to fault reaction active (from any state but fault)."""
        if self.state not in (S.FAULT, S.FAULT_REACTION_ACTIVE):
            self._go(S.FAULT_REACTION_ACTIVE, 13)

    def fault_reaction_done(self) -> None:
        """Transition 14: the fault reaction has completed."""
        if self.state == S.FAULT_REACTION_ACTIVE:
            self._go(S.FAULT, 14)
