"""Bad input in configuration files: every field of every TOML schema (the dataclasses walked, the
operator's force profiles included) given a value of the wrong type, a value out of range, and every
table an unknown key; each must give one line on stderr naming the dotted field, and exit code 2,
through the `--config` of the commands that read it. Most cases run in-process; a sample through
the console scripts.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from hil.config import to_mapping, to_toml
from hil.control import registry
from hil.control.params import SchemeParams
from hil.plant.operator import PROFILES
from master_station import station as master_station
from master_station.config import MasterStationConfig
from slave_station import station as slave_station
from slave_station.config import SlaveStationConfig
from teleop import cli as teleop_cli
from teleop.scenario import Scenario
from tests.cli_run import check_one_line, run_in_process

BIN = Path(sys.executable).parent


@dataclasses.dataclass(frozen=True)
class Reader:
    """A command that reads a schema from --config; argv(file, tmp) is its command line."""

    name: str
    schema: type
    main: Callable[[list[str]], int | None]
    argv: Callable[[Path, Path], list[str]]


def _station(path: Path, tmp: Path) -> list[str]:
    return ["--config", str(path), "--peer-timeout", "0.2", "--duration", "0.1", "--out", str(tmp / "out")]


READERS = [
    Reader("teleop simulate", Scenario, teleop_cli.main,
           lambda f, t: ["simulate", "--config", str(f), "--no-plots", "--out", str(t / "run")]),
    Reader("master-station", MasterStationConfig, master_station.main, _station),
    Reader("slave-station", SlaveStationConfig, slave_station.main, _station),
]  # fmt: skip
# the other readers of a scenario, on a sample of the cases (they share teleop simulate's loading)
SAMPLE_READERS = [
    Reader("teleop sweep", Scenario, teleop_cli.main,
           lambda f, t: ["sweep", "--config", str(f), "--no-plots", "--delays-ms", "0", "--out", str(t / "sw")]),
    Reader("teleop demo", Scenario, teleop_cli.main,
           lambda f, t: ["demo", "--config", str(f), "--no-plots", "--out", str(t / "run"), "--start-timeout", "5"]),
]  # fmt: skip

# Numeric fields for which any finite value, negative included, is meaningful (everything else must
# reject -1): the operator's force levels and the start time of its profile, the drives' position limits,
# the position of the environment's wall.
ANY_SIGN = {"operator.amplitude_n", "operator.offset_n", "operator.start_s", "position_min_m", "position_max_m",
            "wall_m"}  # fmt: skip
# Out of range beyond the sign: a drive's limits past what its I32 objects hold at 1e6 increments/m, rates
# beyond 100 kHz, delays beyond an hour.
TOO_LARGE = {"position_min_m": 1e9, "position_max_m": 1e9, "max_velocity_mps": 1e9, "rate_hz": 1e6, "delay_ms": 1e300}


def _fields(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def _schemes() -> dict[str, type]:
    """The `[controllers.<name>]` tables: each installed scheme's params dataclass."""
    return {name: scheme.params for name, scheme in registry.schemes().items()}


def leaves(cls: type, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted name, type) of every scalar field of dataclass `cls`, nested tables walked."""
    out = []
    for name, tp in _fields(cls).items():
        dotted = f"{prefix}{name}"
        tp = _table_type(tp)
        if tp is SchemeParams:
            for scheme, params in _schemes().items():
                out += leaves(params, f"{dotted}.{scheme}.")
        elif dataclasses.is_dataclass(tp):
            out += leaves(tp, f"{dotted}.")
        elif typing.get_origin(tp) is dict or tp is dict:
            if dotted == "operator":
                continue  # the operator's fields are those of its profile: see profile_leaves
            out.append((dotted, tp))
        else:
            out.append((dotted, tp))
    return out


def tables(cls: type, prefix: str = "") -> list[str]:
    """Dotted names of every table of `cls` ("" for the top level)."""
    out = [prefix.rstrip(".")]
    for name, tp in _fields(cls).items():
        tp = _table_type(tp)
        if tp is SchemeParams:
            out.append(f"{prefix}{name}")
            for scheme, params in _schemes().items():
                out += tables(params, f"{prefix}{name}.{scheme}.")
        elif dataclasses.is_dataclass(tp):
            out += tables(tp, f"{prefix}{name}.")
    return out


def profile_leaves() -> list[tuple[str, str, Any]]:
    """(profile kind, dotted name, type) of the operator's force profiles' fields."""
    return [
        (kind, f"operator.{name}", tp)
        for kind, profile in PROFILES.items() if dataclasses.is_dataclass(profile)
        for name, tp in typing.get_type_hints(profile).items()
    ]  # fmt: skip


def required_fields(schema: type, table: str) -> set[str]:
    """The fields without a default of a table (they must be given when the table is)."""
    cls: Any = schema
    for part in filter(None, table.split(".")):
        cls = _schemes()[part] if cls is SchemeParams else _table_type(typing.get_type_hints(cls)[part])
    if not dataclasses.is_dataclass(cls):
        return set()
    return {f.name for f in dataclasses.fields(cls)
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}  # fmt: skip


def _table_type(tp: Any) -> Any:
    """X for an optional table X | None (e.g. the scenario's draws), else tp."""
    base = _base_type(tp)
    return base if dataclasses.is_dataclass(base) else tp


def _base_type(tp: Any) -> Any:
    """X for X | None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return next(a for a in typing.get_args(tp) if a is not type(None))
    return tp


def bad_values(dotted: str, tp: Any) -> list[tuple[str, Any]]:
    """(what, value) pairs: a wrong type, and out of range for the numbers."""
    tp = _base_type(tp)
    if tp is bool:
        return [("wrong type", 1)]
    if tp is str:
        return [("wrong type", 5)]
    if tp is int:
        return [("wrong type", "abc"), ("wrong type", 1.5), ("out of range", -1)]
    if tp is float:
        cases: list[tuple[str, Any]] = [("wrong type", "abc"), ("wrong type", True), ("out of range", float("nan")),
                                        ("out of range", float("inf"))]  # fmt: skip
        leaf = dotted.rpartition(".")[2]
        if dotted not in ANY_SIGN and leaf not in ANY_SIGN:
            cases.append(("out of range", -1.0))
        if leaf in TOO_LARGE:
            cases.append(("out of range", TOO_LARGE[leaf]))
        return cases
    return [("wrong type", 5)]  # a table given a number


def table_defaults(schema: type, table: str) -> dict[str, Any]:
    """The scalar fields of a table of the default `schema()` (a table is given whole or not at all)."""
    obj: Any = schema()
    for part in filter(None, table.split(".")):
        parent = obj
        obj = obj.of(part) if isinstance(obj, SchemeParams) else getattr(obj, part)
        if obj is None:  # an optional table absent by default: its own defaults
            obj = _table_type(typing.get_type_hints(type(parent))[part])()
    if not dataclasses.is_dataclass(obj):
        return {}
    data = to_mapping(obj)
    return {k: v for k, v in data.items() if not isinstance(v, dict)}


def toml_with(dotted: str, value: Any, extra: dict[str, Any] | None = None) -> str:
    """A TOML document setting `dotted` (and the `extra` keys of the same table)."""
    *table, key = dotted.split(".")
    items = {**(extra or {}), key: value}
    body = "\n".join(f"{k} = {_toml(v)}" for k, v in items.items())
    return (f"[{'.'.join(table)}]\n" if table else "") + body + "\n"


def _toml(value: Any) -> str:
    if isinstance(value, float) and value != value:
        return "nan"
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return "inf" if value > 0 else "-inf"
    return to_toml({"v": value}).split("=", 1)[1].strip()


def cases() -> list[tuple[Reader, str, str, str, list[str]]]:
    """(reader, dotted field, what is tried, TOML text, names any of which the error must contain)."""
    out = []
    for reader in READERS:
        for dotted, tp in leaves(reader.schema):
            rest = table_defaults(reader.schema, dotted.rpartition(".")[0])
            for what, value in bad_values(dotted, tp):
                out.append((reader, dotted, f"{what} {value!r}", toml_with(dotted, value, rest), [dotted]))
            if dotted.rpartition(".")[2] in required_fields(reader.schema, dotted.rpartition(".")[0]):
                rest = {k: v for k, v in rest.items() if k != dotted.rpartition(".")[2]}
                *table, _key = dotted.split(".")
                text = f"[{'.'.join(table)}]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in rest.items())
                out.append((reader, dotted, "missing", text, [dotted]))
        if "operator" in typing.get_type_hints(reader.schema):
            for kind, dotted, tp in profile_leaves():
                for what, value in bad_values(dotted, tp):
                    text = toml_with(dotted, value, {"kind": kind})
                    out.append((reader, dotted, f"{kind} {what} {value!r}", text, [dotted]))
            out.append((reader, "operator.path", "csv profile, no such file",
                        toml_with("operator.path", "/nonexistent/force.csv", {"kind": "csv"}), ["operator.path"]))
            out.append((reader, "operator.kind", "unknown profile", toml_with("operator.kind", "wobble"),
                        ["operator.kind"]))  # fmt: skip
            out.append((reader, "operator", "unknown key", toml_with("operator.no_such_key", 1),
                        ["operator.no_such_key"]))  # fmt: skip
        for table in tables(reader.schema):
            dotted = f"{table}.no_such_key" if table else "no_such_key"
            out.append((reader, dotted, "unknown key", toml_with(dotted, 1), [dotted]))
    return out


CASES = cases()


def _id(case: tuple[Reader, str, str, str, list[str]]) -> str:
    reader, dotted, what, _text, _names = case
    return f"{reader.name} {dotted} {what}"


def check_names_field(stderr: str, dotted: str) -> None:
    """The one line names the dotted field, or its table and the field's own name."""
    line = stderr.strip()
    table, _, leaf = dotted.rpartition(".")
    assert dotted in line or (table and f"{table}:" in line and leaf in line), f"does not name {dotted}: {line}"


@pytest.mark.parametrize("case", CASES, ids=[_id(c) for c in CASES])
def test_bad_field_is_one_line_naming_it(case, tmp_path):
    reader, dotted, _what, text, _names = case
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    code, stderr = run_in_process(reader.main, reader.argv(path, tmp_path))
    check_one_line(code, stderr, ["--config"])
    check_names_field(stderr, dotted)


SAMPLE = [c for c in CASES if c[0].name == "teleop simulate"][::25]


@pytest.mark.parametrize("reader", SAMPLE_READERS, ids=[r.name for r in SAMPLE_READERS])
@pytest.mark.parametrize("case", SAMPLE, ids=[_id(c) for c in SAMPLE])
def test_other_scenario_readers(reader, case, tmp_path):
    _reader, dotted, _what, text, _names = case
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    code, stderr = run_in_process(reader.main, reader.argv(path, tmp_path))
    check_one_line(code, stderr, ["--config"])
    check_names_field(stderr, dotted)


def test_walk_reaches_every_schema():
    names = {d for _, d, *_ in CASES}
    assert {"controllers.paper.master.reaching.epsilon", "controllers.pp.slave_pd.kd_nspm", "controllers.no_such_key",
            "controllers.wave.wave.no_such_key", "slave_drive.rated_force_n", "safe_hold.watchdog_s", "seed",
            "operator.frequency_hz", "master_device.no_such_key"} <= names  # fmt: skip
    assert len(CASES) > 200


@pytest.mark.parametrize("config", [MasterStationConfig, SlaveStationConfig])
def test_station_config_knows_every_scenario_key(config):
    """A station rejects unknown keys but skips those of a scenario it does not take (OTHER_KEYS)."""
    own = {f.name for f in dataclasses.fields(config)}
    assert own | config.OTHER_KEYS == {f.name for f in dataclasses.fields(Scenario)}
    assert not own & config.OTHER_KEYS


def test_a_station_still_ignores_the_other_roles_keys(tmp_path):
    """A whole scenario file configures both stations: the other role's tables are not unknown keys."""
    path = tmp_path / "scenario.toml"
    path.write_text(to_toml(Scenario(duration_s=5.0)))
    code, stderr = run_in_process(READERS[1].main, [*_station(path, tmp_path), "--peer-timeout", "0.1"])
    assert code == 3, stderr  # no slave: the config was accepted


@pytest.mark.parametrize("script,dotted,value", [
    ("master-station", "controllers.paper.master.eta1", "abc"),
    ("slave-station", "safe_hold.no_such_key", 1),
    ("teleop", "controllers.paper.slave.reaching.rho", 2.0),
])  # fmt: skip
def test_console_script(script, dotted, value, tmp_path):
    path = tmp_path / "scenario.toml"
    path.write_text(toml_with(dotted, value))
    argv = _station(path, tmp_path) if script.endswith("station") else \
        ["simulate", "--config", str(path), "--no-plots", "--out", str(tmp_path / "run")]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    r = subprocess.run([str(BIN / script), *argv], capture_output=True, text=True, timeout=120, env=env)
    check_one_line(r.returncode, r.stderr, ["--config"])
    check_names_field(r.stderr, dotted)
