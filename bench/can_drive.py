"""One emulated CiA 402 drive and its DriveClient at 1 kHz: SYNC-to-feedback latency, CPU, bus load.

inproc: drive and client in this process on `hil.can402.inproc` (the stations' default: the drive
answers in the sender's thread). virtual: the same on python-can's virtual bus (the drive behind a
Notifier thread). udp_multicast: the drive is
`python -m teleop.drive_cmd` in another process and the client runs in a child of this script,
both inside a fresh network namespace with only loopback (needs root; skipped otherwise).
Latency is from just before SYNC is sent to the last TPDO of the cycle received (client side); the
client waits up to 20 ms so that every cycle is measured, and `over_0_8ms` counts the cycles that a
station with the default feedback timeout (0.8 of the period) would have seen as late.
CPU is CPU time over wall time, in % of one core, for drive + client together.
Bus load is what the process image (SYNC, RPDO1, TPDO1, TPDO2, two heartbeats at 10 Hz) would put
on a classic CAN bus at 1 Mbit/s, with the frames' exact bit stuffing and the worst case.
Run: .venv/bin/python bench/can_drive.py [--seconds 5] [--interfaces virtual,udp_multicast]
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can

from hil.can402 import DriveClient, EmulatedDrive
from teleop.drive_cmd import build_axis

REPO = Path(__file__).resolve().parents[1]
UDP_GROUP = "239.74.163.2"
NODE = 5
FEEDBACK_TIMEOUT_S = 0.02


def _timerslack_1ns() -> None:
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK


def _proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _percentiles(values: list[float]) -> dict[str, float]:
    s = sorted(values)
    pick = lambda q: s[min(len(s) - 1, int(q * len(s)))]  # noqa: E731
    return {"p50_us": pick(0.5) * 1e6, "p99_us": pick(0.99) * 1e6, "max_us": s[-1] * 1e6}


def _loop(client: DriveClient, seconds: float, period_s: float = 1e-3) -> dict[str, object]:
    """Run the 1 kHz cycle on absolute deadlines; return latency, achieved rate, CPU of this process."""
    client.setup()
    latencies = []
    n = int(seconds / period_s)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    next_t = wall0
    for k in range(n):
        t0 = time.perf_counter()
        fb = client.sync()
        latencies.append(time.perf_counter() - t0)
        client.send_torque(5.0 if (k // 500) % 2 else -5.0)
        if not fb.complete:
            latencies[-1] = float("inf")
        next_t += period_s
        delay = next_t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        else:
            next_t = time.perf_counter()
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    client.shutdown()
    finite = [x for x in latencies if x != float("inf")]
    return {
        "cycles": n,
        "rate_hz": n / wall,
        "sync_to_feedback": {**_percentiles(finite), "over_0_8ms": sum(x > 0.8e-3 for x in latencies)},
        "missed_feedback": client.missed_feedback,
        "emcy": [f"0x{e.code:04X}" for e in client.emcys],
        "faults": client.fault_count,
        "client_cpu_s": cpu,
        "wall_s": wall,
    }


def bench_in_process(seconds: float, interface: str) -> dict[str, object]:
    axis = build_axis("slave")
    with EmulatedDrive("bench-can-drive", NODE, axis, interface=interface) as drive:
        bus = can.Bus(channel="bench-can-drive", interface=interface)
        try:
            r = _loop(DriveClient(bus, NODE, axis.scaling, feedback_timeout_s=FEEDBACK_TIMEOUT_S), seconds)
        finally:
            bus.shutdown()
        r["drive_malformed_frames"] = drive.node.malformed_frames
    r["cpu_percent_drive_plus_client"] = 100.0 * r.pop("client_cpu_s") / r["wall_s"]  # one process
    return r


def bench_floor(seconds: float) -> dict[str, object]:
    """The same four frames per cycle between a bare python-can echo (Notifier) and a bare loop:
    what python-can's virtual bus and two threads cost before any CANopen logic."""
    a = can.Bus(channel="bench-can-floor", interface="virtual")
    b = can.Bus(channel="bench-can-floor", interface="virtual")
    t1 = can.Message(arbitration_id=0x185, data=bytes(8), is_extended_id=False)
    t2 = can.Message(arbitration_id=0x285, data=bytes(8), is_extended_id=False)

    class Echo(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            if msg.arbitration_id == 0x080:
                b.send(t1)
                b.send(t2)

    notifier = can.Notifier(b, [Echo()], timeout=0.05)
    sync = can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)
    rpdo = can.Message(arbitration_id=0x205, data=bytes(4), is_extended_id=False)
    n = int(seconds * 1000)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    next_t = wall0
    for _ in range(n):
        a.send(rpdo)
        a.send(sync)
        a.recv(1.0)
        a.recv(1.0)
        next_t += 1e-3
        delay = next_t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    notifier.stop()
    a.shutdown()
    b.shutdown()
    return {"cpu_percent": 100.0 * cpu / wall}


def _median_run(fn, seconds: float, repeats: int) -> dict[str, object]:
    """Run repeats times; keep the run with the median CPU, and list every run's CPU."""
    runs = sorted((fn(seconds) for _ in range(repeats)), key=lambda r: r.get("cpu_percent_drive_plus_client", 0.0))
    best = runs[len(runs) // 2]
    best["cpu_percent_runs"] = [r.get("cpu_percent_drive_plus_client") for r in runs]
    return best


def bench_udp_inner(seconds: float) -> dict[str, object]:
    """Inside the namespace: start the drive process, run the client here, measure both."""
    bus = can.Bus(interface="udp_multicast", channel=UDP_GROUP)
    drive = subprocess.Popen(
        [sys.executable, "-m", "teleop.drive_cmd", "--side", "slave", "--interface", "udp_multicast",
         "--channel", UDP_GROUP, "--node-id", str(NODE)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert drive.stdout is not None and "ready" in drive.stdout.readline()
        drive_cpu0 = _proc_cpu_s(drive.pid)
        client = DriveClient(bus, NODE, build_axis("slave").scaling, feedback_timeout_s=FEEDBACK_TIMEOUT_S)
        r = _loop(client, seconds)
        r["drive_cpu_s"] = _proc_cpu_s(drive.pid) - drive_cpu0
    finally:
        drive.terminate()
        drive.communicate(timeout=20)
        bus.shutdown()
    r["cpu_percent_drive"] = 100.0 * r["drive_cpu_s"] / r["wall_s"]
    r["cpu_percent_client"] = 100.0 * r["client_cpu_s"] / r["wall_s"]
    r["cpu_percent_drive_plus_client"] = r["cpu_percent_drive"] + r["cpu_percent_client"]
    return r


def bench_udp(seconds: float) -> dict[str, object]:
    if os.geteuid() != 0:
        return {"skipped": "needs root to make a network namespace"}
    name = f"bench-can-{uuid.uuid4().hex[:8]}"
    if subprocess.run(["ip", "netns", "add", name], capture_output=True).returncode != 0:
        return {"skipped": "cannot make a network namespace"}
    try:
        subprocess.run(["ip", "-n", name, "link", "set", "lo", "up"], check=True)
        subprocess.run(["ip", "-n", name, "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
        run = subprocess.run(
            ["ip", "netns", "exec", name, sys.executable, __file__, "--inner-udp", "--seconds", str(seconds)],
            cwd=REPO, capture_output=True, text=True, timeout=seconds * 10 + 60,
        )  # fmt: skip
        if run.returncode != 0:
            return {"error": run.stderr.strip().splitlines()[-1:]}
        return json.loads(run.stdout)
    finally:
        subprocess.run(["ip", "netns", "delete", name], capture_output=True)


# ---- bus load ---------------------------------------------------------------------------------


def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bits(cob_id: int, data: bytes) -> int:
    """Bits on the wire of a classic base-format data frame, with its actual bit stuffing, plus IFS."""
    bits = [0] + [(cob_id >> i) & 1 for i in range(10, -1, -1)] + [0, 0, 0]
    bits += [(len(data) >> i) & 1 for i in range(3, -1, -1)]
    bits += [(byte >> i) & 1 for byte in data for i in range(7, -1, -1)]
    crc = _crc15(bits)
    bits += [(crc >> i) & 1 for i in range(14, -1, -1)]
    stuffed, run, last = 0, 0, None
    for b in bits:
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1  # the stuff bit starts the next run
    return len(bits) + stuffed + 13  # CRC delimiter, ACK slot + delimiter, EOF 7, IFS 3


def worst_bits(n: int) -> int:
    return 47 + 8 * n + (34 + 8 * n - 1) // 4


def bus_load(rate_hz: float = 1000.0, bitrate: float = 1e6) -> dict[str, object]:
    """Load of the 1 kHz CST image on a 1 Mbit/s bus, from frames captured in a real exchange."""
    axis = build_axis("slave")
    seen: list[can.Message] = []
    with EmulatedDrive("bench-can-load", NODE, axis, deterministic=True) as _:
        bus = can.Bus(channel="bench-can-load", interface="virtual")
        spy = can.Bus(channel="bench-can-load", interface="virtual")
        try:
            client = DriveClient(bus, NODE, axis.scaling, feedback_timeout_s=1.0)
            client.setup()
            while spy.recv(0.0) is not None:
                pass
            cycles = 1000
            for k in range(cycles):
                client.sync()
                client.send_torque(20.0 * ((k // 100) % 3 - 1))
            while (m := spy.recv(0.05)) is not None:
                seen.append(m)
        finally:
            bus.shutdown()
            spy.shutdown()
    image = {0x080: "SYNC", 0x200 + NODE: "RPDO1", 0x180 + NODE: "TPDO1", 0x280 + NODE: "TPDO2"}
    per_cycle = {}
    for cob, name in image.items():
        frames = [m for m in seen if m.arbitration_id == cob]
        bits = [frame_bits(cob, bytes(m.data)) for m in frames]
        per_cycle[name] = {
            "dlc": len(frames[0].data),
            "bits_mean": sum(bits) / len(bits),
            "bits_max": max(bits),
            "bits_worst_case": worst_bits(len(frames[0].data)),
        }
    heartbeat_bits = 2 * worst_bits(1) * 10.0 / rate_hz  # client + drive at 10 Hz, per cycle
    mean = sum(v["bits_mean"] for v in per_cycle.values()) + heartbeat_bits
    worst = sum(v["bits_worst_case"] for v in per_cycle.values()) + heartbeat_bits
    return {
        "frames_per_cycle": len(per_cycle),
        "frames": per_cycle,
        "bitrate": bitrate,
        "rate_hz": rate_hz,
        "load_percent_measured_stuffing": 100.0 * mean * rate_hz / bitrate,
        "load_percent_worst_case_stuffing": 100.0 * worst * rate_hz / bitrate,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="length of each 1 kHz run (s)")
    ap.add_argument("--interfaces", default="inproc,virtual,udp_multicast")
    ap.add_argument("--repeats", type=int, default=3, help="runs per interface (the median CPU run is shown)")
    ap.add_argument("--inner-udp", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    _timerslack_1ns()
    if args.inner_udp:
        print(json.dumps(bench_udp_inner(args.seconds)))
        return
    out: dict[str, object] = {"load_avg_1min_before": os.getloadavg()[0], "cpu_count": os.cpu_count()}
    for interface in args.interfaces.split(","):
        if interface == "udp_multicast":
            out[interface] = _median_run(bench_udp, args.seconds, args.repeats)
        else:
            out[interface] = _median_run(lambda s, i=interface: bench_in_process(s, i), args.seconds, args.repeats)
    out["python_can_virtual_floor"] = bench_floor(args.seconds)
    out["bus_load_1mbit"] = bus_load()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
