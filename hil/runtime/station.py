"""What every station process does, whatever its role: options, start-up, the cycle, shutdown.

A role (master or slave) supplies a `StationRole`: its world (for the emulated drive), its drive
profile (`[<role>_drive]`), its trace columns and its `cycle`. This module opens the Zenoh session and
the peer link, opens the device the profile names (`hil.device.registry`; by default the CiA 402 drive
on the CAN bus, with an emulated drive on it unless --external-drive), waits for the peer, configures
and enables the device, runs the control cycle on absolute deadlines (`Device.read`, the role's cycle,
`Device.write`), and on SIGINT/SIGTERM or at --duration (by default the --config's `duration_s`) sets
the torque to zero, disables the device, closes the link and the session and flushes the trace. It
writes `<role>_trace.arrows` (incrementally) and `<role>_summary.json` into --out.

Start-up and exit codes: 0 after a normal run; 2 for bad options; 3 when the peer was not seen
within --peer-timeout; 4 when the drive could not be enabled; 5 when the drive was lost while
running (no heartbeat for the profile's heartbeat_loss_s, by default DRIVE_LOST_HEARTBEATS of its periods,
and no answer to the last 10 SYNCs: the station sends zero torque and disable voltage, stops its loop and
exits, so its peer sees it gone);
6 when the peer runs another bilateral controller (the role's cycle raises PeerMismatch: the station
logs it, zeroes the torque and stops).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from hil.cli_errors import (
    OneLineArgumentParser,
    UsageError,
    can_interface,
    can_log_file,
    delay_ms,
    int_in,
    key_prefix,
    non_negative_float,
    positive_float,
    positive_int,
    quantile,
    rate_hz,
    rerun_url,
    scheme_name,
)
from hil.config import ConfigError, load_toml
from hil.control import registry
from hil.control.scheme import scheme_id
from hil.device import registry as devices
from hil.device.protocol import Device, DeviceOpenError, Feedback
from hil.device.registry import DeviceContext
from hil.device.scaling import DRIVE_HEARTBEAT_S as DRIVE_HEARTBEAT_S  # the profile's defaults, for bench/
from hil.device.scaling import DRIVE_LOST_HEARTBEATS as DRIVE_LOST_HEARTBEATS
from hil.device.scaling import DriveScaling
from hil.device.servo import ServoAxis
from hil.net.errors import LinkConfigError
from hil.net.link import PeerLink, peer_of
from hil.net.link_security import (
    IDENTITY,
    PASSWORD_ENV,
    LinkSecurity,
    check_dictionary,
    check_exposure,
    read_password,
    read_pem,
    user_name,
)
from hil.net.steady_lag import STEADY_LAG_QUANTILE, SteadyLag
from hil.net.wire import DEFAULT_PREFIX
from hil.net.zenoh_session import endpoint_arg, make_config, open_session
from hil.runtime.scheduling import RT_PRIORITY

if TYPE_CHECKING:
    from hil.runtime.loop import CycleLoop

SPIN_US = 50.0  # measured: 100 us busy-waits of three processes on 2 cores delay each other's wake-ups
EXIT_NO_PEER = 3
EXIT_DRIVE = 4
EXIT_DRIVE_LOST = 5
EXIT_PEER_MISMATCH = 6


class PeerMismatch(Exception):
    """The peer's messages say it runs another controller than this station: the pair cannot work."""


def check_peer_controller(own: str, peer: str, peer_id: int) -> None:
    """Raise PeerMismatch unless the peer's scheme identifier (hil.control.scheme.scheme_id) is this station's."""
    if peer_id == scheme_id(own):
        return
    name = registry.name_of(peer_id)
    theirs = repr(name) if name is not None else f"a scheme not installed here (id 0x{peer_id:08X})"
    raise PeerMismatch(
        f"the {peer} runs controller {theirs}, this station runs {own!r}: start both with the same --controller"
    )


class ReceiveHook(Protocol):
    """A receive-side hook for the peer link (e.g. netem's playout buffer): PeerLink's `intercept`."""

    def __call__(self, deliver: Callable[[bytes], None]) -> Callable[[bytes, int], None]: ...

    def stats(self) -> dict[str, Any]: ...

    def stop(self) -> None: ...


class StationRole(Protocol):
    """The role-specific part of a station."""

    role: str
    trace_columns: Sequence[str]
    scaling: DriveScaling  # the drive profile, `[<role>_drive]`
    rate_hz: float

    def make_axis(self) -> ServoAxis:
        """The emulated drive's physics (used only when the station hosts its own drive)."""

    def cycle(self, k: int, fb: Feedback, link: PeerLink, now_mono_ns: int) -> tuple[float, Sequence[float]]:
        """Control period k (t = k / rate_hz): return the torque to command (N) and the trace row; raise
        PeerMismatch if the peer runs another controller."""

    def summary(self) -> dict[str, Any]:
        """Role counters and figures for the summary file."""


@dataclass
class StationOptions:
    rate_hz: float
    controller: str | None
    duration_s: float | None
    can_interface: str
    can_channel: str
    node_id: int | None  # --node-id, over the profile's
    emulated_drive: bool
    listen: list[str]
    connect: list[str]
    zenoh_config: str | None
    security: LinkSecurity
    prefix: str
    expected_delay_ms: float
    peer_timeout_s: float
    out_dir: Path
    config: str | None
    can_log: Path | None
    playout_delay_ms: float | None
    rerun_connect: str | None
    rerun_save: bool
    rerun_recording_id: str | None
    spin_us: float
    rt_priority: int
    steady_lag_quantile: float
    steady_lag_margin: int | None  # None: hil.net.steady_lag.default_margin


def build_parser(role: str) -> OneLineArgumentParser:
    p = OneLineArgumentParser(prog=f"{role}-station", description=f"The {role} station of the teleoperation HIL.")
    p.add_argument("--config", metavar="FILE", help="scenario TOML; the station takes its own keys")
    p.add_argument("--rate", type=rate_hz, metavar="HZ", help="control rate (default: config or 1000)")
    p.add_argument("--controller", type=scheme_name, metavar="NAME", help="bilateral scheme (default: config or "
                   "paper; `teleop controllers` lists them); both stations must run the same")  # fmt: skip
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds (default: the "
                   "--config's duration_s; without --config, run until stopped)")  # fmt: skip
    p.add_argument(
        "--can-interface", type=can_interface,  # no default here: argparse would check it, importing python-can
        help="python-can interface: inproc (default, emulated drive in this process), virtual, socketcan, ...",
    )  # fmt: skip
    p.add_argument("--can-channel", help="python-can channel (default: a private one for the emulated drive)")
    p.add_argument("--node-id", type=positive_int, help="CANopen node id of the drive (default: the drive profile's "
                   "node_id, 1)")  # fmt: skip
    p.add_argument(
        "--external-drive", action="store_true",
        help="do not host an emulated drive: talk to the one on the bus (real, or `teleop drive`)",
    )  # fmt: skip
    p.add_argument("--listen", action="append", type=endpoint_arg, default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on")  # fmt: skip
    p.add_argument("--connect", action="append", type=endpoint_arg, default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to")  # fmt: skip
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh config file (json5)")
    add_security_arguments(p)
    p.add_argument("--prefix", type=key_prefix, default=DEFAULT_PREFIX,
                   help=f"key expression prefix ({DEFAULT_PREFIX})")  # fmt: skip
    p.add_argument(
        "--expected-delay-ms", type=delay_ms, default=0.0,
        help="one-way delay on the link, for Zenoh's open/accept timeouts (0)",
    )  # fmt: skip
    p.add_argument("--peer-timeout", type=positive_float, default=60.0, metavar="S", help="wait for the peer (60)")
    p.add_argument("--out", metavar="DIR", default=".", help="directory for the trace and summary (.)")
    p.add_argument("--can-log", type=can_log_file, metavar="FILE",
                   help="log the station's CAN bus, every frame sent and received, also with --external-drive "
                   "(.asc, .blf, ...)")  # fmt: skip
    p.add_argument(
        "--playout-delay-ms", type=delay_ms, metavar="MS",
        help="release each received state at its send time + MS (netem playout; needs synchronised clocks)",
    )  # fmt: skip
    p.add_argument(
        "--steady-lag-quantile", type=quantile, default=STEADY_LAG_QUANTILE, metavar="Q",
        help=f"read the peer's state of a steady lag, the Q quantile of the lags its newest state came at plus "
        f"--steady-lag-margin ({STEADY_LAG_QUANTILE:g}: a state a little late is not read late; 0: the newest, as it "
        "comes)",
    )  # fmt: skip
    p.add_argument(
        "--steady-lag-margin", type=int_in(0, 100), default=None, metavar="N",
        help="periods the steady lag adds to the quantile's (default: 1 ms of them, 1 at 1 kHz, 2 at 2 kHz): an "
        "arrival that drifts later by less than N periods is still read at the same lag, for N periods more of delay",
    )  # fmt: skip
    p.add_argument(
        "--spin-us", type=non_negative_float, default=SPIN_US, metavar="US",
        help=f"busy-wait the last US before each deadline ({SPIN_US:g}); more is steadier but costs CPU",
    )  # fmt: skip
    p.add_argument(
        "--rt-priority", type=int_in(0, 99), default=RT_PRIORITY, metavar="N",
        help=f"SCHED_FIFO priority of the control thread ({RT_PRIORITY}; its other threads one lower; 0: normal "
        "scheduling; needs CAP_SYS_NICE, else normal scheduling and a note in the log): the other processes on the "
        "cores no longer delay its cycles",
    )  # fmt: skip
    p.add_argument("--rerun-connect", type=rerun_url, metavar="URL", help="log live to a Rerun viewer (rerun+http://HOST:9876/proxy)")
    p.add_argument("--rerun-save", action="store_true", help="log to <out>/<role>.rrd at full rate")
    p.add_argument("--rerun-recording-id", metavar="ID", help="Rerun recording id (default: the --prefix)")
    return p


def parse_options(role: str, argv: Sequence[str] | None) -> tuple[StationOptions, argparse.Namespace]:
    args = build_parser(role).parse_args(argv)
    if args.node_id is not None and args.node_id > 126:
        build_parser(role).error(f"argument --node-id: must be 1..126 (127 is the station's), got {args.node_id}")
    if args.external_drive and args.can_channel is None:
        build_parser(role).error("--external-drive needs --can-channel")
    try:
        security = security_from_args(args, role)
    except (UsageError, LinkConfigError) as exc:
        build_parser(role).error(str(exc))
    if security.plain_outside_loopback:
        sys.stderr.write(f"{role}-station: warning: --insecure: a plain link outside loopback on "
                         f"{', '.join(security.plain_outside_loopback)}: anyone on that network can command this "
                         "station\n")  # fmt: skip
    opts = StationOptions(
        rate_hz=args.rate or 0.0,
        controller=args.controller,
        duration_s=args.duration,
        can_interface=args.can_interface or "inproc",
        can_channel=args.can_channel or f"{role}-drive-{id(args):x}",
        node_id=args.node_id,
        emulated_drive=not args.external_drive,
        listen=args.listen,
        connect=args.connect,
        zenoh_config=args.zenoh_config,
        security=security,
        prefix=args.prefix,
        expected_delay_ms=args.expected_delay_ms,
        peer_timeout_s=args.peer_timeout,
        out_dir=Path(args.out),
        config=args.config,
        can_log=args.can_log,
        playout_delay_ms=args.playout_delay_ms,
        rerun_connect=args.rerun_connect,
        rerun_save=args.rerun_save,
        rerun_recording_id=args.rerun_recording_id,
        spin_us=args.spin_us,
        rt_priority=args.rt_priority,
        steady_lag_quantile=args.steady_lag_quantile,
        steady_lag_margin=args.steady_lag_margin,
    )
    return opts, args


def add_security_arguments(p: argparse.ArgumentParser) -> None:
    """TLS, mutual TLS, user/password and access-control options (see docs/security.md)."""
    g = p.add_argument_group("secured link (docs/security.md; certificates: teleop certs DIR --host NAME_OR_IP)")
    g.add_argument(
        "--tls-dir", metavar="DIR",
        help="mutual TLS and access control with the certificates of `teleop certs DIR`: DIR/ca.pem, "
        "DIR/<role>.pem and .key, --mtls, --peer-cn teleop-<peer>",
    )  # fmt: skip
    g.add_argument(
        "--insecure", action="store_true",
        help="allow a plain (or not fully secured) link outside loopback, on purpose; the summary records it",
    )  # fmt: skip
    g.add_argument("--tls-ca", metavar="PEM", help="CA certificate that signs the peer's certificate (tls/ endpoints)")
    g.add_argument("--tls-cert", metavar="PEM", help="this station's certificate (needed to listen on tls/)")
    g.add_argument("--tls-key", metavar="PEM", help="the private key of --tls-cert")
    g.add_argument("--mtls", action="store_true", help="mutual TLS: both sides show a certificate signed by --tls-ca")
    g.add_argument(
        "--tls-skip-name-check", action="store_true",
        help="accept a listener certificate that does not name the host connected to (a proxy); the CA is checked",
    )  # fmt: skip
    g.add_argument("--user", type=user_name, metavar="NAME",
                   help="user name presented when connecting (with --password-file)")  # fmt: skip
    g.add_argument(
        "--password-file", metavar="FILE", help=f"file whose first line is the password of --user (or ${PASSWORD_ENV})"
    )
    g.add_argument("--user-dictionary", metavar="FILE", help="`user:password` lines: who may connect to our listeners")
    g.add_argument(
        "--peer-cn", metavar="CN",
        help="access control: only the certificate with this common name exchanges the link's keys (needs --mtls)",
    )  # fmt: skip
    g.add_argument(
        "--peer-user", type=user_name, metavar="NAME",
        help="access control: only this user (from --user-dictionary) exchanges the link's keys with our listeners",
    )  # fmt: skip


def tls_dir_options(path: str, role: str) -> tuple[str, str, str, str]:
    """--tls-ca, --tls-cert, --tls-key and --peer-cn of --tls-dir (the files of `teleop certs DIR`)."""
    d = Path(path)
    if not d.is_dir():
        raise UsageError(f"argument --tls-dir: {path} is not a directory (make one: teleop certs {path} --host ...)")
    files = (d / "ca.pem", d / f"{role}.pem", d / f"{role}.key")
    for f in files:
        if not f.is_file():
            raise UsageError(f"argument --tls-dir: {f} is missing (make them: teleop certs {path} --host ...)")
    return str(files[0]), str(files[1]), str(files[2]), IDENTITY[peer_of(role)]


def security_from_args(args: argparse.Namespace, role: str | None = None) -> LinkSecurity:
    """The link's security from the options, files checked (for a station of `role`: its certificate's name
    too), then the rule of secure by default (hil.net.link_security.check_exposure); UsageError or
    LinkConfigError names the option."""
    tls_ca, tls_cert, tls_key, peer_cn = args.tls_ca, args.tls_cert, args.tls_key, args.peer_cn
    mtls = args.mtls
    tls_dir = getattr(args, "tls_dir", None)
    if tls_dir is not None:
        given = [o for o, v in (("--tls-ca", tls_ca), ("--tls-cert", tls_cert), ("--tls-key", tls_key),
                                ("--peer-cn", peer_cn)) if v is not None]  # fmt: skip
        if given:
            raise UsageError(f"--tls-dir sets --tls-ca, --tls-cert, --tls-key and --peer-cn: give it or {given[0]}")
        if role is None:
            raise UsageError("--tls-dir needs the station's role")
        tls_ca, tls_cert, tls_key, peer_cn = tls_dir_options(tls_dir, role)
        mtls = True
    sec = LinkSecurity(
        tls_ca=None if tls_ca is None else read_pem("--tls-ca", tls_ca, "CERTIFICATE"),
        tls_cert=None if tls_cert is None else read_pem("--tls-cert", tls_cert, "CERTIFICATE"),
        tls_key=None if tls_key is None else read_pem("--tls-key", tls_key, "PRIVATE KEY"),
        mtls=mtls,
        verify_name=not args.tls_skip_name_check,
        user=args.user,
        password=None if args.user is None and args.password_file is None else read_password(args.password_file),
        user_dictionary=None if args.user_dictionary is None else check_dictionary(args.user_dictionary),
        peer_cn=peer_cn,
        peer_user=args.peer_user,
    )
    sec.check(args.listen, args.connect, args.zenoh_config)
    sec.check_tls_files(role)
    config = make_config(args.listen, args.connect, args.zenoh_config, security=sec, role=role or "master",
                         prefix=getattr(args, "prefix", DEFAULT_PREFIX))  # fmt: skip
    insecure = bool(getattr(args, "insecure", False))
    exposed = check_exposure(config, insecure)
    return dataclasses.replace(sec, insecure=insecure, plain_outside_loopback=tuple(exposed))


def station_main(
    role: str,
    config_cls: type,
    make_role: Callable[[Any], StationRole],
    receive_hook: Callable[[float | None], ReceiveHook | None],
    argv: Sequence[str] | None,
) -> int:
    """A station's command line: options, the role's config (scenario file, then --rate), the run.

    receive_hook builds the hook for --playout-delay-ms (None when not given).
    """
    try:
        opts, _args = parse_options(role, argv)
        # here, not at module level: hil.runtime.loop imports numpy and pyarrow, which --help does not need
        from hil.runtime.loop import limit_malloc_arenas

        limit_malloc_arenas()  # before Zenoh's and the station's threads start
        config = load_role_config(config_cls, opts.config)
        if opts.duration_s is None and opts.config:
            opts.duration_s = scenario_duration_s(opts.config)
        if opts.rate_hz:
            config = dataclasses.replace(config, rate_hz=opts.rate_hz)
        if opts.controller:
            config = dataclasses.replace(config, controller=opts.controller)
        return run_station(opts, make_role(config), receive_hook(opts.playout_delay_ms))
    except (UsageError, LinkConfigError, DeviceOpenError) as exc:
        sys.stderr.write(f"{role}-station: error: {exc}\n")
        return 2


def load_role_config(cls: type, path: str | None) -> Any:
    """The role's config dataclass from a scenario file (its own keys; `cls.OTHER_KEYS` skipped), or the defaults."""
    try:
        return load_toml(cls, path, ignore=cls.OTHER_KEYS) if path else cls()
    except ConfigError as exc:
        raise UsageError(f"--config: {exc}") from None


def scenario_duration_s(path: str) -> float | None:
    """The scenario file's `duration_s` (s; one of the keys the role configs skip), None if it has none."""
    try:
        with open(path, "rb") as fh:
            value = tomllib.load(fh).get("duration_s")
    except (OSError, tomllib.TOMLDecodeError) as exc:  # load_role_config has read it already: hardly reached
        raise UsageError(f"--config: cannot read {path}: {exc}") from None
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise UsageError(f"--config: {path}: duration_s must be a positive number of seconds, got {value!r}")
    return float(value)


def _log(role: str, text: str) -> None:
    sys.stderr.write(f"{role}-station: {text}\n")
    sys.stderr.flush()


def run_station(opts: StationOptions, role: StationRole, receive_hook: ReceiveHook | None = None) -> int:
    """Run one station to its end; return the process exit code. receive_hook sits between Zenoh and
    the link's validation (the playout buffer of --playout-delay-ms)."""
    # _run_loop's modules now, before the link opens, not when the loop starts: importing them (Rerun: most of a
    # second) there would leave the peer running alone meanwhile; here, not at module level: --help needs none
    import hil.record.rerun_log  # noqa: F401
    import hil.runtime.loop  # noqa: F401

    stop = threading.Event()
    loop_holder: list[CycleLoop] = []

    stopping: list[bool] = []

    def on_signal(signum: int, _frame: Any) -> None:
        # once only: a second signal (a second Ctrl-C, a signal per thread of a dying launcher) arriving while
        # this handler is inside stop.set() would wait for the lock the interrupted set() holds
        if stopping:
            return
        stopping.append(True)
        for lp in loop_holder:
            lp.stop()
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        opts.out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create --out {opts.out_dir}: {exc.strerror}") from None
    summary: dict[str, Any] = {"role": role.role, "rate_hz": role.rate_hz, "started_unix_s": time.time()}
    session = open_session(
        opts.listen, opts.connect, opts.zenoh_config, opts.expected_delay_ms,
        security=opts.security, role=role.role, prefix=opts.prefix,
    )  # fmt: skip
    steady_lag = (
        SteadyLag(1.0 / role.rate_hz, opts.steady_lag_quantile, margin=opts.steady_lag_margin)
        if opts.steady_lag_quantile else None
    )  # fmt: skip
    link = PeerLink(
        session, role.role, prefix=opts.prefix, intercept=receive_hook, steady_lag=steady_lag, polled=True
    )
    profile = role.scaling if opts.node_id is None else dataclasses.replace(role.scaling, node_id=opts.node_id)
    device: Device | None = None
    code = 0
    try:
        table = f"{role.role}_drive"
        context = DeviceContext(
            role.role, table, role.rate_hz, opts.can_interface, opts.can_channel, opts.can_log,
            role.make_axis() if opts.emulated_drive else None,
        )  # fmt: skip
        device = devices.get(profile.device, f"{table}.device")(profile, context)
        _log(role.role, f"waiting for the {link.peer} (up to {opts.peer_timeout_s:g} s)")
        deadline = time.monotonic() + opts.peer_timeout_s
        while not link.peer_seen and not stop.is_set():
            if time.monotonic() > deadline:
                links = len(list(session.info.peers_zid()))
                why = (
                    f"linked to {links} Zenoh peer(s) but none is the {link.peer} (access control, or another --prefix)"
                    if links else "no Zenoh link (nothing there, or our certificate or password refused)"
                )  # fmt: skip
                _log(role.role, f"the {link.peer} was not seen within {opts.peer_timeout_s:g} s: {why}")
                code = EXIT_NO_PEER
                return code
            stop.wait(0.01)
        if stop.is_set():
            return 0
        try:
            device.configure()
            device.enable()
        except Exception as exc:  # any failure to enable is reported in one line, not a traceback
            _log(role.role, f"cannot enable the drive (node {profile.node_id}): {exc}")
            code = EXIT_DRIVE
            return code
        _log(role.role, f"{link.peer} seen, drive enabled, running at {role.rate_hz:g} Hz")
        link.poll()  # what came while the drive was enabled: not in the first period's work
        summary.update(_run_loop(opts, role, device, link, loop_holder, stop))
        if device.lost:
            code = EXIT_DRIVE_LOST
        elif "peer_mismatch" in summary:
            code = EXIT_PEER_MISMATCH
    finally:
        if device is not None:
            try:
                device.disable()  # nothing for a drive never configured
            except Exception as exc:
                _log(role.role, f"drive shutdown incomplete: {exc}")
        summary["link"] = {**link.counters(), "peer_lost": link.peer_lost, "peer_appeared": link.peer_appeared}
        summary["link_security"] = opts.security.describe()
        # one-way delay of every accepted peer state: receive time minus the sender's send time
        summary[f"measured_delay_{link.peer}_to_{role.role}_ms"] = link.state_inbox.delays.summary_ms()
        if link.steady_lag is not None:
            summary["steady_lag"] = link.steady_lag.stats()
        link.close()
        if receive_hook is not None:
            receive_hook.stop()
            summary["playout"] = receive_hook.stats()
        session.close()
        if device is not None:
            summary.update(device.summary())
            device.close()
        summary["exit_code"] = code
        (opts.out_dir / f"{role.role}_summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return code


def _run_loop(
    opts: StationOptions,
    role: StationRole,
    device: Device,
    link: PeerLink,
    loop_holder: list[CycleLoop],
    stop: threading.Event,
) -> dict[str, Any]:
    # imported already by run_station (before the link opened)
    from hil.record.rerun_log import RerunSink, TeeSink
    from hil.record.trace import TraceWriter
    from hil.runtime.loop import CycleLoop, TraceQueue

    columns = [*role.trace_columns, "drive_torque_n", "drive_statusword", "period_error_us", "wall_time_s"]
    writer = TraceWriter(opts.out_dir / f"{role.role}_trace.arrows", columns)
    sink: Any = writer
    if opts.rerun_connect or opts.rerun_save:
        rerun = RerunSink(
            role.role, columns, opts.rerun_recording_id or opts.prefix, rate_hz=role.rate_hz,
            save_path=opts.out_dir / f"{role.role}.rrd" if opts.rerun_save else None, connect_url=opts.rerun_connect,
        )  # fmt: skip
        sink = TeeSink(writer, rerun)
    trace = TraceQueue(sink)
    period = 1.0 / role.rate_hz

    drive_lost_at: list[tuple[float, float, float, float]] = []  # detection: t (s), unix (s), silent, late (ms)
    mismatch: list[str] = []

    def cycle(k: int, deadline_ns: int) -> None:
        fb = device.read()
        loss = device.lost
        if loss:
            silent_ms = loss.silent_s * 1e3
            drive_lost_at.append((k * period, time.time(), silent_ms, loop.late_ns * 1e-6))
            _log(role.role, f"drive lost at t = {k * period:.3f} s: {loss.reason} for {silent_ms:.0f} ms; "
                            f"torque zero, stopping (exit code {EXIT_DRIVE_LOST})")  # fmt: skip
            device.write(0.0)
            loop.stop()
            return
        for event in device.events():
            _log(role.role, f"{event.what} at t = {k * period:.3f} s{event.detail}")
        try:
            torque, row = role.cycle(k, fb, link, time.monotonic_ns())
        except PeerMismatch as exc:
            device.write(0.0)
            if not mismatch:
                mismatch.append(str(exc))
                _log(role.role, f"error: {exc}; torque zero, stopping (exit code {EXIT_PEER_MISMATCH})")
                loop.stop()
            return
        device.write(torque)
        trace.put((*row, fb.torque_n, float(fb.statusword), loop.late_ns * 1e-3, time.time()))

    loop = CycleLoop(
        cycle, role.rate_hz, duration_s=opts.duration_s, spin_us=opts.spin_us,
        fifo_priority=opts.rt_priority or None,
    )  # fmt: skip
    loop_holder.append(loop)
    if stop.is_set():
        loop.stop()
    loop_start_unix_s = time.time()
    try:
        stats = loop.run()
    finally:
        trace.close()
    if opts.rt_priority and not loop.realtime:
        _log(role.role, f"note: the control thread ran with {loop.sched}")
    return {
        **({"peer_mismatch": mismatch[0]} if mismatch else {}),
        "loop_start_unix_s": loop_start_unix_s,
        "loop": stats,
        "scheduling": loop.sched,
        "trace_rows": writer.rows_written,
        "trace_dropped": trace.dropped,
        **(dict(zip(("drive_lost_t_s", "drive_lost_unix_s", "drive_silent_ms", "drive_lost_cycle_late_ms"),
                    drive_lost_at[0], strict=True)) if drive_lost_at else {}),
        **role.summary(),
    }
