"""PNG figures of a run, laid out like the paper's Figs. 2-5."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: nothing (boxplot's rcParams look-up included) may pick a GUI backend
import numpy as np  # noqa: E402
from matplotlib.cm import ScalarMappable  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

# Figures are made with matplotlib's object API and saved through the Agg canvas, without pyplot's figure
# manager: nothing to close after a save.


def run_figures(trace: dict[str, np.ndarray], out_dir: Path, title: str) -> list[Path]:
    """Write positions_forces.png (Figs. 2/5), errors.png (Fig. 3), control.png (Fig. 4); return paths."""
    t = trace["t"]
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []

    fig = Figure(figsize=(9, 6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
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
    fig = Figure(figsize=(9, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for ax, (column, label) in zip(axes, (top, bottom), strict=True):
        ax.plot(t, trace[column])
        ax.set_ylabel(label)
    axes[1].set_xlabel("time (s)")
    fig.suptitle(title)
    return _save(fig, path)


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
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
        fig = Figure(figsize=(8, 5))
        ax = fig.subplots()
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


MAP_METRICS = (
    "position_error_rms_m", "force_error_rms_n", "master_chattering_rms_n", "slave_chattering_rms_n",
    "unknown_environment.force_error_rms_after_n", "unknown_environment.time_to_converge_s",
    "passivity.energy_min_j",
)  # fmt: skip


def _label(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def stability_map(
    rows: list[dict], x: str, y: str, facets: list[str], out_dir: Path, title: str,
    metric: str = "position_error_rms_m",
) -> Path:  # fmt: skip
    """Write stability_map.png: a grid of cells, swept parameter x across, y up, one panel per combination of
    the `facets` values. A stable ("ok") cell is coloured by `metric` (log scale when it spans a decade and is
    positive) with its value written in; an unstable cell is a red X; a failed or not run one is grey."""
    def key(r: dict, names: list[str]) -> tuple:
        return tuple(r.get(n) for n in names)

    xs = sorted({r.get(x) for r in rows}, key=_sort_key)
    ys = sorted({r.get(y) for r in rows}, key=_sort_key)
    panels = sorted({key(r, facets) for r in rows}, key=lambda k: tuple(_sort_key(v) for v in k))
    values = [r[metric] for r in rows if r.get("status") == "ok" and isinstance(r.get(metric), int | float)]
    finite = [v for v in values if np.isfinite(v)]
    log = bool(finite) and min(finite) > 0 and max(finite) > 10 * min(finite)
    norm = LogNorm(min(finite), max(finite)) if log else (
        Normalize(min(finite), max(finite) if max(finite) > min(finite) else min(finite) + 1)
        if finite else Normalize(0, 1)
    )  # fmt: skip
    cmap = matplotlib.colormaps["viridis"]
    cols = 2 if len(panels) == 4 else min(3, len(panels))
    nrows = -(-len(panels) // cols)
    panel_w, panel_h = max(3.6, 0.9 * len(xs) + 1.4), max(3.0, 0.6 * len(ys) + 1.6)
    fig = Figure(figsize=(panel_w * cols + 1.5, panel_h * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, cols, squeeze=False)
    for ax, panel in zip(axes.flat, panels, strict=False):
        members = {(r.get(x), r.get(y)): r for r in rows if key(r, facets) == panel}
        for i, xv in enumerate(xs):
            for j, yv in enumerate(ys):
                r = members.get((xv, yv))
                status = r.get("status") if r else None
                v = r.get(metric) if r else None
                if status == "ok" and isinstance(v, int | float) and np.isfinite(v):
                    ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, color=cmap(norm(v))))
                    ax.text(i, j, f"{v:.2g}", ha="center", va="center", fontsize=7,
                            color="white" if norm(v) < 0.6 else "black")  # fmt: skip
                elif status == "unstable":
                    ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, color="#f4cccc"))
                    ax.plot(i, j, "x", color="#c00000", markersize=12, mew=2)
                else:
                    ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, color="#dddddd"))
        ax.set_xlim(-0.5, len(xs) - 0.5)
        ax.set_ylim(-0.5, len(ys) - 0.5)
        ax.set_xticks(range(len(xs)), [_label(v) for v in xs])
        ax.set_yticks(range(len(ys)), [_label(v) for v in ys])
        ax.set_xlabel(x)
        if ax in axes[:, 0]:
            ax.set_ylabel(y)
        ax.set_title("\n".join(f"{n}={_label(v)}" for n, v in zip(facets, panel, strict=True)) or "all cases",
                     fontsize=9)  # fmt: skip
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes, label=f"{metric} (stable cells)",
                 shrink=0.8)  # fmt: skip
    fig.suptitle(f"Stability map: red X unstable, grey not run - {title}")
    fig.savefig(out_dir / "stability_map.png", dpi=100, bbox_inches="tight")
    return out_dir / "stability_map.png"


def _sort_key(value: object) -> tuple:
    """Numbers in order, then booleans, then anything else by its text (None last)."""
    if isinstance(value, bool):
        return (1, int(value), "")
    if isinstance(value, int | float):
        return (0, float(value), "")
    return (2 if value is not None else 3, 0.0, str(value))


def draws_spread(rows: list[dict], group_names: list[str], out_dir: Path, title: str) -> Path:
    """Write draws_spread.png from the rows of a sweep with --draws: position error rms (top) and force error
    rms (bottom) over the draws, at each delay (categorical axis), one box and strip of points per combination
    of the `group_names` values (side by side, each its colour). Stable draws are the points (and the box);
    each unstable draw is a red x at the top of the panel, at its delay; failed or not run draws are not
    drawn (the legend counts them). The points' collections have gid "stable|<group>", the unstable ones
    "unstable|<group>" (the checks find them by it)."""
    delays = sorted({r["delay_ms"] for r in rows})
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(n) for n in group_names), []).append(r)
    width = 0.8 / max(1, len(groups))
    fig = Figure(figsize=(max(8.0, 1.2 * len(delays) * max(1, len(groups)) + 2), 7))
    axes = fig.subplots(2, 1, sharex=True)
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (key, label, _) in zip(axes, SWEEP_FIGURES, strict=True):
        values_all: list[float] = []
        for g, (values, members) in enumerate(groups.items()):
            colour = colours[g % len(colours)]
            offset = -0.4 + (g + 0.5) * width
            name = ", ".join(f"{n}={_label(v)}" for n, v in zip(group_names, values, strict=True)) or "all draws"
            stable_x, stable_y, unstable_x, boxes, positions = [], [], [], [], []
            for i, d in enumerate(delays):
                at = [r for r in members if r["delay_ms"] == d]
                ok = [r for r in at if r.get("status") == "ok" and isinstance(r.get(key), int | float)
                      and np.isfinite(r[key])]  # fmt: skip
                stable_x += [i + offset + _jitter(r["draw"], width) for r in ok]
                stable_y += [r[key] for r in ok]
                unstable_x += [i + offset + _jitter(r["draw"], width) for r in at if r.get("status") == "unstable"]
                if ok:
                    boxes.append([r[key] for r in ok])
                    positions.append(i + offset)
            values_all += stable_y
            if boxes:
                ax.boxplot(boxes, positions=positions, widths=0.7 * width, showfliers=False, manage_ticks=False,
                           medianprops={"color": colour}, boxprops={"color": colour}, whiskerprops={"color": colour},
                           capprops={"color": colour})  # fmt: skip
            not_run = sum(r.get("status") not in ("ok", "unstable") for r in members)
            legend = f"{name}: {len(stable_y)} stable, {len(unstable_x)} unstable" + (
                f", {not_run} failed/not run" if not_run else ""
            )
            points = ax.scatter(stable_x, stable_y, s=12, color=colour, alpha=0.7, label=legend, zorder=3)
            points.set_gid(f"stable|{name}")
            marks = ax.scatter(unstable_x, [0.97] * len(unstable_x), marker="x", s=40, color="#c00000", zorder=4,
                               transform=ax.get_xaxis_transform(), clip_on=False)  # fmt: skip
            marks.set_gid(f"unstable|{name}")
        if values_all and min(values_all) > 0 and max(values_all) > 10 * min(values_all):
            ax.set_yscale("log")
        elif values_all and max(values_all) > 0:
            ax.set_ylim(0, 1.15 * max(values_all))
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper left", fontsize="small")
    axes[1].set_xticks(range(len(delays)), [_label(d) for d in delays])
    axes[1].set_xlim(-0.5, len(delays) - 0.5)
    axes[1].set_xlabel("one-way delay T (ms)")
    fig.suptitle(f"Errors over the draws of the true plants (red x: unstable)\n{title}", fontsize=11)
    return _save(fig, out_dir / "draws_spread.png")


def _jitter(draw: int, width: float) -> float:
    """A point's offset within its strip: deterministic in the draw index (golden-ratio sequence), |.| < width/4."""
    return (((draw * 0.6180339887498949) % 1.0) - 0.5) * 0.5 * width
