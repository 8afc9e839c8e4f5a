"""What live Rerun logging costs the control loop: a slave and a master station at 1 kHz on loopback,
run without and with `--rerun-save` (full rate to a file, from the trace writer thread), alternately.

Prints JSON: for each run the loop figures of both stations, and the change of period error p99 (us)
with logging. Target: less than 20 us at p99.
Run: .venv/bin/python bench/rerun_overhead.py [--duration 10] [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_pair(out: Path, duration: float, rerun: bool) -> dict:
    port = free_port()
    extra = ["--rerun-save"] if rerun else []
    common = ["--out", str(out), "--prefix", f"bench/{port}", "--duration", str(duration), *extra]
    slave = subprocess.Popen([sys.executable, "-m", "slave_station", "--listen", f"tcp/127.0.0.1:{port}", *common],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    time.sleep(0.3)
    master = subprocess.run([sys.executable, "-m", "master_station", "--connect", f"tcp/127.0.0.1:{port}", *common],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    slave.wait(60)
    loops = {}
    for role in ("master", "slave"):
        loop = json.loads((out / f"{role}_summary.json").read_text())["loop"]
        loops[role] = {k: loop[k] for k in ("period_error_p50_us", "period_error_p99_us", "overruns", "cycles")}
    return {"rerun": rerun, "exit_codes": [master.returncode, slave.returncode], "loops": loops}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="rerun-overhead-"))
    runs = []
    for i in range(args.repeat):
        for rerun in (False, True):
            runs.append(run_pair(root / f"{i}-{int(rerun)}", args.duration, rerun))
    summary = {}
    for role in ("master", "slave"):
        base = median(r["loops"][role]["period_error_p99_us"] for r in runs if not r["rerun"])
        logged = median(r["loops"][role]["period_error_p99_us"] for r in runs if r["rerun"])
        summary[role] = {"p99_us_without": base, "p99_us_with": logged, "p99_change_us": logged - base}
    print(json.dumps({"load_avg_1min": os.getloadavg()[0], "runs": runs, "median_p99": summary}, indent=2))


if __name__ == "__main__":
    main()
