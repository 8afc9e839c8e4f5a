"""The batched engine (`teleop.batch_engine`) against the scalar one (`teleop.engine.simulate`): the same metrics
for every built-in scheme, and the scalar engine for what it does not batch."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import pytest

from hil.config import with_overrides
from hil.control import batched, registry
from hil.control.builtin import PaperParams
from hil.control.params import SchemeParams
from hil.control.target_adaptation import TargetAdaptationParams
from hil.plant.world import Impedance
from teleop import batch_engine
from teleop.batch_engine import lockstep, plan, scalar_reason, simulate_many
from teleop.engine import simulate
from teleop.scenario import Scenario
from teleop.simulate_cmd import PAPER_PRESET
from teleop.sweep_results import flatten

REL = 1e-9
# the paper's two forms of its laws: sampled (the default) and discrete
SAMPLED = SchemeParams.from_table({"paper": {"master": {"law": "sampled"}, "slave": {"law": "sampled"}}}, "controllers")
DISCRETE = SchemeParams.from_table({"paper": {"master": {"law": "discrete"}, "slave": {"law": "discrete"}}}, "c")
# the discrete laws as `--paper` sets them: fast reaching, nothing in flight, the layers for that timing
DISCRETE_PRESET = with_overrides(Scenario(), PAPER_PRESET).controllers


def assert_same_metrics(batch: dict, scalar: dict, what: str) -> None:
    """Every key the same; numbers to REL relative (NaN for NaN), the others equal."""
    fb, fs = flatten(batch), flatten(scalar)
    assert fb.keys() == fs.keys(), f"{what}: keys differ: {sorted(fb.keys() ^ fs.keys())}"
    for key, s in fs.items():
        b = fb[key]
        if isinstance(s, bool) or not isinstance(s, float):
            assert b == s and type(b) is type(s), f"{what}: {key}: {b!r} != {s!r}"
        elif math.isnan(s):
            assert isinstance(b, float) and math.isnan(b), f"{what}: {key}: {b!r} != nan"
        else:
            assert b == pytest.approx(s, rel=REL, abs=0.0), f"{what}: {key}: {b!r} != {s!r}"


def grid(controller: str, paper: bool = False, controllers: SchemeParams = SAMPLED) -> list[Scenario]:
    """A few delays, with an unstable case for pp and pf (1 s one way), short runs."""
    duration = 1.0 if paper else 3.0  # the paper's timing: ten times the steps
    return [
        Scenario(controller=controller, controllers=controllers, delay_ms=d, duration_s=duration, warmup_s=0.3,
                 paper=paper)
        for d in (0.0, 10.0, 200.0, 1000.0 if not paper else 500.0)
    ]  # fmt: skip


@pytest.mark.parametrize("controller", ["paper", "pp", "pf", "wave"])
def test_every_builtin_scheme_gives_the_scalar_metrics(controller):
    scenarios = grid(controller)
    results = lockstep(scenarios)
    stable = []
    for sc, metrics in zip(scenarios, results, strict=True):
        assert metrics is not None, f"{controller} at {sc.delay_ms} ms handed back to the scalar engine"
        assert_same_metrics(metrics, simulate(sc).metrics, f"{controller} at {sc.delay_ms:g} ms")
        stable.append(metrics["stable"])
    if controller in ("pp", "pf"):  # the 1 s case is beyond the baselines' critical delay (pp: growing slowly)
        assert results[-1]["linear_stable"] is False
    if controller == "pf":
        assert not stable[-1] and "limit cycle" in results[-1]["unstable_reason"]
    assert stable[0]


@pytest.mark.parametrize("controller", ["paper", "pp", "pf", "wave"])
def test_the_papers_timing_too(controller):
    scenarios = grid(controller, paper=True)
    for sc, metrics in zip(scenarios, lockstep(scenarios), strict=True):
        assert metrics is not None
        assert_same_metrics(metrics, simulate(sc).metrics, f"{controller} (paper timing) at {sc.delay_ms:g} ms")


@pytest.mark.parametrize(("paper", "controllers"), [(False, DISCRETE), (True, DISCRETE), (True, DISCRETE_PRESET)])
def test_the_papers_discrete_laws_give_the_scalar_metrics(paper, controllers):
    scenarios = grid("paper", paper=paper, controllers=controllers)
    assert all(sc.params.master.law == sc.params.slave.law == "discrete" for sc in scenarios)
    results = lockstep(scenarios)
    for sc, metrics in zip(scenarios, results, strict=True):
        assert metrics is not None, f"discrete at {sc.delay_ms} ms handed back to the scalar engine"
        assert_same_metrics(metrics, simulate(sc).metrics, f"discrete (paper timing {paper}) at {sc.delay_ms:g} ms")
    assert results[0]["stable"]


def test_per_case_parameters_of_the_discrete_laws():
    base = Scenario(controller="paper", duration_s=2.0, warmup_s=0.3, delay_ms=50.0)
    master, slave = base.params.master, base.params.slave

    def paper(master=master, slave=slave):
        return SchemeParams({"paper": PaperParams(master=master, slave=slave)})

    fast = dataclasses.replace(master.reaching, fast=True)
    sign = dataclasses.replace(slave.reaching, fast=True, boundary_layer=False)
    scenarios = [
        base,
        base.replace(force_noise_std_n=0.05, seed=3),
        base.replace(operator={"kind": "sine", "amplitude_n": 5.0, "frequency_hz": 1.0}),
        base.replace(hand=Impedance(0.5, 2.0, 10.0), delay_ms=120.0),
        base.replace(controllers=paper(slave=dataclasses.replace(slave, beta=5.0, gamma=1.3))),
        base.replace(controllers=paper(master=dataclasses.replace(master, reaching=fast)), delay_ms=0.0),
        base.replace(controllers=paper(slave=dataclasses.replace(slave, reaching=sign))),
        base.replace(controllers=paper(
            master=dataclasses.replace(master, discrete=dataclasses.replace(master.discrete, delay_periods=0)),
            slave=dataclasses.replace(slave, discrete=dataclasses.replace(slave.discrete, delay_periods=0)),
        )),
        base.replace(controllers=paper(
            master=dataclasses.replace(master, discrete=dataclasses.replace(master.discrete, contraction=0.3,
                                                                             integral=0.0)),
            slave=dataclasses.replace(slave, discrete=dataclasses.replace(slave.discrete, bandwidth=0.3,
                                                                           velocity_gain=0.5, acceleration_lead=0.0)),
        )),
        base.replace(controllers=paper(
            master=dataclasses.replace(master, mass_bounds=master.mass_bounds.__class__(0.2, 0.6))
        ), delay_ms=10.0),
    ]  # fmt: skip
    assert len({batch_engine.group_key(sc) for sc in scenarios}) == 1
    for sc, metrics in zip(scenarios, lockstep(scenarios), strict=True):
        assert metrics is not None
        assert_same_metrics(metrics, simulate(sc).metrics, f"{sc}")


def test_the_laws_forms_go_in_separate_groups():
    base = Scenario(duration_s=1.0, warmup_s=0.2)
    mixed = SchemeParams.from_table({"paper": {"master": {"law": "sampled"}, "slave": {"law": "discrete"}}}, "c")
    cases = [base.replace(delay_ms=float(d), controllers=c) for c in (DISCRETE, SAMPLED, mixed) for d in range(4)]
    assert all(scalar_reason(sc) is None for sc in cases)
    assert sorted(map(sorted, plan(cases))) == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    with pytest.raises(ValueError, match="one batchable group"):
        lockstep(cases[3:5])
    for sc, metrics in zip(cases[8:], lockstep(cases[8:]), strict=True):  # sampled master, discrete slave
        assert metrics is not None
        assert_same_metrics(metrics, simulate(sc).metrics, f"mixed at {sc.delay_ms:g} ms")


def test_per_case_parameters_plants_profiles_noise_and_a_diverging_case():
    base = Scenario(controller="paper", controllers=SAMPLED, duration_s=2.0, warmup_s=0.3, delay_ms=50.0)
    slave = base.params.slave
    scenarios = [
        base,
        base.replace(force_noise_std_n=0.05, seed=3),
        base.replace(operator={"kind": "sine", "amplitude_n": 5.0, "frequency_hz": 1.0}),
        base.replace(hand=Impedance(0.5, 2.0, 10.0), delay_ms=120.0),
        base.replace(controllers=SchemeParams({"paper": PaperParams(
            master=base.params.master, slave=dataclasses.replace(slave, beta=5.0, gamma=1.3)
        )})),
        base.replace(environment=Impedance(0.7, 14.0, 30.0)),  # another environment: its metrics too
    ]
    assert scenarios[-1].studies_environment
    pf = [base.replace(controller="pf"), base.replace(controller="pf", environment=Impedance(1.3, 6.0, 70.0))]
    for sc, metrics in zip(scenarios + pf, lockstep(scenarios) + lockstep(pf), strict=True):
        assert metrics is not None
        assert_same_metrics(metrics, simulate(sc).metrics, f"{sc}")
    assert "unknown_environment" in lockstep(scenarios[-2:])[1]
    # the paper's design with a 50 ms step diverges: the run stops where the scalar engine's does
    fast = {"reaching": {"fast": True}}
    diverging = [
        Scenario(controllers=SAMPLED, paper=True, paper_step_s=step, delay_ms=200.0, duration_s=2.0, warmup_s=0.3)
        for step in (0.05, 0.04)
    ]
    sampled_fast = {"paper": {"master": {"law": "sampled", **fast}, "slave": {"law": "sampled"}}}
    diverging.append(diverging[0].replace(controllers=SchemeParams.from_table(sampled_fast, "c")))
    for sc in diverging:
        (metrics,) = simulate_many([sc])
        assert_same_metrics(metrics, simulate(sc).metrics, f"diverging {sc.paper_step_s}")
    assert simulate_many(diverging[:1])[0]["unstable_reason"] == "position diverged beyond 1000 m"


def test_what_is_not_batched_runs_in_the_scalar_engine(monkeypatch):
    adapting = PaperParams(master=PaperParams().master.__class__(adaptation=TargetAdaptationParams(enabled=True)))
    base = Scenario(controllers=SAMPLED, duration_s=1.0, warmup_s=0.2)
    fallback = [
        base.replace(controllers=SchemeParams({"paper": adapting})),
        base.replace(wall_m=0.05),
        base.replace(estimator=base.estimator.__class__(enabled=True)),
    ]
    assert all(scalar_reason(sc) is not None for sc in fallback)
    assert scalar_reason(base) is None
    assert scalar_reason(base.replace(controllers=DISCRETE)) is None  # the paper's discrete laws are batched
    assert set(batched.BATCHED) >= {"paper", "pp", "pf", "wave"}
    assert set(batched.BATCHED) <= set(registry.names())
    units = plan([base, *fallback, base.replace(delay_ms=100.0)], parts=1)
    assert sorted(map(sorted, units)) == [[0, 4], [1], [2], [3]]
    calls = []
    real = batch_engine.simulate

    def counting(sc, *args, **kwargs):
        calls.append(sc)
        return real(sc, *args, **kwargs)

    monkeypatch.setattr(batch_engine, "simulate", counting)
    metrics = simulate_many([base, fallback[1], base.replace(delay_ms=50.0)])
    assert calls == [fallback[1]]  # the batched cases did not go through the scalar engine
    assert_same_metrics(metrics[1], real(fallback[1]).metrics, "wall")
    calls.clear()
    simulate_many([base])  # alone in its group: the scalar engine is faster than a lockstep run of one
    assert calls == [base]
    many = [base.replace(delay_ms=float(d)) for d in range(300)]
    assert [len(u) for u in plan(many[:9], parts=8)] == [5, 4]
    assert [len(u) for u in plan(many, parts=8)] == [38] * 4 + [37] * 4
    assert [len(u) for u in plan(many, parts=1)] == [100] * 3  # at most BATCH_CASES


def test_a_scheme_without_a_batched_step_falls_back(monkeypatch):
    monkeypatch.delitem(batched.BATCHED, "wave")
    sc = Scenario(controller="wave", duration_s=1.0, warmup_s=0.2)
    assert "no batched step" in scalar_reason(sc)
    (metrics,) = simulate_many([sc])
    assert_same_metrics(metrics, simulate(sc).metrics, "wave, scalar")


def test_the_sweep_runs_the_batched_engine_and_gives_the_scalar_results(tmp_path):
    def sweep(out, *extra):
        r = subprocess.run(
            [sys.executable, "-m", "teleop", "sweep", "--delays-ms", "0,100,200,500", "--controller", "pp,wave",
             "--duration", "1.5", "--settle", "0.2", "--no-plots", "--out", str(tmp_path / out), *extra],
            capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        spec = json.loads((tmp_path / out / "sweep.json").read_text())
        rows = json.loads((tmp_path / out / "results.json").read_text())["rows"]
        return r.stderr, spec["engine"], [{k: v for k, v in row.items() if k != "code_version"} for row in rows]

    err, engine, batched_rows = sweep("auto")
    assert engine == {"batched": 8, "scalar": 0} and "engine: 8 cases batched, 0 scalar" in err
    _, engine, scalar_rows = sweep("scalar", "--engine", "scalar")
    assert engine == {"batched": 0, "scalar": 8}
    assert [r["case_id"] for r in batched_rows] == [r["case_id"] for r in scalar_rows]
    for b, s in zip(batched_rows, scalar_rows, strict=True):
        assert_same_metrics(b, s, b["case_id"])
