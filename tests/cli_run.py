"""Running a command's main(argv) in-process as a user would run it, and checking a one-line error."""

from __future__ import annotations

import contextlib
import io
import os
import signal
from collections.abc import Callable

# a case that does not fail (a missing check) must not hang the suite
WATCHDOG_S = float(os.environ.get("CLI_WATCHDOG_S", 60))


class _Watchdog(Exception):
    pass


def run_in_process(main: Callable[[list[str]], int | None], argv: list[str]) -> tuple[int, str]:
    """Run the command's main(argv); return (exit code, stderr). Signal handlers are restored."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGALRM)}

    def on_alarm(*_: object) -> None:
        raise _Watchdog

    err = io.StringIO()
    signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, WATCHDOG_S)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code
            except _Watchdog:
                code = f"still running after {WATCHDOG_S:g} s"
            except Exception as exc:  # a crash: reported as the case's failure, with what escaped
                code = f"raised {type(exc).__name__}: {exc}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        for s, h in handlers.items():
            signal.signal(s, h)
    return code, err.getvalue()


def check_one_line(code: object, stderr: str, names: list[str]) -> None:
    """Exit code 2, one line on stderr, naming one of `names`."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert "Traceback" not in stderr, stderr
    assert code == 2, f"exit code {code!r}, stderr:\n{stderr}"
    assert len(lines) == 1, f"{len(lines)} lines on stderr:\n{stderr}"
    assert any(n in lines[0] for n in names), f"the error does not name {' or '.join(names)}: {lines[0]}"
