"""The stations' cycle budget: `teleop demo` (netem, both stations, both emulated drives) at each rate.

For each rate, runs the real command and prints JSON per station: the control thread's work per cycle
(p50, p99, max, us: wake-up to done, the wait excluded), the period error (p50, p99, max, us), overruns and
skipped deadlines, the stalls seen in its trace (gaps of more than 3 periods between rows, and the longest),
with pass/fail against the targets:
  1 kHz: work p50 <= 30 us, work p99 <= 80 us, period error p99 <= 50 us, overruns <= 0.1 %
  2 kHz: period error p99 <= 100 us, overruns <= 0.5 %
--baseline DIR runs the same cases with the project checked out in DIR (its own .venv) first, in the same
run, so that a change is compared on the same machine under the same load; the load average and the CPU
time the hypervisor took from this VM during each run (steal, /proc/stat) are recorded, with the run's rms
e_p and e_f and its late master and slave reads (metrics.json).
Run: .venv/bin/python bench/cycle_budget.py [--rates 1000,2000] [--duration 20] [--baseline /path/to/old/tree]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from hil.record.trace import read_trace

REPO = Path(__file__).resolve().parents[1]
TARGETS = {
    1000: {"work_p50_us": 30.0, "work_p99_us": 80.0, "period_error_p99_us": 50.0, "overrun_fraction": 0.001},
    2000: {"period_error_p99_us": 100.0, "overrun_fraction": 0.005},
}
KEYS = (
    "work_p50_us", "work_p99_us", "work_max_us", "period_error_p50_us", "period_error_p99_us", "period_error_max_us",
    "overruns", "overrun_fraction", "skipped_deadlines", "cycles", "cpu_percent",
)  # fmt: skip


def cpu_times() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs since boot, from /proc/stat."""
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return fields[7] if len(fields) > 7 else 0, sum(fields)


def steal_percent(since: tuple[int, int]) -> float:
    """The steal time since `since` (a `cpu_times()` reading), in % of the CPU time."""
    steal, total = cpu_times()
    return round(100.0 * (steal - since[0]) / max(total - since[1], 1), 2)


def demo_in(tree: Path, args: list[str]) -> tuple[subprocess.CompletedProcess[str], float]:
    """`teleop demo ARGS` from tree's .venv and code (run in tree, so a checkout sharing another's venv runs its
    own code); the finished process and the steal time over it (% of the CPU time)."""
    start = cpu_times()
    proc = subprocess.run([str(tree / ".venv" / "bin" / "python"), "-m", "teleop", "demo", *args], cwd=tree,
                          capture_output=True, text=True)  # fmt: skip
    return proc, steal_percent(start)


def run_demo(tree: Path, rate: float, duration: float, delay_ms: float, out: Path) -> dict:
    load_before = os.getloadavg()[0]
    proc, steal = demo_in(tree, ["--delay-ms", str(delay_ms), "--duration", str(duration), "--rate", str(rate),
                                 "--out", str(out), "--no-plots"])  # fmt: skip
    result: dict = {"exit_code": proc.returncode, "load_avg_1min_before": load_before, "steal_percent": steal}
    for role in ("master", "slave"):
        summary_path = out / f"{role}_summary.json"
        if not summary_path.exists():
            result[role] = {"error": f"no {summary_path.name}: {proc.stderr.strip().splitlines()[-1:]}"}
            continue
        loop = json.loads(summary_path.read_text()).get("loop", {})
        stats = {k: loop[k] for k in KEYS if k in loop}
        checks = {}
        for key, limit in TARGETS.get(int(rate), {}).items():
            if key in stats:
                checks[f"{key}<={limit:g}"] = stats[key] <= limit
        result[role] = {**stats, **stalls(out / f"{role}_trace.arrows", rate), "checks": checks}
    metrics_path = out / "metrics.json"
    if metrics_path.exists():
        metrics = json.loads(metrics_path.read_text())
        keys = ("position_error_rms_m", "force_error_rms_n", "late_master_reads", "late_slave_reads")
        result.update({k: metrics.get(k) for k in keys})
    return result


def stalls(trace_path: Path, rate: float) -> dict:
    """Gaps between consecutive rows of a station's trace (its wall_time_s) longer than 3 periods: how many,
    and the longest (ms)."""
    if not trace_path.exists():
        return {}
    gaps = np.diff(read_trace(trace_path)["wall_time_s"])
    return {"trace_gaps_over_3_periods": int(np.sum(gaps > 3.0 / rate)),
            "trace_gap_max_ms": float(gaps.max() * 1e3) if gaps.size else 0.0}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="1000,2000", help="comma-separated control rates (Hz)")
    ap.add_argument("--duration", type=float, default=20.0, help="each run (s)")
    ap.add_argument("--delay-ms", type=float, default=200.0)
    ap.add_argument("--baseline", metavar="DIR", help="another checkout of the project (with its .venv) to run first")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each case, baseline and this tree alternating")
    ap.add_argument("--keep", metavar="DIR", help="keep the run directories under DIR")
    args = ap.parse_args()
    root = Path(args.keep or tempfile.mkdtemp(prefix="cycle-budget-"))
    trees = ([("baseline", Path(args.baseline).resolve())] if args.baseline else []) + [("this", REPO)]
    out: dict = {"cpu_count": os.cpu_count(), "duration_s": args.duration, "delay_ms": args.delay_ms, "runs": []}
    for rate in (float(r) for r in args.rates.split(",")):
        for i in range(args.repeat):
            for name, tree in trees:
                res = run_demo(tree, rate, args.duration, args.delay_ms, root / f"{name}-{rate:g}Hz-{i}")
                out["runs"].append({"tree": name, "path": str(tree), "rate_hz": rate, "repeat": i, **res})
            print(f"{name} {rate:g} Hz done", file=sys.stderr)
    json.dump(out, sys.stdout, indent=2)
    print()


if __name__ == "__main__":
    main()
