"""Parity of the offline engine with the networked stations, per scheme: `teleop demo` (netem proxy,
slave and master stations as processes, emulated CiA 402 drives, 1 kHz) against `teleop simulate`
(the same runtimes in virtual time) at the same delay and scenario. Prints JSON: for each scheme the
demo's and the engine's rms position and force errors, their ratios, and whether each ratio lies in
[0.8, 1.25]. Run the schemes one at a time on a quiet machine (the demo is real time). On a busy one
the stations miss deadlines the engine does not: each error also comes against the engine replaying
the demo's measured overruns (`teleop.overruns.Overruns.measured`, `--overrun-draws` draws of their
places, from seeds 0, 1, ...): the mean and range of the draws and the demo's ratio to the mean. The
host's steal time during the demo (`/proc/stat`, in % of the CPU time) comes with the figures.

`--repeat N` runs each scheme's demo N times: the parity of a real-time run varies from run to run, so
the summary gives, per tree, how many runs were within on both errors and the range of each ratio.
`--baseline DIR` (another checkout of the project, with its `.venv`) runs its demo first in each
repeat, alternating with this tree's, so that a change is compared on the same host under the same
load; both trees' demos are measured against this tree's engine.

Run: .venv/bin/python bench/parity.py [--controllers paper,pp,pf,wave] [--delay-ms 200] [--duration 20]
     [--repeat N] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

from cycle_budget import demo_in  # bench/, beside this script

from teleop.engine import simulate
from teleop.overruns import Overruns
from teleop.scenario import Scenario

LOW, HIGH = 0.8, 1.25
ERRORS = ("position_error_rms_m", "force_error_rms_n")


REPO = Path(__file__).resolve().parents[1]


def run_demo(tree: Path, name: str, delay_ms: float, duration_s: float, run: Path) -> tuple[dict | None, dict]:
    """One `teleop demo` of scheme `name` from `tree` (its .venv, its code) into `run`: its metrics.json (None
    if it failed) and the steal time over it, or the failure."""
    proc, steal = demo_in(tree, ["--controller", name, "--delay-ms", str(delay_ms), "--duration", str(duration_s),
                                 "--out", str(run), "--no-plots"])  # fmt: skip
    if proc.returncode != 0 or not (run / "metrics.json").exists():
        return None, {"demo_exit_code": proc.returncode, "stderr": proc.stderr[-2000:]}
    return json.loads((run / "metrics.json").read_text()), {"steal_percent": steal}


def compare(demo: dict, case: Scenario, sim: dict, overrun_draws: int) -> dict:
    """A demo's errors against the engine's (sim, the quiet engine's metrics for `case`) and against the engine
    replaying the demo's measured overruns (overrun_draws draws)."""
    overruns = Overruns.measured(demo.get("loop", {}).values())
    draws = [simulate(replace(case, overruns=overruns, seed=seed)).metrics for seed in range(overrun_draws)]
    entry: dict = {"demo_stable": demo.get("stable"), "engine_stable": sim.get("stable"),
                   "measured_overruns": {"fraction": overruns.fraction, "skipped_mean": overruns.skipped_mean},
                   "late_master_reads": demo.get("late_master_reads")}  # fmt: skip
    for key in ERRORS:
        ratio = demo[key] / sim[key] if sim[key] else float("inf")
        entry[key] = {"demo": demo[key], "engine": sim[key], "ratio": ratio, "within": LOW <= ratio <= HIGH}
        if draws:
            values = [d[key] for d in draws]
            mean = sum(values) / len(values)
            entry[key]["engine_measured_overruns"] = {"mean": mean, "min": min(values), "max": max(values),
                                                      "ratio": demo[key] / mean if mean else float("inf")}
    entry["loop"] = demo.get("loop", {})
    entry["parity"] = all(entry[k]["within"] for k in ERRORS)
    return entry


def summarise(runs: list[dict]) -> dict:
    """Per tree: runs, how many were within [LOW, HIGH] on both errors, and each ratio's range."""
    out: dict = {}
    for tree in dict.fromkeys(r["tree"] for r in runs):
        mine = [r for r in runs if r["tree"] == tree]
        done = [r for r in mine if "parity" in r]
        out[tree] = {"runs": len(mine), "failed": len(mine) - len(done), "within": sum(r["parity"] for r in done)}
        for key in ERRORS:
            ratios = [r[key]["ratio"] for r in done]
            out[tree][f"{key}_ratio_range"] = [min(ratios), max(ratios)] if ratios else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="paper,pp,pf,wave")
    ap.add_argument("--delay-ms", type=float, default=200.0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=1, help="demos of each scheme (and tree)")
    ap.add_argument("--baseline", metavar="DIR", help="another checkout (with its .venv) to run first, alternating")
    ap.add_argument("--keep", metavar="DIR", help="keep the demo run directories under DIR")
    ap.add_argument("--overrun-draws", type=int, default=4, help="engine runs with the demo's measured overruns")
    args = ap.parse_args()
    trees = ([("baseline", Path(args.baseline).resolve())] if args.baseline else []) + [("this", REPO)]
    root = Path(args.keep or tempfile.mkdtemp(prefix="parity-"))
    out: dict = {"delay_ms": args.delay_ms, "duration_s": args.duration, "load_avg_1min_before": os.getloadavg()[0],
                 "trees": {label: str(path) for label, path in trees}, "schemes": {}}  # fmt: skip
    for name in args.controllers.split(","):
        case = Scenario(controller=name, delay_ms=args.delay_ms, duration_s=args.duration)
        sim = simulate(case).metrics
        runs = []
        for i in range(args.repeat):
            for label, tree in trees:
                demo, facts = run_demo(tree, name, args.delay_ms, args.duration, root / f"{name}-{label}-{i}")
                entry = {"tree": label, "repeat": i, **facts}
                if demo is not None:
                    entry.update(compare(demo, case, sim, args.overrun_draws))
                runs.append(entry)
        out["schemes"][name] = {"runs": runs, "summary": summarise(runs)}
    out["all_within"] = all(
        r.get("parity", False) for s in out["schemes"].values() for r in s["runs"] if r["tree"] == "this"
    )
    json.dump(out, sys.stdout, indent=2, default=float)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
