"""The live view (flight.liveview): the flight log's channels over the Foxglove WebSocket protocol, checked with
a real WebSocket client (flight.liveview.Viewer on `websockets`), against what the same log wrote to MCAP."""

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.flight.foxglove_layout import TOPICS, layout_json
from trailnav.flight.liveview import LiveView, Viewer
from trailnav.flight.mcaplog import TRAJECTORY, McapLog, read_log
from trailnav.messages import CameraFrame, Detection, Detections, Setpoint, TrailEstimate, VehicleState

ROOT = Path(__file__).resolve().parents[2]


def until(what, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if what():
            return True
        time.sleep(0.02)
    return bool(what())


def fly_messages(log: McapLog, seconds: float, t0: float = 0.0, hz: float = 20.0):
    """What a flight logs, on its clock, paced to the wall clock so a viewer sees it arrive."""
    img = np.random.default_rng(0).integers(0, 256, (180, 320, 3), dtype=np.uint8)
    for k in range(int(seconds * hz)):
        t = t0 + k / hz
        log.log("/camera/image", CameraFrame(t, img, "rgb8"))
        log.log("/trail/estimate", TrailEstimate(t, (0.1, 0.7, 0.2), (0.2, 0.6, 0.2), frame_t=t))
        log.log("/pilot/setpoint", Setpoint(t, np.array([k * 0.05, 0.0, 1.5]), 0.0, "trail", turn_angle=0.1))
        log.log("/vehicle/state", VehicleState(t=t, position=np.array([k * 0.05, 0.0, 1.5]),
                                               velocity=np.array([1.0, 0.0, 0.0]), attitude=np.array([1.0, 0.0, 0.0, 0.0]),
                                               armed=True, mode="OFFBOARD"))
        log.log("/detections", Detections(t, (Detection(14, "person", 0.8, 10, 20, 30, 60),), 320, 180, t))
        time.sleep(1.0 / hz)


def test_a_viewer_sees_the_log_s_channels_schemas_and_payloads_and_a_late_viewer_gets_the_trail(tmp_path):
    view = LiveView(port=0)
    log = McapLog(tmp_path / "flight.mcap", image_every=1, live=view)
    try:
        log.log_path("/trail/centreline", 0.0, np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [10.0, 2.0, 0.0]]))
        viewer = Viewer(view.url)  # connects after the centre line was logged: it must still get it
        fly_messages(log, 1.6)
        assert until(lambda: viewer.counts.get("/trail/centreline", 0) >= 1 and viewer.counts.get(TRAJECTORY), 3.0)
        viewer.close()
    finally:
        log.close()
        view.close()
    assert viewer.error is None
    recorded = read_log(tmp_path / "flight.mcap")
    for topic, got in viewer.counts.items():
        assert topic in recorded and got >= 1
        schema, last = recorded[topic][-1][0], recorded[topic][-1][2]
        assert viewer.schemas[topic] == schema  # the same schema name on both sinks
        if topic != "/trail/centreline":  # (the latched one was re-sent: its last is the same message anyway)
            assert viewer.last[topic] == last  # and the same payload
    assert {"/camera/image", "/trail/estimate", "/pilot/setpoint", "/pilot/setpoint/pose", "/vehicle/state",
            "/vehicle/state/pose", "/detections", "/detections/annotations", TRAJECTORY} <= set(viewer.counts)
    assert viewer.last["/trail/estimate"]["vo"] == [0.1, 0.7, 0.2] and viewer.last["/trail/estimate"]["lo"] == [0.2, 0.6, 0.2]
    assert viewer.last["/pilot/setpoint"]["turn_angle_deg"] == pytest.approx(np.degrees(0.1))
    assert viewer.last["/camera/image"]["format"] == "jpeg" and len(viewer.last["/camera/image"]["data"]) > 1000
    assert len(viewer.last[TRAJECTORY]["poses"]) >= 5  # the path so far, 5 points a second
    assert viewer.last["/detections/annotations"]["texts"][0]["text"].startswith("person")


def test_viewers_come_and_go_and_the_log_goes_on(tmp_path):
    view = LiveView(port=0)
    log = McapLog(tmp_path / "flight.mcap", live=view)
    try:
        first = Viewer(view.url)
        fly_messages(log, 0.5)
        assert until(lambda: first.counts.get("/vehicle/state", 0) > 0, 2.0)
        first.close(abrupt=True)  # its network drops: no closing handshake
        fly_messages(log, 0.5, t0=0.5)
        second = Viewer(view.url, topics=("/vehicle/state",))
        fly_messages(log, 0.5, t0=1.0)
        assert until(lambda: second.counts.get("/vehicle/state", 0) >= 5, 2.0)
        assert set(second.counts) == {"/vehicle/state"}  # a viewer gets only what it subscribed to
        second.close()
        fly_messages(log, 0.3, t0=1.5)  # nobody watching: publishing still costs nothing and raises nothing
        summary = view.summary()
    finally:
        log.close()
        view.close()
    assert summary["viewers"] == 2 and summary["published"] == log.messages
    assert len(read_log(tmp_path / "flight.mcap")["/vehicle/state"]) == int(1.8 * 20)  # the file lost nothing


def test_a_taken_port_is_one_line():
    view = LiveView(port=0)
    try:
        with pytest.raises(BadInputError, match="live view: cannot serve on"):
            LiveView(port=view.port)
    finally:
        view.close()
    with pytest.raises(BadInputError, match="no server at"):
        Viewer(view.url, connect_timeout_s=1.0)


@pytest.mark.slow
def test_a_simulated_flight_serves_itself_live(tmp_path):
    from trailnav.flight.simflight import FlightConfig, SimFlight

    cfg = FlightConfig(seed=20000000001, trail="straight", distance_m=12.0, backend="oracle", video=False,
                       live=True, live_port=0, realtime=True)
    flight = SimFlight(cfg, tmp_path / "run")
    done = {}
    th = threading.Thread(target=lambda: done.update(summary=flight.run()), daemon=True)
    th.start()
    assert until(lambda: flight.live is not None, 60.0)
    viewer = Viewer(flight.live.url)
    th.join(180)
    viewer.close()
    summary = done["summary"]
    assert summary["live"]["viewers"] == 1 and summary["live"]["published"] > 100
    for topic in ("/camera/image", "/trail/estimate", "/pilot/setpoint", "/vehicle/state/pose", "/trail/centreline",
                  TRAJECTORY):
        assert viewer.counts.get(topic, 0) > 0, (topic, viewer.counts)
    assert set(viewer.counts) <= set(read_log(tmp_path / "run" / "flight.mcap"))


def test_the_shipped_layout_is_the_layouts_code_and_names_the_logged_topics():
    doc = (ROOT / "docs" / "foxglove-layout.json").read_text()
    assert doc == layout_json(), "docs/foxglove-layout.json is stale: python -m trailnav.flight.foxglove_layout " \
                                 "docs/foxglove-layout.json"
    text = json.dumps(json.loads(doc))
    for topic in TOPICS:
        assert topic in text
