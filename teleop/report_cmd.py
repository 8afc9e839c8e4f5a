"""`teleop report RUN_DIR`: figures and a Markdown summary of a run or of a sweep; `teleop report DIR_A DIR_B`:
one run of the two stations' directories of a two-host run.

A run (`teleop simulate` or `teleop demo`: metrics.json and a trace) gets the paper's figures and
report.md with every metric; a sweep (results.json) gets the errors against delay and report.md
with the table of cases. A real-time run whose launcher was killed (a demo or a hil sweep case: the
stations' traces and scenario.toml, no metrics.json, nobody writing the directory any more) is measured
on what was recorded first: its metrics.json is written, marked incomplete with the reason.

Two hosts (README's recipe: each station writes its trace and summary on its own host, e.g. runA/ and runB/):
the two directories become one run directory (--out), as `teleop demo` writes it, with the slave's records
put on the master's clock by the offset estimated from the round trips (teleop.clock_offset; no synchronised
clocks needed): metrics.json (the demo's keys, plus clock_offset_ms and its bound), the figures,
recording.rrd and report.md. The scenario is the stations' --config (found in either directory, or given).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
from pathlib import Path
from typing import Any

from hil.cli_errors import UsageError, positive_float
from hil.config import load_toml, to_toml
from teleop.rundir import InUse, being_written, new_run_dir, write_json, writing
from teleop.scenario import Scenario
from teleop.sweep_results import flatten, markdown_table, read_results, write_draws_summary

LAUNCHER_GONE = "its launcher ended before writing metrics.json (killed)"
RUN_FIGURES = (
    ("positions_forces.png", "Positions and forces (Figs. 2, 5)"),
    ("errors.png", "Position and force errors (Fig. 3)"),
    ("control.png", "Control signals (Fig. 4)"),
)


def register(sub: Any) -> None:
    p = sub.add_parser("report", help="figures and a Markdown summary of a run or a sweep directory")
    p.add_argument("run_dir", metavar="RUN_DIR", nargs="+",
                   help="a run (simulate, demo) or sweep directory; or the two stations' directories of a two-host "
                   "run (one holds the master's trace, the other the slave's)")  # fmt: skip
    p.add_argument("--out", metavar="DIR", help="two hosts: the run directory to write (default: runs/report-...)")
    p.add_argument("--config", metavar="FILE",
                   help="two hosts: the scenario the stations ran (default: scenario.toml in DIR_A or DIR_B)")
    p.add_argument("--duration", type=positive_float, metavar="S",
                   help="two hosts: the run's length (default: the scenario's duration_s, which the stations run)")
    p.add_argument("--no-plots", action="store_true", help="two hosts: skip the PNG figures")
    p.set_defaults(run=run)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    if isinstance(v, list):
        return json.dumps(v)
    return "" if v is None else str(v)


def run_report(run_dir: Path, plots: bool = True) -> Path:
    """The paper's figures and report.md of a single run; returns the report's path."""
    # here, not at module level: the trace (pyarrow, numpy) and the figures (matplotlib, rerun); --help needs none
    from hil.record.trace import read_trace
    from teleop.hil_metrics import hil_figures
    from teleop.plots import run_figures

    metrics = json.loads((run_dir / "metrics.json").read_text())
    if (run_dir / "trace.arrows").exists():
        timing = "paper timing" if metrics.get("timing") == "paper" else f"{metrics.get('control_rate_hz', 0):g} Hz"
        run_figures(read_trace(run_dir / "trace.arrows"), run_dir, f"T = {metrics.get('delay_ms', 0):g} ms, {timing}")
        kind = "offline engine"
    else:
        hil_figures(run_dir, load_toml(Scenario, run_dir / "scenario.toml"), plots=plots)
        kind = "real-time stations"
    lines = [f"# Run {run_dir.name}", "", f"{kind}, T = {metrics.get('delay_ms', 0):g} ms, "
             f"{metrics.get('duration_s', 0):g} s, stable: {_value(metrics.get('stable'))}", ""]  # fmt: skip
    if "clock_offset_ms" in metrics:
        lines += [f"Two hosts ({', '.join(f'{r}: {d}' for r, d in metrics.get('stations', {}).items())}), on the "
                  f"master's clock: the slave's ran {metrics['clock_offset_ms']:.3f} ms ahead, within "
                  f"+-{metrics['clock_offset_uncertainty_ms']:.3f} ms (half the smallest round trip).", ""]
    if metrics.get("incomplete"):
        lines += [f"Incomplete: {metrics.get('incomplete_reason')}", ""]
    if not metrics.get("stable", True):
        lines += [f"Unstable because: {metrics.get('unstable_reason')}", ""]
    lines += ["| metric | value |", "|---|---|"]
    lines += [f"| {k} | {_value(v)} |" for k, v in sorted(flatten(metrics).items())]
    lines.append("")
    for name, caption in RUN_FIGURES:
        if (run_dir / name).exists():
            lines += [f"## {caption}", "", f"![{caption}]({name})", ""]
    path = run_dir / "report.md"
    path.write_text("\n".join(lines))
    return path


def measure_killed_run(run_dir: Path) -> None:
    """metrics.json of a real-time run whose launcher was killed, from what the stations recorded."""
    # here, not at module level: the metrics' modules import numpy, pyarrow and rerun; --help needs none
    from teleop.hil_metrics import hil_metrics

    if being_written(run_dir):
        raise UsageError(f"{run_dir}: its launcher is still running; report it when the run has ended")
    sc = load_toml(Scenario, run_dir / "scenario.toml")
    write_json(run_dir / "metrics.json", hil_metrics(sc, run_dir, LAUNCHER_GONE))


def sweep_report(sweep_dir: Path) -> Path:
    """Errors against delay (with --draws: their spread, draws_spread.png, and the summary of draws.md) and
    report.md of a sweep; returns the report's path."""
    from teleop.plots import draws_spread, errors_vs_delay  # here, not at module level: matplotlib, not for --help

    data = read_results(sweep_dir / "results.json")
    rows, names = data["rows"], data["parameters"]
    durations = sorted({r["duration_s"] for r in rows if isinstance(r.get("duration_s"), float)})
    per_case = f", {durations[0]:g} s per case" if len(durations) == 1 else ""
    title = f"{data.get('mode')}{per_case}"
    draws = "draw" in names
    others = [n for n in names[1:] if n != "draw"]
    if draws:
        figures = [draws_spread(rows, others, sweep_dir, title)]
    else:
        figures = errors_vs_delay(rows, names[1:], sweep_dir, title)
    counts = {s: sum(r.get("status") == s for r in rows) for s in ("ok", "unstable", "failed", "pending")}
    lines = [
        f"# Sweep {sweep_dir.name}", "",
        f"Mode: {data.get('mode')}; code: {data.get('code_version')}; swept: {', '.join(names)}; "
        + ", ".join(f"{n} {s}" for s, n in counts.items() if n) + ".", "",
    ]  # fmt: skip
    for fig in figures:
        lines += [f"![{fig.stem.replace('_', ' ')}]({fig.name})", ""]
    if draws:  # the fraction stable and the worst case per grid point, as of the rows now
        write_draws_summary(sweep_dir, rows, [names[0], *others], _sweep_seed(sweep_dir))
        lines += ["#" + (sweep_dir / "draws.md").read_text()]
    lines += [markdown_table(rows, names)]
    path = sweep_dir / "report.md"
    path.write_text("\n".join(lines))
    return path


def _sweep_seed(sweep_dir: Path) -> int:
    """The seed in a sweep's sweep.json (0 if it cannot be read)."""
    try:
        return int(json.loads((sweep_dir / "sweep.json").read_text())["seed"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0


def _station_dirs(a: Path, b: Path) -> dict[str, Path]:
    """{"master": dir, "slave": dir} of two stations' directories, either order; UsageError otherwise."""
    roles: dict[str, Path] = {}
    for d in (a, b):
        if not d.is_dir():
            raise UsageError(f"{d}: no such directory")
        held = [r for r in ("master", "slave") if (d / f"{r}_trace.arrows").exists()]
        if len(held) != 1:
            what = "both stations' traces (report it alone)" if held else "no station trace (<role>_trace.arrows)"
            raise UsageError(f"{d}: {what}")
        if held[0] in roles:
            raise UsageError(f"{a} and {b}: both hold the {held[0]}'s trace; give one master's and one slave's")
        roles[held[0]] = d
    return roles


def _scenario(args: argparse.Namespace, dirs: list[Path]) -> Scenario:
    """The scenario of --config, or of a scenario.toml in the directories; --duration over its duration_s."""
    found = [d / "scenario.toml" for d in dirs if (d / "scenario.toml").is_file()]
    path = Path(args.config) if args.config else found[0] if found else None
    if path is None:
        raise UsageError("two hosts: give --config FILE, the scenario the stations ran with (no scenario.toml in "
                         + " or ".join(map(str, dirs)) + ")")  # fmt: skip
    sc = load_toml(Scenario, path)
    if args.duration is not None:
        sc = dataclasses.replace(sc, duration_s=args.duration)
    return sc


def two_host_report(args: argparse.Namespace) -> tuple[Path, dict[str, Any]]:
    """One run directory of two stations' directories (their clocks aligned by the round trips); returns
    report.md's path and the metrics."""
    # here, not at module level: the traces (pyarrow, numpy) and the metrics (rerun); --help needs none
    from hil.record.trace import read_trace_closed
    from teleop.clock_offset import estimate, to_master_clock, write_trace
    from teleop.hil_metrics import STATION_FILES, hil_metrics

    a, b = map(Path, args.run_dir)
    roles = _station_dirs(a, b)
    try:
        sc = _scenario(args, [a, b])
        out = new_run_dir(args.out, "report")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if out.resolve() in (a.resolve(), b.resolve()):
        raise UsageError(f"--out {out}: is a station's directory; give a new one")
    traces: dict[str, dict] = {}
    closed: dict[str, bool] = {}
    summaries: dict[str, dict[str, Any]] = {}
    for role, d in roles.items():
        traces[role], closed[role] = read_trace_closed(d / f"{role}_trace.arrows")
        path = d / f"{role}_summary.json"
        summaries[role] = json.loads(path.read_text()) if path.exists() else {}
    offset = estimate(traces["master"], traces["slave"])
    to_master_clock(traces["master"], summaries["master"], traces["slave"], summaries["slave"], offset.offset_ms)
    try:
        with writing(out):
            for name in (*STATION_FILES, "netem_stats.json", "metrics.json", "report.md", "recording.rrd",
                         *(png for png, _ in RUN_FIGURES)):  # an earlier report's in --out
                (out / name).unlink(missing_ok=True)
            (out / "scenario.toml").write_text(to_toml(sc))
            for role in roles:
                write_trace(out / f"{role}_trace.arrows", traces[role], closed[role])
                if summaries[role]:
                    write_json(out / f"{role}_summary.json", summaries[role])
            netem = [d / "netem_stats.json" for d in roles.values() if (d / "netem_stats.json").exists()]
            if netem:  # the proxy's, on the master's host in the README's recipe
                shutil.copyfile(netem[0], out / "netem_stats.json")
            metrics = hil_metrics(sc, out)
            metrics.update(offset.metrics())
            metrics["stations"] = {role: str(d) for role, d in roles.items()}
            write_json(out / "metrics.json", metrics)
            path = run_report(out, plots=not args.no_plots)
    except InUse as exc:
        raise UsageError(f"--out {out}: {exc}") from None
    return path, metrics


def run(args: argparse.Namespace) -> int:
    from teleop.hil_metrics import STATION_FILES  # here, not at module level: hil_metrics imports numpy, rerun, ...

    if len(args.run_dir) > 2:
        raise UsageError(f"RUN_DIR: one run or sweep directory, or two stations' directories, not {len(args.run_dir)}")
    if len(args.run_dir) == 2:
        try:
            path, m = two_host_report(args)
        except (OSError, ValueError) as exc:  # unreadable or corrupt files (JSON, Arrow, TOML), no round trip
            raise UsageError(str(exc)) from None
        print(f"teleop report: {path}")
        print(f"teleop report: clock offset (slave - master) {m['clock_offset_ms']:.3f} ms, within "
              f"+-{m['clock_offset_uncertainty_ms']:.3f} ms (half the round trip); aligned on the master's clock")
        if m.get("incomplete"):
            print(f"teleop report: incomplete run: {m.get('incomplete_reason')}")
        return 0
    for opt in ("out", "config", "duration"):
        if getattr(args, opt) is not None:
            raise UsageError(f"--{opt} is for two stations' directories (teleop report DIR_A DIR_B)")
    d = Path(args.run_dir[0])
    if not d.is_dir():
        raise UsageError(f"{d}: no such directory")
    has_trace = any((d / n).exists() for n in ("trace.arrows", "slave_trace.arrows"))
    # a real-time run whose launcher did not get to write metrics.json (killed, or still running)
    unmeasured = not (d / "metrics.json").exists() and (d / "scenario.toml").exists()
    unmeasured &= any((d / n).exists() for n in STATION_FILES)
    incomplete = None
    try:
        if (d / "results.json").exists():
            path = sweep_report(d)
        elif unmeasured or (d / "metrics.json").exists() and has_trace:
            if unmeasured:
                measure_killed_run(d)
            path = run_report(d)
            incomplete = json.loads((d / "metrics.json").read_text()).get("incomplete_reason")
        elif any((d / f"{r}_trace.arrows").exists() for r in ("master", "slave")):
            raise UsageError(f"{d}: one station's directory (no scenario.toml, no metrics.json): report it with the "
                             "other station's, teleop report DIR_A DIR_B --config scenario.toml")  # fmt: skip
        else:
            raise UsageError(f"{d}: neither a run (metrics.json and a trace) nor a sweep (results.json)")
    except (OSError, ValueError) as exc:  # unreadable or corrupt files (JSON, Arrow, TOML)
        raise UsageError(f"{d}: {exc}") from None
    print(f"teleop report: {path}")
    if incomplete:
        print(f"teleop report: incomplete run: {incomplete}")
    return 0
