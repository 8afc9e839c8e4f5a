"""A sweep's results: one row per case (status, reason, swept values, every metric flattened with dots),
written as results.json, results.csv and a Markdown table, and read back for resume and reports.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from teleop.rundir import write_json

STATUSES = ("ok", "unstable", "failed", "pending")
DONE = ("ok", "unstable")

TABLE_METRICS = (
    ("position_error_rms_m", "e_p rms (m)"),
    ("position_error_max_m", "e_p max (m)"),
    ("force_error_rms_n", "e_f rms (N)"),
    ("force_error_max_n", "e_f max (N)"),
    ("linear_critical_delay_ms", "linear T_c (ms)"),
    ("linear_stable", "linear: stable"),
    ("master_chattering_rms_n", "master chat. rms (N)"),
    ("slave_chattering_rms_n", "slave chat. rms (N)"),
    ("measured_delay_ms.p50", "measured delay p50 (ms)"),
    ("measured_delay_ms.p99", "measured delay p99 (ms)"),
    ("loop.master.period_error_p99_us", "master period err. p99 (us)"),
    ("loop.slave.period_error_p99_us", "slave period err. p99 (us)"),
    ("unknown_environment.time_to_converge_s", "t converge (s)"),
    ("unknown_environment.force_error_rms_before_n", "e_f rms before conv. (N)"),
    ("unknown_environment.force_error_rms_after_n", "e_f rms after conv. (N)"),
    ("unknown_environment.contact.force_peak_n", "contact f_e peak (N)"),
    ("passivity.energy_min_j", "passivity E min (J)"),
)


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts as one level with dotted keys; other values (lists included) as they are."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def case_row(
    case_id: str, params: dict[str, Any], metrics: dict[str, Any] | None, failure: str | None
) -> dict[str, Any]:
    """The results row of one case. A case that failed to run keeps `failure` as its reason; one that ran
    is "ok" or "unstable" (with the metrics' unstable_reason)."""
    if failure is not None:
        status, reason = "failed", failure
    elif metrics is None:
        status, reason = "pending", None
    elif metrics.get("stable"):
        status, reason = "ok", None
    else:
        status, reason = "unstable", metrics.get("unstable_reason", "unstable")
    row: dict[str, Any] = {"case_id": case_id, "status": status, "reason": reason, **params}
    for key, value in flatten(metrics or {}).items():
        row.setdefault(key, value)
    return row


def columns(rows: list[dict[str, Any]], param_names: list[str]) -> list[str]:
    """case_id, status, reason, the swept parameters, then every other key of any row, sorted."""
    first = ["case_id", "status", "reason", *param_names]
    return first + sorted({k for row in rows for k in row} - set(first))


def _csv_cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | dict):
        return json.dumps(value)
    return str(value)


def to_csv(rows: list[dict[str, Any]], param_names: list[str]) -> str:
    cols = columns(rows, param_names)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for row in rows:
        w.writerow([_csv_cell(row.get(c)) for c in cols])
    return buf.getvalue()


def _md_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    return str(value).replace("|", "\\|")


def _param_cell(value: Any) -> Any:
    """A swept value as given (1000, not 1e+03)."""
    return f"{value:g}" if isinstance(value, float) else value


def markdown_table(rows: list[dict[str, Any]], param_names: list[str]) -> str:
    """The headline columns of every row: id, status, swept values, errors (and hil figures), reason."""
    metric_cols = [(k, label) for k, label in TABLE_METRICS if any(k in r for r in rows)]
    header = ["case", "status", *param_names, *(label for _, label in metric_cols), "reason"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        cells = [r["case_id"], r["status"], *(_param_cell(r.get(n)) for n in param_names)]
        cells += [*(r.get(k) for k, _ in metric_cols), r.get("reason")]
        lines.append("| " + " | ".join(_md_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def write_results(out_dir: Path, header: dict[str, Any], rows: list[dict[str, Any]]) -> None:
    """results.json ({...header, rows}), results.csv and results.md in `out_dir`."""
    write_json(out_dir / "results.json", {**header, "rows": rows})
    (out_dir / "results.csv").write_text(to_csv(rows, header["parameters"]))
    (out_dir / "results.md").write_text(markdown_table(rows, header["parameters"]))


def write_draws_summary(out_dir: Path, rows: list[dict[str, Any]], group_names: list[str], seed: int) -> None:
    """draws.json ({seed, parameters: the grid point's names, summary: [one entry per grid point]}) and
    draws.md, the summary of a sweep with --draws (`teleop.draws.summarize`)."""
    from teleop.draws import summarize, summary_markdown

    summary = summarize(rows, group_names)
    write_json(out_dir / "draws.json", {"seed": seed, "parameters": group_names, "summary": summary})
    (out_dir / "draws.md").write_text(summary_markdown(summary, group_names, seed))


def read_results(path: Path) -> dict[str, Any]:
    """results.json of a sweep; raises ValueError with a one-line reason if it is not one."""
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read sweep results: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("rows"), list) or "parameters" not in data:
        raise ValueError(f"{path}: not the results of a sweep")
    return data
