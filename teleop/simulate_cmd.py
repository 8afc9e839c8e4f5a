"""`teleop simulate`: run the offline engine once and write a run directory.

Precedence: built-in defaults < `--paper`'s settings < `--config FILE` (TOML, every field of
`teleop.scenario.Scenario`) < the other command-line flags given. `--paper` selects the paper's setup:
idealised timing (fine step, exact sensors, no actuation delay, so the discrete laws predict nothing), the
fast terminal reaching laws of eqs. (25) and (26) with the paper's gains, and the discrete layers tuned for
that timing; a config file may set any of those but the timing itself.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.cli_errors import UsageError, delay_ms, non_negative_float, positive_float, rate_hz, scheme_name, seed
from hil.config import ConfigError, load_toml, with_overrides
from teleop.rundir import new_run_dir, summary_table, write_json
from teleop.scenario import Scenario
from teleop.sweep_results import flatten

if TYPE_CHECKING:
    from teleop.engine import SimulationResult

PAPER_PRESET = {
    "paper": True, "controllers.paper.master.reaching.fast": True, "controllers.paper.slave.reaching.fast": True,
    # the force acts at once: nothing in flight to predict
    "controllers.paper.master.discrete.delay_periods": 0, "controllers.paper.slave.discrete.delay_periods": 0,
    # the discrete layers for this timing (docs/controllers.md, "The paper's timing"): a slower master
    # contraction, whose smoother f_h the slave follows with a thicker velocity layer and a longer lead
    "controllers.paper.master.discrete.margin": 0.25,
    "controllers.paper.slave.discrete.velocity_gain": 0.01,
    "controllers.paper.slave.discrete.acceleration_lead": 0.7,
}  # fmt: skip
MAX_OFFLINE_PERIODS = 2_000_000  # the engine keeps about 1 KB per control period: 2 GB


def register(sub: Any) -> None:
    p = sub.add_parser("simulate", help="run the offline engine (master + delay + slave in virtual time)")
    add_scenario_arguments(p)
    p.add_argument("--out", metavar="DIR", help="run directory (default: a new one under runs/)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(run=run)


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """The flags that define a scenario (shared by the commands that run one)."""
    p.add_argument("--config", metavar="FILE", help="TOML file with scenario parameters")
    p.add_argument("--delay-ms", type=delay_ms, help="one-way delay T in ms, each direction (200)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="run length in s (20)")
    p.add_argument("--rate", type=rate_hz, metavar="HZ", help="control rate in Hz (1000)")
    p.add_argument("--warmup", type=non_negative_float, metavar="S", help="excluded after T from metrics (1.0)")
    p.add_argument("--seed", type=seed, help="seed of every random draw (0)")
    p.add_argument("--controller", type=scheme_name, metavar="NAME",
                   help="bilateral scheme of both stations (paper; `teleop controllers` lists them)")  # fmt: skip
    p.add_argument("--paper", action="store_true",
                   help="the paper's idealised timing, fast reaching laws and the discrete layers for it")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Defaults, then `--paper`'s settings, then the config file, then the other flags; raises UsageError for
    a bad config."""
    try:
        sc = load_toml(Scenario, args.config) if args.config else Scenario()
    except ConfigError as exc:
        raise UsageError(f"--config: {exc}") from None
    try:
        overrides: dict[str, Any] = {}
        if args.paper:
            configured = _dotted_keys(args.config) if args.config else set()
            overrides = {k: v for k, v in PAPER_PRESET.items() if k == "paper" or k not in configured}
        for flag, key in (
            ("delay_ms", "delay_ms"),
            ("duration", "duration_s"),
            ("rate", "rate_hz"),
            ("warmup", "warmup_s"),
            ("seed", "seed"),
            ("controller", "controller"),
        ):
            value = getattr(args, flag, None)
            if value is not None:
                overrides[key] = value
        return with_overrides(sc, overrides) if overrides else sc
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def _dotted_keys(path: str) -> set[str]:
    """The dotted keys of the leaves a TOML file sets (read once already by `load_toml`, so it parses)."""
    with open(path, "rb") as fh:
        return set(flatten(tomllib.load(fh)))


def check_measurable(sc: Scenario) -> None:
    """The run must outlast the delay and the warmup (the metrics start after both); UsageError if not."""
    if not sc.duration_s > sc.delay_ms * 1e-3 + sc.warmup_s:
        raise UsageError(
            f"--duration {sc.duration_s:g} s leaves nothing to measure after --delay-ms {sc.delay_ms:g} "
            f"and --warmup {sc.warmup_s:g} s"
        )


def check_offline_length(sc: Scenario) -> None:
    """The offline engine holds the whole trace in memory: at most MAX_OFFLINE_PERIODS control periods."""
    periods = sc.duration_s / sc.control_period_s
    if periods > MAX_OFFLINE_PERIODS:
        raise UsageError(
            f"--duration {sc.duration_s:g} s at {1 / sc.control_period_s:g} Hz is {periods:.3g} control periods; "
            f"the offline engine runs at most {MAX_OFFLINE_PERIODS:,} (about 1 KB of memory each)"
        )


def write_run(result: SimulationResult, out_dir: Path, plots: bool = True) -> None:
    """Trace (Arrow stream), metrics.json, scenario.json, the Rerun recording and the figures."""
    from teleop.view_writer import write_views

    write_data(result, out_dir)
    write_views(result.trace, out_dir, run_title(result.scenario), plots)


def write_data(result: SimulationResult, out_dir: Path) -> None:
    """Trace (Arrow stream), metrics.json and scenario.json."""
    from hil.record.trace import TraceWriter  # pyarrow: imported here, not for the parser
    from teleop.engine import TRACE_COLUMNS

    with TraceWriter(out_dir / "trace.arrows", TRACE_COLUMNS) as w:
        w.write_columns(result.trace)
    write_json(out_dir / "metrics.json", result.metrics)
    (out_dir / "scenario.json").write_text(json.dumps(result.scenario.record(), indent=2) + "\n")


def run_title(sc: Scenario) -> str:
    """The figures' title: scheme, delay, timing."""
    timing = "paper timing" if sc.paper else f"{1 / sc.control_period_s:g} Hz"
    return f"{sc.controller}, T = {sc.delay_ms:g} ms, {timing}"


def run(args: argparse.Namespace) -> int:
    sc = scenario_from_args(args)
    check_measurable(sc)
    check_offline_length(sc)
    try:
        out_dir = new_run_dir(args.out, "sim")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    from teleop.engine import simulate  # numpy: imported here, not for the parser
    from teleop.view_writer import ViewWriter, ViewWriterError

    with ViewWriter(out_dir, run_title(sc), plots=not args.no_plots) as views:  # its imports run beside the engine
        t0 = time.perf_counter()
        result = simulate(sc)
        wall = time.perf_counter() - t0
        write_data(result, out_dir)
        metrics = result.metrics
        del result  # the trace is the writer's to read from its file now: not held by both processes
        try:
            views.finish()
        except ViewWriterError as exc:
            sys.stderr.write(f"teleop simulate: error: {exc}\n")
            return 1
    print(f"teleop simulate: {sc.duration_s:g} s simulated in {wall:.2f} s -> {out_dir}")
    print(summary_table(metrics))
    return 0
