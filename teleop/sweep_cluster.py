"""`teleop sweep --cluster`: a sweep's units of cases as the tasks of a Dask cluster (the `distributed` package).

`--cluster tcp://HOST:PORT` (or tls://) connects to a running scheduler; `--cluster local:N` starts one with N worker
processes on this host (loopback, no dashboard) for the length of the sweep. A task runs a unit runner that only
computes (`teleop.sweep_runners.sim_batch`) and returns its outcomes: this process writes every file, as without a
cluster, so the workers need no shared filesystem.

Only workers that run this sweep's `versions` (the project's code_version, and every scheme plugin's distribution
and version) are given its tasks: an accepted worker gets a resource named after the versions, which every task
needs; a refused one is named once on stderr, with its versions and the sweep's. Workers that join during the sweep
are checked as they appear. The tasks of a worker that is lost run again on the others (Dask; when it was the last,
they are submitted again once a worker is accepted); each case is reported once. This module is imported only for
--cluster: it imports `distributed`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import queue
import signal
import sys
import time
import uuid
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any

import distributed

from hil.cli_errors import UsageError
from hil.control.registry import GROUP
from teleop.sweep import Case
from teleop.sweep_runners import Outcome, UnitRunner

CONNECT_TIMEOUT_S = 5.0  # to reach the scheduler, and for it to have a worker
JOIN_CHECK_S = 2.0  # how often the scheduler is asked for workers that joined


def versions() -> dict[str, str]:
    """What a worker must run to be given the sweep's tasks: {"teleop-hil": code_version, "SCHEME (DIST)": version}
    for every scheme plugin installed (the built-in ones are teleop-hil's)."""
    from teleop.sweep_cmd import code_version

    found = {"teleop-hil": code_version()}
    for ep in entry_points(group=GROUP):
        if ep.dist is not None:
            found[f"{ep.name} ({ep.dist.name})"] = ep.dist.version
        else:
            found[ep.name] = "unknown"
    return found


async def _check(expected: dict[str, str], token: str, dask_worker: Any) -> dict[str, str]:
    """On a worker (`Client.run`): its versions; when they are the sweep's, the worker takes the sweep's resource,
    one per thread, so that the scheduler gives it the tasks."""
    found = versions()
    if found == expected:
        await dask_worker.set_resources(**{token: dask_worker.state.nthreads})
    return found


def _difference(theirs: dict[str, str], ours: dict[str, str]) -> str:
    """`damped_pp (teleop-damped-pp) 9.9.9, this sweep damped_pp (teleop-damped-pp) 0.1.0`: the differing entries."""
    names = [n for n in {**ours, **theirs} if theirs.get(n) != ours.get(n)]
    return (", ".join(f"{n} {theirs.get(n, 'absent')}" for n in names) + ", this sweep "
            + ", ".join(f"{n} {ours.get(n, 'absent')}" for n in names))  # fmt: skip


class Cluster:
    """A sweep's connection to a Dask scheduler (`tcp://HOST:PORT`, or `local:N`: a local cluster of N worker
    processes started here), with the workers accepted for its versions. A context manager: closes what it opened."""

    def __init__(self, address: str) -> None:
        self.address = address
        self._local: distributed.LocalCluster | None = None
        self._ours = versions()
        self._token = "teleop-" + hashlib.sha1(json.dumps(self._ours, sort_keys=True).encode()).hexdigest()[:16]
        self._checked: set[str] = set()
        self._accepted: dict[str, int] = {}  # address: threads
        self.client: distributed.Client | None = None
        try:
            self._connect()
            self._check_new()
            if not self._accepted:
                raise UsageError(
                    f"--cluster {address}: no worker runs this sweep's version ({len(self._checked)} refused)"
                )
        except BaseException:  # a usage error, Ctrl-C while a local cluster starts: close what was opened
            self.close()
            raise

    def _connect(self) -> None:
        """The client, of the local cluster it starts (`local:N`) or of the scheduler at the address, which must
        have a worker within CONNECT_TIMEOUT_S."""
        if self.address.startswith("local:"):
            n = int(self.address.removeprefix("local:"))
            # its worker processes inherit SIGINT ignored: a Ctrl-C in the terminal is the sweep's, which closes them
            default = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                self._local = distributed.LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                    silence_logs=logging.ERROR,  # not its warnings about the tasks a Ctrl-C cancels
                )
            finally:
                signal.signal(signal.SIGINT, default)
            self.client = distributed.Client(self._local, set_as_default=False)  # its workers have started
            return
        try:
            self.client = distributed.Client(self.address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, ValueError) as exc:  # unreachable (TimeoutError is an OSError), or not an address
            raise UsageError(f"--cluster {self.address}: cannot reach the scheduler ({exc})") from None
        try:
            self.client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise UsageError(f"--cluster {self.address}: the scheduler has no worker") from None

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        if self._local is not None:
            self._local.close()

    @property
    def threads(self) -> int:
        """Threads of the accepted workers (each runs a task at a time)."""
        return sum(self._accepted.values())

    def _check_new(self) -> bool:
        """Check the workers not checked yet: accept those with the sweep's versions, name the others on stderr.
        Whether it accepted one."""
        workers = self.client.scheduler_info(n_workers=-1)["workers"]
        new = [w for w in workers if w not in self._checked]
        if not new:
            return False
        found = self.client.run(_check, self._ours, self._token, workers=new, on_error="return")
        for worker in new:
            self._checked.add(worker)
            theirs = found.get(worker)
            if theirs == self._ours:
                self._accepted[worker] = workers[worker]["nthreads"]
            elif isinstance(theirs, dict):
                sys.stderr.write(f"teleop sweep: refused worker {worker}: {_difference(theirs, self._ours)}\n")
            else:  # it could not even run the check (no teleop-hil, or it left meanwhile)
                why = f"{type(theirs).__name__}: {theirs}" if isinstance(theirs, BaseException) else "no answer"
                sys.stderr.write(f"teleop sweep: refused worker {worker}: {why}, this sweep teleop-hil "
                                 f"{self._ours['teleop-hil']}\n")  # fmt: skip
        return any(w in self._accepted for w in new)

    def run_units(
        self, units: list[list[Case]], runner: UnitRunner, on_done: Callable[[Case, Outcome], None],
        after_unit: Callable[[], None] | None = None,
    ) -> None:  # fmt: skip
        """`teleop.sweep_runners.run_units` on the cluster: a task per unit, on_done for each case of a unit as the
        unit's task finishes (each case once), then after_unit(). Ctrl-C cancels the tasks not finished."""
        finished: queue.Queue[distributed.Future] = queue.Queue()
        run_id = uuid.uuid4().hex[:12]  # unique keys: equal units of two sweeps are two tasks
        numbers = itertools.count()
        tasks: dict[str, tuple[distributed.Future, list[Case]]] = {}  # the unfinished ones, by key

        def submit(unit: list[Case]) -> None:
            key = f"teleop-sweep-{run_id}-{next(numbers)}"
            future = self.client.submit(runner, unit, key=key, resources={self._token: 1})
            tasks[key] = (future, unit)
            future.add_done_callback(finished.put)

        for unit in units:
            submit(unit)
        reported: set[str] = set()
        next_check = time.monotonic() + JOIN_CHECK_S
        try:
            while tasks:
                try:
                    future = finished.get(timeout=max(0.0, next_check - time.monotonic()))
                except queue.Empty:
                    future = None
                if time.monotonic() >= next_check:
                    if self._check_new():
                        self._submit_unplaced_again(tasks, submit)
                    next_check = time.monotonic() + JOIN_CHECK_S
                if future is None or future.key not in tasks:  # nothing yet, or a task submitted again since
                    continue
                unit = tasks.pop(future.key)[1]
                try:
                    outcomes = future.result()
                except Exception as exc:  # e.g. KilledWorker: the unit's workers kept dying; its cases failed
                    outcomes = [(None, f"task failed: {type(exc).__name__}: {exc}")] * len(unit)
                for case, outcome in zip(unit, outcomes, strict=True):
                    if case.case_id not in reported:  # a task finishes once; a case is reported once anyway
                        reported.add(case.case_id)
                        on_done(case, outcome)
                if after_unit is not None:
                    after_unit()
        except KeyboardInterrupt:
            self.client.cancel([f for f, _ in tasks.values()])
            raise

    def _submit_unplaced_again(
        self, tasks: dict[str, tuple[distributed.Future, list[Case]]], submit: Callable[[list[Case]], None]
    ) -> None:
        """Submit again, in place of the old ones, the unfinished tasks no worker holds: those left without a worker
        when every accepted worker was lost, which the scheduler does not give to a worker accepted later (it gets
        the resource after it joined). One placed meanwhile, or just finished, then runs twice, reported once."""
        placed = {key for keys in self.client.processing().values() for key in keys}
        unplaced = [key for key, (future, _) in tasks.items() if key not in placed and future.status == "pending"]
        for key in unplaced:
            future, unit = tasks.pop(key)
            future.cancel()
            submit(unit)
