"""The offline engine's channel: one direction of the link, in control periods, with outages.

A sample sent in period j arrives in period j + delay_periods, unless j falls in an outage (then it
is lost). A side sees the newest sample that has arrived and the newest report (sent on the same
channel, sparsely), and how many periods ago the newest sample arrived. Before t = 0 the link was up
and the sender at rest: until the first real sample arrives, the at-rest sample arrives every period.
A line holds the last delay_periods + 1 periods only: periods are sent and received in order.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Generic, TypeVar

S = TypeVar("S")
R = TypeVar("R")


class DelayLine(Generic[S, R]):
    """delay_periods >= 0; at_rest: what arrives before the first sample; outages: (first, end) period
    ranges (end excluded) whose samples and reports are lost."""

    def __init__(self, delay_periods: int, at_rest: S, outages: Sequence[tuple[int, int]] = ()) -> None:
        if delay_periods < 0:
            raise ValueError(f"delay_periods must be >= 0, got {delay_periods}")
        self.delay_periods = delay_periods
        self._outages = tuple(outages)
        # the periods still to arrive and the one arriving now (None: lost or skipped)
        self._samples: deque[S | None] = deque(maxlen=delay_periods + 1)
        self._sent = 0  # periods sent so far
        self._reports: dict[int, R] = {}
        self._newest = at_rest
        self._report: R | None = None
        self._arrived_k = 0
        self.lost = 0

    def _is_lost(self, j: int) -> bool:
        return any(a <= j < b for a, b in self._outages)

    def send(self, k: int, sample: S, report: R | None = None) -> None:
        """Send in period k (periods are sent in order, one sample each)."""
        if self._outages and self._is_lost(k):
            self.lost += 1
            self._append(None)
            return
        self._append(sample)
        if report is not None:
            self._reports[k] = report

    def skip(self, k: int) -> None:
        """Send nothing in period k (the sender missed its deadline): the receiver keeps the newest sample."""
        self._append(None)

    def _append(self, sample: S | None) -> None:
        self._samples.append(sample)
        self._sent += 1

    def receive(self, k: int) -> tuple[S, R | None, int]:
        """What has arrived by period k: the newest sample, the newest report (None: none yet) and the
        periods since the newest sample arrived."""
        j = k - self.delay_periods
        if j < 0:
            self._arrived_k = k
        else:
            i = j - (self._sent - len(self._samples))  # its place among the periods held
            if i < 0:
                raise ValueError(f"period {j} is no longer held: receive the periods in order")
            sample = self._samples[i]
            if sample is not None:
                self._newest = sample
                self._arrived_k = k
                if self._reports:
                    report = self._reports.pop(j, None)
                    if report is not None:
                        self._report = report
        return self._newest, self._report, k - self._arrived_k
