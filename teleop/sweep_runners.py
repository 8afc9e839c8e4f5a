"""Running a sweep's cases, and the offline engine's runners.

A runner takes a case and its directory and returns the case's metrics and, if the case could not be
run, why (an unstable case is a result, not a failure). `run_cases` runs them inline (`workers` 1)
or in a pool of worker processes and hands each outcome to the caller, in the main process, as
soon as it is known. `run_units` does the same with units of several cases (a unit runner returns one
outcome per case): `sim_batch` runs a unit of `teleop.batch_engine.plan` (the batched engine's lockstep
chunk, or one case in the scalar engine) and only computes: the main process writes each case's files
(`write_case`), so that the same runner also runs on machines without this one's filesystem
(`teleop.sweep_cluster`). This module imports only what a worker needs (the engines), so that a worker
starts in a fraction of a second; the real stations' runner is `teleop.sweep_hil.hil_case`.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from teleop.batch_engine import lockstep
from teleop.child import die_with_parent
from teleop.engine import simulate
from teleop.rundir import write_json
from teleop.sweep import Case

Outcome = tuple[dict[str, Any] | None, str | None]
Runner = Callable[[Case, Path], Outcome]
UnitRunner = Callable[[list[Case]], list[Outcome]]


def scalar_case(case: Case) -> Outcome:
    """One case in the scalar engine: its metrics, or why it could not be run."""
    try:
        return simulate(case.scenario).metrics, None
    except Exception as exc:  # a crash of the engine is this case's result, not the sweep's end
        return None, f"{type(exc).__name__}: {exc}"


def write_case(case: Case, case_dir: Path, metrics: dict[str, Any] | None) -> None:
    """A case's directory: metrics.json and scenario.json (empty for a case that could not be run)."""
    case_dir.mkdir(parents=True, exist_ok=True)
    if metrics is not None:
        write_json(case_dir / "metrics.json", metrics)
        write_json(case_dir / "scenario.json", case.scenario.record())


def sim_case(case: Case, case_dir: Path, keep_traces: bool = False) -> Outcome:
    """One case in the offline engine, written into case_dir: metrics.json and scenario.json (with keep_traces,
    the whole run directory of `teleop simulate` without figures: trace.arrows and recording.rrd too)."""
    if not keep_traces:
        outcome = scalar_case(case)
        write_case(case, case_dir, outcome[0])
        return outcome
    case_dir.mkdir(parents=True, exist_ok=True)
    try:
        result = simulate(case.scenario)
    except Exception as exc:  # a crash of the engine is this case's result, not the sweep's end
        return None, f"{type(exc).__name__}: {exc}"
    from teleop.simulate_cmd import write_run  # Rerun: imported only when needed

    write_run(result, case_dir, plots=False)
    return result.metrics, None


def sim_batch(cases: list[Case]) -> list[Outcome]:
    """A unit of `teleop.batch_engine.plan` in the offline engine: a lockstep chunk of the batched engine (a case
    it hands back, whose trace went non-finite or out of the drive's range, reruns in the scalar engine), or one
    case in the scalar engine. Writes nothing: the caller writes each case's files (`write_case`)."""
    if len(cases) == 1:
        return [scalar_case(cases[0])]
    try:
        results = lockstep([c.scenario for c in cases])
    except Exception as exc:  # a bug of the batched engine must not cost the cases: the scalar engine runs them
        sys.stderr.write(f"teleop sweep: batched engine failed ({type(exc).__name__}: {exc}); "
                         f"running its {len(cases)} cases in the scalar engine\n")  # fmt: skip
        results = [None] * len(cases)
    return [scalar_case(c) if m is None else (m, None) for c, m in zip(cases, results, strict=True)]


def one_case(runner: Runner, cases_dir: Path, unit: list[Case]) -> list[Outcome]:
    """A unit runner from a case runner that writes into cases_dir/<case_id>, for units of one case."""
    return [runner(unit[0], cases_dir / unit[0].case_id)]


def _init_worker(parent_pid: int) -> None:
    """A pool worker: Ctrl-C is the main process's to handle; SIGTERM, sent when the main process dies
    (teleop.child), ends the worker."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent(parent_pid)


def run_cases(
    cases: list[Case], runner: Runner, cases_dir: Path, workers: int, on_done: Callable[[Case, Outcome], None]
) -> None:
    """Run every case (inline, or in `workers` processes that ignore Ctrl-C, the main process stops them,
    and die with the main process if it is killed); call on_done(case, outcome) in this process as each
    finishes."""
    run_units([[c] for c in cases], functools.partial(one_case, runner, cases_dir), workers, on_done)


def run_units(
    units: list[list[Case]], runner: UnitRunner, workers: int, on_done: Callable[[Case, Outcome], None],
    after_unit: Callable[[], None] | None = None,
) -> None:  # fmt: skip
    """`run_cases` by units of cases: runner(unit) gives the outcome of each case of the unit; on_done
    is called for each case of a unit as the unit finishes, then after_unit() once (e.g. to save the results)."""
    if workers <= 1 or len(units) <= 1:
        for unit in units:
            for case, outcome in zip(unit, runner(unit), strict=True):
                on_done(case, outcome)
            if after_unit is not None:
                after_unit()
        return
    ctx = multiprocessing.get_context("spawn")  # fresh workers: no inherited threads or locks
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(os.getpid(),)
    ) as pool:
        futures = {pool.submit(runner, u): u for u in units}
        try:
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    unit = futures[f]
                    try:
                        outcomes = f.result()
                    except Exception as exc:  # a worker that died: its cases failed, the others go on
                        outcomes = [(None, f"worker failed: {type(exc).__name__}: {exc}")] * len(unit)
                    for case, outcome in zip(unit, outcomes, strict=True):
                        on_done(case, outcome)
                    if after_unit is not None:
                        after_unit()
        except KeyboardInterrupt:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
