"""The networked demo against its targets: tracking, delay and loop quality with all processes running.

For each delay, runs `teleop demo` (netem proxy + slave + master, 1 kHz, the paper's scenario) and
`teleop simulate` with the same configuration, and prints JSON per delay: the HIL metrics, the
simulation's, their ratio, and pass/fail against the targets:
  stable; position_error_rms_m <= 1e-3; force_error_rms_n <= 0.2; measured delay p99 <= T + 1 ms;
  each error within 2x of the simulation; loop period error p99 <= 200 us; overruns <= 0.5 % of cycles.
Run: .venv/bin/python bench/demo_quality.py [--delays-ms 200,1000] [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from teleop.engine import simulate
from teleop.scenario import Scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays-ms", default="200,1000")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--mechanisms", default="proxy,playout", help="netem mechanisms to run (proxy,playout)")
    ap.add_argument("--keep", metavar="DIR", help="keep the run directories under DIR")
    args = ap.parse_args()
    root = Path(args.keep or tempfile.mkdtemp(prefix="demo-quality-"))
    results = {"load_avg_1min_before": os.getloadavg()[0], "cases": []}
    cases = [(mech, float(d)) for mech in args.mechanisms.split(",") for d in args.delays_ms.split(",")]
    sims = {}
    for mechanism, delay in cases:
        out = root / f"{mechanism}-T{delay:g}"
        cmd = [sys.executable, "-m", "teleop", "demo", "--delay-ms", str(delay), "--duration", str(args.duration),
               "--mechanism", mechanism, "--out", str(out), "--no-plots"]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True)
        hil = json.loads((out / "metrics.json").read_text())
        if delay not in sims:
            sims[delay] = simulate(Scenario(delay_ms=delay, duration_s=args.duration)).metrics
        sim = sims[delay]
        loops = hil.get("loop", {})
        checks = {
            "stable": bool(hil.get("stable")),
            "position_error_rms_le_1e-3": hil["position_error_rms_m"] <= 1e-3,
            "force_error_rms_le_0.2": hil["force_error_rms_n"] <= 0.2,
            "delay_p99_within_1ms": hil["measured_delay_ms"].get("p99", 1e9) <= delay + 1.0,
            "position_within_2x_sim": hil["position_error_rms_m"] <= 2 * sim["position_error_rms_m"],
            "force_within_2x_sim": hil["force_error_rms_n"] <= 2 * sim["force_error_rms_n"],
        }
        for role, lp in loops.items():
            checks[f"{role}_period_error_p99_le_200us"] = lp["period_error_p99_us"] <= 200
            checks[f"{role}_overruns_le_0.5pct"] = lp["overruns"] <= 0.005 * lp["cycles"]
        results["cases"].append({
            "mechanism": mechanism,
            "delay_ms": delay,
            "exit_code": proc.returncode,
            "hil": {k: hil.get(k) for k in ("position_error_rms_m", "force_error_rms_n", "measured_delay_ms",
                                            "measured_delay_slave_to_master_ms", "loop", "counters")},
            "sim": {k: sim[k] for k in ("position_error_rms_m", "force_error_rms_n")},
            "ratio_hil_over_sim": {
                "position": hil["position_error_rms_m"] / sim["position_error_rms_m"],
                "force": hil["force_error_rms_n"] / sim["force_error_rms_n"],
            },
            "checks": checks,
            "pass": all(checks.values()),
            "run_dir": str(out),
        })  # fmt: skip
    results["load_avg_1min_after"] = os.getloadavg()[0]
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
