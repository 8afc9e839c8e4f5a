from collections import Counter

import numpy as np
import rerun.chunk as rrc

from teleop.engine import TRACE_COLUMNS
from teleop.recording import write_simulation_recording


def test_offline_recording_has_the_target_estimate_and_energy_entities(tmp_path):
    t = np.arange(100) * 1e-3
    trace = {k: np.sin(t + i) for i, k in enumerate(TRACE_COLUMNS)}
    trace["t"] = t
    trace["est_b"] = np.full_like(t, np.nan)  # no estimate yet: nothing logged for it
    write_simulation_recording(tmp_path / "r.rrd", "rec", trace)
    rows = Counter()
    for chunk in rrc.RrdReader(str(tmp_path / "r.rrd")).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    for e in ("/master/target_k", "/master/target_f0", "/slave/est_k", "/passivity/energy_j", "/errors/e_f"):
        assert rows[e] == 100, rows
    assert "/slave/est_b" not in rows
