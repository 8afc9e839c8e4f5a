"""`teleop simulate` on the command line: outputs, and one-line errors with exit code 2."""

import argparse
import json
import os
import subprocess
import sys
from collections import Counter

import pytest
import rerun.chunk as rrc

from hil.record.trace import read_trace
from tests.teleop.figures import assert_png_of_a_run_figure


def teleop(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "teleop", *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_writes_trace_metrics_and_figures(tmp_path):
    out = tmp_path / "run"
    r = teleop("simulate", "--delay-ms", "100", "--duration", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "position error rms" in r.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "delay_ms", "duration_s", "control_rate_hz", "warmup_s", "position_error_rms_m", "position_error_max_m",
        "force_error_rms_n", "force_error_max_n", "stable", "master_control_effort_rms_n",
        "slave_control_effort_rms_n", "master_chattering_rms_n", "slave_chattering_rms_n",
    ):  # fmt: skip
        assert key in metrics
    assert metrics["delay_ms"] == 100.0 and metrics["stable"] is True
    trace = read_trace(out / "trace.arrows")
    assert trace["t"].size == 3000
    assert {"t", "x_m", "dx_m", "f_h", "x_s", "dx_s", "f_e", "u_m", "u_s", "s_m", "s_s", "e_p", "e_f"} <= set(trace)
    for png in ("positions_forces.png", "errors.png", "control.png"):
        assert_png_of_a_run_figure(out / png)
    rows = Counter()
    for chunk in rrc.RrdReader(str(out / "recording.rrd")).stream():
        rows[str(chunk.entity_path)] += chunk.num_rows
    assert rows["/master/x_m"] == rows["/slave/f_e"] == 3000, rows


def test_a_failed_view_writer_is_one_line_and_exit_1(tmp_path):
    """The views cannot be written (recording.rrd is a directory here): the data files are, and the command
    says so in one line."""
    out = tmp_path / "run"
    (out / "recording.rrd").mkdir(parents=True)
    r = teleop("simulate", "--duration", "1.5", "--out", str(out), "--no-plots")
    assert r.returncode == 1
    assert (out / "metrics.json").is_file() and (out / "trace.arrows").is_file()
    lines = r.stderr.strip().splitlines()  # the writer's reason, then the command's (between them, Rerun's log)
    assert "Traceback" not in r.stderr, r.stderr
    assert "cannot write the views" in lines[0] and "recording.rrd" in lines[0]
    assert lines[-1].startswith("teleop simulate: error: the recording and the figures were not written")


def test_no_plots_does_not_need_matplotlib(tmp_path):
    """--no-plots writes no figure and never imports matplotlib, in the command or its view writer: here
    `import matplotlib` raises ImportError."""
    shim = tmp_path / "shim" / "matplotlib"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text("raise ImportError('matplotlib is not installed here')\n")
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shim.parent), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-m", "teleop", "simulate", "--duration", "1.5", "--out", str(out),
                        "--no-plots"], capture_output=True, text=True, timeout=120, env=env)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (out / "metrics.json").is_file() and (out / "trace.arrows").is_file() and (out / "recording.rrd").is_file()
    assert not list(out.glob("*.png"))


def test_config_file_and_flags(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("delay_ms = 50\nrate_hz = 500\n[controllers.paper.slave.reaching]\nepsilon = 0.3\n")
    out = tmp_path / "run"
    r = teleop("simulate", "--config", str(cfg), "--duration", "2", "--out", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["delay_ms"] == 50 and m["control_rate_hz"] == 500
    written = json.loads((out / "scenario.json").read_text())
    assert written["controllers"]["paper"]["slave"]["reaching"]["epsilon"] == 0.3


def test_a_config_file_tunes_what_paper_sets_but_its_timing(tmp_path):
    """--paper's settings come before the config file's: the file's velocity_gain stays, the preset's other
    keys apply, and `paper = false` in the file does not undo the flag."""
    from teleop.simulate_cmd import PAPER_PRESET, scenario_from_args

    cfg = tmp_path / "c.toml"
    cfg.write_text("paper = false\n[controllers.paper.slave.discrete]\nvelocity_gain = 0.05\n")
    flags = dict(delay_ms=None, duration=None, rate=None, warmup=None, seed=None, controller=None)
    sc = scenario_from_args(argparse.Namespace(config=str(cfg), paper=True, **flags))
    slave = sc.params.slave.discrete
    assert sc.paper and slave.velocity_gain == 0.05
    assert slave.acceleration_lead == PAPER_PRESET["controllers.paper.slave.discrete.acceleration_lead"] != 0.5
    assert slave.delay_periods == 0 and sc.params.master.discrete.margin == 0.25


@pytest.mark.parametrize(
    ("args", "config", "match"),
    [
        (["--delay-ms", "abc"], None, "--delay-ms: not a number"),
        (["--delay-ms", "-5"], None, "--delay-ms: must be >= 0"),
        (["--duration", "0"], None, "--duration: must be > 0"),
        (["--rate", "nan"], None, "--rate: must be finite"),
        (["--seed", "x"], None, "--seed"),
        (["--bogus"], None, "unrecognized arguments"),
        (["--config", "/nonexistent/c.toml"], None, "cannot read config"),
        ([], "delay_ms = [", "not valid TOML"),
        ([], "wobble = 1", "wobble: unknown key"),
        ([], "[controllers.paper.slave]\ngamma = 3.0", "controllers.paper.slave.gamma"),
        ([], "[controllers.paper.master.mass_bounds]\nmin = 2.0\nmax = 1.0", "controllers.paper.master.mass_bounds"),
        ([], "operator = { kind = 'csv', path = '/nonexistent.csv' }", "cannot read force profile"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, config, match):
    if config is not None:
        cfg = tmp_path / "bad.toml"
        cfg.write_text(config)
        args = [*args, "--config", str(cfg)]
    r = teleop("simulate", *args, "--out", str(tmp_path / "run"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert match in lines[0] and "Traceback" not in r.stderr
