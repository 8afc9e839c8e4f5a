"""The views of an offline run written by a second process: what it writes once ordered, and that it writes
nothing when cancelled, when its launcher is interrupted or killed; a failed write is an error."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import psutil
import pytest
import rerun.chunk as rrc

from hil.record.trace import read_trace
from teleop.engine import simulate
from teleop.scenario import Scenario
from teleop.simulate_cmd import write_data
from teleop.view_writer import ViewWriter, ViewWriterError, write_views
from tests.teleop.figures import RUN_FIGURES, assert_png_of_a_run_figure, assert_run_figures, capture
from tests.waiting import wait_for

VIEWS = ("recording.rrd", *RUN_FIGURES)


@pytest.fixture(scope="module")
def trace_file(tmp_path_factory):
    """The trace of a 1.5 s run."""
    out = tmp_path_factory.mktemp("run")
    write_data(simulate(Scenario(duration_s=1.5, delay_ms=100.0)), out)
    return out / "trace.arrows"


@pytest.fixture
def run_dir(tmp_path, trace_file):
    """A run directory holding that trace and no view yet."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "trace.arrows").write_bytes(trace_file.read_bytes())
    return out


def recorded(path, entity):
    """The scalars logged on `entity` in the recording at path."""
    values = []
    for chunk in rrc.RrdReader(str(path)).stream():
        if str(chunk.entity_path) == entity:
            values.extend(chunk.to_record_batch().column("Scalars:scalars").flatten().to_pylist())
    return np.asarray(values)


def gone(pid):
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def test_write_views_plots_and_records_the_trace(tmp_path, monkeypatch, trace_file):
    """What the writer process runs, in this process: each panel plots its columns, the recording holds them."""
    figures = capture(monkeypatch)
    trace = read_trace(trace_file)
    write_views(trace, tmp_path, "title")
    assert_run_figures(figures, trace)
    np.testing.assert_array_equal(recorded(tmp_path / "recording.rrd", "/slave/f_e"), trace["f_e"])


def test_the_writer_writes_the_views_of_the_trace_once_ordered(tmp_path, trace_file):
    out = tmp_path / "run"
    out.mkdir()
    with ViewWriter(out, "title") as views:  # started before the trace is there, as `teleop simulate` does
        (out / "trace.arrows").write_bytes(trace_file.read_bytes())
        views.finish()
    assert views.returncode == 0
    trace = read_trace(out / "trace.arrows")
    np.testing.assert_array_equal(recorded(out / "recording.rrd", "/master/x_m"), trace["x_m"])
    for name in RUN_FIGURES:
        assert_png_of_a_run_figure(out / name)


def test_without_plots_it_writes_the_recording_only(run_dir):
    with ViewWriter(run_dir, "title", plots=False) as views:
        views.finish()
    assert (run_dir / "recording.rrd").is_file()
    assert not list(run_dir.glob("*.png"))


def test_a_cancelled_writer_ends_and_writes_nothing(run_dir):
    with ViewWriter(run_dir, "title") as views:
        pass
    assert views.returncode is not None
    assert not any((run_dir / name).exists() for name in VIEWS)


def test_a_failed_write_is_an_error_with_its_reason(tmp_path, capfd):
    with ViewWriter(tmp_path, "title") as views, pytest.raises(ViewWriterError, match="exit code: 1"):
        views.finish()  # no trace.arrows in tmp_path
    err = capfd.readouterr().err
    assert "cannot write the views" in err and "trace.arrows" in err and "Traceback" not in err


LAUNCHER = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from teleop.view_writer import ViewWriter
    with ViewWriter(Path(sys.argv[1]), "title") as views:
        print(views.pid, flush=True)
        if sys.argv[2] == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        sys.stdin.readline()  # until interrupted
""")


@pytest.mark.parametrize("end", ["interrupt", "kill"])
def test_a_writer_whose_launcher_is_interrupted_or_killed_ends_and_writes_nothing(run_dir, end):
    """Ctrl-C at the terminal (SIGINT to the launcher's process group): the launcher cancels the writer, which
    has a session of its own; kill -9 of the launcher: the writer reads end of file and exits."""
    launcher = subprocess.Popen(
        [sys.executable, "-c", LAUNCHER, str(run_dir), end], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    pid = int(launcher.stdout.readline())
    assert os.getsid(pid) != os.getsid(launcher.pid)
    if end == "interrupt":
        os.killpg(launcher.pid, signal.SIGINT)
    _, err = launcher.communicate(timeout=60)
    assert launcher.returncode == (-signal.SIGKILL if end == "kill" else -signal.SIGINT), err
    wait_for(lambda: gone(pid), 60.0, "the writer ended")
    assert not any((run_dir / name).exists() for name in VIEWS)
