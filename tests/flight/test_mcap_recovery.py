"""A flight log whose writer is killed outright (SIGKILL, a crash, a power cut) keeps all but its last second,
and `trailnav log recover` turns it into a closed MCAP that the standard reader opens."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from trailnav.errors import BadInputError
from trailnav.flight.mcaplog import is_closed, log_info, read_log, recover_log

WRITER = r"""
import sys, time
from trailnav.flight.mcaplog import McapLog
log = McapLog(sys.argv[1], flush_every_s=0.2)
i = 0
while True:  # ~100 events a second until killed
    log.write("/events", "trailnav.Event", i * 0.01, {"timestamp": {"sec": 0, "nsec": 0}, "kind": "tick",
                                                      "detail": {"i": i}})
    if i == 150:
        print("ready", flush=True)
    i += 1
    time.sleep(0.01)
"""


def _killed_log(path):
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        proc.kill()
    return proc.returncode


def test_a_killed_writer_leaves_all_but_its_last_flush_and_recover_closes_it(tmp_path, capsys):
    path = tmp_path / "flight.mcap"
    assert _killed_log(path) == -signal.SIGKILL
    assert not is_closed(path)
    with pytest.raises(BadInputError, match="unfinished MCAP.*trailnav log recover"):
        read_log(path)
    partial = read_log(path, unfinished_ok=True)["/events"]
    n = len(partial)
    assert n >= 150  # written at least up to "ready" (flushed every 0.2 s; ~0.5 s more were running)
    assert [m[2]["detail"]["i"] for m in partial] == list(range(n))  # in order, none garbled, none missing

    from typer.testing import CliRunner

    from trailnav.cli import app

    res = CliRunner().invoke(app, ["log", "recover", str(path)])
    assert res.exit_code == 0, res.output
    fixed = tmp_path / "flight.recovered.mcap"
    assert f"wrote {fixed}: {n} messages on 1 topics" in res.output
    assert is_closed(fixed) and path.is_file()  # the original is kept

    from mcap.reader import make_reader

    with open(fixed, "rb") as f:  # the standard (seeking) reader: summary, statistics, every message
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == n
        assert [json.loads(m.data)["detail"]["i"] for _, _, m in reader.iter_messages()] == list(range(n))
    info = log_info(fixed)
    assert info["closed"] and info["topics"] == {"/events": {"schema": "trailnav.Event", "messages": n}}
    with pytest.raises(BadInputError, match="already a closed MCAP"):
        recover_log(fixed)


def test_damaged_tails_and_non_mcap_files_are_clear_errors_or_cut(tmp_path):
    from trailnav.flight.mcaplog import McapLog

    path = tmp_path / "f.mcap"
    log = McapLog(path, flush_every_s=0.0)  # a chunk per message
    for i in range(50):
        log.write("/events", "trailnav.Event", i, {"timestamp": {"sec": i, "nsec": 0}, "kind": "k", "detail": {}})
    log._w.flush()
    log._f.flush()
    whole = path.read_bytes()
    # a power cut can leave zeros (or anything) where the last chunk was being written
    path.write_bytes(whole + b"\x00" * 4096)
    assert len(read_log(path, unfinished_ok=True)["/events"]) == 50
    # a chunk cut in the middle: the messages before it survive, the cut one is dropped whole
    path.write_bytes(whole[:-40])
    assert len(read_log(path, unfinished_ok=True)["/events"]) == 49
    # a flipped byte inside the last chunk fails its CRC: that chunk is dropped, nothing garbled gets through
    bad = bytearray(whole)
    bad[-60] ^= 0xFF
    path.write_bytes(bytes(bad))
    assert 48 <= len(read_log(path, unfinished_ok=True)["/events"]) <= 49
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BadInputError, match="not an MCAP file"):
        log_info(tmp_path / "x.mcap")
    with pytest.raises(BadInputError, match="no such file"):
        recover_log(tmp_path / "missing.mcap")
    log._f.close()


@pytest.mark.slow
def test_a_simulated_flight_killed_outright_keeps_its_trace_and_its_log_to_the_last_second(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "trailnav", "fly", "--backend", "oracle", "--trail", "straight",
                             "--distance", "200", "--sim-camera", "160x90", "--out", str(out)],
                            env={**os.environ, "MUJOCO_GL": "egl"}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (out / "onboard.mp4").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        time.sleep(4.0)  # flying
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    log = out / "flight.mcap"
    assert not is_closed(log)
    info = recover_log(log)
    topics = info["topics"]
    for topic in ("/camera/image", "/trail/estimate", "/vehicle/state"):
        assert topics.get(topic, {}).get("messages", 0) > 0, topics
    assert info["duration_s"] > 1.0  # seconds of flight, not just the first chunk
    # the trace is written a line at a time: ground truth up to the kill, whole lines only
    lines = (out / "trace.csv").read_text().splitlines()
    assert lines[0].startswith("t,x,y,z,yaw") and len(lines) > 20
    assert all(len(line.split(",")) == len(lines[0].split(",")) for line in lines[1:])


def test_the_background_log_never_holds_many_frames_nor_hangs_the_flight_on_a_stuck_disk(tmp_path):
    import threading

    import numpy as np

    from trailnav.flight.mcaplog import BackgroundMcapLog
    from trailnav.messages import CameraFrame, TrailEstimate

    log = BackgroundMcapLog(tmp_path / "f.mcap", image_every=3, max_frames_queued=4)
    stuck = threading.Event()
    real_log = log._log.log
    log._log.log = lambda topic, msg: (stuck.wait(10), real_log(topic, msg))  # a disk that hangs
    frame = np.zeros((360, 640, 3), np.uint8)
    for i in range(300):
        log.log("/camera/image", CameraFrame(t=i / 30, image=frame, encoding="bgr8", seq=i))
        log.log("/trail/estimate", TrailEstimate.from_raw(i / 30, [0, 1, 0, 0, 1, 0]))
    # 100 frames pass the decimation; one is being written, 4 wait: the rest are dropped, not held
    assert log._frames_queued <= 4 and log.dropped >= 100 - 5
    t0 = time.monotonic()
    log.close(timeout_s=0.5)
    assert time.monotonic() - t0 < 2.0 and "writer stuck" in log.error
    stuck.set()


def test_the_background_log_writes_everything_it_was_given_in_time(tmp_path):
    import numpy as np

    from trailnav.flight.mcaplog import BackgroundMcapLog
    from trailnav.messages import CameraFrame, TrailEstimate

    log = BackgroundMcapLog(tmp_path / "f.mcap", image_every=3, time_offset_s=1_700_000_000.0)
    frame = np.zeros((720, 1280, 3), np.uint8)
    for i in range(30):
        log.log("/camera/image", CameraFrame(t=i / 30, image=frame, encoding="bgr8", seq=i))
        log.log("/trail/estimate", TrailEstimate.from_raw(i / 30, [0, 1, 0, 0, 1, 0]))
        time.sleep(0.005)
    log.close()
    assert log.error is None and log.dropped == 0
    msgs = read_log(tmp_path / "f.mcap")
    assert len(msgs["/camera/image"]) == 10 and len(msgs["/trail/estimate"]) == 30
    assert msgs["/trail/estimate"][0][1] == 1_700_000_000 * 10**9  # on the epoch clock given


def test_zeros_or_a_cut_inside_the_last_chunk_are_cut_not_a_traceback(tmp_path):
    """A power cut can leave zeros in the pages of the last chunk (LZ4 then fails before any CRC is checked) or
    cut a record's header: recover keeps what is whole and leaves no temporary file."""
    from trailnav.flight.mcaplog import McapLog

    path = tmp_path / "f.mcap"
    log = McapLog(path, flush_every_s=0.0)
    for i in range(40):
        log.write("/events", "trailnav.Event", i, {"timestamp": {"sec": i, "nsec": 0}, "kind": "k",
                                                   "detail": {"pad": "x" * 300}})
    log._w.flush()
    log._f.flush()
    whole = path.read_bytes()
    counts = set()
    for cut in range(len(whole) - 600, len(whole), 7):  # every few bytes through the last chunks
        for tail in (b"", b"\x00" * 300):
            damaged = bytearray(whole[:cut] + tail)
            path.write_bytes(bytes(damaged))
            info = recover_log(path)
            counts.add(info["messages"])
            assert 35 <= info["messages"] <= 40
    zeroed = bytearray(whole)
    zeroed[-200:-20] = b"\x00" * 180  # zeros inside the last chunk's compressed records
    path.write_bytes(bytes(zeroed))
    assert 38 <= recover_log(path)["messages"] <= 39
    assert not list(tmp_path.glob("*.tmp")) and len(counts) > 1
    log._f.close()


def test_a_full_disk_stops_the_per_tick_log_not_the_flight(tmp_path):
    import numpy as np

    from trailnav.control.bench import NullVehicle
    from trailnav.control.live import SyntheticFrames, fly_live
    from trailnav.messages import TrailEstimate

    class Straight:
        def predict(self, image, encoding="rgb8", t=0.0):
            return TrailEstimate.from_raw(t, [0, 1, 0, 0, 1, 0])

    import threading

    stop = threading.Event()
    threading.Timer(1.0, stop.set).start()  # the flight's end, a second in: every tick before it writes a line
    res = fly_live(NullVehicle(), SyntheticFrames(np.zeros((36, 64, 3), np.uint8)), Straight(), duration_s=60,
                   land_at_end=False, log_path="/dev/full", mcap_path="/dev/full", stop=stop)
    assert 1.0 <= res.seconds < 10 and res.estimates > 5  # flew on to its end
