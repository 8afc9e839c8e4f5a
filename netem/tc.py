"""`tc qdisc ... netem` commands for hosts whose kernel has the netem qdisc.

netem acts on an interface's egress only: apply it on each host's interface towards the peer (one
direction each). Jitter conventions differ: ours is a standard deviation, netem's uniform jitter is
a half-width (we pass sqrt(3) x sigma); netem's pareto table is its own (not our shifted Pareto).
"""

from __future__ import annotations

import math
import os
import platform
import shlex
import shutil
import subprocess
from pathlib import Path

from hil.cli_errors import UsageError
from netem.model import LinkParams


def _fmt(value: float) -> str:
    return f"{value:.6g}"


def netem_args(params: LinkParams, max_rate_pps: float) -> list[str]:
    """The `netem ...` part of a qdisc command for one direction."""
    args = ["netem", "delay", f"{_fmt(params.delay_ms)}ms"]
    if params.jitter_ms:
        if params.distribution == "uniform":
            args.append(f"{_fmt(params.jitter_ms * math.sqrt(3.0))}ms")
        else:
            args += [f"{_fmt(params.jitter_ms)}ms", "distribution", params.distribution]
    if params.loss_pct:
        args += ["loss", f"{_fmt(params.loss_pct)}%"]
    if params.duplicate_pct:
        args += ["duplicate", f"{_fmt(params.duplicate_pct)}%"]
    held = max_rate_pps * (params.delay_ms + 4 * params.jitter_ms + 50.0) / 1e3
    if held > 2**32 - 1:  # the qdisc's packet limit is a u32
        raise UsageError(f"--max-rate-pps {max_rate_pps:g}: {held:.3g} packets in flight, more than a qdisc holds")
    args += ["limit", str(max(1000, math.ceil(held)))]
    return args


def apply_commands(dev: str, params: LinkParams, max_rate_pps: float = 10_000.0) -> list[list[str]]:
    return [["tc", "qdisc", "replace", "dev", dev, "root", *netem_args(params, max_rate_pps)]]


def clear_commands(dev: str) -> list[list[str]]:
    return [["tc", "qdisc", "del", "dev", dev, "root"]]


def kernel_has_netem(root: Path = Path("/")) -> bool:
    """Whether sch_netem is loaded, built in, or installed as a loadable module for this kernel."""
    if (root / "sys/module/sch_netem").exists():
        return True
    modules = root / "lib/modules" / platform.release()
    builtin = modules / "modules.builtin"
    if builtin.is_file() and "sch_netem.ko" in builtin.read_text(errors="replace"):
        return True
    return modules.is_dir() and any(modules.rglob("sch_netem.ko*"))


def run(commands: list[list[str]]) -> None:
    """Run tc commands (root, a kernel with netem); UsageError in one line if that cannot be done."""
    if not kernel_has_netem():
        raise UsageError("this kernel has no netem qdisc (sch_netem); use `netem proxy` or the playout buffer")
    if shutil.which("tc") is None:
        raise UsageError("`tc` not found (install iproute2)")
    if os.geteuid() != 0:
        raise UsageError("tc qdisc changes need root")
    for cmd in commands:
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["failed"])[0]
            raise UsageError(f"{shlex.join(cmd)}: {first}")
