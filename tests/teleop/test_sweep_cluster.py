"""`teleop sweep --cluster` (teleop.sweep_cluster) on a real Dask scheduler and worker processes on loopback: the same
rows as a local run, a worker killed mid-sweep, a worker of another version refused, --resume of a local sweep with
--cluster local:N, and the usage errors (an unreachable scheduler, one without workers, none of the sweep's version).

Each test starts its own scheduler (`dask scheduler`) and workers (`dask worker --no-nanny`: `kill -9` really loses
the worker) as processes, waits for them by condition, and kills them when it ends, however it ends.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import distributed
import pytest

from teleop.cli import main
from teleop.sweep_cluster import Cluster
from teleop.sweep_results import flatten
from tests.waiting import wait_for

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "controllers" / "damped_pp"
DEADLINE_S = 60.0  # for a process of the cluster to be up, on a loaded 2-core host
# short cases: one of 4 s takes about 0.5 s in the scalar engine on a loaded 2-core host, less in lockstep chunks
GRID = ["--delays-ms", "0,50,100,150", "--param", "seed=0,1", "--duration", "3", "--no-plots"]


def env_with(*paths: Path) -> dict[str, str]:
    """This environment with paths, then this source tree, first on PYTHONPATH (the same teleop everywhere)."""
    given = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([*map(str, paths), str(REPO), *([given] if given else [])])}


def sweep(*args: str, env: dict[str, str] | None = None, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "teleop", "sweep", *args], capture_output=True, text=True,
                          env=env or env_with(), timeout=timeout)  # fmt: skip


def stop(proc: subprocess.Popen) -> None:
    """End a process this test started: SIGTERM, then SIGKILL if it does not go."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class DaskCluster:
    """A scheduler and one worker per environment, processes of this test, on 127.0.0.1 without dashboards; `start`
    them, and `close` them however starting ended."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        self.address = ""

    def start(self, worker_envs: list[dict[str, str]]) -> None:
        """The scheduler (once its file names its address), then the workers (once they are all in)."""
        file = self.tmp / "scheduler.json"
        self._start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                     str(file)], env_with(), "scheduler")  # fmt: skip
        def address() -> str:
            return json.loads(file.read_text() or "{}").get("address", "") if file.is_file() else ""

        wait_for(address, DEADLINE_S, "the scheduler file")
        self.address = address()
        for i, env in enumerate(worker_envs):
            self.workers.append(self.add_worker(env, f"w{i}"))
        with distributed.Client(self.address, timeout=DEADLINE_S, set_as_default=False) as client:
            client.wait_for_workers(len(worker_envs), timeout=DEADLINE_S)

    def _start(self, argv: list[str], env: dict[str, str], name: str) -> subprocess.Popen:
        log = (self.tmp / f"{name}.log").open("w")
        proc = subprocess.Popen([sys.executable, "-m", "dask", *argv], env=env, cwd=self.tmp, stdout=log,
                                stderr=subprocess.STDOUT)  # fmt: skip
        self.procs.append(proc)
        return proc

    def add_worker(self, env: dict[str, str], name: str) -> subprocess.Popen:
        return self._start(["worker", self.address, "--nthreads", "1", "--nworkers", "1", "--no-nanny",
                            "--no-dashboard", "--host", "127.0.0.1", "--name", name,
                            "--local-directory", str(self.tmp / name)], env, name)  # fmt: skip

    def close(self) -> None:
        for proc in reversed(self.procs):
            stop(proc)


@pytest.fixture
def cluster_of(tmp_path: Path) -> Iterator:
    """cluster_of(env, env, ...): a DaskCluster with a worker per environment, stopped when the test ends."""
    made: list[DaskCluster] = []

    def make(*envs: dict[str, str]) -> DaskCluster:
        (tmp_path / "dask").mkdir(exist_ok=True)
        made.append(DaskCluster(tmp_path / "dask"))
        made[-1].start(list(envs))
        return made[-1]

    try:
        yield make
    finally:
        for c in made:
            c.close()


def rows_by_case(out: Path) -> dict[str, dict]:
    rows = json.loads((out / "results.json").read_text())["rows"]
    ids = Counter(r["case_id"] for r in rows)
    assert all(n == 1 for n in ids.values()), ids
    return {r["case_id"]: r for r in rows}


def assert_same_rows(a: dict[str, dict], b: dict[str, dict]) -> None:
    """The same cases with the same values: numbers to 1e-12 relative (the same engine), the others equal."""
    assert a.keys() == b.keys()
    for case_id, row in a.items():
        fa, fb = flatten(row), flatten(b[case_id])
        assert fa.keys() == fb.keys()
        for key, value in fa.items():
            if isinstance(value, float) and not isinstance(value, bool):
                assert math.isclose(value, fb[key], rel_tol=1e-12) or (math.isnan(value) and math.isnan(fb[key])), key
            else:
                assert value == fb[key], key


def test_a_cluster_gives_the_rows_and_files_of_a_local_run(tmp_path, cluster_of):
    cluster = cluster_of(env_with(), env_with())
    local, remote = tmp_path / "local", tmp_path / "remote"
    r = sweep(*GRID, "--workers", "2", "--out", str(local))
    assert r.returncode == 0, r.stderr
    r = sweep(*GRID, "--cluster", cluster.address, "--out", str(remote))
    assert r.returncode == 0, r.stderr
    assert "8 cases (8 ok)" in r.stdout and "8/8" in r.stderr
    rows = rows_by_case(local)
    assert len(rows) == 8 and all(row["status"] == "ok" for row in rows.values())
    assert_same_rows(rows_by_case(remote), rows)
    for case_id in rows:  # written by the sweep's process, from what the tasks returned
        for name in ("metrics.json", "scenario.json"):
            assert (remote / "cases" / case_id / name).read_text() == (local / "cases" / case_id / name).read_text()
    with distributed.Client(cluster.address, set_as_default=False) as client:  # both workers took tasks
        assert all(n > 0 for n in client.run(lambda dask_worker: dask_worker.state.executed_count).values())


def kill_mid_sweep(cluster: DaskCluster, out: Path, victim: str, then=lambda: None) -> tuple[str, str]:
    """Run a sweep of 8 cases, a task each, on the cluster; once a case is done and the worker named `victim` has
    tasks, kill -9 it and call then(); the sweep's stdout and stderr, once it succeeded with every case once."""
    grid = ["--delays-ms", "0:70:10", "--duration", "4", "--engine", "scalar", "--no-plots"]
    proc = subprocess.Popen([sys.executable, "-m", "teleop", "sweep", *grid, "--cluster", cluster.address,
                             "--out", str(out)], env=env_with(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        with distributed.Client(cluster.address, set_as_default=False) as client:
            workers = client.scheduler_info()["workers"]
            address = next(a for a, w in workers.items() if w["name"] == victim)

            def one_done_and_victim_busy() -> bool:
                done = 0
                for partial in out.parent.glob(f"{out.name}.tmp-*/results.json"):  # written at the start, then
                    with contextlib.suppress(OSError, ValueError):  # as cases end
                        done = sum(r["status"] == "ok" for r in json.loads(partial.read_text())["rows"])
                return done >= 1 and bool(client.processing().get(address))

            wait_for(one_done_and_victim_busy, DEADLINE_S, f"a case done and tasks on {victim}", poll_s=0.05)
            os.kill(cluster.workers[int(victim[1:])].pid, signal.SIGKILL)
            then()
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        stop(proc)
    assert proc.returncode == 0, stderr
    assert "8 cases (8 ok)" in stdout
    assert "8/8" in stderr and "9/8" not in stderr  # the progress counted each case once
    rows = rows_by_case(out)
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows.values())
    assert all((out / "cases" / c / "metrics.json").is_file() for c in rows)
    return stdout, stderr


def test_a_worker_killed_mid_sweep_loses_no_case_and_repeats_none(tmp_path, cluster_of):
    cluster = cluster_of(env_with(), env_with())
    kill_mid_sweep(cluster, tmp_path / "sw", "w1")
    # the last worker killed: its tasks wait for a worker, and one that joins then takes them
    kill_mid_sweep(cluster, tmp_path / "sw2", "w0", lambda: cluster.add_worker(env_with(), "w2"))


def plugin_copy(tmp: Path, version: str) -> Path:
    """The example scheme damped_pp as installed in a directory of its own (`pip install --target` makes the same
    files: the module and its dist-info, which importlib.metadata reads), with `version` as its version."""
    target = tmp / f"damped_pp-{version}"
    info = target / f"teleop_damped_pp-{version}.dist-info"
    info.mkdir(parents=True)
    shutil.copy(EXAMPLE / "damped_pp.py", target / "damped_pp.py")
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: teleop-damped-pp\nVersion: {version}\n")
    (info / "entry_points.txt").write_text("[teleop.controllers]\ndamped_pp = damped_pp:SCHEME\n")
    return target


def test_a_worker_of_another_version_is_refused_in_one_line(tmp_path, cluster_of, capsys, monkeypatch):
    ours, other = plugin_copy(tmp_path, "0.1.0"), plugin_copy(tmp_path, "9.9.9")
    cluster = cluster_of(env_with(ours), env_with(other))
    out = tmp_path / "sw"
    grid = ["--controller", "damped_pp,pp", "--delays-ms", "0,50", "--duration", "3", "--no-plots"]
    r = sweep(*grid, "--cluster", cluster.address, "--out", str(out), env=env_with(ours))
    assert r.returncode == 0, r.stderr
    refused = [line for line in r.stderr.splitlines() if "refused" in line]
    assert len(refused) == 1, r.stderr
    assert re.fullmatch(r"teleop sweep: refused worker tcp://127\.0\.0\.1:\d+: damped_pp \(teleop-damped-pp\) 9\.9\.9, "
                        r"this sweep damped_pp \(teleop-damped-pp\) 0\.1\.0", refused[0]), refused[0]  # fmt: skip
    rows = rows_by_case(out)
    assert len(rows) == 4 and all(row["status"] == "ok" for row in rows.values())
    with distributed.Client(cluster.address, set_as_default=False) as client:  # the refused worker ran nothing
        executed = dict(client.run(lambda dask_worker: (dask_worker.name, dask_worker.state.executed_count)).values())
    assert executed["w0"] > 0 and executed["w1"] == 0

    # a sweep without the plugin: both workers have another version; none to run it is a usage error
    r = sweep(*GRID, "--cluster", cluster.address, "--out", str(tmp_path / "none"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len([line for line in lines if "refused worker" in line]) == 2
    assert lines[-1] == f"teleop sweep: error: --cluster {cluster.address}: no worker runs this sweep's version " \
                        "(2 refused)"  # fmt: skip
    assert not list(tmp_path.glob("none*"))

    # a worker that joins during a sweep is checked as it appears (here: the check the sweep's loop makes)
    monkeypatch.syspath_prepend(str(ours))  # this process: the sweep's versions, with damped_pp 0.1.0
    with Cluster(cluster.address) as joined:
        assert joined.threads == 1
        capsys.readouterr()
        w2 = cluster.add_worker(env_with(ours), "w2")
        with distributed.Client(cluster.address, set_as_default=False) as client:
            client.wait_for_workers(3, timeout=DEADLINE_S)
        joined._check_new()
        assert joined.threads == 2 and "refused" not in capsys.readouterr().err
        stop(w2)

    # a scheduler without workers: one line, after a few seconds
    for proc in cluster.workers:
        stop(proc)
    with distributed.Client(cluster.address, set_as_default=False) as client:
        wait_for(lambda: not client.scheduler_info()["workers"], DEADLINE_S, "the workers to leave", poll_s=0.05)
    code = main(["sweep", *GRID, "--cluster", cluster.address, "--out", str(tmp_path / "none")])
    assert code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"teleop sweep: error: --cluster {cluster.address}: the scheduler has no worker"
    ]


def mark_pending(out: Path, rows: slice) -> None:
    """Those rows of a finished sweep not done, and their case directories gone, as an interrupted sweep leaves them."""
    results = json.loads((out / "results.json").read_text())
    for row in results["rows"][rows]:
        row["status"] = "pending"
        shutil.rmtree(out / "cases" / row["case_id"])
    (out / "results.json").write_text(json.dumps(results))


def test_resume_continues_on_a_cluster_what_ran_locally_and_back(tmp_path):
    out = tmp_path / "sw"
    r = sweep(*GRID, "--workers", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    done = rows_by_case(out)
    for rows, resume in ((slice(None, None, 2), ["--cluster", "local:2"]), (slice(1, None, 2), ["--workers", "2"])):
        mark_pending(out, rows)
        r = sweep("--resume", str(out), *resume)
        assert r.returncode == 0, r.stderr
        assert "4 of 8 cases already done" in r.stderr and "8 cases (8 ok)" in r.stdout
        assert_same_rows(rows_by_case(out), done)
        assert all((out / "cases" / c / "metrics.json").is_file() for c in done)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--cluster", "local:0"], "--cluster: expected tcp://HOST:PORT or local:N (N >= 1), got 'local:0'"),
        (["--cluster", "foo"], "--cluster: expected tcp://HOST:PORT or local:N (N >= 1), got 'foo'"),
        (["--cluster", "local:2", "--mode", "hil"], "--cluster: a hil sweep runs its cases on this host's stations"),
        (["--cluster", "local:2", "--keep-traces"], "--keep-traces: not with --cluster"),
        (["--cluster", "tcp://127.0.0.1:1"], "--cluster tcp://127.0.0.1:1: cannot reach the scheduler ("),
    ],
)
def test_cluster_usage_errors_are_one_line(tmp_path, capsys, args, message):
    t0 = time.monotonic()
    try:
        code = main(["sweep", "--delays-ms", "0", "--duration", "2", "--out", str(tmp_path / "sw"), *args])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and message in lines[0], lines
    assert time.monotonic() - t0 < 15.0  # an unreachable scheduler: a few seconds, not forever
    assert not list(tmp_path.iterdir())


def test_without_distributed_cluster_says_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.delitem(sys.modules, "teleop.sweep_cluster")
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` fails as if it were not installed
    code = main(["sweep", "--delays-ms", "0", "--duration", "2", "--out", str(tmp_path / "sw"), "--cluster", "local:2"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert "--cluster needs the distributed package: pip install 'teleop-hil[cluster]'" in lines[0]
    assert not list(tmp_path.iterdir())
