"""One background thread that runs calls in the order they were submitted (the onboard video's encoding).

A flight's main thread is its critical path: while it waits in the renderer (which releases the GIL) a second
core is often idle, so work that only has to happen eventually, in order, goes here. The queue is bounded, so
a slow consumer slows the flight down instead of growing memory, and nothing submitted is dropped. An error
in a call is raised on the next ``submit`` or on ``close``; calls submitted after it are not run.
"""

from __future__ import annotations

import queue
import threading
from typing import Callable

_STOP = object()


class SerialWorker:
    def __init__(self, name: str = "writer", max_pending: int = 32) -> None:
        self._q: queue.Queue = queue.Queue(maxsize=max_pending)
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, fn: Callable, *args) -> None:
        if self._closed:
            raise RuntimeError("SerialWorker: submit after close")
        self._raise_pending()
        self._q.put((fn, args))

    def close(self) -> None:
        """Run everything still queued, stop the thread, and raise the first error any call raised."""
        if not self._closed:
            self._closed = True
            self._q.put(_STOP)
            self._thread.join()
        self._raise_pending()

    def _raise_pending(self) -> None:
        if self._error is not None:
            raise self._error

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is _STOP:
                return
            if self._error is not None:
                continue  # after a failure the rest is skipped; the error is raised to the submitter
            fn, args = item
            try:
                fn(*args)
            except BaseException as e:  # noqa: BLE001 - handed to the submitting thread
                self._error = e
