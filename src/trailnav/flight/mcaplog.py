"""The flight log in MCAP: every published message, on JSON channels whose schemas Foxglove understands.

Frames go out as ``foxglove.CompressedImage`` (JPEG, base64 in JSON as Foxglove's JSON encoding wants), poses
as ``foxglove.PoseInFrame``, the trail centre line as ``foxglove.PosesInFrame``; TrailNet's predictions,
setpoints, teleop and safety-pilot events get trailnav JSON schemas of their own. The `mcap` reader (and
Foxglove, and the `mcap` CLI) read the file back.
"""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType, Writer

from ..messages import CameraFrame, Setpoint, TeleopCommand, TrailEstimate, VehicleState

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = {"title": "foxglove.Vector3", "type": "object",
         "properties": {k: {"type": "number"} for k in ("x", "y", "z")}}
_QUAT = {"title": "foxglove.Quaternion", "type": "object",
         "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")}}
_POSE = {"title": "foxglove.Pose", "type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_NUM3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}

SCHEMAS: dict[str, dict] = {
    "foxglove.CompressedImage": {
        "title": "foxglove.CompressedImage", "description": "A compressed image", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "data": {"type": "string", "contentEncoding": "base64"}, "format": {"type": "string"}}},
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame", "description": "A timestamped pose in a frame", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}},
    "foxglove.PosesInFrame": {
        "title": "foxglove.PosesInFrame", "description": "An array of poses in a frame", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "poses": {"type": "array", "items": _POSE}}},
    "trailnav.TrailEstimate": {
        "title": "trailnav.TrailEstimate", "type": "object",
        "description": "TrailNet output: view orientation and lateral offset heads (left, centre, right)",
        "properties": {"timestamp": _TIME, "vo": _NUM3, "lo": _NUM3, "has_lateral": {"type": "boolean"},
                       "frame_t": {"type": "number"}, "latency_ms": {"type": "number"},
                       "turn_deg": {"type": "number"}}},
    "trailnav.Setpoint": {
        "title": "trailnav.Setpoint", "type": "object", "description": "Position and yaw setpoint, world ENU",
        "properties": {"timestamp": _TIME, "position": _NUM3, "yaw": {"type": "number"},
                       "source": {"type": "string"}, "reason": {"type": "string"}}},
    "trailnav.VehicleState": {
        "title": "trailnav.VehicleState", "type": "object", "description": "Vehicle state, world ENU",
        "properties": {"timestamp": _TIME, "position": _NUM3, "velocity": _NUM3, "yaw": {"type": "number"},
                       "armed": {"type": "boolean"}, "mode": {"type": "string"}, "landed": {"type": "boolean"}}},
    "trailnav.TeleopCommand": {
        "title": "trailnav.TeleopCommand", "type": "object", "description": "Joystick after the dead zone",
        "properties": {"timestamp": _TIME, **{k: {"type": "number"} for k in ("linear", "angular", "altitude", "yaw")}}},
    "trailnav.Event": {
        "title": "trailnav.Event", "type": "object", "description": "A flight event (safety override, ...)",
        "properties": {"timestamp": _TIME, "kind": {"type": "string"}, "detail": {"type": "object"}}},
}


def stamp(t: float) -> dict:
    ns = max(0, int(round(t * 1e9)))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose(position, q_wxyz) -> dict:
    p = [float(v) for v in position]
    w, x, y, z = (float(v) for v in q_wxyz)
    return {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": x, "y": y, "z": z, "w": w}}


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


class McapLog:
    """Writes messages to an MCAP file. Use ``log(topic, msg)`` as a bus listener; frames are decimated to
    ``image_every``-th (JPEG quality ``jpeg_quality``) to keep the log small."""

    def __init__(self, path, *, image_every: int = 3, jpeg_quality: int = 75) -> None:
        self.path = Path(path)
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, compression=CompressionType.LZ4)
        self._w.start(profile="", library="trailnav")
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.image_every = max(1, int(image_every))
        self.jpeg_quality = int(jpeg_quality)
        self._frames_seen = 0
        self.messages = 0

    def _channel(self, topic: str, schema: str) -> int:
        if topic not in self._channels:
            if schema not in self._schema_ids:
                self._schema_ids[schema] = self._w.register_schema(
                    name=schema, encoding="jsonschema", data=json.dumps(SCHEMAS[schema]).encode())
            self._channels[topic] = self._w.register_channel(topic=topic, message_encoding="json",
                                                             schema_id=self._schema_ids[schema])
        return self._channels[topic]

    def write(self, topic: str, schema: str, t: float, payload: dict) -> None:
        ns = max(0, int(round(t * 1e9)))
        self._w.add_message(self._channel(topic, schema), log_time=ns, publish_time=ns,
                            data=json.dumps(payload, separators=(",", ":")).encode())
        self.messages += 1

    def log(self, topic: str, msg: Any) -> None:
        """Log one bus message, picking the schema from its type (unknown types are skipped)."""
        if isinstance(msg, CameraFrame):
            self._frames_seen += 1
            if (self._frames_seen - 1) % self.image_every:
                return
            img = msg.image
            bgr = img[..., ::-1] if msg.encoding == "rgb8" else img[..., :3]
            ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(bgr), [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if ok:
                self.write(topic, "foxglove.CompressedImage", msg.t,
                           {"timestamp": stamp(msg.t), "frame_id": "camera", "format": "jpeg",
                            "data": base64.b64encode(buf.tobytes()).decode("ascii")})
        elif isinstance(msg, TrailEstimate):
            self.write(topic, "trailnav.TrailEstimate", msg.t,
                       {"timestamp": stamp(msg.t), "vo": list(msg.vo), "lo": list(msg.lo),
                        "has_lateral": msg.has_lateral, "frame_t": msg.frame_t, "latency_ms": msg.latency_s * 1e3})
        elif isinstance(msg, Setpoint):
            self.write(topic, "trailnav.Setpoint", msg.t,
                       {"timestamp": stamp(msg.t), "position": [float(v) for v in msg.position],
                        "yaw": float(msg.yaw), "source": msg.source, "reason": msg.reason})
            self.write(topic + "/pose", "foxglove.PoseInFrame", msg.t,
                       {"timestamp": stamp(msg.t), "frame_id": "world", "pose": _pose(msg.position, yaw_quat(msg.yaw))})
        elif isinstance(msg, VehicleState):
            self.write(topic, "trailnav.VehicleState", msg.t,
                       {"timestamp": stamp(msg.t), "position": [float(v) for v in msg.position],
                        "velocity": [float(v) for v in msg.velocity], "yaw": float(msg.yaw), "armed": msg.armed,
                        "mode": msg.mode, "landed": msg.landed})
            self.write(topic + "/pose", "foxglove.PoseInFrame", msg.t,
                       {"timestamp": stamp(msg.t), "frame_id": "world", "pose": _pose(msg.position, msg.attitude)})
        elif isinstance(msg, TeleopCommand):
            self.write(topic, "trailnav.TeleopCommand", msg.t,
                       {"timestamp": stamp(msg.t), "linear": msg.linear, "angular": msg.angular,
                        "altitude": msg.altitude, "yaw": msg.yaw})
        elif isinstance(msg, dict) and "kind" in msg and "t" in msg:
            self.write(topic, "trailnav.Event", msg["t"],
                       {"timestamp": stamp(msg["t"]), "kind": msg["kind"],
                        "detail": {k: v for k, v in msg.items() if k not in ("t", "kind")}})

    def log_path(self, topic: str, t: float, points: np.ndarray, yaws: np.ndarray | None = None) -> None:
        """A polyline (e.g. the trail centre line) as ``foxglove.PosesInFrame``."""
        pts = np.asarray(points, dtype=np.float64)
        if yaws is None:
            d = np.gradient(pts[:, :2], axis=0)
            yaws = np.arctan2(d[:, 1], d[:, 0])
        poses = [_pose(p if len(p) == 3 else (*p, 0.0), yaw_quat(float(y))) for p, y in zip(pts, yaws)]
        self.write(topic, "foxglove.PosesInFrame", t, {"timestamp": stamp(t), "frame_id": "world", "poses": poses})

    def close(self) -> None:
        if self._f is not None:
            self._w.finish()
            self._f.close()
            self._f = None


def read_log(path) -> dict[str, list[tuple[str, int, dict]]]:
    """Read an MCAP log back: {topic: [(schema name, log_time ns, decoded JSON)]}."""
    from mcap.reader import make_reader

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append((schema.name if schema else "", message.log_time,
                                                      json.loads(message.data)))
    return out
