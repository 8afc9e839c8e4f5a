"""Cases per second of `teleop sweep --mode sim` in the local pool, on `--cluster local:2` and on a Dask scheduler
with two workers, the same cases in one run; and the overhead per case of each cluster against the local pool.

Runs the real command (a child process, as a user would) into a temporary directory three times: `--workers W`
(the local pool), `--cluster local:W` (its cluster's start included in the wall time) and `--cluster ADDRESS` of a
scheduler and W single-thread workers the bench starts on 127.0.0.1 beforehand (their start is timed apart, and
they are stopped at the end). Prints JSON: per run the wall time (s), cases, their statuses, cases per second, the
overhead per case against the local pool ((wall - local wall) / cases, in ms) and whether its rows equal the local
pool's. Needs `distributed` (teleop-hil[cluster]).
Run: .venv/bin/python bench/cluster_speed.py [--delays-ms 0:39:1] [--duration 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import distributed

REPO = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 120.0


def dask(argv: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    return subprocess.Popen([sys.executable, "-m", "dask", *argv], cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip


def start_cluster(tmp: Path, workers: int, procs: list[subprocess.Popen]) -> str:
    """A scheduler and `workers` workers on 127.0.0.1 (appended to procs); its address once every worker is in."""
    file = tmp / "scheduler.json"
    procs.append(dask(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                       str(file)], tmp))  # fmt: skip
    deadline = time.monotonic() + START_TIMEOUT_S
    while not (file.is_file() and file.stat().st_size):
        if time.monotonic() > deadline or procs[-1].poll() is not None:
            raise SystemExit("bench: the scheduler did not start")
        time.sleep(0.05)
    address = json.loads(file.read_text())["address"]
    for i in range(workers):
        procs.append(dask(["worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host",
                           "127.0.0.1", "--local-directory", str(tmp / f"w{i}")], tmp))  # fmt: skip
    with distributed.Client(address, timeout=START_TIMEOUT_S, set_as_default=False) as client:
        client.wait_for_workers(workers, timeout=START_TIMEOUT_S)
    return address


def metrics_by_case(sweep_dir: Path) -> dict[str, dict]:
    rows = json.loads((sweep_dir / "results.json").read_text())["rows"]
    return {r["case_id"]: {k: v for k, v in r.items() if k != "code_version"} for r in rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays-ms", default="0:39:1", help="the cases' delays (0:39:1: 40 cases)")
    ap.add_argument("--duration", type=float, default=20.0, help="length of each case in s (20)")
    ap.add_argument("--workers", type=int, default=2, help="local pool processes, and workers of each cluster (2)")
    args = ap.parse_args()
    sweep = ["--mode", "sim", "--delays-ms", args.delays_ms, "--duration", f"{args.duration:g}", "--no-plots"]
    out = {
        "command": f"teleop sweep {' '.join(sweep)}",
        "cpu_count": os.cpu_count(),
        "load_avg_1min_before": round(os.getloadavg()[0], 2),
        "runs": [],
    }
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        try:
            t0 = time.perf_counter()
            address = start_cluster(tmp, args.workers, procs)
            out["external_cluster_start_s"] = round(time.perf_counter() - t0, 2)
            local = None
            for name, flags in (("local pool", ["--workers", f"{args.workers}"]),
                                (f"local:{args.workers}", ["--cluster", f"local:{args.workers}"]),
                                (f"scheduler with {args.workers} workers", ["--cluster", address])):  # fmt: skip
                sweep_dir = tmp / f"run{len(out['runs'])}"
                t0 = time.perf_counter()
                r = subprocess.run([sys.executable, "-m", "teleop", "sweep", *sweep, *flags, "--out", str(sweep_dir)],
                                   capture_output=True, text=True)  # fmt: skip
                wall = time.perf_counter() - t0
                rows = metrics_by_case(sweep_dir) if r.returncode == 0 else {}
                run = {
                    "run": name, "exit_code": r.returncode, "wall_s": round(wall, 2), "cases": len(rows),
                    "statuses": dict(Counter(row["status"] for row in rows.values())),
                    "cases_per_s": round(len(rows) / wall, 2),
                }  # fmt: skip
                if r.returncode != 0:
                    run["stderr_tail"] = r.stderr.strip().splitlines()[-3:]
                if local is None:
                    local = (wall, rows)
                else:
                    run["overhead_per_case_ms"] = round((wall - local[0]) / max(len(rows), 1) * 1e3, 1)
                    run["rows_equal_local_pool"] = rows == local[1]
                out["runs"].append(run)
        finally:
            for proc in reversed(procs):
                proc.terminate()
            for proc in procs:
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    out["load_avg_1min_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
