"""`teleop view RUN_DIR`: open a run's Rerun recording (or every case's, for a sweep) in the viewer.

The viewer is the `rerun` executable of the rerun-sdk package, next to this Python or on PATH.
`--print-command` prints the command instead of running it.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from hil.cli_errors import UsageError


def register(sub: Any) -> None:
    p = sub.add_parser("view", help="open a run's recording.rrd in the Rerun viewer")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run or sweep directory, or an .rrd file")
    p.add_argument("--print-command", action="store_true", help="print the viewer command instead of running it")
    p.set_defaults(run=run)


def rerun_executable() -> str:
    """The `rerun` viewer beside sys.executable (a virtualenv's bin/), else on PATH."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise UsageError("the Rerun viewer (`rerun`, from the rerun-sdk package) is not installed")
    return found


def recordings(target: Path) -> list[Path]:
    """The recordings to open: the file itself, RUN_DIR/recording.rrd, or a sweep's cases/*/recording.rrd."""
    if target.is_file() and target.suffix == ".rrd":
        return [target]
    if not target.is_dir():
        raise UsageError(f"{target}: no such run directory")
    if (target / "recording.rrd").is_file():
        return [target / "recording.rrd"]
    cases = sorted((target / "cases").glob("*/recording.rrd"))
    if cases:
        return cases
    hint = " (sim sweeps keep recordings with --keep-traces)" if (target / "results.json").exists() else ""
    raise UsageError(f"{target}: no recording.rrd{hint}")


def run(args: argparse.Namespace) -> int:
    command = [rerun_executable(), *map(str, recordings(Path(args.run_dir)))]
    if args.print_command:
        print(shlex.join(command))
        return 0
    return subprocess.run(command).returncode
