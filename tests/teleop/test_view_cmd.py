"""`teleop view RUN_DIR`: the viewer command it runs (checked with --print-command: no GUI in tests)."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

from teleop.cli import main


def teleop(*args):
    return subprocess.run([sys.executable, "-m", "teleop", *args], capture_output=True, text=True, timeout=120)


def test_view_opens_the_runs_recording_in_the_rerun_viewer(tmp_path):
    run = tmp_path / "run"
    assert main(["simulate", "--duration", "1.5", "--no-plots", "--out", str(run)]) == 0
    r = teleop("view", str(run), "--print-command")
    assert r.returncode == 0, r.stderr
    viewer, *paths = shlex.split(r.stdout.strip())
    assert viewer == str(Path(sys.executable).parent / "rerun")  # the rerun-sdk viewer of this environment
    assert paths == [str(run / "recording.rrd")]
    # the command is runnable: the viewer executable answers (its version, no window)
    assert subprocess.run([viewer, "--version"], capture_output=True, timeout=60).returncode == 0


def test_view_of_a_sweep_opens_every_case(tmp_path, capsys):
    sweep = tmp_path / "sw"
    assert main(["sweep", "--delays-ms", "0,100", "--duration", "1.5", "--workers", "1", "--no-plots", "--out",
                 str(sweep)]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["view", str(sweep), "--print-command"]) == 2  # no recordings without --keep-traces
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no recording.rrd (sim sweeps keep recordings with --keep-traces)" in err[0]
    assert main(["sweep", "--delays-ms", "0,100", "--duration", "1.5", "--workers", "1", "--no-plots",
                 "--keep-traces", "--out", str(tmp_path / "sw2")]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["view", str(tmp_path / "sw2"), "--print-command"]) == 0
    _, *paths = shlex.split(capsys.readouterr().out.strip())
    ids = sorted(row["case_id"] for row in json.loads((tmp_path / "sw2" / "results.json").read_text())["rows"])
    assert paths == [str(tmp_path / "sw2" / "cases" / i / "recording.rrd") for i in ids]


def test_missing_run_directory_or_recording(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for target, match in ((tmp_path / "missing", "no such run directory"), (tmp_path / "empty", "no recording.rrd")):
        assert main(["view", str(target), "--print-command"]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and match in lines[0] and lines[0].startswith("teleop view: error:"), lines


def test_missing_viewer(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "recording.rrd").write_bytes(b"")
    # a Python without rerun beside it and nothing on PATH: /usr/bin/env -i clears PATH for the child
    code = (
        "import sys; sys.executable = '/nonexistent/python'; from teleop.cli import main; "
        f"raise SystemExit(main(['view', {str(run)!r}]))"
    )
    r = subprocess.run(["/usr/bin/env", "-i", "PATH=/nonexistent", sys.executable, "-c", code],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2, r.stderr
    expected = "teleop view: error: the Rerun viewer (`rerun`, from the rerun-sdk package) is not installed"
    assert r.stderr.strip() == expected
