"""The built-in schemes give bit-identical offline traces to those saved before the engine ran the
stations' runtimes and devices (data/trace_digests.json: SHA-256 of each column's float64 bytes, made
with the engine of commit fe917ef). The paper's cases pin its plain sampled law (`law = "sampled"`, the
default before the discrete design of docs/controllers.md), which those digests were made with."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from hil.config import with_overrides
from teleop.engine import simulate
from teleop.scenario import Scenario

DIGESTS = json.loads((Path(__file__).parent / "data" / "trace_digests.json").read_text())
SAMPLED_LAWS = {"controllers.paper.master.law": "sampled", "controllers.paper.slave.law": "sampled"}


def _digest(column: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(column, dtype=np.float64).tobytes()).hexdigest()[:16]


@pytest.mark.parametrize("key", sorted(DIGESTS))
def test_trace_is_bit_identical_to_the_saved_one(key: str) -> None:
    scheme, timing, noise = key.split("/")
    sc = Scenario(
        controller=scheme, delay_ms=200.0, duration_s=1.5 if timing != "paper" else 0.6,
        paper=timing == "paper", force_noise_std_n=float(noise.removeprefix("noise=")),
    )  # fmt: skip
    if scheme == "paper":
        sc = with_overrides(sc, SAMPLED_LAWS)
    trace = simulate(sc, through_can=timing == "can").trace
    saved = DIGESTS[key]
    assert trace["t"].size == saved["_rows"]
    columns = [c for c in saved if not c.startswith("_")]
    assert {c: _digest(trace[c]) for c in columns} == {c: saved[c] for c in columns}
