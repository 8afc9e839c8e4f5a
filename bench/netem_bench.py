"""One-way delay applied by netem's two mechanisms (proxy, playout) against the requested T; prints JSON.

Same as `netem bench`: 1 kHz, 64-byte Zenoh samples, 5000 per point (plus 200 warm-up samples left out).
Run: .venv/bin/python bench/netem_bench.py --delays-ms 0,1,10,200,1000,2000 --json runs/netem_bench.json
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from netem.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
