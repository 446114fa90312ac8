"""Ctrl-C and SIGTERM during a simulated flight stop it between ticks, not inside MuJoCo, OpenVINO or the MCAP
writer: the flight then ends as any flight does (threads joined, MCAP and video closed, summary written) and the
caller raises ``errors.Interrupted``. A second Ctrl-C stops at once, as Python's default does."""

from __future__ import annotations

import contextlib
import signal
import threading


class StopRequest:
    def __init__(self):
        self.signal_number: int | None = None

    @property
    def name(self) -> str | None:
        return None if self.signal_number is None else signal.Signals(self.signal_number).name


@contextlib.contextmanager
def graceful_stop():
    """Yields a StopRequest whose ``signal_number`` is set by the first SIGINT / SIGTERM while inside; outside
    the main thread (where Python cannot take signals) it is never set and nothing is installed."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    # a signal the shell made the process ignore (a background job's Ctrl-C) stays ignored; one whose handler was
    # set outside Python (getsignal None) cannot be restored, so it is left alone
    previous = {s: h for s in (signal.SIGINT, signal.SIGTERM)
                if (h := signal.getsignal(s)) is not None and h is not signal.SIG_IGN}

    def handler(signum, frame):
        request.signal_number = signum
        for s, h in previous.items():  # a second signal acts at once
            signal.signal(s, h)

    for s in previous:
        signal.signal(s, handler)
    try:
        yield request
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
