"""Reading the peer's states at a steady lag, so that a state delivered a little late is not read late.

A station reads the peer's newest state at the start of each of its control periods. Each state
reaches it after the channel's delay plus a jitter (its sender's thread, the network or netem, its own
Zenoh thread): 0.3-2 ms on a loaded two-core host. Whatever phase the two loops run at, a share of the
periods then find the state of the period before, which the offline engine's delay line never delivers.

`SteadyLag` instead reads, in period k, the state the peer sent in its period k - L. L (in periods) is
fixed once, as the `quantile` of the lags at which the newest state stood over the first `window` periods
(by default those of the first second; the newest state is read until then) plus `margin` periods; it
stays fixed, so that the delay the law sees is constant, as it is in the offline engine (a lag
re-estimated as it goes moved between two values and made the delay vary). The margin is for the
arrivals' phase: the peer publishes at the end of its cycle's work, which drifts by tens of microseconds
within a run, so arrivals that sat just inside a period in the first second can fall just past it later,
and without the margin a growing share of them was read a period late (up to a third at T = 1 s). The
margin is a time, 1 ms by default (one period at 1 kHz, two at 2 kHz), because the arrivals' drift and
jitter are: at 2 kHz a margin of one period still left 1-36 % of the reads late. With the 0.95 quantile
and that margin the state is there in nearly every period, at the cost of the millisecond or so by which L
exceeds the newest state's usual lag; a state later than that is read late, as without the reader. The
peer's period is taken from the state's time (its t_s, k_peer periods of the same length): no common clock
is needed. A new peer incarnation (another boot_id) starts over. quantile 0 reads the newest state, as it
comes.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from hil.net.link import Received

STEADY_LAG_QUANTILE = 0.95  # the stations' default
STEADY_LAG_MARGIN_S = 1e-3  # the margin added to the quantile's lag by default (s), in whole periods


def default_margin(period_s: float) -> int:
    """The periods of margin by default: STEADY_LAG_MARGIN_S in whole periods, at least one (1 at 1 kHz, 2 at 2 kHz)."""
    return max(1, round(STEADY_LAG_MARGIN_S / period_s))


class SteadyLag:
    """The peer's states read at a steady lag: see the module docstring. period_s (s): both stations' control
    period; quantile in [0, 1); window: the periods whose lags fix L (None: those of the first second); margin:
    periods added to the quantile's lag (None: `default_margin`, a millisecond's worth)."""

    def __init__(
        self, period_s: float, quantile: float = 0.95, window: int | None = None, margin: int | None = None
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        if not 0.0 <= quantile < 1.0:
            raise ValueError(f"quantile must be in [0, 1), got {quantile}")
        if window is None:
            window = max(1, round(1.0 / period_s))
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if margin is None:
            margin = default_margin(period_s)
        if margin < 0:
            raise ValueError(f"margin must be >= 0, got {margin}")
        self.period_s = period_s
        self.quantile = quantile
        self.window = window
        self.margin = margin
        self._lags: list[int] = []
        self._boot: int | None = None
        self.lag_periods: int | None = None  # L, once fixed
        self.reads = 0
        self.older_than_newest = 0  # reads that took a state older than the newest (its lag was above L)

    def _peer_period(self, received: Received) -> int:
        return round(received.msg.t_s / self.period_s)

    def pick(self, k: int, newest: Received, recent: Iterable[Received]) -> Received:
        """The state to use in period k: of the states received (`recent`, oldest first, newest among them;
        copied only when the newest is too new, so an inbox's deque may be passed as it fills), the newest
        from the peer's period k - L or before; the newest state if there is none such."""
        self.reads += 1
        if newest.msg.boot_id != self._boot:
            self._boot = newest.msg.boot_id
            self._lags.clear()
            self.lag_periods = None
        if self.quantile == 0.0:
            return newest
        lag = k - self._peer_period(newest)
        steady = self.lag_periods
        if steady is None:
            self._lags.append(lag)
            if len(self._lags) >= self.window:
                ranked = sorted(self._lags)
                self.lag_periods = ranked[min(len(ranked) - 1, int(self.quantile * len(ranked)))] + self.margin
                self._lags.clear()
            return newest
        if lag >= steady:
            return newest
        target = k - steady
        for r in reversed(list(recent)):  # newest first: the first at or before the target
            if r.msg.boot_id == self._boot and self._peer_period(r) <= target:
                if r is not newest:
                    self.older_than_newest += 1
                return r
        return newest

    def stats(self) -> dict[str, Any]:
        """For the station's summary: the quantile, the margin and L (periods; None until fixed), the reads and
        the share of them that took a state older than the newest."""
        return {
            "quantile": self.quantile,
            "margin_periods": self.margin,
            "lag_periods": self.lag_periods,
            "reads": self.reads,
            "older_than_newest_fraction": self.older_than_newest / self.reads if self.reads else 0.0,
        }
