"""The example controller plugin (examples/controllers/damped_pp) installed as a package of its own and run through
every command: `teleop simulate`, `teleop demo`, the two stations started by hand, `teleop sweep` and
`teleop controllers`.

The package is installed once per session with pip into a temporary directory, never into the venv, so the other
tests see only the built-in schemes. Every command runs as a process with that directory on PYTHONPATH, where
importlib.metadata finds the package's `teleop.controllers` entry point, as it would in a user's venv.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import importlib.util
import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import tomllib
import zlib
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from hil.record.trace import read_trace

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "controllers" / "damped_pp"
BIN = Path(sys.executable).parent
NAME = "damped_pp"
# a real-time run's rms errors against the offline engine's on the same case and window (the project's parity)
PARITY = (0.8, 1.25)


def _can_build_offline() -> bool:
    """Whether this interpreter's setuptools builds wheels by itself (>= 70.1, or with the wheel package), so that
    pip needs no build environment from the registry."""
    try:
        major, minor = (int(p) for p in importlib.metadata.version("setuptools").split(".")[:2])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


@pytest.fixture(scope="session")
def plugin_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example package installed with pip into a directory of its own: --no-deps, so that pip never looks
    for teleop-hil (the venv's, under test, is used); without build isolation when setuptools here can build,
    else pip fetches only the build backend. Built from a copy: the build leaves nothing in the source tree."""
    source = tmp_path_factory.mktemp("source") / NAME
    shutil.copytree(EXAMPLE, source, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = tmp_path_factory.mktemp("plugins")
    isolation = ["--no-build-isolation"] if _can_build_offline() else []
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", *isolation, "--no-input", "--disable-pip-version-check",
         "--quiet", "--target", str(target), str(source)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert (target / f"{NAME}.py").is_file()
    return target


@pytest.fixture(scope="session")
def env(plugin_dir: Path) -> dict[str, str]:
    """The environment of every command: the plugin directory, then this source tree, on PYTHONPATH."""
    given = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin_dir), str(REPO), *([given] if given else [])])}


@pytest.fixture(scope="session")
def example(plugin_dir: Path) -> ModuleType:
    """The installed module, loaded from its file (this process's registry and sys.path are left alone)."""
    spec = importlib.util.spec_from_file_location(f"installed_{NAME}", plugin_dir / f"{NAME}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # a dataclass's module must be importable while its class is made
    spec.loader.exec_module(module)
    return module


def command(script: str, module: str) -> list[str]:
    """The venv's console script, or `python -m module` when the scripts are not installed."""
    path = BIN / script
    return [str(path)] if path.exists() else [sys.executable, "-m", module]


def run(env: dict[str, str], *argv: str, timeout: float = 180.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*command("teleop", "teleop"), *argv], capture_output=True, text=True, env=env,
                          timeout=timeout, cwd=REPO)  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def engine_metrics(env: dict[str, str], cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """teleop.engine.simulate called directly (in a process that sees the plugin) on Scenario(**case) for each case."""
    script = textwrap.dedent("""
        import json, sys
        from teleop.engine import simulate
        from teleop.scenario import Scenario
        print(json.dumps([simulate(Scenario(**case)).metrics for case in json.loads(sys.argv[1])]))
    """)
    r = subprocess.run([sys.executable, "-c", script, json.dumps(cases)], capture_output=True, text=True, env=env,
                       timeout=120, cwd=REPO)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def engine_metrics_of_run(env: dict[str, str], run_dir: Path) -> dict[str, Any]:
    """The offline engine's metrics for the scenario a real-time run wrote (its scenario.toml) on the run's
    tracking window (`teleop.hil_metrics`: warmup start - operator_start_s, duration end - operator_start_s + T)."""
    m = json.loads((run_dir / "metrics.json").read_text())
    start, end = m["tracking_window_s"]
    script = textwrap.dedent("""
        import dataclasses, json, sys
        from hil.config import load_toml
        from teleop.engine import simulate
        from teleop.scenario import Scenario
        path, duration_s, warmup_s = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
        sc = dataclasses.replace(load_toml(Scenario, path), duration_s=duration_s, warmup_s=warmup_s)
        print(json.dumps(simulate(sc).metrics))
    """)
    t_op = m["operator_start_s"]  # the emulated operator's start (master time; slave time ~ the data's master time)
    warmup_s, duration_s = start - t_op, end - t_op + m["delay_ms"] * 1e-3
    r = subprocess.run([sys.executable, "-c", script, str(run_dir / "scenario.toml"), repr(duration_s), repr(warmup_s)],
                       capture_output=True, text=True, env=env, timeout=120, cwd=REPO)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def reference_loop(p: Any, delay_ms: float, duration_s: float, dt: float = 1e-3) -> tuple[float, float]:
    """The rms e_p (m) and e_f (N) of the default scenario under the P+d law, written out here from the plants'
    equations and the sampled timing the engine documents, without its code: each side samples its sensors at
    t = k dt, the force computed at k acts over [k+1, k+2) dt (one period of actuation delay), the master's sample
    reaches the slave d = round(T/dt) periods later and the slave's reaches the master max(d, 1) periods later
    (at rest before). No quantisation, no torque limit; RK4 with four substeps per period."""
    m_h, b_h, k_h = 1.0, 1.0, 3.0  # the hand (kg, N s/m, N/m), moving with the 0.1 kg, 0.6 N s/m device
    m_e, b_e, k_e = 1.0, 10.0, 50.0  # the environment, moving with the 5 kg, 1.5 N s/m robot
    bodies = ((0.1 + m_h, 0.6 + b_h, k_h), (5.0 + m_e, 1.5 + b_e, k_e))

    def f_op(t: float) -> float:  # the operator's pulses: 10 N for 4 s every 8 s
        return 10.0 if t % 8.0 < 4.0 else 0.0

    def advance(state: tuple[float, float], body: tuple[float, float, float], f: float) -> tuple[float, float]:
        (x, v), (m, b, k), h = state, body, dt / 4

        def acc(x: float, v: float) -> float:
            return (f - b * v - k * x) / m

        for _ in range(4):
            a1 = acc(x, v)
            a2 = acc(x + 0.5 * h * v, v + 0.5 * h * a1)
            a3 = acc(x + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2)
            a4 = acc(x + h * (v + 0.5 * h * a2), v + h * a3)
            x, v = x + h * v + h * h / 6 * (a1 + a2 + a3), v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        return x, v

    d = round(delay_ms * 1e-3 / dt)
    master = slave = (0.0, 0.0)
    u_m = u_s = (0.0, 0.0)  # (acting now, latched at the next period)
    to_slave: list[tuple[float, float]] = []
    to_master: list[float] = []
    e_p, e_f = [], []
    for k in range(round(duration_s / dt)):
        t = k * dt
        (x_m, v_m), (m1, b1, k1) = master, bodies[0]
        f_h = f_op(t) - (m_h * (u_m[0] + f_op(t) - b1 * v_m - k1 * x_m) / m1 + b_h * v_m + k_h * x_m)
        x_s_rx = to_master[k - max(d, 1)] if k >= max(d, 1) else 0.0
        u_m = (u_m[1], p.master_kp_npm * (x_s_rx - x_m) - p.master_damping_nspm * v_m)
        to_slave.append((x_m, f_h))
        master = advance(master, bodies[0], u_m[0] + f_op(t + 0.5 * dt))
        (x_s, v_s), (m2, b2, k2) = slave, bodies[1]
        f_e = m_e * (u_s[0] - b2 * v_s - k2 * x_s) / m2 + b_e * v_s + k_e * x_s
        x_m_rx, f_h_rx = to_slave[k - d] if k >= d else (0.0, 0.0)
        u_s = (u_s[1], p.slave_kp_npm * (x_m_rx - x_s) - p.slave_damping_nspm * v_s)
        to_master.append(x_s)
        slave = advance(slave, bodies[1], u_s[0])
        if t >= delay_ms * 1e-3 + 1.0:  # the metrics' window: after T and the 1 s warmup
            e_p.append(x_m_rx - x_s)
            e_f.append(f_h_rx - f_e)
    return float(np.sqrt(np.mean(np.square(e_p)))), float(np.sqrt(np.mean(np.square(e_f))))


# The reference leaves out the drives' quantisation (1 um, 1 mN, torque steps of 0.01 N and 0.05 N): measured
# 0.2 % apart from the engine at most. Against it, 10 % more stiffness moves e_p by 12 %, 10 % more master
# damping by 2.3 %, 100 ms less delay by 22 %; a law of the wrong sign diverges.
REFERENCE_RTOL = 0.01


def check_master_law(trace: dict[str, np.ndarray], kp: float, damping: float) -> None:
    """The master station commanded u_m = K_m (x_s(t - T) - x_m) - B_m dx_m from the slave state it received."""
    fresh = trace["slave_fresh"] == 1.0
    assert fresh.sum() > 1000
    expected = kp * (trace["x_s_rx"][fresh] - trace["x_m"][fresh]) - damping * trace["dx_m"][fresh]
    np.testing.assert_allclose(trace["u_m"][fresh], expected, rtol=1e-12, atol=1e-9)
    assert np.all(trace["wave_rx"] == 0.0)  # the scheme sends no wave variable


def check_slave_law(trace: dict[str, np.ndarray], kp: float, damping: float) -> None:
    """The slave station's law (before the safe hold blends it) was u_s = K_s (x_m(t - T) - x_s) - B_s dx_s."""
    rx = np.isfinite(trace["t_m_rx"])
    assert rx.sum() > 1000 and np.any(trace["hold_weight"] == 1.0)
    expected = kp * (trace["x_m_rx"][rx] - trace["x_s"][rx]) - damping * trace["dx_s"][rx]
    np.testing.assert_allclose(trace["u_ctrl"][rx], expected, rtol=1e-12, atol=1e-9)
    assert np.all(trace["wave_rx"] == 0.0)


def test_simulate_gives_the_engine_and_the_loop_written_out(env, example, tmp_path):
    out = tmp_path / "sim"
    r = run(env, "simulate", "--controller", NAME, "--duration", "6", "--out", str(out), "--no-plots")
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller"] == NAME and m["delay_ms"] == 200.0 and m["timing"] == "sampled"
    assert m["stable"] is True, m.get("unstable_reason")
    # the command runs exactly what the engine computes for the scenario
    (direct,) = engine_metrics(env, [{"controller": NAME, "duration_s": 6.0}])
    for key in ("position_error_rms_m", "force_error_rms_n", "master_control_effort_rms_n"):
        assert m[key] == pytest.approx(direct[key], rel=1e-12), key
    # and the engine what the plants and the law give when written out by hand
    e_p, e_f = reference_loop(example.DampedPPParams(), 200.0, 6.0)
    assert m["position_error_rms_m"] == pytest.approx(e_p, rel=REFERENCE_RTOL)
    assert m["force_error_rms_n"] == pytest.approx(e_f, rel=REFERENCE_RTOL)
    # within its passive round trip (0.5 s > 2 x 200 ms) the channel never gave back more energy than it took
    assert example.DampedPPParams().passive_round_trip_s() == pytest.approx(0.5)
    assert m["passivity"]["negative"] is False


def test_demo_runs_the_scheme_on_both_stations(env, tmp_path):
    """The gains of a [controllers.damped_pp] table reach both stations: each one's trace obeys its law with them."""
    gains = {"master_kp_npm": 800.0, "master_damping_nspm": 300.0, "slave_kp_npm": 1200.0, "slave_damping_nspm": 200.0}
    config = tmp_path / "scenario.toml"
    config.write_text(f"[controllers.{NAME}]\n" + "".join(f"{k} = {v}\n" for k, v in gains.items()))
    out = tmp_path / "run"
    r = run(env, "demo", "--controller", NAME, "--config", str(config), "--delay-ms", "200", "--duration", "3",
            "--out", str(out), "--no-plots")  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["controller"] == NAME and m["stable"] is True, m.get("unstable_reason")
    assert m["counters"]["master_drive_faults"] == 0 and m["counters"]["slave_drive_faults"] == 0
    assert m["measured_delay_ms"]["p50"] >= 200.0
    # against the offline engine on the same scenario (the run's scenario.toml: these gains) and window
    ref = engine_metrics_of_run(env, out)
    assert ref["controller"] == NAME
    ratio = m["position_error_rms_m"] / ref["position_error_rms_m"]
    assert PARITY[0] <= ratio <= PARITY[1], (m["position_error_rms_m"], ref["position_error_rms_m"])
    for role in ("master", "slave"):
        summary = json.loads((out / f"{role}_summary.json").read_text())
        assert summary["exit_code"] == 0 and summary["drive"]["faults"] == 0
        assert summary["link"]["accepted"] > 1000 and summary["link"]["peer_restarts"] == 0
    check_master_law(read_trace(out / "master_trace.arrows"), gains["master_kp_npm"], gains["master_damping_nspm"])
    check_slave_law(read_trace(out / "slave_trace.arrows"), gains["slave_kp_npm"], gains["slave_damping_nspm"])


def test_two_stations_started_by_hand(env, example, tmp_path):
    port = free_port()
    common = ["--controller", NAME, "--prefix", f"test/own-controller/{port}"]
    procs: list[subprocess.Popen[bytes]] = []

    def start(role: str, *args: str) -> subprocess.Popen[bytes]:
        log = (tmp_path / f"{role}.log").open("w")
        p = subprocess.Popen(
            [*command(f"{role}-station", f"{role}_station"), *args, *common, "--out", str(tmp_path / role)],
            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, cwd=REPO,
        )  # fmt: skip
        procs.append(p)
        return p

    try:
        slave = start("slave", "--listen", f"tcp/127.0.0.1:{port}", "--duration", "4")
        master = start("master", "--connect", f"tcp/127.0.0.1:{port}", "--duration", "3")
        assert master.wait(60) == 0, (tmp_path / "master.log").read_text()
        assert slave.wait(60) == 0, (tmp_path / "slave.log").read_text()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    p = example.DampedPPParams()
    for role in ("master", "slave"):
        summary = json.loads((tmp_path / role / f"{role}_summary.json").read_text())
        assert summary["exit_code"] == 0 and summary["drive"]["faults"] == 0
        assert summary["link"]["accepted"] > 1000 and summary["link"]["peer_restarts"] == 0
    check_master_law(read_trace(tmp_path / "master" / "master_trace.arrows"), p.master_kp_npm, p.master_damping_nspm)
    check_slave_law(read_trace(tmp_path / "slave" / "slave_trace.arrows"), p.slave_kp_npm, p.slave_damping_nspm)


def test_sweep_compares_the_scheme_with_paper(env, example, tmp_path, monkeypatch, capsys):
    out = tmp_path / "sweep"
    r = run(env, "sweep", "--controller", f"paper,{NAME}", "--delays-ms", "0,200", "--duration", "3",
            "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert sorted((row["controller"], row["delay_ms"]) for row in rows) == [
        (NAME, 0.0), (NAME, 200.0), ("paper", 0.0), ("paper", 200.0)
    ]  # fmt: skip
    assert all(row["status"] == "ok" and row["stable"] is True for row in rows), rows
    cases = [{"controller": row["controller"], "delay_ms": row["delay_ms"], "duration_s": 3.0} for row in rows]
    for row, direct in zip(rows, engine_metrics(env, cases), strict=True):
        assert row["position_error_rms_m"] == pytest.approx(direct["position_error_rms_m"], rel=1e-12)
        assert row["force_error_rms_n"] == pytest.approx(direct["force_error_rms_n"], rel=1e-12)
        if row["controller"] == NAME:
            e_p, e_f = reference_loop(example.DampedPPParams(), row["delay_ms"], 3.0)
            assert row["position_error_rms_m"] == pytest.approx(e_p, rel=REFERENCE_RTOL)
            assert row["force_error_rms_n"] == pytest.approx(e_f, rel=REFERENCE_RTOL)
    # the figures made again here from results.json (`teleop report` on a copy: it needs no plugin), kept:
    # the results' points; the sweep's PNGs are these figures pixel for pixel
    from teleop.cli import main
    from tests.teleop.figures import SWEEP_PNG_SHAPE, assert_png, assert_same_png, assert_sweep_figures, capture

    again = tmp_path / "again"
    shutil.copytree(out, again, ignore=shutil.ignore_patterns("cases"))
    figures = capture(monkeypatch)
    assert main(["report", str(again)]) == 0
    capsys.readouterr()
    names = json.loads((out / "results.json").read_text())["parameters"]
    assert_sweep_figures(figures, rows, names[1:])
    for png in ("position_error_vs_delay.png", "force_error_vs_delay.png"):
        assert_png(out / png, SWEEP_PNG_SHAPE)
        assert_same_png(out / png, again / png)
    assert f"| {NAME} |" in (out / "results.md").read_text()


def test_controllers_lists_the_scheme(env, example):
    from teleop.cli import SUBCOMMANDS

    if "teleop.controllers_cmd" not in SUBCOMMANDS:
        pytest.skip("this tree has no `teleop controllers`")
    r = run(env, "controllers", timeout=60)
    assert r.returncode == 0, r.stderr
    scheme = example.SCHEME
    wire_id = zlib.crc32(NAME.encode())
    assert f"# {NAME}: {scheme.description} (wire id 0x{wire_id:08X})\n[controllers.{NAME}]\n" in r.stdout
    assert "not loaded" not in r.stdout
    r = run(env, "controllers", NAME, timeout=60)
    assert r.returncode == 0, r.stderr
    assert tomllib.loads(r.stdout) == {"controllers": {NAME: dataclasses.asdict(example.DampedPPParams())}}


def test_a_bad_gain_in_the_table_is_one_line_naming_it(env, tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text(f'controller = "{NAME}"\n[controllers.{NAME}]\nmaster_damping_nspm = -1.0\n')
    r = run(env, "simulate", "--config", str(config), "--out", str(tmp_path / "run"), timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        f"teleop simulate: error: --config: {config}: controllers.{NAME}.master_damping_nspm: must be > 0 and "
        "finite, got -1.0"
    ]


def test_the_guide_lists_the_example_files_as_they_are():
    """docs/own_controller.md shows pyproject.toml and damped_pp.py in full: a user who types them gets the example."""
    guide = (REPO / "docs" / "own_controller.md").read_text()
    for name, lang in (("pyproject.toml", "toml"), (f"{NAME}.py", "python")):
        listing = f"```{lang}\n{(EXAMPLE / name).read_text()}```\n"
        assert listing in guide, f"the guide's {name} is not the example's"
