"""Bad input on every command line: each option that takes a value, given no value, a value of the
wrong type and a value out of range, must give one line on stderr naming the option and exit code 2.

The options are read from the commands' real argparse parsers (subcommands walked), so an option
added later is tried too; an option whose kind of value this file does not know fails
`test_every_option_has_bad_values` until it is added to OPTION_KINDS (or, with a reason, to EXEMPT).
Most cases run in-process through each command's main(argv); a sample runs through the console scripts.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from hil import cli_errors
from hil.can402 import decode
from hil.net import zenoh_session
from hil.runtime.station import build_parser as station_parser
from master_station import station as master_station
from netem import cli as netem_cli
from slave_station import station as slave_station
from teleop import cli as teleop_cli
from teleop import drive_cmd
from tests.cli_run import check_one_line, run_in_process

BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class Command:
    """One command: how to build its parser, run it in-process, and the arguments that make it valid."""

    name: str  # as typed: "teleop simulate", "netem proxy", "master-station", ...
    parser: Callable[[], argparse.ArgumentParser]
    main: Callable[[list[str]], int | None]
    prefix: tuple[str, ...]  # argv before the options (the subcommand)
    baseline: tuple[str, ...]  # options given before the one under test: valid, and quick to fail past it
    positionals: tuple[str, ...] = ()  # valid values of the positional arguments, in order


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _teleop_sub(name: str) -> Callable[[], argparse.ArgumentParser]:
    return lambda: _subparsers(teleop_cli.build_parser())[name]


def _netem_sub(name: str) -> Callable[[], argparse.ArgumentParser]:
    return lambda: _subparsers(netem_cli.build_parser())[name]


# {tmp}: the case's temporary directory; {log}: a valid (empty) CAN log in it
_STATION = ("--peer-timeout", "0.2", "--duration", "0.1", "--out", "{tmp}/out")
_BASELINES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "teleop simulate": (("--duration", "1.5", "--no-plots", "--out", "{tmp}/run"), ()),
    "teleop drive": (("--side", "master", "--node-id", "1", "--interface", "virtual"), ()),
    "teleop demo": (("--duration", "1.5", "--no-plots", "--out", "{tmp}/run", "--start-timeout", "5"), ()),
    "teleop sweep": (("--duration", "0.5", "--settle", "0", "--delays-ms", "0", "--no-plots", "--workers", "1",
                      "--out", "{tmp}/sweep"), ()),  # fmt: skip
    "teleop report": ((), ("{tmp}",)),
    "teleop view": (("--print-command",), ("{tmp}",)),
    "teleop controllers": ((), ("paper",)),
    "teleop certs": ((), ("{tmp}/certs",)),
    "netem proxy": (("--listen", "tcp/127.0.0.1:1", "--upstream", "tcp/127.0.0.1:2"), ()),
    "netem set": (("--connect", "tcp/127.0.0.1:1", "--timeout-s", "0.2"), ()),
    "netem stats": (("--connect", "tcp/127.0.0.1:1", "--timeout-s", "0.2"), ()),
    "netem tc": (("--dev", "lo"), ()),
    "netem bench": (("--count", "1", "--delays-ms", "0", "--mechanisms", "direct"), ()),
    "python -m hil.can402.decode": ((), ("{log}",)),
}


def commands() -> list[Command]:
    cmds = [
        Command("master-station", lambda: station_parser("master"), master_station.main, (), _STATION),
        Command("slave-station", lambda: station_parser("slave"), slave_station.main, (), _STATION),
    ]
    for name in _subparsers(teleop_cli.build_parser()):
        cmds.append(Command(f"teleop {name}", _teleop_sub(name), teleop_cli.main, (name,),
                            *_BASELINES[f"teleop {name}"]))  # fmt: skip
    for name in _subparsers(netem_cli.build_parser()):
        cmds.append(Command(f"netem {name}", _netem_sub(name), netem_cli.main, (name,), *_BASELINES[f"netem {name}"]))
    name = "python -m hil.can402.decode"
    cmds.append(Command(name, decode.build_parser, decode.main, (), *_BASELINES[name]))
    return cmds


# What is wrong for each kind of value: (wrong type, out of range). "{tmp}" is the case's directory.
BAD_VALUES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "positive_float": (("abc", "1,5"), ("0", "-1", "nan", "inf", "1e400")),
    "non_negative_float": (("abc",), ("-1", "nan", "-inf", "1e400")),
    "rate_hz": (("abc",), ("0", "-1", "nan", "inf", "1e6")),
    "delay_ms": (("abc",), ("-1", "nan", "inf", "3600001")),
    "offline_duration": (("abc",), ("0", "-1", "nan", "1e300")),
    "warmup": (("abc",), ("-1", "nan", "1e300")),
    "packet_rate": (("abc",), ("0", "-1", "nan", "1e300")),
    "finite_float": (("abc",), ("nan", "inf")),
    "positive_int": (("1.5", "abc"), ("0", "-3")),
    "seed": (("1.5", "abc"), ("-1", str(2**64))),
    "node_id": (("1.5", "abc"), ("0", "128")),
    "port": (("1.5", "abc"), ("0", "65534")),
    "rt_priority": (("1.5", "abc"), ("-1", "100")),
    "lag_margin": (("1.5", "abc"), ("-1", "101")),
    "percent": (("abc",), ("-1", "101", "nan")),
    "quantile": (("abc",), ("-0.1", "1", "nan")),
    "endpoint": (("notanendpoint", "tcp/notanaddress"), ("tcp/127.0.0.1:70000", "carrier-pigeon/1.2.3.4:5")),
    "delay_list": (("abc", "1,x"), ("-1", "nan", "1:2:0", "5:1:1")),
    "read_file": (("{tmp}/no-such-file",), ("{tmp}",)),
    "dir_to_read": (("{tmp}/no-such-dir",), ("{tmp}/a-file",)),
    "out_dir": (("{tmp}/a-file",), ("{tmp}/a-file/sub",)),
    "write_file": (("{tmp}",), ("{tmp}/a-file/sub.json",)),
    "can_log": (("{tmp}/log.xyz",), ("{tmp}/a-file/sub.asc",)),
    "key_prefix": (("",), ("a/*/b", "a/#", "a//b", "/a", "a/b/")),
    "key_chunk": (("",), ("a/b", "*", "a$")),
    "rerun_url": (("notaurl",), ("http://127.0.0.1:9876/proxy", "rerun+http://127.0.0.1:9876/nope")),
    "can_interface": (("",), ("no-such-interface",)),
    "ifname": (("",), ("a" * 16, "a/b", "a b")),
    "user_name": (("",), ("a:b", "a\nb")),
    "map_axes": (("delay_ms",), ("delay_ms,nosuch.field", "delay_ms,delay_ms")),
    "choice_list": (("",), ("no-such-controller", "paper,no-such-controller", "paper,,pp")),
    "can_channel": (("",), ("nosuchdev0",)),  # on socketcan (OPTION_CONTEXT)
    "mechanisms": (("",), ("teleport", "direct,teleport")),
    "scheme_name": (("",), ("no-such-scheme",)),
    "param": (("noequals", "slave.reaching.epsilon=abc"), ("nosuch.field=1", "slave.reaching.epsilon=-1")),
    "host": (("",), ("a..b", "bad_host!", "-a.lab")),
    "days": (("1.5", "abc"), ("0", "3651")),
    "cluster": (("", "sched.lab:8786", "local:0", "local:x"), ("tcp://127.0.0.1:1",)),
}
CHOICE = "no-such-choice"

# Options whose type= function does not say what they hold (plain strings, Path, int): by long flag,
# or "command flag" where a flag means different things in different commands.
OPTION_KINDS: dict[str, str] = {
    "--config": "read_file",
    "--zenoh-config": "read_file",
    "--listen": "endpoint",
    "--connect": "endpoint",
    "--schedule": "read_file",
    "--tls-ca": "read_file",
    "--tls-cert": "read_file",
    "--tls-key": "read_file",
    "--password-file": "read_file",
    "--user-dictionary": "read_file",
    "--user": "user_name",
    "--peer-user": "user_name",
    "log": "read_file",
    "RUN_DIR": "dir_to_read",
    "--resume": "dir_to_read",
    "--tls-dir": "dir_to_read",
    "teleop certs DIR": "out_dir",
    "teleop certs --host": "host",
    "teleop certs --days": "days",
    "--out": "out_dir",
    "--json": "write_file",
    "--ready-file": "write_file",
    "--stats-json": "write_file",
    "--can-log": "can_log",
    "teleop drive --log": "can_log",
    "--prefix": "key_prefix",
    "--name": "key_chunk",
    "--rerun-connect": "rerun_url",
    "--can-interface": "can_interface",
    "--dev": "ifname",
    "--mechanisms": "mechanisms",
    "--param": "param",
    "--can-channel": "can_channel",
    "--channel": "can_channel",
    "--map": "map_axes",
    "teleop sweep --controller": "choice_list",
    "teleop controllers NAME": "scheme_name",
    "--controller": "scheme_name",
    "teleop sweep --delays-ms": "delay_list",
    "--seed": "seed",
    "teleop simulate --duration": "offline_duration",
    "teleop simulate --warmup": "warmup",
    "teleop demo --warmup": "warmup",
    "netem tc --max-rate-pps": "packet_rate",
    "--rt-priority": "rt_priority",
    "--netem-rt-priority": "rt_priority",
    "--steady-lag-margin": "lag_margin",
    "--cluster": "cluster",
    "--port-base": "port",
    "--limit": "positive_int",
}
# Options that are checked only together with another: that other option, valid.
OPTION_CONTEXT: dict[str, tuple[str, ...]] = {
    "--user": ("--password-file", "{tmp}/password"),
    "--can-channel": ("--can-interface", "socketcan"),
    "--channel": ("--interface", "socketcan"),
}
TYPE_KINDS: dict[Callable[[str], object], str] = {
    cli_errors.positive_float: "positive_float",
    cli_errors.non_negative_float: "non_negative_float",
    cli_errors.finite_float: "finite_float",
    cli_errors.quantile: "quantile",
    cli_errors.positive_int: "positive_int",
    cli_errors.seed: "seed",
    cli_errors.rate_hz: "rate_hz",
    cli_errors.delay_ms: "delay_ms",
    cli_errors.key_chunk: "key_chunk",
    cli_errors.key_prefix: "key_prefix",
    cli_errors.rerun_url: "rerun_url",
    cli_errors.file_to_write: "write_file",
    cli_errors.can_log_file: "can_log",
    cli_errors.can_interface: "can_interface",
    zenoh_session.endpoint_arg: "endpoint",
    drive_cmd.node_id: "node_id",
}
TYPE_NAMES = {
    "_percent": "percent", "_delays_list": "delay_list", "_interface_name": "ifname", "_endpoint": "endpoint",
    "map_metric": "choice",
}  # fmt: skip

# Options with no value that can be wrong, and why.
EXEMPT: dict[str, str] = {
    "--rerun-recording-id": "any string is a Rerun recording id",
    "--peer-cn": "any string is a certificate's common name; one no peer has lets no peer publish",
    "--direction": "the running netem instance names its directions and answers an unknown one in one line",
}


def _flag(action: argparse.Action) -> str:
    longs = [o for o in action.option_strings if o.startswith("--")]
    return longs[0] if longs else (action.metavar or action.dest)


def _takes_value(action: argparse.Action) -> bool:
    return not isinstance(action, argparse._HelpAction | argparse._SubParsersAction) and action.nargs != 0


def kind_of(cmd: Command, action: argparse.Action) -> str | None:
    """The kind of value the option takes (a key of BAD_VALUES, "choice" or "exempt"), None if unknown."""
    flag = _flag(action)
    if action.choices is not None:
        return "choice"
    for key in (f"{cmd.name} {flag}", flag):
        if key in OPTION_KINDS:
            return OPTION_KINDS[key]
    if action.type in TYPE_KINDS:
        return TYPE_KINDS[action.type]
    if getattr(action.type, "__name__", None) in TYPE_NAMES:
        return TYPE_NAMES[action.type.__name__]
    if flag in EXEMPT:
        return "exempt"
    return None


def options() -> list[tuple[Command, argparse.Action]]:
    return [(cmd, a) for cmd in commands() for a in cmd.parser()._actions if _takes_value(a)]


def cases() -> list[tuple[Command, argparse.Action, str, str | None]]:
    """(command, option, what is tried, value or None for a missing value)."""
    out = []
    for cmd, action in options():
        kind = kind_of(cmd, action)
        if kind is None or kind == "exempt":
            continue
        if action.option_strings or action.nargs not in ("?", "*"):  # an optional positional may be left out
            out.append((cmd, action, "missing", None))
        if kind == "choice":
            out.append((cmd, action, "choice", CHOICE))
            continue
        wrong, out_of_range = BAD_VALUES[kind]
        out += [(cmd, action, f"wrong type ({kind})", v) for v in wrong]
        out += [(cmd, action, f"out of range ({kind})", v) for v in out_of_range]
    return out


def argv_for(cmd: Command, action: argparse.Action, value: str | None, tmp: Path) -> list[str]:
    """The command line: baseline, then the option under test with the bad value (last, so it wins)."""
    positionals = list(cmd.positionals)
    tail: list[str] = []
    if not action.option_strings:  # a positional: replace (or, missing, leave out) its value
        index = [a.dest for a in cmd.parser()._actions if not a.option_strings and _takes_value(a)].index(action.dest)
        if value is None:
            positionals = positionals[:index]
        else:
            positionals[index] = value
    else:
        tail = [action.option_strings[-1]] if value is None else [f"{_flag(action)}={value}"]
    log = tmp / "empty.asc"
    context = OPTION_CONTEXT.get(_flag(action), ())
    return [x.replace("{tmp}", str(tmp)).replace("{log}", str(log))
            for x in [*cmd.prefix, *positionals, *cmd.baseline, *context, *tail]]  # fmt: skip


def prepare(tmp: Path) -> None:
    (tmp / "a-file").write_text("not a directory\n")
    (tmp / "password").write_text("secret\n")
    (tmp / "empty.asc").write_text("date Sun Dec 13 12:00:00.000 am 2026\nbase hex  timestamps absolute\n")


def names_of(action: argparse.Action, value: str | None, tmp: Path) -> list[str]:
    """What the error must name: the long flag; for a positional, its name or the value given."""
    if action.option_strings or value is None:
        return [_flag(action)]
    return [_flag(action), value.replace("{tmp}", str(tmp))]


def _case_id(case: tuple[Command, argparse.Action, str, str | None]) -> str:
    cmd, action, what, value = case
    return f"{cmd.name} {_flag(action)} {what}" + ("" if value is None else f" {value[:20]!r}")


CASES = cases()


@pytest.mark.parametrize("case", CASES, ids=[_case_id(c) for c in CASES])
def test_bad_value_is_one_line_naming_the_option(case, tmp_path):
    cmd, action, _what, value = case
    prepare(tmp_path)
    argv = argv_for(cmd, action, value, tmp_path)
    code, stderr = run_in_process(cmd.main, argv)
    check_one_line(code, stderr, names_of(action, value, tmp_path))


def test_every_option_has_bad_values():
    unknown = [f"{cmd.name} {_flag(a)}" for cmd, a in options() if kind_of(cmd, a) is None]
    assert not unknown, f"options without bad values to try (add them to OPTION_KINDS or EXEMPT): {unknown}"
    assert len(EXEMPT) <= 4, "keep the exemptions few"


def test_enumeration_reaches_every_command():
    names = {cmd.name for cmd in commands()}
    assert {"master-station", "slave-station", "teleop simulate", "teleop sweep", "netem proxy"} <= names
    assert len(CASES) > 300


# A sample through the real console scripts (the entry points, the interpreter's start-up, its stderr).
SCRIPT_SAMPLE = [
    ("master-station", "--rate", "nan"),
    ("slave-station", "--prefix", "a/*"),
    ("teleop simulate", "--duration", "-1"),
    ("teleop sweep", "--delays-ms", "1:2:0"),
    ("teleop drive", "--node-id", "128"),
    ("netem proxy", "--loss-pct", "101"),
    ("netem tc", "--dev", None),
    ("python -m hil.can402.decode", "--limit", "abc"),
]


@pytest.mark.parametrize("name,flag,value", SCRIPT_SAMPLE, ids=[" ".join(map(str, s)) for s in SCRIPT_SAMPLE])
def test_console_script(name, flag, value, tmp_path):
    prepare(tmp_path)
    cmd = next(c for c in commands() if c.name == name)
    action = next(a for a in cmd.parser()._actions if _flag(a) == flag)
    argv = argv_for(cmd, action, value, tmp_path)
    script = [sys.executable, "-m", "hil.can402.decode"] if name.startswith("python") else [str(BIN / name.split()[0])]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    r = subprocess.run([*script, *argv], capture_output=True, text=True, timeout=120, env=env)
    check_one_line(r.returncode, r.stderr, [flag])
