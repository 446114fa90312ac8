"""The flight log in MCAP: every published message, on JSON channels whose schemas Foxglove understands.

Frames go out as ``foxglove.CompressedImage`` (JPEG, base64 in JSON as Foxglove's JSON encoding wants), poses
as ``foxglove.PoseInFrame``, the trail centre line as ``foxglove.PosesInFrame``; TrailNet's predictions,
setpoints, teleop and safety-pilot events get trailnav JSON schemas of their own. The `mcap` reader (and
Foxglove, and the `mcap` CLI) read the file back.

A process killed outright (SIGKILL, the OOM killer, a crash, a drone's computer losing power) cannot write the
summary section at the end. The log is therefore flushed as a complete chunk about once a second, so such a
file holds all but its last second, and ``recover_log`` (``trailnav log recover``) rewrites what it holds as a
closed MCAP that any reader opens.
"""

from __future__ import annotations

import base64
import json
import math
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType, Writer

from ..errors import BadInputError
from ..messages import (CameraFrame, Detections, Obstacles, OdometryMap, Setpoint, TeleopCommand, TrailEstimate,
                        VehicleState)

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = {"title": "foxglove.Vector3", "type": "object",
         "properties": {k: {"type": "number"} for k in ("x", "y", "z")}}
_QUAT = {"title": "foxglove.Quaternion", "type": "object",
         "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")}}
_POSE = {"title": "foxglove.Pose", "type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_POINT2 = {"title": "foxglove.Point2", "type": "object", "properties": {k: {"type": "number"} for k in ("x", "y")}}
_COLOR = {"title": "foxglove.Color", "type": "object",
          "properties": {k: {"type": "number", "minimum": 0, "maximum": 1} for k in ("r", "g", "b", "a")}}
_NUM3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}

SCHEMAS: dict[str, dict] = {
    "foxglove.PointCloud": {
        "title": "foxglove.PointCloud", "description": "A collection of N-dimensional points", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE,
                       "point_stride": {"type": "integer", "minimum": 0},
                       "fields": {"type": "array", "items": {
                           "title": "foxglove.PackedElementField", "type": "object",
                           "properties": {"name": {"type": "string"}, "offset": {"type": "integer"},
                                          "type": {"type": "integer"}}}},
                       "data": {"type": "string", "contentEncoding": "base64"}}},
    "trailnav.Obstacles": {
        "title": "trailnav.Obstacles", "type": "object",
        "description": "Obstacles in the flight corridor from the scaled visual odometry",
        "properties": {"timestamp": _TIME, "nearest_m": {"type": ["number", "null"]},
                       "in_corridor": {"type": "integer"}, "points": {"type": "integer"},
                       "frame_t": {"type": ["number", "null"]}}},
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
                       "source": {"type": "string"}, "reason": {"type": "string"},
                       "turn_angle_deg": {"type": ["number", "null"],
                                          "description": "the filtered turn angle steered by (trail following)"}}},
    "trailnav.VehicleState": {
        "title": "trailnav.VehicleState", "type": "object", "description": "Vehicle state, world ENU",
        "properties": {"timestamp": _TIME, "position": _NUM3, "velocity": _NUM3, "yaw": {"type": "number"},
                       "armed": {"type": "boolean"}, "mode": {"type": "string"}, "landed": {"type": "boolean"}}},
    "trailnav.TeleopCommand": {
        "title": "trailnav.TeleopCommand", "type": "object", "description": "Joystick after the dead zone",
        "properties": {"timestamp": _TIME, **{k: {"type": "number"} for k in ("linear", "angular", "altitude", "yaw")}}},
    # Foxglove draws these over the camera image whose timestamp they carry (the frame the detector saw)
    "foxglove.ImageAnnotations": {
        "title": "foxglove.ImageAnnotations", "type": "object",
        "description": "Array of annotations for a 2D image",
        "properties": {
            "circles": {"type": "array", "items": {"type": "object"}},
            "points": {"type": "array", "items": {
                "title": "foxglove.PointsAnnotation", "type": "object",
                "properties": {"timestamp": _TIME, "type": {"type": "integer"},
                               "points": {"type": "array", "items": _POINT2},
                               "outline_color": _COLOR, "outline_colors": {"type": "array", "items": _COLOR},
                               "fill_color": _COLOR, "thickness": {"type": "number"}}}},
            "texts": {"type": "array", "items": {
                "title": "foxglove.TextAnnotation", "type": "object",
                "properties": {"timestamp": _TIME, "position": _POINT2, "text": {"type": "string"},
                               "font_size": {"type": "number"}, "text_color": _COLOR,
                               "background_color": _COLOR}}}}},
    "trailnav.Detections": {
        "title": "trailnav.Detections", "type": "object",
        "description": "Object detector output: boxes in pixels of the camera image (redtail's rows)",
        "properties": {"timestamp": _TIME, "image_width": {"type": "integer"}, "image_height": {"type": "integer"},
                       "frame_t": {"type": "number"}, "latency_ms": {"type": "number"},
                       "boxes": {"type": "array", "items": {
                           "type": "object", "properties": {
                               "label": {"type": "integer"}, "name": {"type": "string"}, "prob": {"type": "number"},
                               **{k: {"type": "number"} for k in ("x", "y", "w", "h")}}}}}},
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


TRAJECTORY = "/vehicle/trajectory"  # the flown path so far, from /vehicle/state: a line for the 3D panel
TRAJECTORY_EVERY_S = 1.0  # how often it is written (of message time); positions kept every 0.2 s
TRAJECTORY_MAX_POINTS = 150  # beyond this, every other kept point is dropped: the path keeps its shape, and the
# path, written whole each second, adds under 1 MB to a 430 s flight's log (2,000 points added 21 MB)


class McapLog:
    """Writes messages to an MCAP file. Use ``log(topic, msg)`` as a bus listener; frames are decimated to
    ``image_every``-th (JPEG quality ``jpeg_quality``) to keep the log small. What was logged reaches the file
    every ``flush_every_s`` seconds (wall clock) as a complete chunk, so a killed process loses at most that."""

    def __init__(self, path, *, image_every: int = 3, jpeg_quality: int = 75, flush_every_s: float = 1.0,
                 time_offset_s: float = 0.0, max_image_width: int | None = None, live=None) -> None:
        self.path = Path(path)
        self.live = live  # a flight.liveview.LiveView: every message written is also served live
        self.time_offset_s = float(time_offset_s)  # added to message times (a live flight's monotonic -> epoch)
        self.max_image_width = max_image_width  # wider frames are scaled down before JPEG
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, compression=CompressionType.LZ4)
        self.flush_every_s = float(flush_every_s)
        self._flushed_at = time.monotonic()
        self._w.start(profile="", library="trailnav")
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.image_every = max(1, int(image_every))
        self.jpeg_quality = int(jpeg_quality)
        self._frames_seen = 0
        self.messages = 0
        self._track: list[tuple[float, float, float]] = []
        self._track_t = self._track_written_t = -math.inf

    def _channel(self, topic: str, schema: str) -> int:
        if topic not in self._channels:
            if schema not in self._schema_ids:
                self._schema_ids[schema] = self._w.register_schema(
                    name=schema, encoding="jsonschema", data=json.dumps(SCHEMAS[schema]).encode())
            self._channels[topic] = self._w.register_channel(topic=topic, message_encoding="json",
                                                             schema_id=self._schema_ids[schema])
        return self._channels[topic]

    def _stamp(self, t: float) -> dict:
        return stamp(t + self.time_offset_s)

    def write(self, topic: str, schema: str, t: float, payload: dict) -> None:
        ns = max(0, int(round((t + self.time_offset_s) * 1e9)))
        data = json.dumps(payload, separators=(",", ":")).encode()
        self._w.add_message(self._channel(topic, schema), log_time=ns, publish_time=ns, data=data)
        self.messages += 1
        if self.live is not None:
            self.live.publish(topic, schema, SCHEMAS[schema], ns, data)
        now = time.monotonic()
        if now - self._flushed_at >= self.flush_every_s:
            self._w.flush()  # the chunk so far, whole, to the OS (it survives the process; no fsync: the loop
            self._flushed_at = now  # must not wait on a slow SD card)

    def log(self, topic: str, msg: Any) -> None:
        """Log one bus message, picking the schema from its type (unknown types are skipped)."""
        if isinstance(msg, CameraFrame):
            self._frames_seen += 1
            if (self._frames_seen - 1) % self.image_every:
                return
            img = msg.image
            bgr = img[..., ::-1] if msg.encoding == "rgb8" else img[..., :3]
            if self.max_image_width and bgr.shape[1] > self.max_image_width:
                h = max(1, round(bgr.shape[0] * self.max_image_width / bgr.shape[1]))
                bgr = cv2.resize(np.ascontiguousarray(bgr), (self.max_image_width, h), interpolation=cv2.INTER_AREA)
            ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(bgr), [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if ok:
                self.write(topic, "foxglove.CompressedImage", msg.t,
                           {"timestamp": self._stamp(msg.t), "frame_id": "camera", "format": "jpeg",
                            "data": base64.b64encode(buf.tobytes()).decode("ascii")})
        elif isinstance(msg, TrailEstimate):
            # logged when it was delivered (capture + compute latency); its timestamp is the frame's capture time
            self.write(topic, "trailnav.TrailEstimate", msg.t + max(0.0, msg.latency_s),
                       {"timestamp": self._stamp(msg.t), "vo": list(msg.vo), "lo": list(msg.lo),
                        "has_lateral": msg.has_lateral, "frame_t": msg.frame_t, "latency_ms": msg.latency_s * 1e3})
        elif isinstance(msg, Setpoint):
            self.write(topic, "trailnav.Setpoint", msg.t,
                       {"timestamp": self._stamp(msg.t), "position": [float(v) for v in msg.position],
                        "yaw": float(msg.yaw), "source": msg.source, "reason": msg.reason,
                        "turn_angle_deg": None if msg.turn_angle is None else math.degrees(msg.turn_angle)})
            self.write(topic + "/pose", "foxglove.PoseInFrame", msg.t,
                       {"timestamp": self._stamp(msg.t), "frame_id": "world", "pose": _pose(msg.position, yaw_quat(msg.yaw))})
        elif isinstance(msg, VehicleState):
            if topic == "/vehicle/state":
                self._trajectory(msg)
            self.write(topic, "trailnav.VehicleState", msg.t,
                       {"timestamp": self._stamp(msg.t), "position": [float(v) for v in msg.position],
                        "velocity": [float(v) for v in msg.velocity], "yaw": float(msg.yaw), "armed": msg.armed,
                        "mode": msg.mode, "landed": msg.landed})
            self.write(topic + "/pose", "foxglove.PoseInFrame", msg.t,
                       {"timestamp": self._stamp(msg.t), "frame_id": "world", "pose": _pose(msg.position, msg.attitude)})
        elif isinstance(msg, TeleopCommand):
            self.write(topic, "trailnav.TeleopCommand", msg.t,
                       {"timestamp": self._stamp(msg.t), "linear": msg.linear, "angular": msg.angular,
                        "altitude": msg.altitude, "yaw": msg.yaw})
        elif isinstance(msg, Detections):
            self._log_detections(topic, msg)
        elif isinstance(msg, OdometryMap):  # on topic/camera the pose, on topic/points a keyframe's cloud
            self.log_pose(topic + "/camera", msg.t, msg.camera_position)
            if msg.points is not None:
                self.log_points(topic + "/points", msg.t, msg.points)
        elif isinstance(msg, Obstacles):
            n = 0 if msg.points_body is None else len(msg.points_body)
            self.write(topic, "trailnav.Obstacles", msg.t,
                       {"timestamp": self._stamp(msg.t), "nearest_m": _finite(msg.nearest_m),
                        "in_corridor": msg.in_corridor, "points": n, "frame_t": msg.frame_t})
        elif isinstance(msg, dict) and "kind" in msg and "t" in msg:
            self.write(topic, "trailnav.Event", msg["t"],
                       {"timestamp": self._stamp(msg["t"]), "kind": msg["kind"],
                        "detail": {k: v for k, v in msg.items() if k not in ("t", "kind")}})

    def _trajectory(self, msg: VehicleState) -> None:
        """Keep the position every 0.2 s and write the path so far every second, as ``TRAJECTORY``."""
        if not all(math.isfinite(v) for v in msg.position):
            return
        if msg.t - self._track_t >= 0.2:
            self._track.append(tuple(float(v) for v in msg.position))
            self._track_t = msg.t
            if len(self._track) > TRAJECTORY_MAX_POINTS:
                self._track = self._track[::2]
        if msg.t - self._track_written_t >= TRAJECTORY_EVERY_S and len(self._track) >= 2:
            self._track_written_t = msg.t
            self.log_path(TRAJECTORY, msg.t, np.array(self._track))

    def _log_detections(self, topic: str, msg: Detections) -> None:
        """The boxes as trailnav.Detections and, on ``topic/annotations``, as foxglove.ImageAnnotations stamped
        with the frame's time, so Foxglove's image panel draws them on that frame. Logged when delivered."""
        from ..perception.detect import STOP_CLASSES

        at = msg.t + max(0.0, msg.latency_s)
        ts = self._stamp(msg.t)
        self.write(topic, "trailnav.Detections", at,
                   {"timestamp": ts, "image_width": msg.image_width, "image_height": msg.image_height,
                    "frame_t": msg.frame_t, "latency_ms": msg.latency_s * 1e3,
                    "boxes": [{"label": b.label, "name": b.name, "prob": b.prob, "x": b.x, "y": b.y, "w": b.w,
                               "h": b.h} for b in msg.boxes]})
        points, texts = [], []
        for b in msg.boxes:
            c = {"r": 0.9, "g": 0.16, "b": 0.16, "a": 1.0} if b.name in STOP_CLASSES else \
                {"r": 0.16, "g": 0.78, "b": 0.9, "a": 1.0}
            corners = [(b.x, b.y), (b.x + b.w, b.y), (b.x + b.w, b.y + b.h), (b.x, b.y + b.h)]  # type 2: LINE_LOOP
            points.append({"timestamp": ts, "type": 2, "points": [{"x": x, "y": y} for x, y in corners],
                           "outline_color": c, "outline_colors": [], "fill_color": {"r": 0, "g": 0, "b": 0, "a": 0},
                           "thickness": 2.0})
            texts.append({"timestamp": ts, "position": {"x": b.x, "y": max(0.0, b.y - 2)},
                          "text": f"{b.name} {b.prob:.2f}", "font_size": 12.0, "text_color": c,
                          "background_color": {"r": 0, "g": 0, "b": 0, "a": 0.6}})
        self.write(topic + "/annotations", "foxglove.ImageAnnotations", at,
                   {"circles": [], "points": points, "texts": texts})

    def log_points(self, topic: str, t: float, points: np.ndarray, frame_id: str = "world") -> None:
        """An N x 3 point cloud (metres) as ``foxglove.PointCloud`` (x, y, z float32), for Foxglove's 3D panel."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3))
        fields = [{"name": k, "offset": 4 * i, "type": 7} for i, k in enumerate("xyz")]  # 7 = FLOAT32
        self.write(topic, "foxglove.PointCloud", t,
                   {"timestamp": self._stamp(t), "frame_id": frame_id,
                    "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                    "point_stride": 12, "fields": fields, "data": base64.b64encode(pts.tobytes()).decode("ascii")})

    def log_pose(self, topic: str, t: float, position, q_wxyz=(1.0, 0.0, 0.0, 0.0)) -> None:
        """One pose in the world frame as ``foxglove.PoseInFrame`` (e.g. the odometry's scaled camera position)."""
        self.write(topic, "foxglove.PoseInFrame", t,
                   {"timestamp": self._stamp(t), "frame_id": "world", "pose": _pose(position, q_wxyz)})

    def log_path(self, topic: str, t: float, points: np.ndarray, yaws: np.ndarray | None = None) -> None:
        """A polyline (e.g. the trail centre line) as ``foxglove.PosesInFrame``."""
        pts = np.asarray(points, dtype=np.float64)
        if yaws is None:
            d = np.gradient(pts[:, :2], axis=0)
            yaws = np.arctan2(d[:, 1], d[:, 0])
        poses = [_pose(p if len(p) == 3 else (*p, 0.0), yaw_quat(float(y))) for p, y in zip(pts, yaws)]
        self.write(topic, "foxglove.PosesInFrame", t, {"timestamp": self._stamp(t), "frame_id": "world", "poses": poses})

    def close(self) -> None:
        if self._f is not None:
            self._w.finish()
            self._f.close()
            self._f = None


_MAGIC = b"\x89MCAP0\r\n"


def is_closed(path) -> bool:
    """Whether an MCAP file was finished (ends with the magic after its footer); a killed writer's is not."""
    p = Path(path)
    with open(p, "rb") as f:
        if p.stat().st_size < 2 * len(_MAGIC) or f.read(len(_MAGIC)) != _MAGIC:
            raise BadInputError(f"{p}: not an MCAP file")
        f.seek(-len(_MAGIC), 2)
        return f.read() == _MAGIC


def _stream_messages(path):
    """(schema, channel, message) of every whole record of a possibly unfinished MCAP file, in file order; the
    records after the first damaged or missing byte are dropped (chunk CRCs checked, so no garbage gets in)."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        records = StreamReader(f, validate_crcs=True, record_size_limit=1 << 30).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except Exception:  # noqa: BLE001 - where the writer stopped (EndOfFile, a cut header, LZ4 of zeros,
                return  # a failed CRC): the file is cut there
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message) and rec.channel_id in channels:
                ch = channels[rec.channel_id]
                yield schemas.get(ch.schema_id), ch, rec


def iter_log(path, *, unfinished_ok: bool = False):
    """(schema, channel, message) of an MCAP log. An unfinished file (its writer was killed) is an error naming
    ``trailnav log recover``, or with ``unfinished_ok`` read up to where it stops."""
    from mcap.reader import make_reader

    p = Path(path)
    if not p.is_file():
        raise BadInputError(f"{p}: no such file")
    if not is_closed(p):
        if not unfinished_ok:
            raise BadInputError(f"{p}: unfinished MCAP (its writer was killed before closing it); "
                                f"`trailnav log recover {p}` rescues what it holds")
        yield from _stream_messages(p)
        return
    with open(p, "rb") as f:
        yield from make_reader(f).iter_messages()


class BackgroundMcapLog:
    """A ``McapLog`` written on its own thread, for a loop on the wall clock: ``log`` only queues (JPEG, JSON,
    compression and the disk happen elsewhere); when the writer falls behind, messages are dropped and counted,
    never waited for. Camera frames are decimated (``image_every``) before they are queued and at most
    ``max_frames_queued`` wait at a time, so a stalled disk never holds more than a few frames in memory.
    ``error`` holds the first failure (a full disk): the flight goes on without its log."""

    def __init__(self, path, *, queue_size: int = 512, image_every: int = 3, max_frames_queued: int = 8,
                 **kw) -> None:
        import queue
        import threading

        self._log = McapLog(path, image_every=1, **kw)
        self.path = self._log.path
        self._q: queue.Queue = queue.Queue(queue_size)
        self._full = queue.Full
        self.image_every = max(1, int(image_every))
        self.max_frames_queued = int(max_frames_queued)
        self._frames_seen = 0
        self._frames_queued = 0  # frames in the queue now (the writer thread takes them off)
        self._count_lock = threading.Lock()
        self.dropped = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="mcap", daemon=True)
        self._thread.start()

    def log(self, topic: str, msg: Any) -> None:
        if self.error is not None:
            return
        frame = isinstance(msg, CameraFrame)
        if frame:
            self._frames_seen += 1
            if (self._frames_seen - 1) % self.image_every:
                return
            with self._count_lock:
                if self._frames_queued >= self.max_frames_queued:
                    self.dropped += 1
                    return
                self._frames_queued += 1
        try:
            self._q.put_nowait((topic, msg))
        except self._full:
            with self._count_lock:
                self.dropped += 1
                if frame:
                    self._frames_queued -= 1

    def _run(self) -> None:
        while (item := self._q.get()) is not None:
            if isinstance(item[1], CameraFrame):
                with self._count_lock:
                    self._frames_queued -= 1
            if self.error is None:
                try:
                    self._log.log(*item)
                except Exception as e:  # noqa: BLE001 - the log must never take the flight down
                    self.error = f"{self.path}: flight log stopped ({e})"

    @property
    def messages(self) -> int:
        return self._log.messages

    def close(self, timeout_s: float = 30.0) -> None:
        """Write what is queued and close the file; a writer still stuck after ``timeout_s`` (a hung disk) is
        left behind, the file unfinished (``trailnav log recover`` reads it), rather than the flight's end hang."""
        deadline = time.monotonic() + timeout_s
        while self._thread.is_alive():
            try:
                self._q.put(None, timeout=0.1)
                break
            except self._full:
                if time.monotonic() > deadline:
                    break
        self._thread.join(timeout=max(0.0, deadline - time.monotonic()))
        if self._thread.is_alive():
            self.error = self.error or f"{self.path}: flight log writer stuck; the file was left unfinished"
            return
        try:
            self._log.close()
        except Exception as e:  # noqa: BLE001
            self.error = self.error or f"{self.path}: flight log not closed ({e})"


def read_log(path, *, unfinished_ok: bool = False) -> dict[str, list[tuple[str, int, dict]]]:
    """Read an MCAP log back: {topic: [(schema name, log_time ns, decoded JSON)]}."""
    out: dict[str, list] = {}
    for schema, channel, message in iter_log(path, unfinished_ok=unfinished_ok):
        try:
            data = json.loads(message.data)
        except ValueError:
            raise BadInputError(f"{path}: a message on {channel.topic} is not JSON (a damaged log?)") from None
        out.setdefault(channel.topic, []).append((schema.name if schema else "", message.log_time, data))
    return out


def log_info(path) -> dict:
    """What an MCAP log holds: whether it was closed, messages per topic (with schema), first and last time."""
    p = Path(path)
    closed = is_closed(p)
    topics: dict[str, dict] = {}
    first = last = None
    for schema, channel, message in iter_log(p, unfinished_ok=True):
        t = topics.setdefault(channel.topic, {"schema": schema.name if schema else "", "messages": 0})
        t["messages"] += 1
        first = message.log_time if first is None else min(first, message.log_time)
        last = message.log_time if last is None else max(last, message.log_time)
    return {"path": str(p), "closed": closed, "messages": sum(t["messages"] for t in topics.values()),
            "start_s": None if first is None else first / 1e9, "end_s": None if last is None else last / 1e9,
            "duration_s": None if first is None else (last - first) / 1e9, "topics": topics}


def recover_log(path, out=None) -> dict:
    """Rewrite an unfinished MCAP log's whole records as a closed file (default ``NAME.recovered.mcap`` beside
    it; the original is left as it is). Returns ``log_info`` of the new file."""
    p = Path(path)
    if not p.is_file():
        raise BadInputError(f"{p}: no such file")
    if is_closed(p):
        raise BadInputError(f"{p}: already a closed MCAP file, nothing to recover")
    dst = Path(out) if out is not None else p.with_name(p.stem + ".recovered.mcap")
    if dst.resolve() == p.resolve():
        raise BadInputError(f"{dst}: the output must not be the file being recovered")
    tmp = dst.with_name(dst.name + ".tmp")
    try:
        _rewrite(p, tmp)
        tmp.replace(dst)
    finally:
        tmp.unlink(missing_ok=True)
    return log_info(dst)


def _rewrite(p: Path, tmp: Path) -> None:
    """Every whole message of ``p`` into a new, closed MCAP file ``tmp``."""
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    with open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4)
        w.start(profile="", library="trailnav (recovered)")
        for schema, channel, message in _stream_messages(p):
            sid = 0
            if schema is not None:
                if schema.id not in schema_ids:
                    schema_ids[schema.id] = w.register_schema(name=schema.name, encoding=schema.encoding,
                                                              data=schema.data)
                sid = schema_ids[schema.id]
            if channel.id not in channel_ids:
                channel_ids[channel.id] = w.register_channel(topic=channel.topic,
                                                             message_encoding=channel.message_encoding,
                                                             schema_id=sid, metadata=dict(channel.metadata))
            w.add_message(channel_ids[channel.id], log_time=message.log_time, publish_time=message.publish_time,
                          data=message.data, sequence=message.sequence)
        w.finish()
