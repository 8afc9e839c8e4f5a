"""Wall time of the offline engine: a 20 s run at 1 kHz (default timing) and with the paper's timing.

Prints JSON: for each case the wall time (s, best of --repeat) and the speed-up over real time.
Target: at least 20x faster than real time at 1 kHz on 2 cores.
Run: .venv/bin/python bench/simulate_speed.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import time

from hil.config import with_overrides
from teleop.engine import simulate
from teleop.scenario import Scenario
from teleop.simulate_cmd import PAPER_PRESET


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    cases = {
        "sampled_1khz": Scenario(duration_s=args.duration),
        "paper_10khz": with_overrides(Scenario(duration_s=args.duration), PAPER_PRESET),
    }
    out = {"duration_s": args.duration, "cpu_count": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}
    for name, sc in cases.items():
        walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            simulate(sc)
            walls.append(time.perf_counter() - t0)
        best = min(walls)
        out[name] = {
            "wall_s_best": round(best, 4),
            "wall_s_all": [round(w, 4) for w in walls],
            "steps": int(round(sc.duration_s / sc.control_period_s)),
            "speedup_vs_real_time": round(sc.duration_s / best, 1),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
