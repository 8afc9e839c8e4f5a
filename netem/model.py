"""The delay model shared by the proxy and the playout buffer.

One `Link` is one direction: a constant delay, zero-mean jitter with a seeded distribution, loss,
duplication and outages. `NetemModel` groups the directions, applies runtime changes (from
`netem set`, the control queryable or a schedule file) and logs each change with its time.

Jitter: `jitter_ms` is the standard deviation of a zero-mean draw, so the mean delay stays
`delay_ms` (up to the clip at 0 when jitter is comparable to the delay). `pareto` is a shifted
Pareto with shape 3 (heavy upper tail, bounded below at -1.73 sigma).
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import sys
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.cli_errors import UsageError

DISTRIBUTIONS = ("uniform", "normal", "pareto")
_PARETO_SHAPE = 3.0
_PARETO_MEAN = _PARETO_SHAPE / (_PARETO_SHAPE - 1.0)  # x_m = 1
_PARETO_STD = math.sqrt(_PARETO_SHAPE / ((_PARETO_SHAPE - 1.0) ** 2 * (_PARETO_SHAPE - 2.0)))
_MAX_DELAY_MS = 3_600_000.0

PARAM_KEYS = ("delay_ms", "jitter_ms", "distribution", "loss_pct", "duplicate_pct")
CHANGE_KEYS = (*PARAM_KEYS, "outage_s", "direction")


@dataclass(frozen=True)
class LinkParams:
    """Parameters of one direction (see the module docstring for the jitter convention)."""

    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    distribution: str = "normal"
    loss_pct: float = 0.0
    duplicate_pct: float = 0.0

    def __post_init__(self) -> None:
        for key in ("delay_ms", "jitter_ms", "loss_pct", "duplicate_pct"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise UsageError(f"{key} must be a finite number, got {value!r}")
            if value < 0:
                raise UsageError(f"{key} must be >= 0, got {value}")
        for key in ("delay_ms", "jitter_ms"):
            if getattr(self, key) > _MAX_DELAY_MS:
                raise UsageError(f"{key} must be <= {_MAX_DELAY_MS:.0f}, got {getattr(self, key)}")
        for key in ("loss_pct", "duplicate_pct"):
            if getattr(self, key) > 100:
                raise UsageError(f"{key} must be <= 100, got {getattr(self, key)}")
        if self.distribution not in DISTRIBUTIONS:
            raise UsageError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}, got {self.distribution!r}")

    def replace(self, **changes: Any) -> LinkParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class Link:
    """One direction: draws release times for packets or samples; thread safe; changeable live."""

    def __init__(self, params: LinkParams, seed: int = 0) -> None:
        self._lock = threading.Lock()
        self._params = params
        self._rng = random.Random(seed)
        self._outage_ns: tuple[int, int] = (0, 0)  # [start, end), time.monotonic_ns()
        self.counts = {"planned": 0, "lost": 0, "duplicated": 0, "outage_held": 0, "outage_dropped": 0}

    @property
    def params(self) -> LinkParams:
        return self._params

    def set(self, params: LinkParams) -> None:
        """Replace the parameters; takes effect for the next packet."""
        with self._lock:
            self._params = params

    def outage(self, start_ns: int, duration_ns: int) -> None:
        """Link down during [start, start + duration) on time.monotonic_ns()."""
        with self._lock:
            self._outage_ns = (start_ns, start_ns + duration_ns)

    def plan(self, sent_ns: int, reliable: bool) -> list[int]:
        """Release times for a packet entering the link at sent_ns: [] if lost, two if duplicated.

        All times are time.monotonic_ns() (the playout buffer converts its sender's clock first).
        reliable (TCP): no loss or duplication; an outage holds the packet until the link is back.
        Otherwise (UDP, playout): loss and duplication apply; a packet sent during an outage is lost.
        Order is the caller's business (a stream keeps max(release, previous release)).
        """
        with self._lock:
            p = self._params
            self.counts["planned"] += 1
            start, end = self._outage_ns
            base = sent_ns
            if start <= sent_ns < end:
                if not reliable:
                    self.counts["outage_dropped"] += 1
                    return []
                self.counts["outage_held"] += 1
                base = end
            if not reliable and p.loss_pct and self._rng.random() * 100.0 < p.loss_pct:
                self.counts["lost"] += 1
                return []
            times = [base + self._draw_ns(p)]
            if not reliable and p.duplicate_pct and self._rng.random() * 100.0 < p.duplicate_pct:
                self.counts["duplicated"] += 1
                times.append(base + self._draw_ns(p))
            return times

    def _draw_ns(self, p: LinkParams) -> int:
        """One delay draw in ns: delay + zero-mean jitter with std jitter_ms, clipped at 0."""
        delay_ms = p.delay_ms
        if p.jitter_ms:
            delay_ms += p.jitter_ms * self._unit_jitter(p.distribution)
        return max(0, round(delay_ms * 1e6))

    def _unit_jitter(self, distribution: str) -> float:
        """Zero mean, unit standard deviation."""
        if distribution == "normal":
            return self._rng.gauss(0.0, 1.0)
        if distribution == "uniform":
            return self._rng.uniform(-math.sqrt(3.0), math.sqrt(3.0))
        return (self._rng.paretovariate(_PARETO_SHAPE) - _PARETO_MEAN) / _PARETO_STD


def parse_change(change: Mapping[str, Any]) -> dict[str, Any]:
    """Validate a runtime change {delay_ms?, jitter_ms?, ..., outage_s?, direction?}; UsageError if bad."""
    if not isinstance(change, Mapping):
        raise UsageError(f"a change must be an object, got {change!r}")
    unknown = sorted(set(change) - set(CHANGE_KEYS))
    if unknown:
        raise UsageError(f"unknown key(s) {', '.join(unknown)} (known: {', '.join(CHANGE_KEYS)})")
    out = dict(change)
    if "outage_s" in out:
        v = out["outage_s"]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
            raise UsageError(f"outage_s must be a finite number >= 0, got {v!r}")
    LinkParams().replace(**{k: v for k, v in out.items() if k in PARAM_KEYS})  # validates values
    return out


class NetemModel:
    """The named directions of one netem instance, with logged runtime changes."""

    def __init__(
        self,
        params: LinkParams | Mapping[str, LinkParams],
        directions: Iterable[str] = ("up", "down"),
        seed: int = 0,
        log: Any = sys.stderr,
    ) -> None:
        names = list(directions)
        per_dir = params if isinstance(params, Mapping) else {d: params for d in names}
        self.links = {d: Link(per_dir[d], seed=seed + i) for i, d in enumerate(names)}
        self.changes: list[dict[str, Any]] = []
        self._log = log
        self._lock = threading.Lock()

    def apply(self, change: Mapping[str, Any], source: str = "api") -> dict[str, Any]:
        """Apply a validated change to its direction(s) (default all); log and return the record."""
        change = parse_change(change)
        direction = change.pop("direction", "both")
        targets = list(self.links) if direction == "both" else [direction]
        if any(t not in self.links for t in targets):
            raise UsageError(f"unknown direction {direction!r} (known: both, {', '.join(self.links)})")
        outage_s = change.pop("outage_s", None)
        wall_ns, mono_ns = time.time_ns(), time.monotonic_ns()
        with self._lock:
            for t in targets:
                link = self.links[t]
                if change:
                    link.set(link.params.replace(**change))
                if outage_s is not None:
                    link.outage(mono_ns, round(outage_s * 1e9))
            record = {
                "time_utc": format_utc(wall_ns),
                "time_ns": wall_ns,
                "monotonic_ns": mono_ns,
                "source": source,
                "directions": targets,
                "change": {**change, **({"outage_s": outage_s} if outage_s is not None else {})},
                "now": {t: self.links[t].params.as_dict() for t in targets},
            }
            self.changes.append(record)
        if self._log is not None:
            print(f"netem: {record['time_utc']} {source} set {','.join(targets)} "
                  f"{json.dumps(record['change'], sort_keys=True)}", file=self._log, flush=True)
        return record

    def describe(self) -> dict[str, Any]:
        """Current parameters and counters per direction."""
        return {d: {"params": link.params.as_dict(), "counts": dict(link.counts)} for d, link in self.links.items()}


def format_utc(wall_ns: int) -> str:
    """ISO 8601 UTC with microseconds, e.g. 2026-01-01T12:00:00.123456Z."""
    secs, rem = divmod(wall_ns, 1_000_000_000)
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(secs)) + f".{rem // 1000:06d}Z"


@dataclass(frozen=True)
class ScheduleEntry:
    """At `at_s` seconds after start, apply `change` (a parse_change dict)."""

    at_s: float
    change: dict[str, Any]


def load_schedule(path: str | Path) -> list[ScheduleEntry]:
    """Read a JSON list of {"at_s": s, <change keys>...}; UsageError naming the file if bad."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise UsageError(f"cannot read schedule {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"schedule {path} is not valid JSON: {exc}") from None
    if not isinstance(data, list):
        raise UsageError(f"schedule {path} must be a JSON list of entries")
    entries = []
    for i, item in enumerate(data):
        if not isinstance(item, dict) or "at_s" not in item:
            raise UsageError(f"schedule {path} entry {i}: must be an object with at_s")
        at_s = item["at_s"]
        if isinstance(at_s, bool) or not isinstance(at_s, int | float) or not math.isfinite(at_s) or at_s < 0:
            raise UsageError(f"schedule {path} entry {i}: at_s must be a number >= 0, got {at_s!r}")
        change = {k: v for k, v in item.items() if k != "at_s"}
        try:
            entries.append(ScheduleEntry(float(at_s), parse_change(change)))
        except UsageError as exc:
            raise UsageError(f"schedule {path} entry {i}: {exc}") from None
    return sorted(entries, key=lambda e: e.at_s)


class ScheduleRunner:
    """Applies schedule entries at their times (relative to start()) on a background thread."""

    def __init__(self, model: NetemModel, entries: list[ScheduleEntry]) -> None:
        self._model = model
        self._entries = entries
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="netem-schedule", daemon=True)

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def _run(self) -> None:
        for entry in self._entries:
            if self._stop.wait(max(0.0, self._t0 + entry.at_s - time.monotonic())):
                return
            self._model.apply(entry.change, source=f"schedule@{entry.at_s:g}s")
