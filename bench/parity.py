"""Parity of the offline engine with the networked stations, per scheme: `teleop demo` (netem proxy,
slave and master stations as processes, emulated CiA 402 drives, 1 kHz) against `teleop simulate`
(the same runtimes in virtual time) at the same delay and scenario. Prints JSON: for each scheme the
demo's and the engine's rms position and force errors, their ratios, and whether each ratio lies in
[0.8, 1.25]. Run the schemes one at a time on a quiet machine (the demo is real time). On a busy one
the stations miss deadlines the engine does not: each error also comes against the engine replaying
the demo's measured overruns (`teleop.overruns.Overruns.measured`, `--overrun-draws` draws of their
places, from seeds 0, 1, ...): the mean and range of the draws and the demo's ratio to the mean. The
host's steal time during the demo (`/proc/stat`, in % of the CPU time) comes with the figures.

Run: .venv/bin/python bench/parity.py [--controllers paper,pp,pf,wave] [--delay-ms 200] [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

from cycle_budget import cpu_times  # bench/, beside this script

from teleop.engine import simulate
from teleop.overruns import Overruns
from teleop.scenario import Scenario

LOW, HIGH = 0.8, 1.25
ERRORS = ("position_error_rms_m", "force_error_rms_n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="paper,pp,pf,wave")
    ap.add_argument("--delay-ms", type=float, default=200.0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--keep", metavar="DIR", help="keep the demo run directories under DIR")
    ap.add_argument("--overrun-draws", type=int, default=4, help="engine runs with the demo's measured overruns")
    args = ap.parse_args()
    root = Path(args.keep or tempfile.mkdtemp(prefix="parity-"))
    out: dict = {"delay_ms": args.delay_ms, "duration_s": args.duration, "load_avg_1min_before": os.getloadavg()[0],
                 "schemes": {}}  # fmt: skip
    for name in args.controllers.split(","):
        run = root / name
        cmd = [sys.executable, "-m", "teleop", "demo", "--controller", name, "--delay-ms", str(args.delay_ms),
               "--duration", str(args.duration), "--out", str(run), "--no-plots"]  # fmt: skip
        steal0, total0 = cpu_times()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        steal1, total1 = cpu_times()
        if proc.returncode != 0 or not (run / "metrics.json").exists():
            out["schemes"][name] = {"demo_exit_code": proc.returncode, "stderr": proc.stderr[-2000:]}
            continue
        demo = json.loads((run / "metrics.json").read_text())
        case = Scenario(controller=name, delay_ms=args.delay_ms, duration_s=args.duration)
        sim = simulate(case).metrics
        overruns = Overruns.measured(demo.get("loop", {}).values())
        draws = [simulate(replace(case, overruns=overruns, seed=seed)).metrics for seed in range(args.overrun_draws)]
        entry: dict = {"demo_stable": demo.get("stable"), "engine_stable": sim.get("stable"),
                       "steal_percent": round(100.0 * (steal1 - steal0) / max(total1 - total0, 1), 2),
                       "measured_overruns": {"fraction": overruns.fraction, "skipped_mean": overruns.skipped_mean}}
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
        out["schemes"][name] = entry
    out["all_within"] = all(s.get("parity", False) for s in out["schemes"].values())
    json.dump(out, sys.stdout, indent=2, default=float)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
