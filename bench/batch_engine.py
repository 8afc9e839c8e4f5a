"""Wall time of `teleop sweep --mode sim` on 1,000 cases of 20 s at 1 kHz: the batched engine against the scalar one.

Runs the real command (a child process, as a user would) twice in the same run: the whole grid with the
default engine (batched), and a subset of it (`--baseline-cases`, every n-th delay) with `--engine scalar`,
whose wall time per case, times the grid's cases, is the scalar engine's estimate for the grid. The subset's
metrics are compared between the two runs (every numeric metric to 1e-9 relative). Prints JSON, with the CPU
time (s) of each command and its workers besides the wall time (the machine may be shared: the load average
before is printed too).
Target: the grid in <= 60 s on 2 cores.
Run: .venv/bin/python bench/batch_engine.py [--controller paper,pp,pf,wave] [--cases 1000] [--baseline-cases 16]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

NON_METRICS = ("case_id", "status", "reason", "code_version")


def sweep(out: Path, delays: list[float], controllers: str, duration: float, workers: int, engine: str,
          plots: bool) -> tuple[float, float, subprocess.CompletedProcess]:  # fmt: skip
    cmd = [sys.executable, "-m", "teleop", "sweep", "--mode", "sim", "--delays-ms", ",".join(f"{d:g}" for d in delays),
           "--controller", controllers, "--duration", f"{duration}", "--workers", f"{workers}", "--engine", engine,
           "--out", str(out), *([] if plots else ["--no-plots"])]  # fmt: skip
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the sweep and its workers (waited for)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, cpu, r


def rows_by_case(out: Path) -> dict[tuple, dict]:
    rows = json.loads((out / "results.json").read_text())["rows"]
    return {(row["delay_ms"], row.get("controller")): row for row in rows}


def worst_difference(a: dict, b: dict) -> tuple[float, list[str]]:
    """The largest relative difference of the numeric metrics of two rows, and the keys that differ otherwise."""
    worst, other = 0.0, []
    for key in a.keys() | b.keys():
        if key in NON_METRICS:
            continue
        x, y = a.get(key), b.get(key)
        if isinstance(x, float) and isinstance(y, float) and not isinstance(x, bool):
            if x != y and not (math.isnan(x) and math.isnan(y)):
                worst = max(worst, abs(x - y) / max(abs(x), abs(y)))
        elif x != y:
            other.append(key)
    return worst, other


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="paper", help="comma-separated schemes (paper)")
    ap.add_argument("--cases", type=int, default=1000, help="grid size: delays x controllers (1000)")
    ap.add_argument("--max-delay-ms", type=float, default=999.0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--baseline-cases", type=int, default=16, help="cases of the scalar baseline (16)")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args()
    controllers = [c.strip() for c in args.controller.split(",")]
    n_delays = args.cases // len(controllers)
    delays = [round(args.max_delay_ms * i / max(n_delays - 1, 1), 3) for i in range(n_delays)]
    every = max(1, len(delays) * len(controllers) // args.baseline_cases)
    subset = delays[:: every] if every < len(delays) else delays[:1]
    out = {
        "command": f"teleop sweep --mode sim --delays-ms <{len(delays)} delays 0..{args.max_delay_ms:g}> "
                   f"--controller {args.controller} --duration {args.duration:g} --workers {args.workers}",
        "cases": len(delays) * len(controllers),
        "duration_s": args.duration,
        "cpu_count": os.cpu_count(),
        "load_avg_1min_before": round(os.getloadavg()[0], 2),
        "target_wall_s": 60.0,
    }  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        wall_s, cpu_s, r = sweep(Path(tmp) / "batched", delays, args.controller, args.duration, args.workers, "auto",
                          not args.no_plots)  # fmt: skip
        rows = rows_by_case(Path(tmp) / "batched") if r.returncode == 0 else {}
        out["batched"] = {
            "exit_code": r.returncode, "wall_s": round(wall_s, 2), "cpu_s": round(cpu_s, 1), "cases": len(rows),
            "statuses": dict(Counter(row["status"] for row in rows.values())),
            "engine": json.loads((Path(tmp) / "batched" / "sweep.json").read_text()).get("engine") if rows else None,
            "under_target": wall_s <= out["target_wall_s"],
        }  # fmt: skip
        if r.returncode != 0:
            out["batched"]["stderr"] = r.stderr[-2000:]
        base_s, base_cpu_s, rb = sweep(Path(tmp) / "scalar", subset, args.controller, args.duration, args.workers,
                                       "scalar", False)  # fmt: skip
        base = rows_by_case(Path(tmp) / "scalar") if rb.returncode == 0 else {}
        per_case = base_s / max(len(base), 1)
        diffs = [worst_difference(rows[k], row) for k, row in base.items() if k in rows]
        out["scalar_baseline"] = {
            "exit_code": rb.returncode, "cases": len(base), "wall_s": round(base_s, 2), "cpu_s": round(base_cpu_s, 1),
            "wall_s_per_case": round(per_case, 3),
            "estimated_wall_s_for_the_grid": round(per_case * out["cases"], 1),
        }  # fmt: skip
        out["speedup"] = round(per_case * out["cases"] / wall_s, 1) if rows else None
        out["cpu_speedup"] = round(base_cpu_s / max(len(base), 1) * out["cases"] / cpu_s, 1) if rows else None
        out["subset_metrics_equal"] = {
            "compared": len(diffs),
            "worst_relative_difference": max((d for d, _ in diffs), default=None),
            "other_keys_differing": sorted({k for _, keys in diffs for k in keys}),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
