"""Perception modules in processes of their own (``control.isolated``): frames through shared memory, a hung
module killed and restarted, a crashing one restarted with back-off and declared crashed, real child processes."""

import os
import time

import numpy as np
from stand_ins import frame_stats_module

from trailnav.control.isolated import ProcessWorker
from trailnav.messages import CameraFrame


class Frames:
    """A 50 Hz camera whose every frame has all pixels equal to its sequence number (mod 256)."""

    def __init__(self, shape=(36, 64, 3)):
        self.shape, self.seq = shape, 0

    def wait_newer(self, seq, timeout=0.5):
        time.sleep(0.02)
        self.seq += 1
        return CameraFrame(t=time.monotonic(), image=np.full(self.shape, self.seq % 256, np.uint8), encoding="rgb8",
                           seq=self.seq)


class QuickRestarts(ProcessWorker):
    RESTART_BACKOFF_S = (0.05, 0.1)


def _wait(pred, timeout=60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return False


def test_frames_reach_the_child_through_shared_memory_with_the_state_taken_up_with_them():
    w = ProcessWorker("stats", frame_stats_module, Frames(), state_of=lambda: {"pose": 7})
    try:
        assert w.wait_ready(60.0)
        assert _wait(lambda: len(w.latencies_ms) >= 5)
        seq, mean, shape, state = w.latest
        assert mean == seq % 256 and shape == (36, 64, 3) and state == {"pose": 7}
        assert w.pid != os.getpid() and w.status() == "ok" and w.error is None and w.startup_times_s
    finally:
        w.close()
    assert w.status() == "stopped"


def test_a_hung_module_is_killed_and_restarted_and_works_again():
    w = QuickRestarts("stats", frame_stats_module, Frames(), hang_s=0.5)
    try:
        assert w.wait_ready(60.0)
        first_pid = w.pid
        w.inject_fault("hang")
        assert _wait(lambda: w.restarts == 1)
        n = len(w.latencies_ms)
        assert _wait(lambda: len(w.latencies_ms) > n + 3)  # results again, from a new process
        assert w.pid != first_pid and w.status() == "ok" and "hung" in w.error and "killed" in w.error
    finally:
        w.close()


def test_a_module_that_dies_at_every_start_is_declared_crashed_after_its_restarts():
    w = QuickRestarts("stats", frame_stats_module, Frames())
    try:
        assert w.wait_ready(60.0)
        w.inject_fault("crash-loop")
        assert _wait(lambda: w.status() == "crashed", 120.0)
        assert w.restarts == 2 and "crashed (exit code 3)" in w.error and "after 2 restarts" in w.error
    finally:
        w.close()
