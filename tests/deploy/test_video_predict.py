"""`trailnav predict-video`: TrailNet and the steering formula on every frame of a real mp4."""

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import imageio.v2 as iio
import numpy as np
import pytest

from trailnav.control.steering import SteeringConfig, turn_angle
from trailnav.deploy.backends import Backend, create_backend
from trailnav.deploy.video_predict import predict_video, read_predictions
from trailnav.errors import BadInputError
from trailnav.flight.video import read_video_frames
from trailnav.messages import TrailEstimate

from shared_data import shared_path

ORDER = ("tran_l.jpg", "tran_l.jpg", "tran_l.jpg", "tran_r.jpg", "tran_r.jpg", "tran_r.jpg", "rot_c.jpg")


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    """Seven frames of real trail photos as an H.264 mp4 at 5 fps (frame 3 onwards: the other side)."""
    real = shared_path("realdata/redtail_tests", *sorted(set(ORDER)))
    path = tmp_path_factory.mktemp("video") / "walk.mp4"
    w = iio.get_writer(str(path), fps=5, macro_block_size=1, quality=9)
    for name in ORDER:
        w.append_data(cv2.resize(cv2.imread(str(real / name))[..., ::-1], (640, 360), interpolation=cv2.INTER_AREA))
    w.close()
    return path


def _decoded(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            return frames
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


@pytest.mark.slow
def test_every_frame_is_predicted_steered_and_drawn(footage, tmp_path):
    be = create_backend("torch-fp32")  # the shipped model, mirror-averaged as it asks
    summary = predict_video(be, footage, tmp_path / "out", progress=False)
    rows = read_predictions(tmp_path / "out" / "predictions.csv")
    frames = _decoded(footage)
    assert [r["frame"] for r in rows] == list(range(len(ORDER))) == list(range(len(frames)))
    assert [r["time_s"] for r in rows] == pytest.approx([i / 5 for i in range(len(ORDER))])
    for r, rgb in zip(rows, frames):  # the CSV holds what the backend says of each decoded frame
        raw = be.predict(rgb, "rgb8").raw
        got = [r[k] for k in ("vo_left", "vo_centre", "vo_right", "lo_left", "lo_centre", "lo_right")]
        assert got == pytest.approx(raw, abs=1e-5)
        est = TrailEstimate.from_raw(0.0, got)
        assert r["turn_deg"] == pytest.approx(math.degrees(turn_angle(est, SteeringConfig())), abs=2e-3)
    # what it means: shifted left of the trail -> lateral "left" and a turn to the right (negative), and back
    lo_wins = [int(np.argmax([r["lo_left"], r["lo_centre"], r["lo_right"]])) for r in rows]
    assert lo_wins[:3] == [0, 0, 0] and lo_wins[3:6] == [2, 2, 2]
    assert all(r["turn_deg"] < 0 for r in rows[:3]) and all(r["turn_deg"] > 0 for r in rows[3:6])
    assert read_video_frames(tmp_path / "out" / "overlay.mp4") == (len(ORDER), (640, 360))
    assert cv2.imread(str(tmp_path / "out" / "timeline.png")) is not None
    assert summary["frames_predicted"] == len(ORDER) and summary["frames_unusable"] == 0
    assert (summary["backend"], summary["mirror_average"]) == ("torch-fp32", True)  # a name, not a repr
    assert summary["winning_class_share"]["lo"]["left"] == pytest.approx(lo_wins.count(0) / len(ORDER), abs=1e-4)
    assert json.loads((tmp_path / "out" / "summary.json").read_text()) == summary
    assert summary["files"] == ["predictions.csv", "overlay.mp4", "timeline.png", "summary.json"]
    # a rerun into the same folder without the overlay leaves no earlier overlay behind to mislead
    again = predict_video(be, footage, tmp_path / "out", max_frames=1, overlay=False, progress=False)
    assert again["files"] == ["predictions.csv", "timeline.png", "summary.json"]  # one frame: a timeline of a point
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["predictions.csv", "summary.json", "timeline.png"]
    assert "warning" not in again  # --max-frames stopped it, not a damaged end


@pytest.mark.slow
def test_a_video_that_ends_before_the_frames_it_declares_is_a_warning(tmp_path):
    video = tmp_path / "walk.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (320, 180))
    rng = np.random.default_rng(0)
    for _ in range(40):
        w.write(rng.integers(0, 255, (180, 320, 3), np.uint8))
    w.release()
    cut = tmp_path / "cut.avi"  # a card pulled mid-recording: the header says 40 frames, the data holds fewer
    cut.write_bytes(video.read_bytes()[:video.stat().st_size * 4 // 10])
    r = subprocess.run([sys.executable, "-m", "trailnav", "predict-video", str(cut), "--out", str(tmp_path / "o"),
                        "--backend", "torch-fp32", "--no-overlay"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-1000:]
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["video_frames_said"] == 40 and summary["frames_predicted"] < 30
    assert summary["warning"].startswith(f"decoded {summary['frames_predicted']} of the 40 frames")
    assert f"warning: {cut}: decoded" in r.stderr


def test_an_orientation_only_network_reports_no_lateral_answer(footage, tmp_path):
    from trailnav import nets
    from trailnav.deploy.weights import save_weights

    w = save_weights(tmp_path / "g.safetensors", nets.build("giusti", seed=0), "giusti", provenance={"test": 1})
    summary = predict_video(create_backend("torch-fp32", w), footage, tmp_path / "g", progress=False)
    assert summary["winning_class_share"]["lo"] is None
    assert sum(summary["winning_class_share"]["vo"].values()) == pytest.approx(1.0, abs=1e-3)


class _SometimesNaN(Backend):
    """A network whose output goes NaN on odd frames (what a broken accelerator or weights could give)."""

    name = "test-nan"

    def __init__(self):
        super().__init__(None, {"arch": "trailnet"}, None)
        self.calls = 0

    def infer(self, batch):
        self.calls += 1
        p = np.full((1, 6), 1 / 3, np.float32)
        return p * np.nan if self.calls % 2 == 0 else p


def test_unusable_predictions_hover_and_the_run_goes_on(footage, tmp_path):
    summary = predict_video(_SometimesNaN(), footage, tmp_path / "o", every=2, progress=False)
    rows = read_predictions(tmp_path / "o" / "predictions.csv")
    assert [r["frame"] for r in rows] == [0, 2, 4, 6]
    assert [math.isnan(r["turn_deg"]) for r in rows] == [False, True, False, True]
    assert summary["frames_unusable"] == 2 and summary["frames_predicted"] == 4
    assert read_video_frames(tmp_path / "o" / "overlay.mp4")[0] == 4  # the hover frames are in the video too


@pytest.mark.slow
def test_bad_videos_and_options_are_one_line_errors(footage, tmp_path):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 4000)
    r = subprocess.run([sys.executable, "-m", "trailnav", "predict-video", str(bad), "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].startswith(f"error: {bad}: cannot open as a video")
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr  # FFmpeg's own complaint is not printed before it
    assert not (tmp_path / "x").exists()
    r = subprocess.run([sys.executable, "-m", "trailnav", "predict-video", str(footage), "--out", str(tmp_path / "z"),
                        "--every", "0", "--backend", "openvino-int8", "--calib", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)  # before any calibration or network load
    assert r.returncode == 1 and r.stderr.strip().splitlines()[-1] == "error: --every must be >= 1, got 0"
    be = _SometimesNaN()
    with pytest.raises(BadInputError, match="--every must be >= 1"):
        predict_video(be, footage, tmp_path / "y", every=0, progress=False)
    run = tmp_path / "run"  # a training run folder: its summary.json is not ours to replace
    run.mkdir()
    (run / "summary.json").write_text('{"global_step": 12}')
    with pytest.raises(BadInputError, match="holds a summary.json of another command"):
        predict_video(be, footage, run, progress=False)
    assert (run / "summary.json").read_text() == '{"global_step": 12}'
    (tmp_path / "f").write_text("x")
    with pytest.raises(BadInputError, match="is a file; --out names a folder"):
        predict_video(be, footage, tmp_path / "f", progress=False)
    # a file OpenCV opens but cannot decode (a text file named .jpg): an error, and no empty outputs left behind
    junk = tmp_path / "junk.jpg"
    junk.write_text("garbage\n")
    with pytest.raises(BadInputError, match="no frame could be decoded"):
        predict_video(be, junk, tmp_path / "j", progress=False)
    assert not (tmp_path / "j").exists()
