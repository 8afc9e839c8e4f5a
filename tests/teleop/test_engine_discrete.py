"""The discrete design of the paper's laws on the offline engine (docs/controllers.md): it beats the plain
sampled law at 1 kHz, meets the issue's targets on the pulse, renders the target impedance to the hand,
and stays stable for random true plants inside the controllers' bounds."""

import random

import numpy as np
import pytest

from hil.analysis.rendering import ideal_master_position
from hil.config import with_overrides
from hil.plant.operator import make_profile
from hil.plant.world import Impedance
from teleop.engine import simulate
from teleop.overruns import Overruns
from teleop.scenario import Scenario

DISCRETE = {"controllers.paper.master.law": "discrete", "controllers.paper.slave.law": "discrete"}  # the default
SAMPLED = {"controllers.paper.master.law": "sampled", "controllers.paper.slave.law": "sampled"}
SHORT = 9.0  # s: two pulse edges (4 s and 8 s) after the warmup


@pytest.fixture(scope="module")
def runs():
    sc = Scenario(delay_ms=200.0, duration_s=SHORT)
    return {"discrete": simulate(sc), "sampled": simulate(with_overrides(sc, SAMPLED))}


def test_discrete_beats_sampled_at_1khz_and_meets_the_targets(runs):
    d, s = runs["discrete"].metrics, runs["sampled"].metrics
    assert d["stable"] and s["stable"]
    assert d["position_error_rms_m"] <= 0.2e-3 and d["force_error_rms_n"] <= 0.08
    # the sampled law's own figures (0.80 mm, 0.136 N over 20 s): at least 4x and 1.5x better
    assert d["position_error_rms_m"] < s["position_error_rms_m"] / 4
    assert d["force_error_rms_n"] < s["force_error_rms_n"] / 1.5


def test_master_renders_the_target_impedance_to_the_hand(runs):
    errors = {}
    for law, r in runs.items():
        t = r.trace["t"]
        w = t >= 1.2
        sc = r.scenario
        ideal = ideal_master_position(sc.hand, sc.params.master.target, make_profile(sc.operator), t)
        errors[law] = float(np.sqrt(np.mean((r.trace["x_m"] - ideal)[w] ** 2)))
    assert errors["discrete"] <= 0.1e-3
    assert errors["discrete"] < errors["sampled"] / 2


def random_plants(count: int, seed: int, base: Scenario) -> list[Scenario]:
    p, rng, out = base.params, random.Random(seed), []
    for _ in range(count):
        mb, bb, sb, sd = p.master.mass_bounds, p.master.damping_bounds, p.slave.mass_bounds, p.slave.damping_bounds
        device = Impedance(rng.uniform(mb.min, mb.max), rng.uniform(bb.min, bb.max))
        robot = Impedance(rng.uniform(sb.min, sb.max), rng.uniform(sd.min, sd.max))
        out.append(base.replace(master_device=device, slave_robot=robot))
    return out


def test_stable_for_random_true_plants_inside_the_bounds():
    """6 plants here, 4.5 s each (a pulse edge after the warmup); bench/discrete_robustness.py runs 50."""
    for sc in random_plants(6, 15, with_overrides(Scenario(delay_ms=200.0, duration_s=4.5), DISCRETE)):
        m = simulate(sc).metrics
        assert m["stable"], (sc.master_device, sc.slave_robot, m.get("unstable_reason"))
        assert m["position_error_rms_m"] < 0.5e-3


def test_on_a_loaded_host_the_recovery_keeps_it_better_than_the_sampled_law():
    """35 % of each side's cycles overrun, skipping 2.3 deadlines on average (a loaded 2-core VM's stations
    measured 17-35 % and 1.7-2.3); seed 1 draws a stall of 19 periods at 7.4 s. Without its recovery the
    layer is thin again right after each stall and the slave falls into a limit cycle; with it (0.02 s) both
    errors stay below the plain sampled law's in the same case."""
    sc = Scenario(delay_ms=200.0, duration_s=SHORT, seed=1, overruns=Overruns(0.35, 2.3))
    sampled = simulate(with_overrides(sc, SAMPLED)).metrics
    discrete = simulate(sc).metrics
    no_recovery = {f"controllers.paper.{side}.discrete.recovery_s": 0.0 for side in ("master", "slave")}
    bare = simulate(with_overrides(sc, {**DISCRETE, **no_recovery})).metrics
    assert bare["position_error_rms_m"] > 5 * sampled["position_error_rms_m"]  # measured 9x
    assert discrete["stable"]
    assert discrete["position_error_rms_m"] < sampled["position_error_rms_m"]
    assert discrete["force_error_rms_n"] < sampled["force_error_rms_n"]
