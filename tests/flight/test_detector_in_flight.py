"""The object detector as a module of the simulated flight (flight.detection): at its own rate, its detections
delivered after their compute time and stamped with their frame's time, the pilot's object stop, the events,
the onboard video and the MCAP log (foxglove.ImageAnnotations on the camera's frames).

Two real yolo-small networks stand in for a trained detector: one whose head sees a person, 0.39 of the frame
tall, in every cell whatever the image, and one that sees nothing."""

import json

import pytest
from stand_ins import fixed_detector

from trailnav import nets
from trailnav.deploy.weights import save_weights
from trailnav.errors import BadInputError
from trailnav.flight.compute import LatencyConfig
from trailnav.flight.mcaplog import read_log
from trailnav.flight.simflight import FlightConfig, SimFlight

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def detectors(tmp_path_factory):
    root = tmp_path_factory.mktemp("detectors")
    return {"person": fixed_detector(root / "person.safetensors", True),
            "nothing": fixed_detector(root / "nothing.safetensors", False),
            "trail": save_weights(root / "giusti.safetensors", nets.build("giusti", seed=0), "giusti",
                                  provenance={})}


def _cfg(detector, **kw):
    return FlightConfig(trail="straight", distance_m=8.0, backend="oracle", detector=str(detector),
                        detector_backend="torch-fp32", latency=LatencyConfig(detector_ms=50.0), stuck_s=6.0,
                        **kw)


def test_a_person_ahead_stops_the_flight_and_is_logged_and_drawn(detectors, tmp_path):
    out = tmp_path / "f"
    s = SimFlight(_cfg(detectors["person"], video=True, mcap=True), out).run()
    assert s["detector"] == str(detectors["person"]) and s["detector_backend"] == "torch-fp32"
    det = s["modules"]["detector"]
    assert det["outputs"] > 10 and det["capture_to_delivery_ms"]["p50"] == pytest.approx(50.0, abs=1e-6)
    assert s["latency"]["detector"] == "fixed 50 ms"
    assert s["object_stop_min_prob"] == 0.2  # its weights name no threshold: redtail's
    # the pilot's object stop: at the first detection after take-off, and the flight never gets far
    assert s["object_stops"] and s["object_stops"][0]["reason"].startswith("person ahead")
    assert s["object_stops"][0]["boxes"][0]["name"] == "person"
    assert not s["completed"] and s["distance_m"] < 2.0
    events = json.loads((out / "events.json").read_text())
    assert "object_stop" in [e["kind"] for e in events]
    log = read_log(out / "flight.mcap")
    dets = log["/detections"]
    notes = log["/detections/annotations"]
    assert dets and len(notes) == len(dets)
    schema, log_ns, first = dets[0]
    assert schema == "trailnav.Detections" and first["boxes"][0]["name"] == "person"
    # logged when delivered, stamped with its frame's capture time (what Foxglove matches the image by)
    stamp_ns = first["timestamp"]["sec"] * 10**9 + first["timestamp"]["nsec"]
    assert log_ns - stamp_ns == pytest.approx(50e6, abs=1e3)
    schema, _, ann = notes[0]
    assert schema == "foxglove.ImageAnnotations" and ann["points"][0]["type"] == 2
    assert len(ann["points"][0]["points"]) == 4 and ann["texts"][0]["text"].startswith("person")
    assert (out / "onboard.mp4").stat().st_size > 0


def test_the_stop_threshold_is_the_detectors_own_unless_given(detectors):
    from trailnav.flight.detection import detector_path, stop_threshold

    assert stop_threshold(detector_path("auto")) == 0.5  # chosen on validation flights, in the shipped file
    assert stop_threshold(detectors["person"]) == 0.2 and stop_threshold(None) == 0.2  # none recorded: redtail's
    assert stop_threshold(detector_path("auto"), 0.3) == 0.3  # --set object_stop_min_prob=0.3
    with pytest.raises(BadInputError, match="object_stop_min_prob must be in"):
        FlightConfig(object_stop_min_prob=1.5).validate()


def test_a_detector_that_sees_nothing_leaves_the_flight_alone(detectors):
    s = SimFlight(_cfg(detectors["nothing"], video=False, mcap=False)).run()
    assert s["completed"] and s["object_stops"] == []
    assert s["modules"]["detector"]["outputs"] > 10


def test_no_detector_and_a_wrong_file(detectors):
    s = SimFlight(_cfg("none", video=False, mcap=False, max_time_s=3.0)).run()
    assert s["detector"] == "none (switched off)" and "detector" not in s["modules"]
    with pytest.raises(BadInputError, match="trail network"):
        SimFlight(_cfg(detectors["trail"]))
    with pytest.raises(BadInputError, match="no such file"):
        SimFlight(_cfg(detectors["trail"].parent / "missing.safetensors"))


def test_auto_runs_the_shipped_detector_where_the_flight_renders_anyway(detectors, monkeypatch):
    """detector "auto": TRAILNAV_DETECTOR (or models/detector.safetensors); an oracle flight without a camera
    runs none rather than render only for it."""
    monkeypatch.setenv("TRAILNAV_DETECTOR", str(detectors["nothing"]))
    blind = SimFlight(FlightConfig(trail="straight", distance_m=3.0, backend="oracle", video=False, mcap=False,
                                   detector="auto"))
    assert blind.detect is None and not blind.render
    assert blind.detector_info["detector"] == "none (auto: this flight renders no camera)"
    seeing = SimFlight(FlightConfig(trail="straight", distance_m=3.0, backend="oracle", video=False, mcap=False,
                                    render=True, detector="auto", detector_backend="torch-fp32"))
    assert seeing.detect is not None and seeing.detector_info["detector"] == str(detectors["nothing"])
    monkeypatch.setenv("TRAILNAV_DETECTOR", str(detectors["nothing"].parent / "gone.safetensors"))
    with pytest.raises(BadInputError, match="TRAILNAV_DETECTOR"):
        SimFlight(FlightConfig(trail="straight", distance_m=3.0, backend="oracle", render=True, detector="auto"))
