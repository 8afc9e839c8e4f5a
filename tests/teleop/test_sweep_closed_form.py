"""The sweep harness against a closed form: a pure delay tau on x(t) = A sin(w t) gives an RMS error of
sqrt(2) A |sin(w tau / 2)|.

The cases come from the sweep's grid (`--delays-ms` syntax), run through `run_cases` with a runner
whose "slave" is the master delayed by the case's delay, exactly (x_s(t) = x_m(t - tau)), seen
without delay compensation (e_p = x_m - x_s); the metrics are the engine's `compute_metrics`, and
the rows go through `case_row`, results.json and results.csv, as in `teleop sweep`.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np

from teleop.engine import TRACE_COLUMNS, compute_metrics
from teleop.rundir import write_json
from teleop.scenario import Scenario
from teleop.sweep import build_cases, parse_delays
from teleop.sweep_results import case_row, read_results, write_results
from teleop.sweep_runners import run_cases

A_M = 0.01
F_HZ = 20.0
W = 2 * math.pi * F_HZ


def pure_delay(case, case_dir):
    """x_m = A sin(w t), x_s = x_m(t - tau), tau = the case's delay; metrics as the engine computes them."""
    sc = case.scenario
    t = np.arange(int(round(sc.duration_s / sc.control_period_s))) * sc.control_period_s
    tau = sc.delay_ms * 1e-3
    trace = {name: np.zeros_like(t) for name in TRACE_COLUMNS}
    trace.update(t=t, x_m=A_M * np.sin(W * t), x_s=A_M * np.sin(W * (t - tau)))
    trace["e_p"] = trace["x_m"] - trace["x_s"]
    metrics = compute_metrics(sc, trace, None)
    case_dir.mkdir(parents=True)
    write_json(case_dir / "metrics.json", metrics)
    return metrics, None


def test_rms_error_of_a_pure_delay_matches_the_closed_form(tmp_path):
    delays = parse_delays("0:50:5,12.5,37.5")
    assert delays[:11] == [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0]
    base = Scenario(duration_s=20.0, warmup_s=1.0)
    cases = build_cases("sim", base, delays, {"seed": [0, 1]})
    rows = {}

    def on_done(case, outcome):
        rows[case.case_id] = case_row(case.case_id, case.params, *outcome)

    run_cases(cases, pure_delay, tmp_path / "cases", 1, on_done)
    header = {"mode": "sim", "code_version": "test", "parameters": ["delay_ms", "seed"]}
    write_results(tmp_path, header, list(rows.values()))

    # the window t >= tau + warmup is not a whole number of periods: the mean of cos(2 w t + phi)
    # over L seconds (sampled or not) is at most 1 / (w L), which bounds the deviation of the RMS
    window_s = base.duration_s - max(delays) * 1e-3 - base.warmup_s
    tol = math.sqrt(2) * A_M / (W * window_s)
    assert tol < 1e-5
    from_json = read_results(tmp_path / "results.json")["rows"]
    with (tmp_path / "results.csv").open() as fh:
        from_csv = list(csv.DictReader(fh))
    assert len(from_json) == len(from_csv) == 2 * len(delays)
    for rj, rc in zip(from_json, from_csv, strict=True):
        tau = rj["delay_ms"] * 1e-3
        expected = math.sqrt(2) * A_M * abs(math.sin(W * tau / 2))
        assert rj["status"] == "ok"
        assert abs(rj["position_error_rms_m"] - expected) <= tol, (rj["delay_ms"], rj["position_error_rms_m"])
        assert float(rc["position_error_rms_m"]) == rj["position_error_rms_m"]
        assert float(rc["delay_ms"]) == rj["delay_ms"] and int(rc["seed"]) == rj["seed"]
        case_metrics = json.loads((tmp_path / "cases" / rj["case_id"] / "metrics.json").read_text())
        assert case_metrics["delay_ms"] == rj["delay_ms"]
    # the extremes are where the formula puts them: no error at tau = 0 and one period, 2A at half a period
    by_delay = {r["delay_ms"]: r["position_error_rms_m"] for r in from_json}
    assert by_delay[0.0] < 1e-12 and by_delay[50.0] < 1e-9
    assert abs(by_delay[25.0] - math.sqrt(2) * A_M) <= tol
