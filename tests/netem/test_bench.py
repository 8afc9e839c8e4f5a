"""`netem bench` runs end to end and reports every point (no precision asserted: that is its job)."""

from __future__ import annotations

import json

from tests.netem.helpers import free_port_block, netem


def test_bench_smoke_writes_json_and_table(tmp_path) -> None:
    out = tmp_path / "b.json"
    done = netem("bench", "--delays-ms", "0,5", "--count", "100", "--mechanisms", "direct,proxy,playout",
                 "--port-base", str(free_port_block(2 * 5)), "--json", str(out), timeout=120)  # 2 per point
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert json.loads(done.stdout) == result
    points = [(p["mechanism"], p["requested_ms"]) for p in result["points"]]
    assert points == [("direct", 0.0), ("proxy", 0.0), ("proxy", 5.0), ("playout", 0.0), ("playout", 5.0)]
    for p in result["points"]:
        assert p["received"] == p["sent"] == 100 and p["lost"] == 0
        assert p["p50_ms"] >= p["requested_ms"] and p["error_p99_ms"] >= p["error_p50_ms"]
    assert result["points"][2]["proxy_applied_up"]["min_ms"] >= 5.0
    assert "| proxy | 5 |" in done.stderr
