"""Loop quality of hil.runtime.loop.CycleLoop: prints JSON of the loop stats per scenario.

Scenarios, each for --seconds at --rate:
  trivial        the cycle does nothing
  work           the cycle computes for about --work-us
  work_trace     work + one row of --columns (16) per cycle to a TraceQueue (writer thread, Arrow file)
  work_trace_zenoh  work_trace + a PeerLink publishing its state every cycle to a second
                 in-process session on loopback (its Zenoh callbacks compete for the GIL)

Usage: .venv/bin/python bench/loop_jitter.py [--seconds 10] [--rate 1000] [--work-us 100]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from hil.net.link import PeerLink
from hil.net.wire import MasterState
from hil.net.zenoh_session import open_session
from hil.record.trace import TraceWriter
from hil.runtime.loop import CycleLoop, TraceQueue


def busy(work_ns: int) -> float:
    """Compute for about work_ns (ns) of wall time; return something so it is not optimised away."""
    end = time.monotonic_ns() + work_ns
    acc = 0.0
    while time.monotonic_ns() < end:
        acc += math.sin(acc)
    return acc


def run(cycle: Callable[[int, int], object], args: argparse.Namespace) -> dict[str, object]:
    loop = CycleLoop(cycle, args.rate, duration_s=args.seconds, spin_us=args.spin_us, fifo_priority=args.fifo)
    stats: dict[str, object] = dict(loop.run())
    stats["sched"] = loop.sched
    return stats


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--work-us", type=float, default=100.0)
    p.add_argument("--spin-us", type=float, default=100.0)
    p.add_argument("--fifo", type=int, default=None, help="SCHED_FIFO priority (default: SCHED_OTHER)")
    p.add_argument("--scenarios", default="trivial,work,work_trace,work_trace_zenoh")
    p.add_argument("--columns", type=int, default=16, help="columns of the trace rows (a station's: about 45)")
    args = p.parse_args()
    columns = [f"c{i}" for i in range(args.columns)]
    work_ns = int(args.work_us * 1000)
    out: dict[str, object] = {
        "rate_hz_target": args.rate,
        "seconds": args.seconds,
        "work_us": args.work_us,
        "spin_us": args.spin_us,
        "columns": args.columns,
        "cpus": os.cpu_count(),
        "loadavg_before": os.getloadavg()[0],
    }
    wanted = args.scenarios.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        if "trivial" in wanted:
            out["trivial"] = run(lambda k, d: None, args)
        if "work" in wanted:
            out["work"] = run(lambda k, d: busy(work_ns), args)
        if "work_trace" in wanted:
            queue = TraceQueue(TraceWriter(Path(tmp) / "a.arrows", columns, flush_every_s=0.2))

            def traced(k: int, d: int) -> None:
                busy(work_ns)
                queue.put((float(k),) * args.columns)

            out["work_trace"] = run(traced, args)
            queue.close()
            out["work_trace"]["trace_dropped"] = queue.dropped  # type: ignore[index]
        if "work_trace_zenoh" in wanted:
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
            rx_session = open_session(listen=[endpoint])
            tx_session = open_session(connect=[endpoint])
            rx = PeerLink(rx_session, "slave", prefix="teleop/bench")
            tx = PeerLink(tx_session, "master", prefix="teleop/bench")
            queue = TraceQueue(TraceWriter(Path(tmp) / "b.arrows", columns, flush_every_s=0.2))
            try:
                deadline = time.monotonic() + 10
                while not rx.peer_alive and time.monotonic() < deadline:
                    time.sleep(0.01)

                def linked(k: int, d: int) -> None:
                    rx.take()
                    busy(work_ns)
                    tx.publish(MasterState(k * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0))
                    queue.put((float(k),) * args.columns)

                stats = run(linked, args)
                time.sleep(0.2)
                stats["zenoh_received"] = rx.state_inbox.accepted
                stats["zenoh_dropped"] = rx.state_inbox.dropped_total
                stats["trace_dropped"] = queue.dropped
                out["work_trace_zenoh"] = stats
            finally:
                queue.close()
                tx.close()
                rx.close()
                tx_session.close()
                rx_session.close()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
