"""Run directories: where a run's trace, metrics, figures and recording go."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any


def new_run_dir(out: str | None, kind: str) -> Path:
    """`out` if given (created, may exist but must be a directory), else a new runs/<kind>-<time>."""
    if out:
        path = Path(out)
        if path.exists() and not path.is_dir():
            raise ValueError(f"--out {out}: exists and is not a directory")
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = Path("runs") / f"{kind}-{stamp}"
        n = 1
        while path.exists():
            n += 1
            path = Path("runs") / f"{kind}-{stamp}-{n}"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create {'--out ' if out else 'run directory '}{path}: {exc.strerror}") from None
    return path


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (temporary file, then rename); non-finite floats become null."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_json_safe(data), indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


SUMMARY_KEYS = (
    ("delay_ms", "delay (ms)", "{:.1f}"),
    ("control_rate_hz", "control rate (Hz)", "{:.0f}"),
    ("stable", "stable", "{}"),
    ("position_error_rms_m", "position error rms (m)", "{:.3e}"),
    ("position_error_max_m", "position error max (m)", "{:.3e}"),
    ("force_error_rms_n", "force error rms (N)", "{:.4f}"),
    ("force_error_max_n", "force error max (N)", "{:.3f}"),
    ("master_control_effort_rms_n", "master effort rms (N)", "{:.3f}"),
    ("slave_control_effort_rms_n", "slave effort rms (N)", "{:.3f}"),
    ("master_chattering_rms_n", "master chattering rms (N)", "{:.4f}"),
    ("slave_chattering_rms_n", "slave chattering rms (N)", "{:.4f}"),
)


def summary_table(metrics: dict[str, Any]) -> str:
    """A short two-column table of the headline metrics."""
    lines = []
    for key, label, fmt in SUMMARY_KEYS:
        if key in metrics:
            value = metrics[key]
            text = "n/a" if value is None else fmt.format(value)
            lines.append(f"  {label:<28} {text}")
    if not metrics.get("stable", True):
        lines.append(f"  {'unstable because':<28} {metrics.get('unstable_reason')}")
    return "\n".join(lines)
