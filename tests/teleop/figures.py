"""What the run figures of teleop/plots.py plot: their matplotlib figures, checked against the trace."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from matplotlib.figure import Figure

from teleop import plots

# each figure of plots.run_figures: the trace columns of its top and bottom panels, in plotting order
RUN_FIGURES = {
    "positions_forces.png": (("x_m", "x_s"), ("f_h", "f_e")),
    "errors.png": (("e_p",), ("e_f",)),
    "control.png": (("u_m",), ("u_s",)),
}


def capture(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """Keep every figure teleop.plots saves (by file name), for its lines to be checked; plots' own save
    writes the file."""
    figures: dict[str, Figure] = {}
    saved = plots._save

    def save(fig: Figure, path: Path) -> Path:
        figures[path.name] = fig
        return saved(fig, path)

    monkeypatch.setattr(plots, "_save", save)
    return figures


def assert_run_figures(figures: dict[str, Figure], trace: dict[str, np.ndarray]) -> None:
    """Each panel plots exactly its columns of `trace` against trace["t"], point for point."""
    assert set(RUN_FIGURES) <= set(figures), sorted(figures)
    for name, panels in RUN_FIGURES.items():
        axes = figures[name].axes
        assert len(axes) == len(panels), name
        for ax, columns in zip(axes, panels, strict=True):
            lines = ax.get_lines()
            assert len(lines) == len(columns), (name, columns)
            for line, column in zip(lines, columns, strict=True):
                np.testing.assert_array_equal(line.get_xdata(), trace["t"], err_msg=f"{name}: t of {column}")
                np.testing.assert_array_equal(line.get_ydata(), trace[column], err_msg=f"{name}: {column}")


def assert_png_of_a_run_figure(path: Path) -> None:
    """The file is a decodable PNG of a run figure's size (9 x 6 in at 100 dpi), not blank."""
    img = matplotlib.image.imread(path)
    assert img.shape[:2] == (600, 900), (path.name, img.shape)
    assert np.unique(img.reshape(-1, img.shape[-1]), axis=0).shape[0] > 10, f"{path.name} is blank"


def assert_png(path: Path, shape: tuple[int, int] | None = None) -> None:
    """The file is a decodable PNG (of `shape`, rows x columns of pixels, if given), not blank."""
    img = matplotlib.image.imread(path)
    if shape is not None:
        assert img.shape[:2] == shape, (path.name, img.shape)
    assert np.unique(img.reshape(-1, img.shape[-1]), axis=0).shape[0] > 10, f"{path.name} is blank"


def assert_same_png(made: Path, again: Path) -> None:
    """Two PNGs decode to the same pixels: a figure made by another process is the one made again here from
    the files it wrote (Agg renders the same figure to the same pixels)."""
    a, b = matplotlib.image.imread(made), matplotlib.image.imread(again)
    assert a.shape == b.shape, (made.name, a.shape, b.shape)
    np.testing.assert_array_equal(a, b, err_msg=f"{made} is not the figure of the data it was made from")


SWEEP_PNG_SHAPE = (500, 800)  # errors against delay: 8 x 5 in at 100 dpi


def assert_sweep_figures(figures: dict[str, Figure], rows: list[dict], group_names: list[str]) -> None:
    """Each errors-against-delay figure has a line per combination of the `group_names` values of the sweep's
    result rows, in their order, through the stable cases' (delay, metric) sorted by delay, point for point;
    every stable case is plotted in each."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(n) for n in group_names), []).append(row)
    for key, _label, name in plots.SWEEP_FIGURES:
        assert name in figures, sorted(figures)
        (ax,) = figures[name].axes
        lines = ax.get_lines()
        assert len(lines) == len(groups), (name, len(lines), list(groups))
        plotted = 0
        for line, members in zip(lines, groups.values(), strict=True):
            ok = sorted((r["delay_ms"], r[key]) for r in members if r.get("status") == "ok" and r.get(key) is not None)
            np.testing.assert_array_equal(line.get_xdata(), [d for d, _ in ok], err_msg=f"{name}: delays")
            np.testing.assert_array_equal(line.get_ydata(), [v for _, v in ok], err_msg=f"{name}: {key}")
            plotted += len(ok)
        assert plotted == sum(r.get("status") == "ok" for r in rows) > 0, name


def station_run_plotted(run_dir: Path) -> dict[str, np.ndarray]:
    """What the figures of a real-time run plot, from its stations' traces and summaries: the slave's columns
    on its time axis, the master's interpolated there (its loop started `offset` s after the slave's)."""
    import json

    from hil.config import load_toml
    from hil.record.trace import read_trace
    from teleop.hil_metrics import nominal_errors
    from teleop.scenario import Scenario

    master, slave = read_trace(run_dir / "master_trace.arrows"), read_trace(run_dir / "slave_trace.arrows")
    summary = {r: json.loads((run_dir / f"{r}_summary.json").read_text()) for r in ("master", "slave")}
    offset = summary["master"]["loop_start_unix_s"] - summary["slave"]["loop_start_unix_s"]
    plotted = {k: slave[k] for k in ("t", "x_s", "f_e", "u_s")}
    for k in ("x_m", "f_h", "u_m"):
        plotted[k] = np.interp(slave["t"], master["t"] + offset, master[k], left=np.nan, right=np.nan)
    assert np.isfinite(plotted["x_m"]).sum() > 0.5 * master["t"].size  # the two axes overlap: a real check
    # the errors (eqs. 39, 40) against the master's trace at t - T (`nominal_errors`, tested on a closed form in
    # tests/teleop/test_hil_metrics.py)
    rate_hz = load_toml(Scenario, run_dir / "scenario.toml").rate_hz
    plotted["e_p"], plotted["e_f"] = nominal_errors(master, slave, rate_hz)
    return plotted
