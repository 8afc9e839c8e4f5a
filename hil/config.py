"""Typed configuration: nested frozen dataclasses read from TOML, with errors that name the key.

`from_mapping(cls, data)` builds a dataclass from a mapping, checking every key and value type
(unknown keys, wrong types and the dataclass's own validation all raise ConfigError naming the
dotted path; a field whose type has `from_table(value, path)` and `to_table(full)` reads and writes its own
table). A key that is not a field but is in the dataclass's `MOVED_KEYS` (a ClassVar mapping an old
key to where it is now) gets that hint instead of the list of known keys. `with_overrides(obj, {"a.b": v})`
returns a copy with dotted fields replaced (sweeps).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import tomllib
import types
import typing
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration mistake; the message names the offending key."""


def _coerce(tp: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{path}: invalid value {value!r}")
    if isinstance(tp, type) and hasattr(tp, "from_table"):  # a type that reads its own table
        return tp.from_table(value, path)
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a table, got {type(value).__name__}")
        return from_mapping(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be finite, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a table, got {type(value).__name__}")
        return dict(value)
    raise ConfigError(f"{path}: unsupported type {tp!r}")


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """typing.get_type_hints of a dataclass, once per class (it compiles every string annotation each call)."""
    return typing.get_type_hints(cls)


def from_mapping(cls: type[T], data: Mapping[str, Any], path: str = "") -> T:
    """Build dataclass `cls` from `data`, with defaults for missing keys."""
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        where = f"{path}.{key}" if path else key
        if key not in fields:
            moved = getattr(cls, "MOVED_KEYS", {})
            if key in moved:
                raise ConfigError(f"{where}: moved to {moved[key]}")
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{where}: unknown key (known: {known})")
        kwargs[key] = _coerce(hints[key], value, where)
    missing = [name for name, f in fields.items() if name not in kwargs and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]  # fmt: skip
    if missing:
        where = ", ".join(f"{path}.{name}" if path else name for name in missing)
        raise ConfigError(f"{where}: missing (this table has no default for it)")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(_within(path, str(exc), fields)) from None


def _within(path: str, message: str, fields: Mapping[str, Any]) -> str:
    """A dataclass's own validation message, with the dotted path of its table in front (once)."""
    head = re.split(r"[\s:.]", message, maxsplit=1)[0]
    if not path or message.startswith((f"{path}.", f"{path}:")):
        return message
    return f"{path}.{message}" if head in fields else f"{path}: {message}"


def load_toml(cls: type[T], path: str | Path, ignore: Collection[str] = ()) -> T:
    """Read a TOML file into dataclass `cls`; the top-level keys in `ignore` are skipped (a station
    reading a whole scenario file skips the keys of the other station and of the offline engine)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"cannot read config {p}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    data = {k: v for k, v in data.items() if k not in ignore}
    try:
        return from_mapping(cls, data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def to_mapping(obj: Any, full: bool = False) -> Any:
    """A dataclass as plain dicts (None values dropped: TOML has no null). A field with `to_table(full)`
    writes its own table; full asks it for every entry, defaults included (to override one leaf)."""
    if dataclasses.is_dataclass(obj):
        return {
            f.name: to_mapping(getattr(obj, f.name), full)
            for f in dataclasses.fields(obj)
            if getattr(obj, f.name) is not None
        }
    if hasattr(obj, "to_table"):
        return obj.to_table(full)
    if isinstance(obj, Mapping):
        return {k: to_mapping(v, full) for k, v in obj.items()}
    return obj


def with_overrides(obj: T, overrides: Mapping[str, Any]) -> T:
    """A copy of dataclass `obj` with dotted fields replaced, e.g. {"slave.reaching.epsilon": 0.1}."""
    data = to_mapping(obj, full=True)
    for dotted, value in overrides.items():
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            child = node.get(part) if isinstance(node, dict) else None
            if not isinstance(child, dict):
                if child is None and isinstance(node, dict):
                    child = node[part] = {}
                else:
                    raise ConfigError(f"{dotted}: {part} is not a table")
            node = child
        node[parts[-1]] = value
    return from_mapping(type(obj), data)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ConfigError(f"cannot write {type(value).__name__} to TOML")


def to_toml(obj: Any) -> str:
    """A dataclass (or mapping) as a TOML document that `load_toml` reads back."""
    lines: list[str] = []

    def table(data: Mapping[str, Any], prefix: str) -> None:
        scalars = {k: v for k, v in data.items() if not isinstance(v, Mapping)}
        tables = {k: v for k, v in data.items() if isinstance(v, Mapping)}
        if prefix and scalars:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml_value(v)}")
        if scalars:
            lines.append("")
        for k, v in tables.items():
            table(v, f"{prefix}.{k}" if prefix else k)

    table(to_mapping(obj), "")
    return "\n".join(lines)
