"""SerialWorker: calls run in order on one thread, nothing is dropped, errors reach the submitter."""

import threading
import time

import pytest

from trailnav.flight.background import SerialWorker


def test_runs_every_call_in_order_off_the_calling_thread():
    done, threads = [], set()
    w = SerialWorker(max_pending=2)  # a queue shorter than the work: submit blocks, nothing is dropped

    def job(k):
        time.sleep(0.002 if k % 3 == 0 else 0.0)
        done.append(k)
        threads.add(threading.current_thread().name)

    for k in range(40):
        w.submit(job, k)
    w.close()
    assert done == list(range(40))
    assert threads == {"writer"}


def test_an_error_is_raised_on_the_next_submit_or_on_close_and_later_calls_are_skipped():
    ran = []
    w = SerialWorker()

    def bad():
        raise ValueError("encoder gone")

    w.submit(bad)
    w.submit(ran.append, 1)  # queued before the failure is known: skipped
    with pytest.raises(ValueError, match="encoder gone"):
        w.close()
    assert ran == []

    w = SerialWorker()
    w.submit(bad)
    deadline = time.time() + 5
    with pytest.raises(ValueError):
        while time.time() < deadline:
            w.submit(ran.append, 2)
            time.sleep(0.01)
    assert ran == []
    with pytest.raises(ValueError):  # the error sticks: close raises it too
        w.close()
    with pytest.raises(RuntimeError, match="after close"):
        w.submit(ran.append, 3)
