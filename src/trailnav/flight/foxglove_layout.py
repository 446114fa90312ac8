"""The Foxglove layout for a trailnav flight, live (``fly --live``) or recorded (``flight.mcap``): the same
channels either way, so one layout shows both. ``docs/foxglove-layout.json`` is this layout as JSON (import it
in Foxglove: Layouts, Import from file); ``python -m trailnav.flight.foxglove_layout OUT.json`` writes it.

Panels: the onboard camera with the detector's boxes; the 3D scene (the trail's centre line, the flown
trajectory, the vehicle and setpoint poses, the odometry's points and camera); TrailNet's six probabilities
and the turn angle over time; the pilot's mode and setpoint source as state transitions; the events.
"""

from __future__ import annotations

import sys
from pathlib import Path

import foxglove.layouts as fl

# topic -> what the layout shows of it; the flight log (flight.mcaplog) writes these
CAMERA = "/camera/image"
DETECTIONS = "/detections/annotations"
TRAIL = "/trail/centreline"
TRAJECTORY = "/vehicle/trajectory"
STATE_POSE = "/vehicle/state/pose"
SETPOINT_POSE = "/pilot/setpoint/pose"
ODOMETRY_POINTS = "/odometry/points"
ODOMETRY_CAMERA = "/odometry/camera"
ESTIMATE = "/trail/estimate"
SETPOINT = "/pilot/setpoint"
STATE = "/vehicle/state"
EVENTS = "/events"
TOPICS = (CAMERA, DETECTIONS, TRAIL, TRAJECTORY, STATE_POSE, SETPOINT_POSE, ODOMETRY_POINTS, ODOMETRY_CAMERA,
          ESTIMATE, SETPOINT, STATE, EVENTS)


def build_layout() -> fl.Layout:
    camera = fl.ImagePanel(title="onboard camera", config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
        image_topic=CAMERA, annotations={DETECTIONS: fl.ImageAnnotationSettings(visible=True)})))
    scene = fl.ThreeDeePanel(title="trail, trajectory, vehicle", config=fl.ThreeDeeConfig(
        follow_tf="world", topics={
            TRAIL: fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.15,
                                                     gradient=("#c8a46eff", "#c8a46eff")),
            TRAJECTORY: fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.08,
                                                          gradient=("#2f80edff", "#2f80edff")),
            STATE_POSE: fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#2f80edff"),
            SETPOINT_POSE: fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#eb5757ff"),
            ODOMETRY_POINTS: fl.BaseRendererPointCloudTopicSettings(visible=True, point_size=3.0, decay_time=0.5,
                                                                    color_mode="flat", flat_color="#27ae60ff"),
            ODOMETRY_CAMERA: fl.BaseRendererPoseTopicSettings(visible=True, type="axis", axis_scale=0.5),
        }))
    probabilities = fl.PlotPanel(title="TrailNet: view orientation and lateral offset", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{ESTIMATE}.{head}[{i}]", label=f"{head} {name}")
               for head in ("vo", "lo") for i, name in enumerate(("left", "centre", "right"))],
        min_y_value=0.0, max_y_value=1.0, show_legend=True))
    turn = fl.PlotPanel(title="turn angle (deg)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{SETPOINT}.turn_angle_deg", label="turn angle")], show_legend=False))
    modes = fl.StateTransitionsPanel(title="pilot and vehicle", config=fl.StateTransitionsConfig(paths=[
        fl.StateTransitionsSeries(value=f"{SETPOINT}.source", label="setpoint source"),
        fl.StateTransitionsSeries(value=f"{STATE}.mode", label="PX4 mode"),
        fl.StateTransitionsSeries(value=f"{STATE}.armed", label="armed")]))
    events = fl.RawMessagesPanel(title="events", config=fl.RawMessagesConfig(topic_path=EVENTS))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=probabilities), fl.SplitItem(proportion=1, content=turn),
        fl.SplitItem(proportion=1, content=modes), fl.SplitItem(proportion=1, content=events)])
    left = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=1, content=camera),
                                                         fl.SplitItem(proportion=1, content=scene)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=right)]))


def layout_json() -> str:
    import json

    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":  # python -m trailnav.flight.foxglove_layout docs/foxglove-layout.json
    Path(sys.argv[1] if len(sys.argv) > 1 else "foxglove-layout.json").write_text(layout_json())
