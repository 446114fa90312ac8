"""Visual odometry, scale and obstacles as a module of the simulated flight: it runs on the camera frames and the
vehicle's own pose estimate, its obstacles reach the pilot, the summary, the MCAP log (Foxglove 3D) and the
video carry it; ``eval-odometry``'s scoring runs on a short flight."""

import math

import numpy as np
import pytest

from trailnav import splits
from trailnav.flight.compute import LatencyConfig
from trailnav.flight.mcaplog import read_log
from trailnav.flight.odometry_eval import OdometryEvalConfig, run_odometry_eval
from trailnav.flight.simflight import FlightConfig, SimFlight
from trailnav.perception.awareness import AwarenessOutput

pytestmark = pytest.mark.slow

SEED = splits.world_seed("val", 91)


def test_odometry_in_a_flight(tmp_path):
    out = tmp_path / "f"
    cfg = FlightConfig(seed=SEED, trail="straight", distance_m=12.0, backend="oracle", odometry=True,
                       latency=LatencyConfig(odometry_ms=20.0), video=True, mcap=True)
    flight = SimFlight(cfg, out)
    flight.odometry_outputs = []
    s = flight.run()
    odo = s["odometry"]
    assert odo["frames"] > 200 and odo["tracking_pct"] > 50
    assert s["latency"]["odometry"] == "fixed 20 ms"
    assert s["modules"]["odometry"]["capture_to_delivery_ms"]["p50"] == pytest.approx(20.0, abs=1e-6)
    assert isinstance(s["obstacle_stops"], list)
    outs = flight.odometry_outputs
    assert outs and all(isinstance(o, AwarenessOutput) for o in outs)
    known = [o for o in outs if o.obstacles is not None]
    assert known, "the scale settles and obstacles are reported within a 12 m flight"
    assert all(o.similarity is not None and o.similarity.scale > 0 for o in known)
    # the online metric position follows the vehicle's own camera position (both metres, same frame)
    err = [np.linalg.norm(o.metric_position - o.vehicle_camera) for o in known if o.vehicle_camera is not None]
    assert np.median(err) < 1.0
    log = read_log(out / "flight.mcap")
    assert log["/obstacles"][0][0] == "trailnav.Obstacles"
    assert log["/odometry/camera"][0][0] == "foxglove.PoseInFrame"
    schema, _, cloud = log["/odometry/points"][0]
    assert schema == "foxglove.PointCloud" and cloud["point_stride"] == 12 and cloud["frame_id"] == "world"
    assert (out / "onboard.mp4").stat().st_size > 0


def test_eval_odometry_scores_a_short_trail(tmp_path):
    r = run_odometry_eval(OdometryEvalConfig(trails=1, first_seed=SEED, distance_m=12.0), tmp_path)
    t = r["trails"][str(SEED)]
    assert t["split"] == "val" and t["frames"] > 200
    assert t["ate_rmse_m"] is not None and math.isfinite(t["ate_rmse_m"])
    # how many points it scores depends on how many frames the odometry kept up with (a loaded CPU drops some)
    assert t["depth_points"] > 100 and 0 <= t["depth_within_25pct"] <= 1
    ob = t["obstacles"]
    assert ob["tp"] + ob["fp"] + ob["fn"] + ob["tn"] + ob["unknown"] == t["frames"]
    assert (tmp_path / "odometry.md").read_text().count("|") > 10 and (tmp_path / "scale.png").is_file()
    again = run_odometry_eval(OdometryEvalConfig(trails=1, first_seed=SEED, distance_m=12.0), tmp_path)
    assert again["trails"] == r["trails"]  # kept, not flown again (a flight's measured latency would differ)


def test_eval_odometry_refuses_training_worlds():
    from trailnav.errors import BadInputError

    with pytest.raises(BadInputError):
        OdometryEvalConfig(first_seed=splits.world_seed("train", 5)).validate()
