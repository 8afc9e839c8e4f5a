"""The scenario tests again on the other interfaces: `inproc` (the stations' default: the drive answers
in the sender's thread) and `udp_multicast`, with the drive in another process, inside a network
namespace that has only loopback (python-can's udp_multicast sends on the default-route interface)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
SCENARIOS = [
    "test_can402_statemachine.py",
    "test_can402_sdo.py",
    "test_can402_pdo.py",
    "test_can402_sync.py",
    "test_can402_monitoring.py",
    "test_can402_malformed.py",
    "test_can402_client.py",
    "test_can402_host.py",
]

pytestmark = pytest.mark.skipif(
    os.environ.get("CAN402_TEST_INTERFACE", "virtual") != "virtual", reason="already inside an inner run"
)
IN_PROCESS_ONLY = {
    "test_real_time_drive_advances_by_elapsed_time_in_substeps",
    "test_optional_objects_a_drive_lacks_are_skipped",
    "test_deterministic_world_steps_are_exactly_the_period",
}


def _run_scenarios(interface: str, report: Path, prefix: list[str]) -> dict:
    """Run the scenario modules with CAN402_TEST_INTERFACE=interface; return counts and skipped names."""
    env = {**os.environ, "CAN402_TEST_INTERFACE": interface}
    cmd = [*prefix, sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={report}",
           *[str(HERE / s) for s in SCENARIOS]]  # fmt: skip
    run = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    suite = ET.parse(report).getroot().find("testsuite")
    assert suite is not None
    counts = {k: int(suite.get(k, "0")) for k in ("tests", "failures", "errors", "skipped")}
    assert counts["failures"] == counts["errors"] == 0
    skipped = {c.get("name", "") for c in suite.iter("testcase") if c.find("skipped") is not None}
    return {**counts, "skipped_names": skipped}


def test_scenarios_on_inproc(tmp_path: Path) -> None:
    r = _run_scenarios("inproc", tmp_path / "inproc.xml", [])
    assert r["skipped"] == 0 and r["tests"] >= 90, r


def test_scenarios_on_udp_multicast(netns: str, tmp_path: Path) -> None:
    r = _run_scenarios("udp_multicast", tmp_path / "udp.xml", ["ip", "netns", "exec", netns])
    assert r["skipped_names"] <= IN_PROCESS_ONLY, r
    assert r["tests"] - r["skipped"] >= 80, r


def test_teleop_drive_command_on_udp_multicast(netns: str) -> None:
    """`teleop drive` in one process, a DriveClient in another, both in the namespace."""
    client_code = (
        "import can, json\n"
        "from hil.can402 import DriveClient\n"
        "from hil.device.scaling import DriveScaling\n"
        "bus = can.Bus(interface='udp_multicast', channel='239.74.163.2')\n"
        # deadlines of seconds: this test is about the transport; a loaded machine stalls the client for more
        # than the default 0.1 s RPDO deadline (the drive then faults, as it should), see test_can402_monitoring
        "c = DriveClient(bus, 9, DriveScaling(rated_force_n=10.0), feedback_timeout_s=1.0,\n"
        "                rpdo_deadline_s=5.0, heartbeat_timeout_s=5.0)\n"
        "c.setup()\n"
        "fbs = []\n"
        "for k in range(300):\n"
        "    fbs.append(c.sync()); c.send_torque(2.0)\n"
        "c.shutdown()\n"
        "print(json.dumps({'x': fbs[-1].position_m, 'state': fbs[-1].state.name, 'missed': c.missed_feedback}))\n"
        "bus.shutdown()\n"
    )
    drive = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "teleop", "drive", "--side", "master",
         "--interface", "udp_multicast", "--node-id", "9"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert drive.stdout is not None
        assert "ready" in drive.stdout.readline()  # (printed once its bus is open)
        client = subprocess.run(["ip", "netns", "exec", netns, sys.executable, "-c", client_code],
                                cwd=REPO, capture_output=True, text=True, timeout=120)
        assert client.returncode == 0, client.stderr
        result = json.loads(client.stdout)
        assert result["state"] == "OPERATION_ENABLED" and result["x"] > 0.0
    finally:
        drive.send_signal(signal.SIGINT)
        out, err = drive.communicate(timeout=20)
    assert drive.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["state"] == "SWITCH_ON_DISABLED" and summary["malformed_frames"] == 0
