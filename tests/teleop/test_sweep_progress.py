"""The sweep's progress bar: one updating line on a terminal, periodic lines otherwise, time left."""

from __future__ import annotations

import io
import re
import threading
import time

from teleop.progress import Progress, format_duration


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_one_line_is_rewritten_in_place():
    out = Terminal()
    p = Progress(4, "teleop sweep (sim)", stream=out)
    p.advance("delay_ms=0: ok")
    p.advance("delay_ms=100: ok")
    text = out.getvalue()
    assert text.count("\r\x1b[2K") == 2 and "\n" not in text
    last = text.split("\r\x1b[2K")[-1]
    expected = r"teleop sweep \(sim\) \[#{12}\.{12}\] 2/4, \d+ s elapsed, ~\d+ s left \(delay_ms=100: ok\)"
    assert re.fullmatch(expected, last), last
    p.advance()
    p.advance()
    assert re.search(r"4/4, \d+ s elapsed, done\n$", out.getvalue())


def test_elsewhere_lines_are_periodic_and_the_last_always_shows():
    out = io.StringIO()
    p = Progress(3, "sweep", stream=out, every_s=3600)
    for _ in range(3):
        p.advance()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("sweep [########................] 1/3")
    assert re.search(r"3/3, \d+ s elapsed, done$", lines[1])


def test_ticking_keeps_the_line_moving_while_an_item_runs():
    out = Terminal()
    p = Progress(2, "sweep", stream=out)
    with p.ticking(0.01):
        deadline = time.monotonic() + 30
        while out.getvalue().count("\r") < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        p.advance("first")
    assert out.getvalue().count("\r") >= 3
    assert re.search(r"0/2, \d+ s elapsed, estimating", out.getvalue())
    # the ticker stops at the end of the block: its thread is gone (joined), nothing else writes the line
    assert not [t for t in threading.enumerate() if t.name == "progress"]


def test_durations():
    assert [format_duration(s) for s in (4.4, 65, 3725)] == ["4 s", "1 min 05 s", "1 h 02 min"]
