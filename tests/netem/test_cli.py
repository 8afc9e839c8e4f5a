"""`netem` as a user runs it: one-line errors with exit code 2, the proxy process, set/stats, tc."""

from __future__ import annotations

import json
import signal
import socket
import threading
import time

import pytest

from netem.tc import kernel_has_netem
from tests.netem.helpers import TcpSink, free_port, netem, start_netem
from tests.waiting import wait_for


@pytest.mark.parametrize(
    "args, words",
    [
        (["proxy", "--listen", "tcp/127.0.0.1:1", "--upstream", "tcp/127.0.0.1:2", "--delay-ms", "-5"], ">= 0"),
        (["proxy", "--listen", "tcp/127.0.0.1:1", "--upstream", "tcp/127.0.0.1:2", "--delay-ms", "abc"],
         "not a number"),
        (["proxy", "--listen", "tcp/127.0.0.1", "--upstream", "tcp/127.0.0.1:2"], "cannot parse endpoint"),
        (["proxy", "--listen", "tcp/127.0.0.1:1", "--upstream", "tcp/127.0.0.1:2", "--schedule", "/nonexistent.json"],
         "cannot read schedule"),
        (["proxy", "--listen", "tcp/127.0.0.1:1", "--listen", "tcp/127.0.0.1:3", "--upstream", "tcp/127.0.0.1:2"],
         "one --upstream for each"),
        (["proxy", "--listen", "tcp/127.0.0.1:1", "--upstream", "udp/127.0.0.1:2"], "same protocol"),
        (["proxy", "--listen", "tcp/127.0.0.1:1", "--upstream", "tcp/127.0.0.1:2", "--loss-pct", "120"], "<= 100"),
        (["set", "--connect", "tcp/nohost", "--delay-ms", "5"], "cannot parse endpoint"),
        (["set", "--connect", "tcp/127.0.0.1:9", "--delay-ms", "-1"], ">= 0"),
        (["set", "--connect", "tcp/127.0.0.1:9"], "nothing to set"),
        (["tc", "--dev", "eth0", "--delay-ms", "abc"], "not a number"),
        (["bench", "--delays-ms", "1,x"], "comma-separated"),
        (["bench", "--mechanisms", "carrier-pigeon"], "unknown"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_user_mistakes_are_one_line_and_exit_2(args: list[str], words: str) -> None:
    done = netem(*args)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and words in done.stderr and "Traceback" not in done.stderr


def test_bad_schedule_content_is_one_line(tmp_path) -> None:
    bad = tmp_path / "s.json"
    bad.write_text('[{"at_s": 1, "delay_ms": "soon"}]')
    done = netem("proxy", "--listen", "tcp/127.0.0.1:1", "--upstream", "tcp/127.0.0.1:2", "--schedule", str(bad))
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "entry 0" in done.stderr


def test_tc_prints_exact_commands() -> None:
    done = netem("tc", "--dev", "veth1", "--delay-ms", "200", "--jitter-ms", "2", "--distribution", "pareto",
                 "--loss-pct", "0.5", "--duplicate-pct", "1")
    assert done.returncode == 0
    assert done.stdout.strip() == ("tc qdisc replace dev veth1 root netem delay 200ms 2ms distribution pareto "
                                   "loss 0.5% duplicate 1% limit 2580")


@pytest.mark.skipif(kernel_has_netem(), reason="this kernel has the netem qdisc")
@pytest.mark.parametrize("flag", ["--apply", "--clear"])
def test_tc_apply_without_kernel_netem_is_one_line_exit_2(flag: str) -> None:
    done = netem("tc", "--dev", "lo", "--delay-ms", "10", flag)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "no netem qdisc" in done.stderr


def test_set_without_a_listener_fails_in_one_line() -> None:
    done = netem("set", "--connect", f"tcp/127.0.0.1:{free_port()}", "--delay-ms", "5", "--timeout-s", "1")
    assert done.returncode == 2 and done.stderr.count("\n") == 1


def test_proxy_process_ready_set_stats_and_clean_exit(tmp_path) -> None:
    sink = TcpSink()
    port, control = free_port(), f"tcp/127.0.0.1:{free_port()}"
    ready_file = tmp_path / "ready"
    proc, ready = start_netem("proxy", "--listen", f"tcp/127.0.0.1:{port}", "--upstream",
                              f"tcp/127.0.0.1:{sink.port}", "--delay-ms", "300", "--control", control,
                              "--ready-file", str(ready_file))
    try:
        assert ready.startswith("netem proxy ready:") and "timeouts >= 11200 ms" in ready
        assert ready_file.read_text().strip() == ready
        with socket.create_connection(("127.0.0.1", port)) as c:
            c.sendall(b"a")
            sink.wait_bytes(1)
            done = netem("set", "--connect", control, "--delay-ms", "0", "--direction", "up")
            assert done.returncode == 0, done.stderr
            record = json.loads(done.stdout)
            assert record["directions"] == ["up"] and record["now"]["up"]["delay_ms"] == 0.0
            t0 = time.monotonic_ns()
            c.sendall(b"b")
            sink.wait_bytes(2)
            assert sink.chunks[-1][0] - t0 < 250_000_000  # the new delay is in force
            bad = netem("set", "--connect", control, "--direction", "sideways", "--delay-ms", "1")
            assert bad.returncode == 2 and "unknown direction" in bad.stderr
            stats = json.loads(netem("stats", "--connect", control).stdout)
            assert stats["directions"]["up"]["params"]["delay_ms"] == 0.0
            assert stats["directions"]["down"]["params"]["delay_ms"] == 300.0
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0
        final = json.loads(out.strip().splitlines()[-1])
        assert [c["source"] for c in final["changes"]] == ["control"]
        assert final["directions"]["up"]["applied_delay"]["max_ms"] >= 300.0  # the first byte was held
        assert "control set up" in err and "Z " in err  # logged with its UTC time
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        sink.close()


def test_proxy_schedule_file_changes_delay_while_running(tmp_path) -> None:
    schedule = tmp_path / "s.json"
    schedule.write_text(json.dumps([{"at_s": 0.2, "delay_ms": 5}, {"at_s": 0.4, "outage_s": 0.1, "direction": "up"}]))
    proc, ready = start_netem("proxy", "--listen", f"tcp/127.0.0.1:{free_port()}", "--upstream",
                              f"tcp/127.0.0.1:{free_port()}", "--delay-ms", "50", "--schedule", str(schedule))
    try:
        assert "ready" in ready
        # the proxy logs each change it applies (to stderr): wait for the schedule's last one
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")), daemon=True)
        reader.start()
        wait_for(lambda: any("schedule@0.4s set" in line for line in lines) or proc.poll() is not None, 60,
                 "the proxy applying the schedule's last change")  # fmt: skip
        rest: list[str] = []  # stdout read here too: communicate() would read the stderr `reader` reads
        writer = threading.Thread(target=lambda: rest.append(proc.stdout.read()), daemon=True)
        writer.start()
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
        writer.join(30)
        reader.join(30)
        out = rest[0]
        final = json.loads(out.strip().splitlines()[-1])
        assert proc.returncode == 0
        assert [c["source"] for c in final["changes"]] == ["schedule@0.2s", "schedule@0.4s"]
        assert final["directions"]["down"]["params"]["delay_ms"] == 5.0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
