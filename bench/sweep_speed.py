"""Wall time of `teleop sweep --mode sim --delays-ms 0,100,200,500,1000` (20 s cases, the default).

Runs the real command (a child process, as a user would) into a temporary directory, once per
--workers value, and prints JSON: wall time (s), cases, their statuses, and whether every output was
written. Target: under 60 s on 2 cores.
Run: .venv/bin/python bench/sweep_speed.py [--workers 1,2] [--delays-ms 0,100,200,500,1000]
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

OUTPUTS = ("results.csv", "results.json", "results.md", "sweep.json", "scenario.toml",
           "position_error_vs_delay.png", "force_error_vs_delay.png")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="2", help="comma-separated worker counts to time (2)")
    ap.add_argument("--delays-ms", default="0,100,200,500,1000")
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    out = {
        "command": f"teleop sweep --mode sim --delays-ms {args.delays_ms} --duration {args.duration:g}",
        "cpu_count": os.cpu_count(),
        "load_avg_1min_before": round(os.getloadavg()[0], 2),
        "target_wall_s": 60.0,
        "runs": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (int(w) for w in args.workers.split(",")):
            sweep_dir = Path(tmp) / f"w{workers}"
            cmd = [sys.executable, "-m", "teleop", "sweep", "--mode", "sim", "--delays-ms", args.delays_ms,
                   "--duration", f"{args.duration}", "--workers", f"{workers}", "--out", str(sweep_dir)]  # fmt: skip
            t0 = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            rows = json.loads((sweep_dir / "results.json").read_text())["rows"] if r.returncode == 0 else []
            out["runs"].append({
                "workers": workers,
                "exit_code": r.returncode,
                "wall_s": round(wall, 2),
                "cases": len(rows),
                "statuses": dict(Counter(row["status"] for row in rows)),
                "all_outputs_written": all((sweep_dir / name).exists() for name in OUTPUTS),
                "under_target": wall < out["target_wall_s"],
            })  # fmt: skip
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
