"""`teleop demo`: the product's main job on one host.

Starts three processes: the netem proxy (the delay T in each direction), the slave station
(listening) and the master station (connecting through the proxy), each with its emulated drive on
an in-process CAN bus; with `--mechanism playout` there is no proxy: the master connects to the
slave and each station's playout buffer releases the peer's states at their send time + T. Runs the
paper's scenario for --duration, then writes the run directory: each station's full-rate trace and
summary, netem's statistics, `metrics.json`, the figures and a Rerun recording.

Ctrl-C (SIGINT) or SIGTERM stops all three processes cleanly and still writes what was recorded. A
process that fails to start is reported in one line and the others are stopped. A demo killed outright
takes its processes with it (teleop.child: they get one SIGTERM and stop as on Ctrl-C) and leaves a run
directory without metrics.json, which `teleop report` measures and marks incomplete.
"""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.cli_errors import UsageError, int_in, positive_float, quantile, rerun_url
from hil.config import to_toml
from hil.net.steady_lag import STEADY_LAG_QUANTILE
from hil.runtime.scheduling import RT_PRIORITY, helper_priority
from teleop.child import popen_options
from teleop.rundir import InUse, new_run_dir, summary_table, write_json, writing
from teleop.scenario import Scenario
from teleop.simulate_cmd import add_scenario_arguments, check_measurable, scenario_from_args

EXTRA_SUMMARY = (
    ("measured_delay_ms", "measured delay p50/p99/max (ms)"),
    ("loop.master", "master loop p50/p99 (us), work p50/p99 (us), overruns"),
    ("loop.slave", "slave loop p50/p99 (us), work p50/p99 (us), overruns"),
    ("late_master_reads", "late master reads, most periods"),
    ("late_slave_reads", "late slave reads, most periods"),
)


def register(sub: Any) -> None:
    p = sub.add_parser("demo", help="run netem, the slave and the master stations as processes on this host")
    add_scenario_arguments(p)
    p.add_argument("--out", metavar="DIR", help="run directory (default: a new one under runs/)")
    p.add_argument("--start-timeout", type=positive_float, default=None, metavar="S",
                   help="how long the stations may take to find each other (default: 20 s + 4 T)")  # fmt: skip
    p.add_argument(
        "--mechanism", choices=("proxy", "playout"), default="proxy",
        help="netem proxy between the stations (default), or receive-side playout in each station",
    )  # fmt: skip
    p.add_argument("--rerun-connect", type=rerun_url, metavar="URL",
                   help="both stations also log live to this Rerun viewer (e.g. rerun+http://127.0.0.1:9876/proxy)")
    p.add_argument(
        "--tls-dir", metavar="DIR",
        help="secured link: mutual TLS and access control with the certificates of `teleop certs DIR` (default: "
        "a plain link, all on loopback)",
    )  # fmt: skip
    p.add_argument("--netem-rt-priority", type=int_in(0, 99), default=None, metavar="N",
                   help="SCHED_FIFO priority of the netem proxy's threads (default: one below --rt-priority, as the "
                   "stations' other threads; 0: normal scheduling; needs CAP_SYS_NICE): on a loaded host its releases "
                   "stay on time")  # fmt: skip
    p.add_argument("--rt-priority", type=int_in(0, 99), default=RT_PRIORITY, metavar="N",
                   help=f"SCHED_FIFO priority of the stations' control threads ({RT_PRIORITY}; 0: normal scheduling; "
                   "needs CAP_SYS_NICE, else normal scheduling and a note in their logs)")  # fmt: skip
    p.add_argument("--steady-lag-quantile", type=quantile, default=STEADY_LAG_QUANTILE, metavar="Q",
                   help=f"the stations read the peer's state of a steady lag, the Q quantile of the lags its newest "
                   f"state came at plus --steady-lag-margin ({STEADY_LAG_QUANTILE:g}; 0: the newest, as it "
                   "comes)")  # fmt: skip
    p.add_argument("--steady-lag-margin", type=int_in(0, 100), default=None, metavar="N",
                   help="the periods the stations' steady lag adds to the quantile's (default: 1 ms of them, 1 at "
                   "1 kHz, 2 at 2 kHz), for arrivals that drift later during the run")  # fmt: skip
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(run=run)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """The demo's child processes; stopping them is idempotent and never leaves one behind. Each gets
    one SIGTERM if this process dies, however it dies (teleop.child): a killed demo leaves none running."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = (self.run_dir / f"{name}.log").open("w")
        proc = subprocess.Popen(
            argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True,  # Ctrl-C reaches the demo only; it stops the children in order
            **popen_options(),
        )  # fmt: skip
        self.procs[name] = proc
        return proc

    def failed(self) -> str | None:
        """Name of a child that has exited with an error, if any."""
        for name, p in self.procs.items():
            code = p.poll()
            if code not in (None, 0):
                return name
        return None

    def stop(self, names: list[str], timeout_s: float = 10.0) -> None:
        """SIGTERM the named children (in order), wait, then SIGKILL what is left."""
        for name in names:
            p = self.procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for name in names:
            p = self.procs.get(name)
            if p is None:
                continue
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def last_line(self, name: str) -> str:
        lines = (self.run_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()
        return lines[-1] if lines else "(no output)"


def _wait_ready(path: Path, procs: Processes, name: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if procs.failed() == name:
            raise RuntimeError(f"{name} failed to start: {procs.last_line(name)}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"{name} not ready after {timeout_s:g} s")
        time.sleep(0.02)


class _Interrupted(Exception):
    pass


@dataclass(frozen=True)
class Topology:
    """Where the three processes run and how they reach each other.

    slave_listen: the slave's Zenoh endpoint (netem's upstream); proxy_listen: netem's endpoint,
    which the master connects to; wrappers: a command prefix per process ("netem", "slave", "master"),
    e.g. ["ip", "netns", "exec", "hostA"] to run it on another (namespace) host.
    """

    slave_listen: str
    proxy_listen: str
    wrappers: dict[str, list[str]] = field(default_factory=dict)


def local_topology() -> Topology:
    """All three processes on this host, on loopback."""
    return Topology(f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}")


TLS_FILES = ("ca.pem", "master.pem", "master.key", "slave.pem", "slave.key")


def check_tls_dir(path: str) -> Path:
    """The --tls-dir directory, holding what scripts/make_certs.sh writes; UsageError naming what is missing."""
    d = Path(path)
    for name in TLS_FILES:
        if not (d / name).is_file():
            raise UsageError(f"argument --tls-dir: {d / name} is missing (make them: scripts/make_certs.sh {d})")
    return d.resolve()


def secured_station_args(tls_dir: Path, role: str) -> list[str]:
    """Station options for mutual TLS with the certificates of make_certs.sh (CN teleop-<role>) and access
    control that admits only the peer's certificate."""
    from hil.net.link import peer_of  # zenoh: imported here, not for the parser

    return [
        "--tls-ca", str(tls_dir / "ca.pem"), "--tls-cert", str(tls_dir / f"{role}.pem"),
        "--tls-key", str(tls_dir / f"{role}.key"), "--mtls", "--peer-cn", f"teleop-{peer_of(role)}",
    ]  # fmt: skip


def as_tls(endpoint: str) -> str:
    """The tls/ endpoint at the address of a tcp/ one (TLS runs over TCP, so the proxy forwards it as is)."""
    return "tls/" + endpoint.partition("/")[2]


def run(args: argparse.Namespace) -> int:
    sc = scenario_from_args(args)
    check_measurable(sc)
    if sc.paper:
        raise UsageError("--paper is the offline engine's idealised timing; the demo runs in real time")
    # numpy, pyarrow, rerun (matplotlib for figures): here, not for the parser (`teleop demo --help` answers at once)
    from teleop.hil_metrics import STATION_FILES, hil_figures, hil_metrics

    tls_dir = None if args.tls_dir is None else check_tls_dir(args.tls_dir)
    try:
        run_dir = new_run_dir(args.out, "demo")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    start_timeout = args.start_timeout or 20.0 + 4 * sc.delay_ms * 1e-3
    try:
        with writing(run_dir):  # until metrics.json is written: a run directory without it lost its launcher
            # the files a run writes: an earlier run's in --out would pass for this one's
            for name in (*STATION_FILES, "netem.ready", "netem_stats.json", "metrics.json"):
                (run_dir / name).unlink(missing_ok=True)
            (run_dir / "scenario.toml").write_text(to_toml(sc))
            status = run_processes(
                sc, run_dir, start_timeout, local_topology(), args.mechanism, args.rerun_connect, tls_dir,
                args.netem_rt_priority, args.rt_priority, args.steady_lag_quantile, args.steady_lag_margin,
            )  # fmt: skip
            metrics = hil_metrics(sc, run_dir, status)
            write_json(run_dir / "metrics.json", metrics)
    except InUse as exc:  # another demo writes the same --out
        raise UsageError(f"--out {run_dir}: {exc}") from None
    hil_figures(run_dir, sc, plots=not args.no_plots)
    print(f"teleop demo: {status} -> {run_dir}")
    print(summary_table(metrics))
    for key, label in EXTRA_SUMMARY:
        value = metrics
        for part in key.split("."):
            value = value.get(part, {}) if isinstance(value, dict) else {}
        if key == "measured_delay_ms" and value:
            print(f"  {label:<28} {value['p50']:.3f} / {value['p99']:.3f} / {value['max']:.3f}")
        elif key in ("late_master_reads", "late_slave_reads") and value:
            print(f"  {label:<28} {100 * value['fraction']:.1f} %, {value['periods_max']}")
        elif value:
            print(
                f"  {label:<28} {value['period_error_p50_us']:.0f} / {value['period_error_p99_us']:.0f}, "
                f"{value['work_p50_us']:.0f} / {value['work_p99_us']:.0f}, {value['overruns']} of {value['cycles']}"
            )
    return 0 if status == "completed" else 1 if status.startswith("failed") else 130


def run_processes(
    sc: Scenario,
    run_dir: Path,
    start_timeout_s: float,
    topo: Topology,
    mechanism: str = "proxy",
    rerun_connect: str | None = None,
    tls_dir: Path | None = None,
    netem_rt_priority: int | None = None,
    rt_priority: int = RT_PRIORITY,
    steady_lag_quantile: float = STEADY_LAG_QUANTILE,
    steady_lag_margin: int | None = None,
) -> str:
    """Run netem (proxy mechanism), slave and master; return "completed", "interrupted" or "failed: <reason>".

    With tls_dir the stations use mutual TLS and access control (`secured_station_args`) on the tcp/
    addresses of the topology; the proxy forwards the TLS bytes unchanged. netem_rt_priority: the proxy's
    `--rt-priority` (0: off; None: `helper_priority(rt_priority)`, that of the stations' threads besides their control
    threads, which would otherwise leave the proxy waiting); rt_priority: the stations' (0: off);
    steady_lag_quantile, steady_lag_margin: the stations' `--steady-lag-quantile` (0: they read the newest state)
    and `--steady-lag-margin` (None: their default, 1 ms of periods)."""
    if netem_rt_priority is None:
        netem_rt_priority = helper_priority(rt_priority)
    procs = Processes(run_dir)
    wrap = topo.wrappers
    prefix = f"teleop/{run_dir.name}".replace(" ", "_")
    py = sys.executable
    delay_s = sc.delay_ms * 1e-3
    common = [
        "--config", str(run_dir / "scenario.toml"), "--out", str(run_dir), "--prefix", prefix,
        "--expected-delay-ms", f"{sc.delay_ms}", "--peer-timeout", f"{start_timeout_s}",
        "--rt-priority", str(rt_priority), "--steady-lag-quantile", f"{steady_lag_quantile:g}",
    ]  # fmt: skip
    if steady_lag_margin is not None:
        common += ["--steady-lag-margin", str(steady_lag_margin)]
    if mechanism == "playout":
        common += ["--playout-delay-ms", f"{sc.delay_ms}"]
    if rerun_connect:
        common += ["--rerun-connect", rerun_connect, "--rerun-recording-id", run_dir.name]
    master_connect = topo.proxy_listen if mechanism == "proxy" else topo.slave_listen
    slave_listen = topo.slave_listen
    secured: dict[str, list[str]] = {"master": [], "slave": []}
    if tls_dir is not None:
        slave_listen, master_connect = as_tls(slave_listen), as_tls(master_connect)
        secured = {role: secured_station_args(tls_dir, role) for role in secured}

    def interrupt(signum: int, _frame: Any) -> None:
        raise _Interrupted

    old = {s: signal.signal(s, interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    status = "completed"
    try:
        if mechanism == "proxy":
            procs.start("netem", [
                *wrap.get("netem", []), py, "-m", "netem", "proxy", "--listen", topo.proxy_listen,
                "--upstream", topo.slave_listen, "--delay-ms", f"{sc.delay_ms}",
                "--rt-priority", str(netem_rt_priority), "--ready-file", str(run_dir / "netem.ready"),
                "--stats-json", str(run_dir / "netem_stats.json"),
            ])  # fmt: skip
            _wait_ready(run_dir / "netem.ready", procs, "netem", 15.0)
        procs.start("slave", [
            *wrap.get("slave", []), py, "-m", "slave_station", "--listen", slave_listen,
            "--duration", f"{sc.duration_s + delay_s + 0.5}", *common, *secured["slave"],
        ])  # fmt: skip
        procs.start("master", [
            *wrap.get("master", []), py, "-m", "master_station", "--connect", master_connect,
            "--duration", f"{sc.duration_s}", *common, *secured["master"],
        ])  # fmt: skip
        status = _watch(procs, sc, start_timeout_s)
    except _Interrupted:
        status = "interrupted"
    except RuntimeError as exc:
        status = f"failed: {exc}"
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        # master first (its last states still reach the slave), then the slave, then netem
        procs.stop(["master", "slave", "netem"])
        if sys.stdout.isatty():
            sys.stdout.write("\n")
    if status.startswith("failed"):
        sys.stderr.write(f"teleop demo: {status}\n")
    return status


def _watch(procs: Processes, sc: Scenario, start_timeout_s: float) -> str:
    """Show progress until the master has finished and the slave after it; detect failures."""
    t0 = time.monotonic()
    total = sc.duration_s + sc.delay_ms * 1e-3 + 0.5
    limit = start_timeout_s + total + 30.0
    tty = sys.stdout.isatty()
    last_print = 0.0
    while True:
        failed = procs.failed()
        if failed is not None:
            raise RuntimeError(f"{failed} station exited: {procs.last_line(failed)}")
        if all(p.poll() is not None for n, p in procs.procs.items() if n != "netem"):
            return "completed"
        elapsed = time.monotonic() - t0
        if elapsed > limit:
            raise RuntimeError(f"the stations did not finish within {limit:.0f} s")
        if elapsed - last_print >= (0.5 if tty else 5.0):
            last_print = elapsed
            line = f"teleop demo: {elapsed:5.1f} s elapsed, run of {sc.duration_s:g} s at T = {sc.delay_ms:g} ms"
            sys.stdout.write(("\r" + line) if tty else (line + "\n"))
            sys.stdout.flush()
        time.sleep(0.1)
