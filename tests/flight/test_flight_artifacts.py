"""A short rendered flight writes every artefact, and they read back (MCAP with the mcap reader, mp4 with a
decoder); the network path runs a real backend on rendered frames."""

import base64
import json

import cv2
import numpy as np
import pytest

pytest.importorskip("trailnav.sim.render")

from trailnav.flight.mcaplog import read_log  # noqa: E402
from trailnav.flight.simflight import FlightConfig, SimFlight  # noqa: E402
from trailnav.flight.compute import LatencyConfig  # noqa: E402
from trailnav.flight.video import read_video_frames  # noqa: E402


@pytest.fixture(scope="module")
def random_trailnet(tmp_path_factory):
    import torch

    from trailnav.deploy.weights import save_weights
    from trailnav.nets import build

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "trailnet-random.safetensors"
    save_weights(path, build("trailnet"), "trailnet", provenance={"source": "random init (test)"})
    return path


@pytest.mark.slow
def test_short_flight_writes_every_artefact_and_they_read_back(tmp_path, random_trailnet):
    cfg = FlightConfig(trail="straight", distance_m=4.0, end_margin_m=6.0, seed=900_201, backend="openvino-bf16",
                       model=str(random_trailnet), threads=1, camera_width=96, camera_height=54, video_fps=10.0,
                       mcap_image_every=3, max_time_s=40.0)
    f = SimFlight(cfg, tmp_path)
    summary = f.run()
    for name in ("summary.json", "run.json", "topdown.png", "onboard.mp4", "flight.mcap", "trace.csv",
                 "events.json"):
        assert (tmp_path / name).is_file(), name
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    for key in ("distance_m", "mean_speed_mps", "autonomy_pct", "overrides", "mean_abs_lateral_m",
                "max_abs_lateral_m", "collisions", "realtime_factor"):
        assert key in on_disk and on_disk[key] == summary[key]
    assert on_disk["backend"] == "openvino-bf16" and on_disk["model"].endswith("trailnet-random.safetensors")
    assert json.loads((tmp_path / "run.json").read_text())["seed"] == 900_201

    # mp4: as many frames as the video module wrote, at the enlarged size
    n, size = read_video_frames(tmp_path / "onboard.mp4")
    assert n == f.video.frames == summary["modules"]["video"]["ticks"] and n > 10
    assert size[0] >= 640 and size[0] / size[1] == pytest.approx(96 / 54, rel=0.02)

    # MCAP: frames (foxglove.CompressedImage), poses, predictions and setpoints, with increasing timestamps
    log = read_log(tmp_path / "flight.mcap")
    frames = log["/camera/image"]
    assert frames[0][0] == "foxglove.CompressedImage"
    assert len(frames) == -(-summary["modules"]["camera"]["ticks"] // 3)
    img = cv2.imdecode(np.frombuffer(base64.b64decode(frames[-1][2]["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (54, 96, 3)
    est = log["/trail/estimate"]
    # TrailNet takes the newest frame whenever it is free: one estimate per computed frame, the rest dropped
    tn = summary["modules"]["trailnet"]
    assert len(est) == tn["outputs"] and 0 < tn["outputs"] <= summary["modules"]["camera"]["ticks"]
    # (at most keep=4 frames waiting and one computing when the flight ends)
    assert tn["outputs"] + tn["dropped_inputs"] >= summary["modules"]["camera"]["ticks"] - 5
    # stamped with the capture time, logged when delivered (its compute time later)
    assert all(m[2]["timestamp"]["sec"] + m[2]["timestamp"]["nsec"] / 1e9 == pytest.approx(m[2]["frame_t"])
               for m in est)
    assert all(m[2]["frame_t"] < m[1] / 1e9 for m in est)
    assert summary["modules"]["trailnet"]["inference_ms"]["p50"] > 0
    assert all(abs(sum(m[2]["vo"]) - 1) < 1e-3 and abs(sum(m[2]["lo"]) - 1) < 1e-3 for m in est)
    assert log["/vehicle/state/pose"][0][0] == "foxglove.PoseInFrame"
    assert log["/pilot/setpoint"][0][0] == "trailnav.Setpoint"
    assert log["/trail/centreline"][0][0] == "foxglove.PosesInFrame"
    stamps = [m[1] for m in log["/pilot/setpoint"]]
    assert stamps == sorted(stamps) and len(stamps) == summary["modules"]["pilot"]["ticks"]
    # the trace the plot and summary come from
    header = (tmp_path / "trace.csv").read_text().splitlines()[0]
    assert header.startswith("t,x,y,z,yaw,s,lateral")


def test_missing_model_is_a_clear_error(tmp_path):
    from trailnav.errors import BadInputError

    with pytest.raises(BadInputError, match="no such model"):
        SimFlight(FlightConfig(model=str(tmp_path / "nope.safetensors"), backend="torch-fp32"), None)
    with pytest.raises(BadInputError, match="--trail"):
        SimFlight(FlightConfig(trail="spiral", backend="oracle"), None)


@pytest.mark.slow
def test_rendered_pipelined_flight_is_deterministic(random_trailnet):
    def once():
        cfg = FlightConfig(trail="zigzag", distance_m=2.0, end_margin_m=5.0, seed=900_202, backend="openvino-bf16", latency=LatencyConfig(trailnet_ms=40.0),
                           model=str(random_trailnet), threads=1, camera_width=96, camera_height=54,
                           video=False, mcap=False, max_time_s=30.0)
        f = SimFlight(cfg, None)
        s = f.run()
        return f.trace.rows, {k: v for k, v in s.items() if k not in ("realtime_factor", "wall_s", "modules")}
    rows1, s1 = once()
    rows2, s2 = once()
    assert rows1 == rows2 and s1 == s2
