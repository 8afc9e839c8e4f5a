"""The paper's laws on a loaded host, offline: the engine's model of missed deadlines (`teleop.overruns`).

For each load (the fraction of each side's cycles that overrun and the deadlines each skips on average, as a
station's summary reports them) runs --seeds draws of the stalls with the plain sampled law and the discrete
design with each recovery time of --recoveries (`discrete.recovery_s`; 0: none), and prints one JSON line per
load and law: the worst and the median rms e_p (mm) and e_f (N) over the seeds, and whether every run was stable.
Run: .venv/bin/python bench/overrun_robustness.py [--loads 0:1,0.05:1.3,0.17:1.7,0.35:2.3,0.5:3] [--seeds 4]
     [--duration 10] [--delay-ms 200] [--recoveries 0,0.02]
"""

from __future__ import annotations

import argparse
import json
import statistics

from hil.config import with_overrides
from teleop.engine import simulate
from teleop.overruns import Overruns
from teleop.scenario import Scenario

DISCRETE = {f"controllers.paper.{side}.law": "discrete" for side in ("master", "slave")}


def laws(recoveries: list[float]) -> dict[str, dict[str, object]]:
    """The overrides of each law compared: the sampled law, the discrete one with each recovery time (s)."""
    out: dict[str, dict[str, object]] = {"sampled": {}}
    for r in recoveries:
        out[f"discrete, recovery {r:g} s"] = {
            **DISCRETE,
            **{f"controllers.paper.{side}.discrete.recovery_s": r for side in ("master", "slave")},
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loads", default="0:1,0.05:1.3,0.17:1.7,0.35:2.3,0.5:3", help="fraction:skipped_mean,...")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--delay-ms", type=float, default=200.0)
    ap.add_argument("--recoveries", default="0,0.02", help="discrete.recovery_s values (s), comma-separated")
    args = ap.parse_args()
    compared = laws([float(r) for r in args.recoveries.split(",")])
    for load in args.loads.split(","):
        fraction, mean = (float(x) for x in load.split(":"))
        overruns = Overruns(fraction, mean)
        for law, overrides in compared.items():
            runs = []
            for seed in range(args.seeds if fraction else 1):
                sc = Scenario(delay_ms=args.delay_ms, duration_s=args.duration, seed=seed, overruns=overruns)
                runs.append(simulate(with_overrides(sc, overrides)).metrics)
            e_p = [m["position_error_rms_m"] * 1e3 for m in runs]
            e_f = [m["force_error_rms_n"] for m in runs]
            print(json.dumps({
                "overrun_fraction": fraction, "skipped_mean": mean,
                "skipped_fraction": round(overruns.skipped_fraction(), 3),
                "law": law, "runs": len(runs), "all_stable": all(m["stable"] for m in runs),
                "e_p_worst_mm": round(max(e_p), 3), "e_p_median_mm": round(statistics.median(e_p), 3),
                "e_f_worst_n": round(max(e_f), 3), "e_f_median_n": round(statistics.median(e_f), 3),
            }), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
