"""`flight.interrupt.graceful_stop`: the first SIGINT / SIGTERM is a request, the second acts; an ignored
SIGINT (a background job's) stays ignored; the handlers before it come back after."""

import os
import signal

import pytest

from trailnav.flight.interrupt import graceful_stop


def test_the_first_signal_is_a_request_and_the_second_acts_as_before():
    before = signal.getsignal(signal.SIGTERM)
    with graceful_stop() as stop:
        assert stop.signal_number is None
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signal_number == signal.SIGTERM and stop.name == "SIGTERM"
        assert signal.getsignal(signal.SIGTERM) == before  # a second one would act at once
    assert signal.getsignal(signal.SIGTERM) == before


def test_an_ignored_sigint_stays_ignored():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with graceful_stop() as stop:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            assert stop.signal_number is None
    finally:
        signal.signal(signal.SIGINT, previous)


def test_pythons_ctrl_c_becomes_a_request_and_comes_back_after():
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal (CI may ignore SIGINT)
    try:
        with graceful_stop() as stop:
            os.kill(os.getpid(), signal.SIGINT)
            assert stop.signal_number == signal.SIGINT and stop.name == "SIGINT"
        with pytest.raises(KeyboardInterrupt):  # restored: Python's own Ctrl-C again
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the handler runs between bytecodes
                pass
    finally:
        signal.signal(signal.SIGINT, previous)
