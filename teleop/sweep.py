"""Sweep grids: the delays and parameters a sweep varies, and the cases (scenarios) they make.

A grid is the one-way delays (ms) times the values of any dotted `Scenario` field
(`controllers.paper.slave.reaching.epsilon`, `rate_hz`, `operator.amplitude_n`, ...). Values are parsed by the field's
type. Each case has a stable id: the first 12 hex digits of the SHA-256 of the canonical JSON of the
mode and the case's full scenario (and its draw, with --draws), so the same configuration has the same id on
any machine. With `draws` N, every grid point is run with N draws of the true plants (`teleop.draws`), the
draw index varying slowest; a case's scenario never carries the `[draws]` table (a run does not use it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from hil.config import ConfigError, to_mapping, with_overrides
from hil.control import registry
from hil.control.params import SchemeParams
from teleop.draws import PLANTS, DrawRanges, draw_plants
from teleop.scenario import Scenario

DEFAULT_DELAYS_MS = (0.0, 10.0, 50.0, 100.0, 200.0, 500.0, 1000.0)


class GridError(ValueError):
    """A sweep specification that cannot be used; the message names the flag or parameter."""


@dataclass(frozen=True)
class Case:
    """One point of the grid: its id, the swept values (delay_ms first, then draw with --draws) and the full
    scenario; drawn: the true plants' values of its draw by dotted name (empty without --draws)."""

    case_id: str
    params: dict[str, Any]
    scenario: Scenario
    drawn: dict[str, float] = field(default_factory=dict)


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise GridError(f"{what}: not a number: {text!r}") from None
    if not math.isfinite(value):
        raise GridError(f"{what}: must be finite, got {text!r}")
    return value


def _clean(value: float) -> float:
    """Round away the floating-point noise of start + i * step (ids must not depend on it)."""
    return float(f"{value:.12g}")


def parse_delays(text: str) -> list[float]:
    """`0,10,50` or `0:1000:100` (start:stop:step, stop included when the steps land on it), or a mix."""
    what = "--delays-ms"
    values: list[float] = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            raise GridError(f"{what}: empty value in {text!r}")
        if ":" in item:
            parts = item.split(":")
            if len(parts) != 3:
                raise GridError(f"{what}: a range is start:stop:step, got {item!r}")
            start, stop, step = (_number(p, what) for p in parts)
            if step <= 0 or stop < start:
                raise GridError(f"{what}: range {item!r} needs step > 0 and stop >= start")
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            if count > 10_000:
                raise GridError(f"{what}: range {item!r} has {count} points (at most 10000)")
            values.extend(_clean(start + i * step) for i in range(count))
        else:
            values.append(_number(item, what))
    if any(v < 0 for v in values):
        raise GridError(f"{what}: delays must be >= 0, got {text!r}")
    return list(dict.fromkeys(values))


def field_type(name: str) -> Any:
    """The type of dotted Scenario field `name` (None for a key inside a free-form table such as
    `operator`); raises GridError naming the parameter if there is no such field."""
    tp: Any = Scenario
    parts = name.split(".")
    for i, part in enumerate(parts):
        where = ".".join(parts[:i]) or "the scenario"
        tp = _unoptional(tp)
        if typing.get_origin(tp) is dict or tp is dict:
            return None
        if tp is SchemeParams:  # controllers.<scheme>: the scheme's params dataclass
            if part not in registry.names():
                known = ", ".join(registry.names())
                raise GridError(
                    f"--param: unknown parameter {name!r}: {where} has no scheme {part!r} (installed: {known})"
                )
            tp = registry.get(part).params
            continue
        if not dataclasses.is_dataclass(tp):
            raise GridError(f"--param: unknown parameter {name!r}: {where} is not a table")
        hints = typing.get_type_hints(tp)
        fields = {f.name for f in dataclasses.fields(tp)}
        moved = getattr(tp, "MOVED_KEYS", {})
        if part in moved and part not in fields:
            raise GridError(f"--param: unknown parameter {name!r}: {part} moved to {moved[part]}")
        if part not in fields:
            known = ", ".join(sorted(fields))
            raise GridError(f"--param: unknown parameter {name!r}: {where} has no {part!r} (known: {known})")
        tp = hints[part]
    if dataclasses.is_dataclass(tp) or tp is SchemeParams or typing.get_origin(tp) is dict or tp is dict:
        raise GridError(f"--param: parameter {name!r} is a table: name one of its fields")
    if typing.get_origin(tp) in (typing.Union, types.UnionType):  # an optional field (e.g. wall_m): its type
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        tp = args[0] if len(args) == 1 else None
    return tp


def _unoptional(tp: Any) -> Any:
    """X for an optional table `X | None` (e.g. draws), else tp."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and dataclasses.is_dataclass(args[0]):
            return args[0]
    return tp


def parse_value(name: str, tp: Any, text: str) -> Any:
    """One value of parameter `name`, parsed by its type (bool, int, float, str; inferred if None)."""
    what = f"--param {name}"
    low = text.strip().lower()
    if tp is bool or (tp is None and low in ("true", "false")):
        if low not in ("true", "false"):
            raise GridError(f"{what}: expected true or false, got {text!r}")
        return low == "true"
    if tp is int or (tp is None and low.lstrip("+-").isdigit()):
        try:
            return int(text)
        except ValueError:
            raise GridError(f"{what}: expected an integer, got {text!r}") from None
    if tp is float:
        return _number(text, what)
    if tp is None:
        try:
            return _number(text, what)
        except GridError:
            return text
    return text


def parse_param(spec: str) -> tuple[str, list[Any]]:
    """`NAME=V1,V2,...` -> (NAME, values)."""
    name, sep, values = spec.partition("=")
    name = name.strip()
    if not sep or not name or not values.strip():
        raise GridError(f"--param: expected NAME=V1,V2,..., got {spec!r}")
    if name == "delay_ms":
        raise GridError("--param delay_ms: sweep the delay with --delays-ms")
    tp = field_type(name)
    parsed = [parse_value(name, tp, v) for v in values.split(",")]
    if any(isinstance(v, str) and not v for v in parsed):
        raise GridError(f"--param {name}: empty value in {values!r}")
    return name, list(dict.fromkeys(parsed))


def case_id(mode: str, sc: Scenario, draw: int | None = None) -> str:
    """Stable id of a case: sha256 of the canonical JSON of mode + full scenario (+ the draw index, with
    --draws: two draws of degenerate ranges are still two cases), first 12 hex digits."""
    data: dict[str, Any] = {"mode": mode, "scenario": to_mapping(sc)}
    if draw is not None:
        data["draw"] = draw
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()[:12]


def check_draws(params: dict[str, list[Any]], draws: int | None) -> None:
    """GridError if the swept parameters clash with the draws: a true plant both swept and drawn, or the
    `[draws]` ranges swept without --draws."""
    for name in params:
        root = name.split(".")[0]
        if draws is not None and root in PLANTS:
            raise GridError(f"--param {name}: --draws draws the true plants ({', '.join(PLANTS)}): "
                            "sweep them or draw them, not both")  # fmt: skip
        if draws is None and root == "draws":
            raise GridError(f"--param {name}: the [draws] ranges act only with --draws")


def build_cases(
    mode: str, base: Scenario, delays_ms: list[float], params: dict[str, list[Any]], draws: int | None = None
) -> list[Case]:
    """Every combination of the parameters' values, the delay varying fastest; with `draws` N, each of them
    N times (draws 0 .. N-1 of the true plants, the draw varying slowest)."""
    check_draws(params, draws)
    if draws is not None and base.draws is None:  # the default ranges, as a table a --param can change
        base = base.replace(draws=DrawRanges())
    names = list(params)
    cases = []
    for combo in itertools.product(*(params[n] for n in names), delays_ms):
        values = dict(zip(names, combo[:-1], strict=True))
        overrides = {**values, "delay_ms": combo[-1]}
        try:
            sc = with_overrides(base, overrides)
        except ConfigError as exc:
            case = ", ".join(f"{k}={v}" for k, v in values.items())
            raise GridError(f"--param {case}: {exc}" if values else f"--delays-ms {combo[-1]:g}: {exc}") from None
        if draws is None:
            sc = sc.replace(draws=None)
            cases.append(Case(case_id(mode, sc), {"delay_ms": combo[-1], **values}, sc))
            continue
        for i in range(draws):
            drawn_sc, drawn = draw_plants(sc, i)
            cases.append(Case(case_id(mode, drawn_sc, i), {"delay_ms": combo[-1], "draw": i, **values}, drawn_sc,
                              drawn))  # fmt: skip
    if draws is not None:  # the draw varying slowest: every grid point has its first draws first
        cases.sort(key=lambda c: c.params["draw"])
    if len({c.case_id for c in cases}) != len(cases):
        raise GridError("two grid points give the same scenario")
    return cases
