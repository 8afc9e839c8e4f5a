"""Raising a process's other threads to SCHED_FIFO and giving them their scheduling back."""

from __future__ import annotations

import os
import threading

import pytest

from hil.net.zenoh_session import open_session
from hil.runtime.scheduling import helper_priority, raise_other_threads, restore_threads
from tests.netem.helpers import free_port
from tests.scheduling import fifo_allowed


def _policy(tid: int) -> tuple[int, int]:
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority


@pytest.mark.skipif(not fifo_allowed(), reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_the_other_threads_are_raised_and_restored_the_caller_is_not() -> None:
    release = threading.Event()
    helper = threading.Thread(target=release.wait)
    helper.start()
    try:
        saved = raise_other_threads(3)
        try:
            assert _policy(helper.native_id) == (os.SCHED_FIFO, 3)
            assert _policy(threading.get_native_id()) == (os.SCHED_OTHER, 0)
            assert helper.native_id in [tid for tid, _, _ in saved]
        finally:
            restore_threads(saved)
        assert _policy(helper.native_id) == (os.SCHED_OTHER, 0)
    finally:
        release.set()
        helper.join()


@pytest.mark.skipif(not fifo_allowed(), reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_a_thread_that_ended_meanwhile_is_skipped_when_restoring() -> None:
    release = threading.Event()
    helper = threading.Thread(target=release.wait)
    helper.start()
    saved = raise_other_threads(3)
    release.set()
    helper.join()
    restore_threads(saved)  # the helper's id is gone: no error
    others = [(tid, (policy, param.sched_priority)) for tid, policy, param in saved if tid != helper.native_id]
    assert all(_policy(tid) == before for tid, before in others)



@pytest.mark.skipif(not fifo_allowed(), reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_zenohs_own_threads_are_raised_too() -> None:
    session = open_session(listen=[f"tcp/127.0.0.1:{free_port()}"])
    try:
        python_ids = {t.native_id for t in threading.enumerate()}
        saved = raise_other_threads(3)
        try:
            others = [tid for tid, _, _ in saved if tid not in python_ids]
            assert others, "no thread besides the Python ones was raised"
            assert all(_policy(tid) == (os.SCHED_FIFO, 3) for tid in others)
        finally:
            restore_threads(saved)
        assert all(_policy(tid) == (policy, param.sched_priority) for tid, policy, param in saved
                   if os.path.exists(f"/proc/self/task/{tid}"))  # fmt: skip
    finally:
        session.close()


def test_the_helpers_run_one_priority_below_at_least_1_and_not_at_all_without_sched_fifo():
    assert [helper_priority(p) for p in (0, 1, 2, 50, 99)] == [0, 1, 1, 49, 98]
