"""`teleop sweep`: tracking and transparency against delay (and any other parameter), as a grid.

`--mode sim` runs each case in the offline engine, in `--workers` processes (2: both cores): by default
the batched engine (`teleop.batch_engine`: the cases it can batch in lockstep chunks, the others in the
scalar engine; `--engine scalar`, and `--keep-traces`, run every case in the scalar engine alone);
`--cluster` runs them as the tasks of a Dask cluster instead (`teleop.sweep_cluster`; this process writes the files);
`--mode hil` runs each case on the real stations through netem, serially, restarting netem and both
stations for every case (no state carries over from one case to the next), with `--settle` seconds
after the first master data excluded from the metrics (the scenario's warmup).

The sweep directory is built in DIR.tmp-XXXXXXXX and renamed to DIR at the end (also after Ctrl-C,
with the cases not run marked "pending"); `--resume DIR` runs the cases that are not done (pending
or failed) and rewrites DIR the same way. A sweep killed outright leaves DIR.tmp-XXXXXXXX, its
partial results (results.json is rewritten after every case, or, once the rows are so many that writing
them takes over a tenth of the time between writes, as often as that allows; the sweep's processes die with it):
`--resume DIR` finds it, runs what is missing in it and renames it to DIR; a new sweep into the same
`--out DIR` says where it is and exits 2. A lock on the directory being written (teleop.rundir.writing)
tells a killed sweep's directory from a running one's.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import glob
import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.cli_errors import UsageError, non_negative_float, positive_float, positive_int, rerun_url, seed
from hil.config import load_toml, to_toml
from hil.control import registry
from teleop.progress import Progress, format_duration
from teleop.rundir import InUse, being_written, write_text, writing
from teleop.scenario import Scenario
from teleop.simulate_cmd import check_offline_length, scenario_from_args
from teleop.sweep import DEFAULT_DELAYS_MS, Case, GridError, build_cases, parse_delays, parse_param
from teleop.sweep_results import DONE, case_row, read_results, write_draws_summary, write_results

if TYPE_CHECKING:
    from teleop.sweep_runners import Outcome

PARTIAL = re.compile(r"(?P<out>.+)\.tmp-[a-z0-9_]{8}")  # DIR.tmp-XXXXXXXX, as tempfile.mkdtemp names it
SPEC_FLAGS = ("mode", "delays_ms", "controller", "param", "draws", "config", "duration", "seed", "settle", "paper")


def register(sub: Any) -> None:
    p = sub.add_parser("sweep", help="run a grid of delays (and other parameters) and tabulate the metrics")
    p.add_argument("--mode", choices=("sim", "hil"), help="offline engine (sim, default) or real stations (hil)")
    p.add_argument("--delays-ms", metavar="LIST", help="one-way delays: 0,10,50 or start:stop:step "
                   f"(default {','.join(f'{d:g}' for d in DEFAULT_DELAYS_MS)})")  # fmt: skip
    p.add_argument("--controller", metavar="LIST", help="bilateral schemes to compare, e.g. paper,pp,pf,wave "
                   "(a swept parameter: results and plots per controller; default: the scenario's)")  # fmt: skip
    p.add_argument("--param", action="append", metavar="NAME=V1,V2", help="also sweep a dotted scenario"
                   " field, e.g. slave.reaching.epsilon=0.1,0.2 (repeatable; the grid: every combination)")  # fmt: skip
    p.add_argument("--draws", type=positive_int, metavar="N", help="sim: run every grid point with N draws of "
                   "the true plants (master device, hand, slave robot, environment) inside the paper scheme's "
                   "bounds and the [draws] ranges, from the seed; summed up in draws.json, draws.md and "
                   "draws_spread.png")  # fmt: skip
    p.add_argument("--config", metavar="FILE", help="TOML file with the base scenario")
    p.add_argument("--duration", type=positive_float, metavar="S", help="length of each case in s (20)")
    p.add_argument("--seed", type=seed, help="seed of every random draw (0)")
    p.add_argument("--settle", type=non_negative_float, metavar="S",
                   help="excluded from the metrics after the first delayed data (scenario warmup_s, 1)")  # fmt: skip
    p.add_argument("--paper", action="store_true",
                   help="sim: the paper's idealised timing, fast reaching laws and the discrete layers tuned for it")
    p.add_argument("--out", metavar="DIR", help="sweep directory (default: a new one under runs/)")
    p.add_argument("--resume", metavar="DIR", help="continue the sweep in DIR, or the partial one a killed sweep "
                   "left in DIR.tmp-*: run only the cases not done")  # fmt: skip
    p.add_argument("--workers", type=positive_int, default=2, help="sim: worker processes (2)")
    p.add_argument("--cluster", type=cluster_address, metavar="ADDRESS",
                   help="sim: run the cases on a Dask cluster: its scheduler's tcp://HOST:PORT, or local:N for N "
                   "worker processes here (needs teleop-hil[cluster]; --workers is then the cluster's)")  # fmt: skip
    p.add_argument("--engine", choices=("auto", "scalar"), default="auto",
                   help="sim: auto batches the cases it can (numpy lockstep, the same metrics; the others run alone), "
                   "scalar runs each case alone (auto)")  # fmt: skip
    p.add_argument("--keep-traces", action="store_true",
                   help="sim: keep each case's trace.arrows and recording.rrd (hil cases always do)")  # fmt: skip
    p.add_argument("--rerun-connect", type=rerun_url, metavar="URL",
                   help="hil: both stations also log live to this Rerun viewer (one recording per case)")  # fmt: skip
    p.add_argument("--map", metavar="X,Y", help="also draw stability_map.png: stable/unstable cells over two swept "
                   "parameters (delay_ms or --param names), one panel per value of the others (default: the first "
                   "two swept with more than one value, --params first)")  # fmt: skip
    p.add_argument("--map-metric", type=map_metric, metavar="METRIC",
                   help="colour of the map's stable cells: a metric of teleop.plots.MAP_METRICS "
                   "(the first, position_error_rms_m)")  # fmt: skip
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(run=run)


def map_metric(text: str) -> str:
    """A metric the stability map can colour its stable cells by."""
    from teleop.plots import MAP_METRICS  # matplotlib: only when the option is given, not for the parser

    if text not in MAP_METRICS:
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(MAP_METRICS)})")
    return text


def cluster_address(text: str) -> str:
    """A Dask scheduler's address (tcp://HOST:PORT, tls://HOST:PORT) or local:N (N worker processes here)."""
    if re.fullmatch(r"(tcp|tls)://\S+:\d+", text) or re.fullmatch(r"local:[1-9]\d*", text):
        return text
    raise argparse.ArgumentTypeError(f"expected tcp://HOST:PORT or local:N (N >= 1), got {text!r}")


def _connect(address: str) -> Any:
    """The `teleop.sweep_cluster.Cluster` of --cluster (imported here: `distributed` is an optional extra)."""
    try:
        from teleop.sweep_cluster import Cluster
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.split(".")[0] not in ("distributed", "dask"):
            raise
        raise UsageError(f"--cluster needs the distributed package: pip install 'teleop-hil[cluster]' ({exc})") \
            from None
    return Cluster(address)


def code_version() -> str:
    """`git describe --always --dirty` of the source tree, else the installed package's version."""
    root = Path(__file__).resolve().parent.parent
    try:
        r = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=root, capture_output=True, text=True,
                           timeout=10)  # fmt: skip
        if r.returncode == 0 and r.stdout.strip():
            return r.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return "teleop-hil " + importlib.metadata.version("teleop-hil")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _spec_from_args(args: argparse.Namespace) -> tuple[dict[str, Any], Scenario]:
    """The sweep specification (JSON-able) and the base scenario, from the flags."""
    base_args = argparse.Namespace(
        config=args.config, paper=args.paper, delay_ms=None, duration=args.duration, rate=None,
        warmup=args.settle, seed=args.seed,
    )  # fmt: skip
    base = scenario_from_args(base_args)
    mode = args.mode or "sim"
    if mode == "sim":
        check_offline_length(base)
    if mode == "hil" and args.draws is not None:
        raise UsageError("--draws: draws the offline engine's plants; the stations' plants come from their configs")
    if mode == "hil" and base.paper:
        raise UsageError("--paper is the offline engine's idealised timing; --mode hil runs in real time")
    for name in args.controller.split(",") if args.controller is not None else []:
        if name.strip() not in registry.names():
            raise UsageError(f"--controller: must be a list of {', '.join(registry.names())}, got {name.strip()!r}")
    try:
        delays = parse_delays(args.delays_ms) if args.delays_ms is not None else list(DEFAULT_DELAYS_MS)
        given = [*([f"controller={args.controller}"] if args.controller else []), *(args.param or [])]
        params = dict(parse_param(p) for p in given)
    except GridError as exc:
        raise UsageError(str(exc)) from None
    if args.draws is not None and args.map is not None:
        raise UsageError("--map: not with --draws (draws_spread.png shows the draws; draws.md the fraction stable)")
    if len(params) != len(given):
        raise UsageError("--param: the same parameter is given twice (--controller is --param controller=...)")
    if base.duration_s <= max(delays) * 1e-3 + base.warmup_s:
        raise UsageError(
            f"--duration {base.duration_s:g} s leaves nothing to measure after the largest delay "
            f"({max(delays):g} ms) and the settle time ({base.warmup_s:g} s)"
        )
    spec = {
        "mode": mode, "delays_ms": delays, "params": params, "config": args.config,
        "duration_s": base.duration_s, "settle_s": base.warmup_s, "seed": base.seed,
    }  # fmt: skip
    if args.draws is not None:
        spec["draws"] = args.draws
    return spec, base


def _spec_from_dir(src: Path) -> tuple[dict[str, Any], Scenario, dict[str, dict[str, Any]]]:
    """A sweep directory's specification, base scenario and rows by case id."""
    if not src.is_dir():
        raise UsageError(f"--resume {src}: no such directory")
    try:
        results = read_results(src / "results.json")
        spec = json.loads((src / "sweep.json").read_text())
        base = load_toml(Scenario, src / "scenario.toml")
    except (ValueError, OSError) as exc:  # ConfigError and JSON errors are ValueErrors
        raise UsageError(f"--resume {src}: not a sweep directory ({exc})") from None
    return spec, base, {r["case_id"]: r for r in results["rows"]}


def map_axes(text: str | None, spec: dict[str, Any]) -> tuple[str, str] | None:
    """The map's (x, y) parameters from --map, or the default pair; None when fewer than two are swept."""
    values = {"delay_ms": spec["delays_ms"], **spec["params"]}
    if text is None:
        varied = [n for n in [*spec["params"], "delay_ms"] if len(values[n]) > 1]
        return (varied[0], varied[1]) if len(varied) >= 2 else None
    names = [n.strip() for n in text.split(",")]
    if len(names) != 2 or names[0] == names[1]:
        raise UsageError(f"--map: expected two different swept parameters X,Y, got {text!r}")
    for n in names:
        if n not in values:
            raise UsageError(f"--map: {n!r} is not swept (swept: {', '.join(values)})")
    return names[0], names[1]


def partials(out: Path) -> list[Path]:
    """The DIR.tmp-XXXXXXXX directories of sweeps into `out` that did not finish (or are running), by name.
    A sweep's sweep.json is the last of its first files: a directory without one holds nothing to resume."""
    found = out.parent.glob(glob.escape(out.name) + ".tmp-*")
    return sorted(p for p in found if PARTIAL.fullmatch(p.name) and (p / "sweep.json").is_file())


def _destination(out: str | None) -> Path:
    if out:
        path = Path(out)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise UsageError(f"--out {out}: exists and is not an empty directory")
        for p in partials(path):
            if being_written(p):
                raise UsageError(f"--out {out}: another sweep is running into it (in {p})")
            raise UsageError(
                f"--out {out}: a sweep into it did not finish (killed?); its partial results are in {p}: "
                f"resume them with `teleop sweep --resume {out}`, or remove {p}"
            )
        return path
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path, n = Path("runs") / f"sweep-{stamp}", 1
    while path.exists():
        n += 1
        path = Path("runs") / f"sweep-{stamp}-{n}"
    return path


def _resume_source(given: Path, out: str | None) -> tuple[Path, Path, bool]:
    """For `--resume given [--out out]`: the sweep directory to continue, the one to finish into, and
    whether to continue it in place. The source is the partial sweep of `given` if there is one
    (DIR.tmp-XXXXXXXX, also when named itself: it finishes into DIR), else `given`; a partial that
    finishes into its own DIR is continued in place, anything else is copied first."""
    m = PARTIAL.fullmatch(given.name)
    if m is not None and (given / "sweep.json").is_file():
        src, own = given, given.with_name(m["out"])
    else:
        found = partials(given)
        if len(found) > 1:
            names = ", ".join(str(p) for p in found)
            raise UsageError(f"--resume {given}: {len(found)} partial sweeps ({names}): resume one by its name")
        if not found and not given.is_dir():
            raise UsageError(f"--resume {given}: no such directory")
        src, own = (found[0] if found else given), given
    if being_written(src):
        raise UsageError(f"--resume {given}: another sweep is running in {src}")
    if out is None or Path(out).resolve() == own.resolve():
        return src, own, src != own
    return src, _destination(out), False


def _copy_case(src: Path, dst: Path) -> None:
    """Copy a finished case directory (hard links where possible: traces can be large)."""

    def link_or_copy(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, dst, copy_function=link_or_copy)


def _publish(tmp: Path, out: Path) -> None:
    """Put the finished directory in place: a rename (over the previous version of a resumed sweep)."""
    if out.exists() and any(out.iterdir()):
        old = Path(tempfile.mkdtemp(prefix=f"{out.name}.old-", dir=out.parent))
        os.rename(out, old / out.name)
        os.rename(tmp, out)
        shutil.rmtree(old)
    else:
        os.rename(tmp, out)


def run(args: argparse.Namespace) -> int:
    if args.resume:
        given = [f"--{f.replace('_', '-')}" for f in SPEC_FLAGS if getattr(args, f) not in (None, False)]
        if given:
            raise UsageError(f"--resume takes the sweep stored in its directory; drop {', '.join(given)}")
        src, out, in_place = _resume_source(Path(args.resume), args.out)
        spec, base, old_rows = _spec_from_dir(src)
        if src != Path(args.resume):
            sys.stderr.write(f"teleop sweep: resuming the partial sweep in {src}\n")
    else:
        spec, base = _spec_from_args(args)
        src, old_rows, in_place = None, {}, False
        out = _destination(args.out)
    if args.rerun_connect and spec["mode"] != "hil":
        raise UsageError("--rerun-connect: the live view is of the stations (--mode hil)")
    if args.cluster and spec["mode"] == "hil":
        raise UsageError("--cluster: a hil sweep runs its cases on this host's stations (--mode sim only)")
    if args.cluster and args.keep_traces:
        raise UsageError("--keep-traces: not with --cluster (the traces would stay on the workers' machines)")
    try:
        cases = build_cases(spec["mode"], base, spec["delays_ms"], spec["params"], spec.get("draws"))
    except GridError as exc:
        raise UsageError(str(exc)) from None
    args.map_axes = map_axes(args.map, spec) if spec.get("draws") is None else None
    # the cluster first: a scheduler that cannot be reached leaves no sweep directory behind
    with _connect(args.cluster) if args.cluster else contextlib.nullcontext() as cluster:
        if in_place:
            tmp = src
        else:
            try:
                out.parent.mkdir(parents=True, exist_ok=True)
                tmp = Path(tempfile.mkdtemp(prefix=f"{out.name}.tmp-", dir=out.parent))
                umask = os.umask(0)
                os.umask(umask)
                tmp.chmod(0o777 & ~umask)  # mkdtemp makes it private; the sweep directory is an ordinary one
            except OSError as exc:
                raise UsageError(f"cannot create --out {out}: {exc.strerror}") from None
        with contextlib.ExitStack() as held:
            try:  # released when the sweep ends, however it ends: a partial sweep that nobody holds was killed
                held.enter_context(writing(tmp))
            except InUse:
                raise UsageError(f"--resume {args.resume}: another sweep is running in {tmp}") from None
            return _sweep(args, spec, base, cases, old_rows, src, tmp, out, cluster)


def _work(
    args: argparse.Namespace, mode: str, todo: list[Case], cases_dir: Path, workers: int
) -> tuple[list[list[Case]], Any, dict[str, int], bool]:
    """The units of work, their unit runner, the engine's split (cases batched, cases scalar) and whether this
    process writes the cases' files (the runner only computes) or the runner does (on this host)."""
    from teleop.batch_engine import plan
    from teleop.sweep_runners import one_case, sim_batch, sim_case

    if mode == "hil":
        from teleop.sweep_hil import hil_case  # zenoh and the stations' analysis: only for a hil sweep

        runner = functools.partial(one_case, functools.partial(hil_case, rerun_connect=args.rerun_connect), cases_dir)
        return [[c] for c in todo], runner, {"batched": 0, "scalar": len(todo)}, False
    if args.keep_traces:  # traces: the scalar engine keeps them, in the run directory of `teleop simulate`
        runner = functools.partial(one_case, functools.partial(sim_case, keep_traces=True), cases_dir)
        return [[c] for c in todo], runner, {"batched": 0, "scalar": len(todo)}, False
    if args.engine == "scalar":  # sim_batch runs a unit of one case in the scalar engine
        return [[c] for c in todo], sim_batch, {"batched": 0, "scalar": len(todo)}, True
    # lockstep chunks: about 4 per worker and group at least (a Ctrl-C keeps the chunks done), the scalar cases alone
    units = [[todo[i] for i in u] for u in plan([c.scenario for c in todo], parts=4 * workers)]
    scalar = sum(len(u) == 1 for u in units)  # a unit of one case runs in the scalar engine
    return units, sim_batch, {"batched": len(todo) - scalar, "scalar": scalar}, True


def _sweep(
    args: argparse.Namespace, spec: dict[str, Any], base: Scenario, cases: list[Case],
    old_rows: dict[str, dict[str, Any]], src: Path | None, tmp: Path, out: Path, cluster: Any,
) -> int:  # fmt: skip
    """Run the cases not done (on `cluster`, a `teleop.sweep_cluster.Cluster`, if not None) into tmp, then publish
    it as out."""
    from teleop.sweep_runners import run_units, write_case  # the engine (numpy, python-can): not for the parser

    mode = spec["mode"]
    spec = {**spec, "code_version": code_version(), "cases": len(cases)}
    workers = 1 if mode == "hil" else cluster.threads if cluster is not None else args.workers
    draws = spec.get("draws")
    names = ["delay_ms", *(["draw"] if draws is not None else []), *spec["params"]]
    header = {"mode": mode, "code_version": spec["code_version"], "parameters": names}
    group_names = [n for n in names if n != "draw"]  # a grid point of the draws' summary

    def write_all(rows_now: list[dict[str, Any]]) -> None:
        write_results(tmp, header, rows_now)
        if draws is not None:
            write_draws_summary(tmp, rows_now, group_names, base.seed)

    rows: dict[str, dict[str, Any]] = {}
    todo = []
    for case in cases:
        old = old_rows.get(case.case_id)
        if old is not None and old["status"] in DONE:
            rows[case.case_id] = old
            if src is not None and src != tmp and (src / "cases" / case.case_id).is_dir():
                _copy_case(src / "cases" / case.case_id, tmp / "cases" / case.case_id)
        else:
            rows[case.case_id] = case_row(case.case_id, {**case.params, **case.drawn}, None, None)
            todo.append(case)
            if (tmp / "cases" / case.case_id).exists():  # what a killed run of the case left (resumed in place)
                shutil.rmtree(tmp / "cases" / case.case_id)
    units, runner, engine, write_here = _work(args, mode, todo, tmp / "cases", workers)
    spec["engine"] = engine
    (tmp / "cases").mkdir(exist_ok=True)
    write_text(tmp / "scenario.toml", to_toml(base))  # atomic: a kill leaves a partial sweep --resume reads
    started = time.monotonic()
    write_all(list(rows.values()))
    last_write = [time.monotonic(), time.monotonic() - started]  # when results were last written, how long it took
    # last: a DIR.tmp-XXXXXXXX with sweep.json is a partial sweep, with every file --resume reads
    write_text(tmp / "sweep.json", json.dumps(spec, indent=2) + "\n")
    progress = Progress(len(todo), f"teleop sweep ({mode})")
    if len(todo) < len(cases):
        sys.stderr.write(f"teleop sweep: {len(cases) - len(todo)} of {len(cases)} cases already done\n")
    if mode == "sim" and todo:
        sys.stderr.write(f"teleop sweep: engine: {engine['batched']} cases batched, {engine['scalar']} scalar\n")

    def on_done(case: Case, outcome: Outcome) -> None:
        metrics, failure = outcome
        if write_here:
            write_case(case, tmp / "cases" / case.case_id, metrics)
        row = case_row(case.case_id, {**case.params, **case.drawn}, metrics, failure)
        row["code_version"] = spec["code_version"]  # a resumed sweep may mix versions: each row says which
        rows[case.case_id] = row
        label = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in case.params.items())
        progress.advance(f"{label}: {row['status']}")

    def save() -> None:  # after a unit (a case, or a lockstep chunk): what a killed sweep leaves is resumable
        now = time.monotonic()
        if now - last_write[0] >= 10.0 * last_write[1]:  # writing thousands of rows is slow: <= 10 % of the time
            write_all(list(rows.values()))
            last_write[:] = [time.monotonic(), time.monotonic() - now]

    t0 = time.monotonic()
    interrupted = False
    try:
        with progress.ticking():
            if cluster is not None:
                cluster.run_units(units, runner, on_done, save)
            else:
                run_units(units, runner, workers, on_done, save)
    except KeyboardInterrupt:
        interrupted = True
        sys.stderr.write("\nteleop sweep: interrupted; writing the cases done so far\n")
    final = list(rows.values())
    write_all(final)
    if not args.no_plots:
        from teleop.plots import MAP_METRICS, draws_spread, errors_vs_delay, stability_map  # matplotlib: only here

        title = f"{mode}, {base.duration_s:g} s per case"
        if draws is None:
            errors_vs_delay(final, names[1:], tmp, title)
        else:  # one line per draw would be unreadable: the draws' spread at each delay instead
            draws_spread(final, group_names[1:], tmp, f"{draws} draws of the plants, seed {base.seed}, {title}")
        if args.map_axes is not None:
            x, y = args.map_axes
            stability_map(final, x, y, [n for n in names if n not in (x, y)], tmp,
                          f"{mode}, {base.duration_s:g} s per case", args.map_metric or MAP_METRICS[0])  # fmt: skip
    _publish(tmp, out)
    counts = {s: sum(r["status"] == s for r in final) for s in ("ok", "unstable", "failed", "pending")}
    summary = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    print(f"teleop sweep: {len(final)} cases ({summary}) in {format_duration(time.monotonic() - t0)} -> {out}")
    if interrupted or counts["pending"] or counts["failed"]:
        print(f"teleop sweep: run the cases not done with: teleop sweep --resume {out}")
    return 130 if interrupted else 1 if counts["failed"] else 0

