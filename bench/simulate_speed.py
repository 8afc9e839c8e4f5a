"""Speed of the offline engine: a 20 s run at 1 kHz (default timing) and with the paper's timing, in-process.

Prints JSON: for each case the wall and CPU time (s, best over --repeat rounds) inside the process and the
speed-up over real time; `teleop simulate` as a whole process (imports, engine, trace, metrics, figures,
recording; and with --no-plots); the steal time over the bench. --baseline DIR runs the same measurements
with the project checked out in DIR (its own .venv) in the same run, one round of each tree in turn, so a
speed-up is measured under the same load.
Target: in-process >= 100x real time at 1 kHz; `teleop simulate` as a whole process >= 30x for 20 s.
Run: .venv/bin/python bench/simulate_speed.py [--repeat 3] [--baseline /path/to/old/tree]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cycle_budget import cpu_times, steal_percent  # bench/, beside this script

REPO = Path(__file__).resolve().parents[1]


def in_process(duration_s: float, repeat: int) -> dict:
    """The engine's timings in this interpreter (the tree it imports from)."""
    from hil.config import with_overrides
    from teleop.engine import simulate
    from teleop.scenario import Scenario
    from teleop.simulate_cmd import PAPER_PRESET

    cases = {
        "sampled_1khz": Scenario(duration_s=duration_s),
        "paper_10khz": with_overrides(Scenario(duration_s=duration_s), PAPER_PRESET),
    }
    out = {}
    for name, sc in cases.items():
        walls, cpus = [], []
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            simulate(sc)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        out[name] = {
            "wall_s_best": round(min(walls), 4),
            "cpu_s_best": round(min(cpus), 4),
            "steps": int(round(sc.duration_s / sc.control_period_s)),
            "speedup_vs_real_time_wall": round(sc.duration_s / min(walls), 1),
            "speedup_vs_real_time_cpu": round(sc.duration_s / min(cpus), 1),
        }
    return out


def whole_process(tree: Path, duration_s: float, extra: list[str]) -> float:
    """Wall time (s) of one `teleop simulate` run as a user runs it, from tree's venv; `-m` from tree puts tree
    first on the path, so a checkout that shares another's venv runs its own code."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(tree / ".venv" / "bin" / "python"), "-m", "teleop", "simulate", "--duration", str(duration_s),
               "--out", str(Path(tmp) / "run"), *extra]  # fmt: skip
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=tree, check=True, capture_output=True)
        return round(time.perf_counter() - t0, 3)


def measure(tree: Path, duration_s: float) -> dict:
    """One of each figure for tree: in-process (best of 2) in a child interpreter of its venv, then the whole
    command."""
    child = subprocess.run(
        [str(tree / ".venv" / "bin" / "python"), str(Path(__file__).resolve()), "--child", "--duration",
         str(duration_s), "--repeat", "2"],
        cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, check=True, capture_output=True, text=True,
    )  # fmt: skip
    return {
        "in_process": json.loads(child.stdout),
        "teleop_simulate": whole_process(tree, duration_s, []),
        "teleop_simulate_no_plots": whole_process(tree, duration_s, ["--no-plots"]),
    }


def best(runs: list[dict], duration_s: float) -> dict:
    """The best (smallest) time of each figure over the rounds, with the speed-ups it gives for runs of
    duration_s (s)."""
    out: dict = {"in_process": {}}
    for case in runs[0]["in_process"]:
        figures = [r["in_process"][case] for r in runs]
        wall, cpu = min(f["wall_s_best"] for f in figures), min(f["cpu_s_best"] for f in figures)
        out["in_process"][case] = {
            "wall_s_best": wall, "cpu_s_best": cpu, "cpu_s_all": [f["cpu_s_best"] for f in figures],
            "steps": figures[0]["steps"],
            "speedup_vs_real_time_wall": round(duration_s / wall, 1),
            "speedup_vs_real_time_cpu": round(duration_s / cpu, 1),
        }  # fmt: skip
    for name in ("teleop_simulate", "teleop_simulate_no_plots"):
        walls = [r[name] for r in runs]
        out[name] = {"wall_s_best": min(walls), "wall_s_all": walls,
                     "speedup_vs_real_time": round(duration_s / min(walls), 1)}  # fmt: skip
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--baseline", metavar="DIR", help="another checkout of the project (with its .venv)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(in_process(args.duration, args.repeat)))
        return
    out: dict = {"duration_s": args.duration, "cpu_count": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}
    trees = ([("baseline", Path(args.baseline).resolve())] if args.baseline else []) + [("this", REPO)]
    runs: dict[str, list[dict]] = {name: [] for name, _ in trees}
    start = cpu_times()
    for _ in range(args.repeat):  # the trees alternate, so that a change of the host's load hits both
        for name, tree in trees:
            runs[name].append(measure(tree, args.duration))
    steal = steal_percent(start)
    for name, tree in trees:
        out[name] = {"path": str(tree), **best(runs[name], args.duration)}
    if args.baseline:
        base, this = out["baseline"]["in_process"], out["this"]["in_process"]
        out["in_process_speedup_cpu"] = {k: round(base[k]["cpu_s_best"] / this[k]["cpu_s_best"], 2) for k in this}
        out["whole_process_speedup"] = {
            k: round(out["baseline"][k]["wall_s_best"] / out["this"][k]["wall_s_best"], 2)
            for k in ("teleop_simulate", "teleop_simulate_no_plots")
        }
    out["steal_percent"] = steal
    out["load_avg_1min_after"] = os.getloadavg()[0]
    json.dump(out, sys.stdout, indent=2)
    print()


if __name__ == "__main__":
    main()
