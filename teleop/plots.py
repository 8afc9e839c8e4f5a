"""PNG figures of a run, laid out like the paper's Figs. 2-5."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def run_figures(trace: dict[str, np.ndarray], out_dir: Path, title: str) -> list[Path]:
    """Write positions_forces.png (Figs. 2/5), errors.png (Fig. 3), control.png (Fig. 4); return paths."""
    t = trace["t"]
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t, trace["x_m"], label="$x_m$ master")
    ax1.plot(t, trace["x_s"], "--", label="$x_s$ slave")
    ax1.set_ylabel("position (m)")
    ax1.legend(loc="upper right")
    ax2.plot(t, trace["f_h"], label="$f_h$ operator")
    ax2.plot(t, trace["f_e"], "--", label="$f_e$ environment")
    ax2.set_ylabel("force (N)")
    ax2.set_xlabel("time (s)")
    ax2.legend(loc="upper right")
    fig.suptitle(f"Position and force tracking - {title}")
    paths.append(_save(fig, out_dir / "positions_forces.png"))

    paths.append(_two_panels(t, trace, ("e_p", "$e_p = x_m(t-T) - x_s$ (m)"), ("e_f", "$e_f = f_h(t-T) - f_e$ (N)"),
                             f"Position and force errors - {title}", out_dir / "errors.png"))  # fmt: skip
    paths.append(_two_panels(t, trace, ("u_m", "$u_m$ (N)"), ("u_s", "$u_s$ (N)"),
                             f"Control signals - {title}", out_dir / "control.png"))  # fmt: skip
    return paths


def _two_panels(
    t: np.ndarray, trace: dict[str, np.ndarray], top: tuple[str, str], bottom: tuple[str, str], title: str, path: Path
) -> Path:
    """One column over another against time: (column, y label) each."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, (column, label) in zip(axes, (top, bottom), strict=True):
        ax.plot(t, trace[column])
        ax.set_ylabel(label)
    axes[1].set_xlabel("time (s)")
    fig.suptitle(title)
    return _save(fig, path)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


SWEEP_FIGURES = (
    ("position_error_rms_m", "position error rms $e_p$ (m)", "position_error_vs_delay.png"),
    ("force_error_rms_n", "force error rms $e_f$ (N)", "force_error_vs_delay.png"),
)


def errors_vs_delay(rows: list[dict], group_names: list[str], out_dir: Path, title: str) -> list[Path]:
    """Write position_error_vs_delay.png and force_error_vs_delay.png from sweep result rows: one line per
    combination of the `group_names` values, stable cases only (the legend counts the others)."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(n) for n in group_names), []).append(row)
    paths = []
    for key, label, filename in SWEEP_FIGURES:
        fig, ax = plt.subplots(figsize=(8, 5))
        values_all: list[float] = []
        for values, members in groups.items():
            ok = sorted((r["delay_ms"], r[key]) for r in members if r.get("status") == "ok" and r.get(key) is not None)
            name = ", ".join(f"{n}={v}" for n, v in zip(group_names, values, strict=True)) or "all cases"
            others = len(members) - len(ok)
            if others:
                name += f" ({others} unstable/failed/not run)"
            x = [d for d, _ in ok]
            y = [v for _, v in ok]
            values_all += y
            ax.plot(x, y, "o-", label=name)
        if values_all and min(values_all) > 0 and max(values_all) > 10 * min(values_all):
            ax.set_yscale("log")
        elif values_all and max(values_all) > 0:
            ax.set_ylim(0, 1.1 * max(values_all))  # errors are >= 0: small differences are not blown up
        ax.set_xlabel("one-way delay T (ms)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize="small")
        ax.set_title(f"{label.split(' $')[0]} against delay - {title}")
        paths.append(_save(fig, out_dir / filename))
    return paths
