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

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t, trace["e_p"])
    ax1.set_ylabel("$e_p = x_m(t-T) - x_s$ (m)")
    ax2.plot(t, trace["e_f"])
    ax2.set_ylabel("$e_f = f_h(t-T) - f_e$ (N)")
    ax2.set_xlabel("time (s)")
    fig.suptitle(f"Position and force errors - {title}")
    paths.append(_save(fig, out_dir / "errors.png"))

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t, trace["u_m"])
    ax1.set_ylabel("$u_m$ (N)")
    ax2.plot(t, trace["u_s"])
    ax2.set_ylabel("$u_s$ (N)")
    ax2.set_xlabel("time (s)")
    fig.suptitle(f"Control signals - {title}")
    paths.append(_save(fig, out_dir / "control.png"))
    return paths


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
