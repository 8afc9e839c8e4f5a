"""A loaded host's missed deadlines, for the offline engine.

A station whose cycle ends after the next deadline overruns: its loop skips to the first deadline still
in the future (`hil.runtime.loop.CycleLoop`). On a loaded or virtualised host the misses come in stalls of
several periods. `Overruns` draws them per side from the scenario's seed: after each cycle, with
probability `fraction`, the next `n` deadlines are skipped, n geometric with mean `skipped_mean`. Both are
what a station's summary reports (`loop.overrun_fraction`, `loop.skipped_deadlines / loop.overruns`), so
the engine can replay a host's figures.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Overruns:
    """fraction: of a side's cycles that overrun, in [0, 0.9] (0: none); skipped_mean: the deadlines each
    overrun skips on average, >= 1."""

    fraction: float = 0.0
    skipped_mean: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.fraction <= 0.9:
            raise ValueError(f"overruns.fraction: must be in [0, 0.9], got {self.fraction}")
        if not self.skipped_mean >= 1.0:
            raise ValueError(f"overruns.skipped_mean: must be >= 1, got {self.skipped_mean}")

    @classmethod
    def measured(cls, loops: Iterable[Mapping[str, Any]]) -> Overruns:
        """The heavier load of a run's stations, from the `loop` of their summaries (`overrun_fraction`,
        `overruns`, `skipped_deadlines`): the figures with which the engine replays the run's host."""
        fraction, mean = 0.0, 1.0
        for loop in loops:
            fraction = max(fraction, float(loop["overrun_fraction"]))
            if loop["overruns"]:
                mean = max(mean, loop["skipped_deadlines"] / loop["overruns"])
        return cls(min(fraction, 0.9), mean)

    def schedule(self, steps: int, seed: int, side: int) -> list[bool]:
        """For periods 0..steps-1, whether the side (0 master, 1 slave) runs its cycle (period 0 always)."""
        runs = [True] * steps
        if not self.fraction:
            return runs
        import numpy as np  # here: the scenario (and so every command's parser) imports this module

        rng = np.random.default_rng([seed, side, 0x6F76])  # a stream of its own: the drives' noise is not moved
        # each cycle overruns or not; an overrun's skipped deadlines follow it
        overrun = rng.random(steps) < self.fraction
        skipped = rng.geometric(1.0 / self.skipped_mean, steps)
        k = 1
        while k < steps:
            if overrun[k - 1]:
                n = int(skipped[k - 1])
                runs[k : k + n] = [False] * len(runs[k : k + n])
                k += n
            k += 1
        return runs

    def skipped_fraction(self) -> float:
        """The long-run fraction of deadlines skipped: f m / (1 + f m)."""
        fm = self.fraction * self.skipped_mean
        return fm / (1.0 + fm)
