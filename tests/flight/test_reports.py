"""Flight artefacts written from scripted data read back: MCAP with the mcap reader, mp4 with a decoder."""

import base64
import math

import cv2
import numpy as np
import pytest

from trailnav.flight.mcaplog import McapLog, read_log
from trailnav.flight.plots import plot_disturbance, plot_top_down, trail_edges
from trailnav.flight.safety import Override
from trailnav.flight.trace import FlightTrace, summarize
from trailnav.flight.video import OnboardVideo, draw_overlay, read_video_frames
from trailnav.messages import CameraFrame, Setpoint, TrailEstimate, VehicleState


def test_mcap_log_reads_back_with_foxglove_schemas(tmp_path):
    log = McapLog(tmp_path / "f.mcap", image_every=2)
    img = np.zeros((36, 64, 3), np.uint8)
    img[:, :32] = (255, 0, 0)  # left half red (RGB)
    for k in range(4):
        t = k / 30
        log.log("/camera/image/compressed", CameraFrame(t=t, image=img))
        log.log("/trail/estimate", TrailEstimate(t=t, vo=(0.1, 0.8, 0.1), lo=(0.2, 0.6, 0.2)))
    log.log("/vehicle/state", VehicleState(t=0.05, position=np.array([1.0, 2.0, 3.0]), velocity=np.zeros(3),
                                           attitude=np.array([1.0, 0, 0, 0])))
    log.log("/pilot/setpoint", Setpoint(t=0.05, position=np.array([3.0, 2.0, 2.0]), yaw=0.5))
    log.log("/events", {"t": 0.06, "kind": "override_start", "reason": "left corridor"})
    log.log_path("/trail/centreline", 0.0, np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0]], float))
    log.close()
    msgs = read_log(tmp_path / "f.mcap")
    imgs = msgs["/camera/image/compressed"]
    assert len(imgs) == 2 and imgs[0][0] == "foxglove.CompressedImage" and imgs[1][1] == round(2 / 30 * 1e9)
    jpg = cv2.imdecode(np.frombuffer(base64.b64decode(imgs[0][2]["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert jpg.shape == (36, 64, 3) and jpg[18, 5, 2] > 200 and jpg[18, 60, 2] < 50  # BGR: red stays left
    assert [m[2]["vo"] for m in msgs["/trail/estimate"]][0] == [0.1, 0.8, 0.1]
    pose = msgs["/vehicle/state/pose"][0]
    assert pose[0] == "foxglove.PoseInFrame" and pose[2]["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 3.0}
    q = msgs["/pilot/setpoint/pose"][0][2]["pose"]["orientation"]
    assert q["z"] == pytest.approx(math.sin(0.25)) and q["w"] == pytest.approx(math.cos(0.25))
    assert msgs["/events"][0][2]["detail"]["reason"] == "left corridor"
    assert len(msgs["/trail/centreline"][0][2]["poses"]) == 3
    # the file's summary section (what `mcap info` and Foxglove read first) is complete and consistent
    from mcap.reader import make_reader

    with open(tmp_path / "f.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == sum(len(v) for v in msgs.values()) == log.messages
    assert {c.topic for c in summary.channels.values()} == set(msgs)
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}


@pytest.mark.parametrize("background", [False, True])
def test_video_writes_every_frame_and_decodes(tmp_path, background):
    v = OnboardVideo(tmp_path / "v.mp4", fps=15, min_width=64, background=background)
    est = TrailEstimate(t=0, vo=(0.7, 0.2, 0.1), lo=(0.1, 0.1, 0.8))
    for k in range(12):
        frame = np.full((36, 64, 3), 20 * k, np.uint8)
        v.add(draw_overlay(frame, est, turn_rad=0.2, overriding=k > 6, text=f"t={k}"))
    v.close()
    n, size = read_video_frames(tmp_path / "v.mp4")
    assert n == 12 and size == (64, 36) and v.frames == 12


@pytest.mark.parametrize("background", [False, True])
def test_a_failing_encoder_is_a_one_line_error(tmp_path, background):
    from trailnav.errors import TrailnavError

    v = OnboardVideo(tmp_path / "missing" / "v.mp4", fps=15, min_width=64, background=background)
    with pytest.raises(TrailnavError, match="the video encoder failed") as e:
        for _ in range(300):  # ffmpeg cannot open its output and exits: the pipe breaks
            v.add(np.zeros((36, 64, 3), np.uint8))
        v.close()
    assert "\n" not in str(e.value)


def test_overlay_draws_bars_in_proportion():
    frame = np.zeros((180, 320, 3), np.uint8)
    a = draw_overlay(frame, TrailEstimate(t=0, vo=(1.0, 0.0, 0.0), lo=(0.0, 0.0, 1.0)))
    b = draw_overlay(frame, TrailEstimate(t=0, vo=(0.0, 0.0, 1.0), lo=(1.0, 0.0, 0.0)))
    assert not np.array_equal(a, b) and frame.max() == 0  # the input is not modified


def test_summary_numbers_from_a_scripted_trace():
    tr = FlightTrace()
    for k in range(201):  # 10 s at 20 Hz, 1 m/s east, lateral 0.1..0.5 m
        t = k / 20
        tr.add(t, (t, 0.0, 2.0), 0.0, s=t, lateral=0.1 + 0.4 * (k == 100), yaw_error=0.0, overriding=False)
    ovs = [Override(start_t=2.0, end_t=3.0, reason="left corridor")]
    s = summarize(tr, ovs, 0.0, 10.0, collisions=1, realtime_factor=2.5)
    assert s["distance_m"] == pytest.approx(10.0) and s["path_length_m"] == pytest.approx(10.0)
    assert s["mean_speed_mps"] == pytest.approx(1.0) and s["autonomy_pct"] == pytest.approx(90.0)
    assert s["overrides"] == 1 and s["collisions"] == 1 and s["max_abs_lateral_m"] == pytest.approx(0.5)
    assert s["mean_abs_lateral_m"] == pytest.approx((200 * 0.1 + 0.5) / 201, abs=1e-4)


def test_plots_are_written(tmp_path):
    s = np.linspace(0, 50, 200)
    pts = np.stack([s, 3 * np.sin(s / 8)], axis=1)
    left, right = trail_edges(pts, 2.0)
    assert np.allclose(np.linalg.norm(left - right, axis=1), 2.0)
    assert left[0, 1] > right[0, 1]  # left of a trail heading east is north
    tr = FlightTrace()
    for k, (x, y) in enumerate(pts):
        tr.add(k * 0.1, (x, y + 0.3, 2), 0, s[k], 0.3, 0, overriding=50 < k < 60)
    p = plot_top_down(tmp_path / "top.png", pts, 2.0, tr.arrays(), title="t")
    assert cv2.imread(str(p)) is not None
    d = plot_disturbance(tmp_path / "d.png", [{"label": "a", "s": s, "lateral": np.sin(s)}] * 2, trail_width=2,
                         marks=[(10, "left"), (30, "right")])
    assert cv2.imread(str(d)).shape[0] > 100
