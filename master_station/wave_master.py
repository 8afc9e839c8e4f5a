"""Wave-variable master: the device's velocity goes out as a forward wave and the backward wave comes
back as a force (`hil.wave.master_port`): u_m = -F_m, with F_m = b dx_m - sqrt(2b) w_s(t-T)."""

from __future__ import annotations

from hil.bilateral import SLAVE_AT_REST, BilateralCommand, SlaveSample
from hil.wave import WaveParams, master_port


class WaveMaster:
    """The master half of the wave-variable scheme, with wave impedance b (N s/m)."""

    def __init__(self, params: WaveParams) -> None:
        self.params = params

    def step(
        self, x: float, v: float, f_h: float, dt_s: float | None = None, *, slave: SlaveSample = SLAVE_AT_REST
    ) -> BilateralCommand:
        """x (m), v (m/s), f_h (unused) and the delayed slave sample (its backward wave): the device force
        (N) and the forward wave to send."""
        force, wave = master_port(self.params.impedance_nspm, v, slave.wave)
        return BilateralCommand(-force, slave.x_s - x, wave)
