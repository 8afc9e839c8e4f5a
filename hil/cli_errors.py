"""Command-line conventions shared by every command: a user mistake is one line and exit code 2."""

from __future__ import annotations

import argparse
import sys
import urllib.parse
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn


class UsageError(Exception):
    """A mistake in the user's input (argument, config file, profile file): reported in one line."""


class OneLineArgumentParser(argparse.ArgumentParser):
    """argparse, but errors are a single line `PROG: error: ...` with exit code 2 (no usage dump)."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def fail(prog: str, message: str) -> NoReturn:
    """Report a user mistake in one line and exit with code 2."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    raise SystemExit(2)


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite float >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def quantile(text: str) -> float:
    """argparse type: a float in [0, 1)."""
    value = finite_float(text)
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return value


def finite_float(text: str) -> float:
    """argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer > 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def int_in(low: int, high: int) -> Callable[[str], int]:
    """argparse type: an integer in low..high."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in {low}..{high}, got {text}")
        return value

    parse.__name__ = f"int_in_{low}_{high}"
    return parse


seed = int_in(0, 2**63 - 1)
"""argparse type: a random seed, 0..2**63-1 (what a TOML file holds)."""


def key_chunk(text: str) -> str:
    """argparse type: one chunk of a Zenoh key expression (non-empty, without / * $ # ?)."""
    if not text or set(text) & set("/*$#?"):
        raise argparse.ArgumentTypeError(f"must be a non-empty name without / * $ # ?, got {text!r}")
    return text


def key_prefix(text: str) -> str:
    """argparse type: a Zenoh key expression prefix: chunks separated by /, each a `key_chunk`."""
    if not all(c and not set(c) & set("*$#?") for c in text.split("/")):
        raise argparse.ArgumentTypeError(f"must be non-empty chunks between single / without * $ # ?, got {text!r}")
    return text


def rerun_url(text: str) -> str:
    """argparse type: a Rerun gRPC URL, rerun+http://HOST:PORT/proxy (scheme rerun, rerun+http or rerun+https)."""
    parts = urllib.parse.urlsplit(text)
    try:
        port_ok = parts.port is None or parts.port > 0
    except ValueError:
        port_ok = False
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname or not port_ok \
            or parts.path != "/proxy":  # fmt: skip
        raise argparse.ArgumentTypeError(f"not a Rerun gRPC URL: {text!r} (expected rerun+http://HOST:PORT/proxy)")
    return text


def file_to_write(text: str) -> Path:
    """argparse type: a file that can be created: not a directory, below a directory (or one still to make)."""
    path = Path(text)
    if not text or path.is_dir():
        raise argparse.ArgumentTypeError(f"must be a file name, got the directory {text!r}")
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {text}: {ancestor} is not a directory")
    return path


def can_log_file(text: str) -> Path:
    """argparse type: a CAN log to write, of a type python-can writes (.asc, .blf, .log, .csv, ...)."""
    import can  # only the commands that log CAN traffic need it

    path = file_to_write(text)
    if path.suffix.lower() not in can.io.MESSAGE_WRITERS:
        known = ", ".join(sorted(can.io.MESSAGE_WRITERS))
        raise argparse.ArgumentTypeError(f"unsupported file type {path.suffix or text!r} (use {known})")
    return path


def can_interface(text: str) -> str:
    """argparse type: a python-can interface name (one of can.VALID_INTERFACES, plugins included)."""
    import can

    if text not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise argparse.ArgumentTypeError(f"unknown python-can interface {text!r} (known: {known})")
    return text


MAX_RATE_HZ = 100_000.0  # a control period of 10 us: beyond what a CAN bus or a station's cycle can carry
MAX_DELAY_MS = 3_600_000.0  # one hour: the longest delay (or jitter) netem and the stations hold


def rate_hz(text: str) -> float:
    """argparse type: a control rate in Hz, > 0 and <= MAX_RATE_HZ."""
    value = positive_float(text)
    if value > MAX_RATE_HZ:
        raise argparse.ArgumentTypeError(f"must be <= {MAX_RATE_HZ:g} Hz, got {text}")
    return value


def delay_ms(text: str) -> float:
    """argparse type: a delay (or jitter) in ms, >= 0 and <= MAX_DELAY_MS."""
    value = non_negative_float(text)
    if value > MAX_DELAY_MS:
        raise argparse.ArgumentTypeError(f"must be <= {MAX_DELAY_MS:.0f} ms, got {text}")
    return value


def scheme_name(text: str) -> str:
    """An installed bilateral scheme (`teleop controllers` lists them)."""
    from hil.control import registry

    try:
        return registry.get(text, "scheme").name
    except registry.UnknownScheme as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("scheme: ")) from None
