"""Soak: the demo (netem proxy + slave + master, 1 kHz) for --minutes N; memory, overruns and gaps.

Runs the demo's three processes (teleop.demo_cmd.run_processes) and samples every --sample-s the
resident memory (RSS, /proc/PID/status VmRSS) of each process, and the load average. Prints JSON:
  memory: per process the RSS (MiB) at minute 2 and at the end and the growth between them (%);
  loop: per station cycles, overruns, skipped deadlines, period error p99/max (us) from its summary;
  longest_cycle_gap_ms: per station the longest wall-clock interval between two consecutive cycles
    (from the trace's wall_time_s; 1 ms when nothing was late);
  longest_peer_gap_ms: the longest time without a new peer state: at the slave the largest age of the
    newest master state (rx_age_ms); at the master the longest interval between two new slave states
    (a new state is a change of rx_delay_ms);
  targets: memory growth < 5 % for every process, no gap over 5 ms; load average (1 min) mean/max.
Run: PYTHONPATH=. .venv/bin/python bench/soak.py --minutes 30 --out /tmp/soak [--json FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow as pa

from hil.config import to_toml
from teleop.demo_cmd import local_topology, run_processes
from teleop.scenario import Scenario

ROLES = {"netem": "-m netem", "slave": "-m slave_station", "master": "-m master_station"}
GROWTH_TARGET_PCT = 5.0
GAP_TARGET_MS = 5.0


def children_by_role() -> dict[str, int]:
    """PIDs of this process's children, by role (from their command lines)."""
    me = os.getpid()
    found: dict[str, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid != me:
                continue
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, ValueError, IndexError):
            continue
        for role, marker in ROLES.items():
            if marker in cmdline:
                found[role] = int(entry)
    return found


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class Sampler(threading.Thread):
    """Samples (t since start s, role, RSS MiB) and the 1-min load average every period_s."""

    def __init__(self, period_s: float) -> None:
        super().__init__(name="soak-sampler", daemon=True)
        self.period_s = period_s
        self.samples: list[tuple[float, str, float]] = []
        self.load: list[float] = []
        self._done = threading.Event()
        self.t0 = time.monotonic()

    def run(self) -> None:
        while not self._done.wait(self.period_s):
            t = time.monotonic() - self.t0
            self.load.append(os.getloadavg()[0])
            for role, pid in children_by_role().items():
                rss = rss_mib(pid)
                if rss is not None:
                    self.samples.append((t, role, rss))

    def stop(self) -> None:
        self._done.set()
        self.join()


def memory_growth(samples: list[tuple[float, str, float]], from_s: float) -> dict[str, dict[str, float]]:
    """Per role: RSS at from_s (median of the minute after it), at the end (median of the last minute), growth %."""
    out = {}
    for role in ROLES:
        s = np.array([(t, r) for t, name, r in samples if name == role])
        if s.size == 0:
            continue
        t, r = s[:, 0], s[:, 1]
        start = r[(t >= from_s) & (t < from_s + 60.0)]
        end = r[t >= t[-1] - 60.0]
        if start.size == 0:
            start = r[:1]
        rss_start, rss_end = float(np.median(start)), float(np.median(end))
        out[role] = {
            "rss_start_mib": round(rss_start, 2),
            "rss_end_mib": round(rss_end, 2),
            "rss_max_mib": round(float(r.max()), 2),
            "growth_pct": round(100.0 * (rss_end - rss_start) / rss_start, 2),
            "samples": int(r.size),
        }
    return out


def read_columns(path: Path, names: list[str]) -> dict[str, np.ndarray]:
    """Only some columns of a (long) trace, batch by batch; a truncated tail is dropped."""
    parts: dict[str, list[np.ndarray]] = {n: [] for n in names}
    with pa.OSFile(str(path), "rb") as source:
        reader = pa.ipc.open_stream(source)
        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError):
                break
            for n in names:
                parts[n].append(batch.column(n).to_numpy())
    return {n: np.concatenate(v) if v else np.empty(0) for n, v in parts.items()}


def trace_gaps(run_dir: Path) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    slave = run_dir / "slave_trace.arrows"
    if slave.exists():
        tr = read_columns(slave, ["wall_time_s", "rx_age_ms", "t"])
        age = tr["rx_age_ms"]
        settled = tr["t"] > 2.0  # the first master state arrives after the start-up
        out["slave"] = {
            "rows": int(tr["t"].size),
            "longest_cycle_gap_ms": float(np.diff(tr["wall_time_s"]).max() * 1e3),
            "longest_peer_gap_ms": float(np.nanmax(age[settled])) if np.any(settled) else float("nan"),
        }
    master = run_dir / "master_trace.arrows"
    if master.exists():
        tr = read_columns(master, ["wall_time_s", "rx_delay_ms", "t"])
        wall, delay = tr["wall_time_s"], tr["rx_delay_ms"]
        ok = (tr["t"] > 2.0) & np.isfinite(delay)
        wall, delay = wall[ok], delay[ok]
        new = np.flatnonzero(np.diff(delay) != 0.0) + 1
        out["master"] = {
            "rows": int(tr["t"].size),
            "longest_cycle_gap_ms": float(np.diff(tr["wall_time_s"]).max() * 1e3),
            "longest_peer_gap_ms": float(np.diff(wall[new]).max() * 1e3) if new.size > 1 else float("nan"),
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="run length (30)")
    ap.add_argument("--delay-ms", type=float, default=200.0, help="netem delay T, each direction (200)")
    ap.add_argument("--out", type=Path, required=True, help="run directory (traces, summaries, logs)")
    ap.add_argument("--sample-s", type=float, default=5.0, help="RSS sampling period (5)")
    ap.add_argument("--json", type=Path, help="also write the result here")
    args = ap.parse_args()
    if args.minutes < 3:
        sys.stderr.write("soak: error: --minutes must be >= 3 (growth is measured from minute 2)\n")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    sc = Scenario(delay_ms=args.delay_ms, duration_s=args.minutes * 60.0)
    (args.out / "scenario.toml").write_text(to_toml(sc))
    sampler = Sampler(args.sample_s)
    sampler.start()
    started = time.time()
    with contextlib.redirect_stdout(sys.stderr):  # the demo's progress lines; stdout is the JSON
        status = run_processes(sc, args.out, 20.0 + 4 * sc.delay_ms * 1e-3, local_topology())
    sampler.stop()
    memory = memory_growth(sampler.samples, from_s=120.0)
    loops = {}
    for role in ("master", "slave"):
        path = args.out / f"{role}_summary.json"
        if path.exists():
            s = json.loads(path.read_text())
            lp = s.get("loop", {})
            loops[role] = {k: lp.get(k) for k in ("cycles", "overruns", "skipped_deadlines",
                                                  "period_error_p99_us", "period_error_max_us", "cpu_percent")}
            loops[role]["trace_dropped"] = s.get("trace_dropped")
    gaps = trace_gaps(args.out)
    per_minute = max(1, int(60 / args.sample_s))
    load = np.array(sampler.load) if sampler.load else np.zeros(1)
    result = {
        "minutes": args.minutes,
        "delay_ms": args.delay_ms,
        "started_unix_s": started,
        "status": status,
        "memory": memory,
        "loop": loops,
        "gaps": gaps,
        "load_avg_1min": {
            "mean": round(float(load.mean()), 2), "max": round(float(load.max()), 2), "cores": os.cpu_count(),
        },
        "targets": {
            "memory_growth_lt_5pct": all(m["growth_pct"] < GROWTH_TARGET_PCT for m in memory.values()),
            "no_cycle_gap_over_5ms": all(g["longest_cycle_gap_ms"] <= GAP_TARGET_MS for g in gaps.values()),
            "no_peer_gap_over_5ms": all(g["longest_peer_gap_ms"] <= GAP_TARGET_MS for g in gaps.values()),
        },
        "rss_series_mib": {  # one sample a minute
            role: [[round(t, 1), round(r, 2)] for t, name, r in sampler.samples if name == role][::per_minute]
            for role in ROLES
        },
    }
    text = json.dumps(result, indent=1)
    if args.json is not None:
        args.json.write_text(text + "\n")
    print(text)
    return 0 if status == "completed" else 1


if __name__ == "__main__":
    sys.exit(main())
