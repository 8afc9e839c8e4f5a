"""Robustness of the paper's laws in the sampled loop: random true plants inside the controllers' bounds.

Draws --plants true plants uniformly inside the bounds the laws are designed for (master device mass and
damping in [controllers.paper.master] mass_bounds and damping_bounds, slave robot's in the slave's), from a
fixed --seed, and runs each through the offline engine with the discrete design (`law = "discrete"`)
and the plain sampled law (`law = "sampled"`). Prints JSON: per plant its parameters, stability
and the rms errors of both laws; then how many were stable and the worst errors.
Run: .venv/bin/python bench/discrete_robustness.py [--plants 50] [--duration 5] [--rate 1000] [--delay-ms 200]
"""

from __future__ import annotations

import argparse
import json
import random
import time

from hil.config import with_overrides
from hil.plant.world import Impedance
from teleop.engine import simulate
from teleop.scenario import Scenario

LAWS = ("discrete", "sampled")


def random_plants(base: Scenario, count: int, seed: int) -> list[Scenario]:
    """`count` copies of base with true device and robot parameters drawn uniformly inside the bounds."""
    p = base.params
    rng = random.Random(seed)
    out = []
    for _ in range(count):
        mb, bb = p.master.mass_bounds, p.master.damping_bounds
        sb, sd = p.slave.mass_bounds, p.slave.damping_bounds
        device = Impedance(rng.uniform(mb.min, mb.max), rng.uniform(bb.min, bb.max))
        robot = Impedance(rng.uniform(sb.min, sb.max), rng.uniform(sd.min, sd.max))
        out.append(base.replace(master_device=device, slave_robot=robot))
    return out


def with_law(sc: Scenario, law: str) -> Scenario:
    return with_overrides(sc, {"controllers.paper.master.law": law, "controllers.paper.slave.law": law})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=50)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--delay-ms", type=float, default=200.0)
    ap.add_argument("--seed", type=int, default=15)
    args = ap.parse_args()
    base = Scenario(delay_ms=args.delay_ms, duration_s=args.duration, rate_hz=args.rate)
    t0 = time.perf_counter()
    rows = []
    for sc in random_plants(base, args.plants, args.seed):
        row = {"device_kg": sc.master_device.mass_kg, "device_nspm": sc.master_device.damping_nspm,
               "robot_kg": sc.slave_robot.mass_kg, "robot_nspm": sc.slave_robot.damping_nspm}  # fmt: skip
        for law in LAWS:
            m = simulate(with_law(sc, law)).metrics
            row[law] = {"stable": m["stable"], "e_p_rms_m": m["position_error_rms_m"],
                        "e_f_rms_n": m["force_error_rms_n"], "reason": m.get("unstable_reason")}  # fmt: skip
        rows.append(row)
    summary = {
        law: {
            "stable": sum(r[law]["stable"] for r in rows),
            "worst_e_p_rms_m": max(r[law]["e_p_rms_m"] for r in rows),
            "worst_e_f_rms_n": max(r[law]["e_f_rms_n"] for r in rows),
        }
        for law in LAWS
    }
    print(json.dumps({
        "plants": args.plants, "seed": args.seed, "duration_s": args.duration, "rate_hz": args.rate,
        "delay_ms": args.delay_ms, "summary": summary, "wall_s": round(time.perf_counter() - t0, 1), "runs": rows,
    }, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
