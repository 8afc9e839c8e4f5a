"""Monte Carlo over the true plants: the ranges `teleop sweep --draws N` draws them from, the draws, and
the summary of a sweep's draws per grid point.

Draw i of a case replaces the scenario's four true plants:

* master_device: mass (kg) and damping (N s/m) uniform in `[controllers.paper.master]`'s mass_bounds and
  damping_bounds (the bounds the paper's master law is designed for), stiffness kept;
* slave_robot: likewise from `[controllers.paper.slave]`'s bounds, stiffness kept;
* hand, environment: mass (kg), damping (N s/m), stiffness (N/m) uniform in the `[draws]` table's ranges
  (the controllers have no bounds for them; default +-50 % around the paper's Table I values).

The paper scheme's bounds are used whatever scheme a case runs, so that every scheme meets the same plants.
A degenerate range (min == max, e.g. the robot's mass 5..5) gives that value. Each value is
min + u (max - min) with u in [0, 1) from the SHA-256 of (seed, i, plant, field): a pure function of the
case's seed and draw index, independent of the numpy or Python version, of the other values drawn and of
the order in which cases run.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from hil.control.sliding import Bounds
from hil.plant.device_hand import paper_hand
from hil.plant.robot_environment import paper_environment
from hil.plant.world import Impedance

if TYPE_CHECKING:
    from teleop.scenario import Scenario

PLANTS = ("master_device", "hand", "slave_robot", "environment")
FIELDS = ("mass_kg", "damping_nspm", "stiffness_npm")
SUMMARY_METRICS = ("position_error_rms_m", "force_error_rms_n")


def around(nominal: float, fraction: float = 0.5) -> Bounds:
    """The range of +-fraction around `nominal`."""
    return Bounds(_clean(nominal * (1.0 - fraction)), _clean(nominal * (1.0 + fraction)))


def _clean(value: float) -> float:
    return float(f"{value:.12g}")


def _default(nominal: Impedance, name: str) -> Any:
    return field(default_factory=lambda: around(getattr(nominal, name)))


@dataclass(frozen=True)
class ImpedanceRanges:
    """The ranges of an impedance's mass_kg (kg, > 0), damping_nspm (N s/m) and stiffness_npm (N/m), each
    {min, max}."""

    mass_kg: Bounds
    damping_nspm: Bounds
    stiffness_npm: Bounds

    def __post_init__(self) -> None:
        self.mass_kg.check("mass_kg", positive=True)
        self.damping_nspm.check("damping_nspm")
        self.stiffness_npm.check("stiffness_npm")


@dataclass(frozen=True)
class HandRanges(ImpedanceRanges):
    """The operator hand's ranges; default +-50 % around Table I's 1 kg, 1 N s/m, 3 N/m."""

    mass_kg: Bounds = _default(paper_hand(), "mass_kg")
    damping_nspm: Bounds = _default(paper_hand(), "damping_nspm")
    stiffness_npm: Bounds = _default(paper_hand(), "stiffness_npm")


@dataclass(frozen=True)
class EnvironmentRanges(ImpedanceRanges):
    """The environment's ranges; default +-50 % around Table I's 1 kg, 10 N s/m, 50 N/m."""

    mass_kg: Bounds = _default(paper_environment(), "mass_kg")
    damping_nspm: Bounds = _default(paper_environment(), "damping_nspm")
    stiffness_npm: Bounds = _default(paper_environment(), "stiffness_npm")


@dataclass(frozen=True)
class DrawRanges:
    """`[draws]`: the ranges `teleop sweep --draws` draws the operator's hand and the environment from
    (the master device's and the slave robot's come from `[controllers.paper.*]`'s bounds). Not used by a
    run; each range defaults to +-50 % around the paper's Table I value."""

    hand: HandRanges = field(default_factory=HandRanges)
    environment: EnvironmentRanges = field(default_factory=EnvironmentRanges)


def uniform(seed: int, draw: int, name: str) -> float:
    """u in [0, 1) for value `name` of draw `draw` of seed `seed` (53 bits of SHA-256)."""
    digest = hashlib.sha256(f"teleop-draws:{seed}:{draw}:{name}".encode()).digest()
    return (int.from_bytes(digest[:8], "big") >> 11) / float(1 << 53)


def _pick(b: Bounds, u: float) -> float:
    """A value of [b.min, b.max] at fraction u; b.min itself when the range is degenerate."""
    return b.min if b.max == b.min else min(b.max, b.min + u * (b.max - b.min))


def plant_ranges(sc: Scenario) -> dict[str, dict[str, Bounds]]:
    """The ranges each plant's values are drawn from in scenario `sc` (values not drawn are absent)."""
    paper = sc.controllers.of("paper")
    ranges = sc.draws or DrawRanges()
    out: dict[str, dict[str, Bounds]] = {
        "master_device": {"mass_kg": paper.master.mass_bounds, "damping_nspm": paper.master.damping_bounds},
        "slave_robot": {"mass_kg": paper.slave.mass_bounds, "damping_nspm": paper.slave.damping_bounds},
    }
    for plant in ("hand", "environment"):
        r: ImpedanceRanges = getattr(ranges, plant)
        out[plant] = {f: getattr(r, f) for f in FIELDS}
    return out


def draw_plants(sc: Scenario, draw: int) -> tuple[Scenario, dict[str, float]]:
    """Scenario `sc` with draw `draw` of its true plants (seed: sc.seed), without its `[draws]` table (a run
    does not use it), and the values drawn by dotted name (`hand.mass_kg`, ...)."""
    if draw < 0:
        raise ValueError(f"draw: must be >= 0, got {draw}")
    changes: dict[str, Any] = {"draws": None}
    values: dict[str, float] = {}
    for plant, fields in plant_ranges(sc).items():
        current: Impedance = getattr(sc, plant)
        new = {f: getattr(current, f) for f in FIELDS}
        for f, b in fields.items():
            new[f] = _pick(b, uniform(sc.seed, draw, f"{plant}.{f}"))
        changes[plant] = Impedance(**new)
        values.update({f"{plant}.{f}": new[f] for f in FIELDS})
    return sc.replace(**changes), values


def drawn_names() -> list[str]:
    """The dotted names of the values a draw sets, as results rows carry them."""
    return [f"{p}.{f}" for p in PLANTS for f in FIELDS]


def summarize(rows: list[dict[str, Any]], group_names: list[str]) -> list[dict[str, Any]]:
    """Per grid point (a combination of the `group_names` values: every swept value but the draw), in order
    of first appearance: the draws, how many ran (ok or unstable), stable ("ok"), unstable, failed or not
    run; stable_fraction = stable / ran (None when none ran); the draws that were unstable; and for each of
    SUMMARY_METRICS the worst (largest) value among the stable draws, with its draw and case id."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(n) for n in group_names), []).append(r)
    out = []
    for key, members in groups.items():
        stable = [r for r in members if r.get("status") == "ok"]
        unstable = [r for r in members if r.get("status") == "unstable"]
        ran = len(stable) + len(unstable)
        entry: dict[str, Any] = dict(zip(group_names, key, strict=True))
        entry.update(
            draws=len(members), ran=ran, stable=len(stable), unstable=len(unstable),
            not_run=len(members) - ran, stable_fraction=len(stable) / ran if ran else None,
            unstable_draws=sorted(r["draw"] for r in unstable),
        )  # fmt: skip
        for metric in SUMMARY_METRICS:
            values = [r for r in stable if _finite(r.get(metric))]
            worst = max(values, key=lambda r: r[metric], default=None)
            entry[f"worst_{metric}"] = worst[metric] if worst else None
            entry[f"worst_{metric}_draw"] = worst["draw"] if worst else None
            entry[f"worst_{metric}_case"] = worst["case_id"] if worst else None
        out.append(entry)
    return out


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_markdown(summary: list[dict[str, Any]], group_names: list[str], seed: int) -> str:
    """draws.md: one line per grid point."""
    header = [*group_names, "draws", "ran", "stable", "fraction stable", "worst e_p rms (m)", "(draw)",
              "worst e_f rms (N)", "(draw)", "unstable draws"]  # fmt: skip
    lines = [f"# Monte Carlo over the true plants (seed {seed})", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]  # fmt: skip
    for s in summary:
        unstable = ", ".join(map(str, s["unstable_draws"][:20])) + (" ..." if len(s["unstable_draws"]) > 20 else "")
        cells = [*(s[n] if not isinstance(s[n], float) else f"{s[n]:g}" for n in group_names), s["draws"], s["ran"],
                 s["stable"], s["stable_fraction"], s["worst_position_error_rms_m"],
                 s["worst_position_error_rms_m_draw"], s["worst_force_error_rms_n"], s["worst_force_error_rms_n_draw"],
                 unstable]  # fmt: skip
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"
