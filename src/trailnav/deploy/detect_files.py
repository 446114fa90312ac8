"""An object detector on photos, folders of photos and videos: redtail's rows per image, and overlays.

Each image gives one result: its rows ``[label, prob, x, y, w, h]`` (``perception.detect.decode``: label a PASCAL
VOC class index, x and y the top-left pixel of the original image, as redtail's message) and the rows' class
names; a video gives one result per frame used and a summary. A missing or corrupt image, an unreadable video,
or a frame the network cannot take gives an error result for that input or frame, never an exception: the run
goes on. Overlays (boxes and labels drawn on the frame) go to ``--out``: one image file or one video file for a
single input of that kind, else a folder with one overlay per input (``<name>`` for an image, ``<stem>.mp4`` for
a video). Each overlay is written beside its target and renamed into place, so an interrupted run leaves no
half-written file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import BadInputError, TrailnavError
from ..images import PHOTO_SUFFIXES, SampledFrames, frame_time_s, open_video, read_image, video_info
from .predict import expand_folders

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
_VEHICLES = ("bicycle", "bus", "car", "motorbike", "train", "aeroplane", "boat")


@dataclass(frozen=True)
class Item:
    """One input: an image or a video file (``error`` set for a folder without images)."""

    path: Path
    kind: str  # "image" | "video"
    error: str | None = None


def inputs(paths) -> list[Item]:
    """Files as they are (a video by its suffix), each folder's images in name order (``predict.expand_folders``);
    a folder without images is an item with its error."""
    items = []
    for p in expand_folders(paths):
        if p.is_dir():
            items.append(Item(p, "image", f"{p}: a folder without images ({', '.join(PHOTO_SUFFIXES)})"))
        else:
            items.append(Item(p, "video" if p.suffix.lower() in VIDEO_SUFFIXES else "image"))
    return items


def plan_overlays(items: list[Item], out: str | Path | None) -> dict[Path, Path]:
    """Where each input's overlay goes (``out``: the module docstring); every problem is one line, before any
    network is loaded."""
    if out is None:
        return {}
    out = Path(out)
    usable = [it for it in items if it.error is None]
    suffix = out.suffix.lower()
    if suffix in PHOTO_SUFFIXES + VIDEO_SUFFIXES:
        kind = "image" if suffix in PHOTO_SUFFIXES else "video"
        if len(usable) != 1:
            raise BadInputError(f"--out {out}: a {suffix} file holds the overlay of one input; give a folder for "
                                f"{len(usable)} inputs")
        if usable[0].kind != kind:
            raise BadInputError(f"--out {out}: a {suffix} file, but {usable[0].path} is a{'n' * (kind == 'video')} "
                                f"{usable[0].kind}; name a {'.mp4' if kind == 'image' else '.png'} file or a folder")
        if out.is_dir():
            raise BadInputError(f"--out {out}: is a folder")
        plan = {usable[0].path: out}
    else:
        if out.exists() and not out.is_dir():
            raise BadInputError(f"--out {out}: is a file; name a folder (or one {'/'.join(PHOTO_SUFFIXES)} or "
                                f".mp4 file for a single input)")
        plan = {it.path: out / (it.path.name if it.kind == "image" else it.path.stem + ".mp4") for it in usable}
        seen: dict[Path, Path] = {}
        for src, dst in plan.items():
            if dst in seen:
                raise BadInputError(f"--out {out}: {seen[dst]} and {src} would both write {dst.name}; "
                                    f"detect them into separate folders")
            seen[dst] = src
    for src, dst in plan.items():
        if dst.resolve() == src.resolve():
            raise BadInputError(f"--out {out}: would overwrite the input {src}")
    return plan


def rows_json(rows: np.ndarray) -> list[list]:
    """redtail's float32 rows as JSON: integer label and pixels, the probability to 4 decimals."""
    return [[int(r[0]), round(float(r[1]), 4), *(int(v) for v in r[2:])] for r in rows]


def names_of(rows: np.ndarray, classes) -> list[str]:
    return [classes[int(r[0])] if 0 <= int(r[0]) < len(classes) else str(int(r[0])) for r in rows]


def _colour(name: str) -> tuple[int, int, int]:
    from ..perception.detect import STOP_CLASSES

    if name in STOP_CLASSES:  # what the pilot stops for: red
        return (230, 40, 40)
    return (250, 200, 30) if name in _VEHICLES else (40, 200, 230)


def draw_detections(rgb: np.ndarray, rows: np.ndarray, classes, scale: float = 1.0) -> np.ndarray:
    """A copy of the RGB frame with each row's box and "name prob" label; ``scale`` maps the rows' pixels to
    the frame's (an overlay drawn on a downsized frame)."""
    import cv2

    img = np.ascontiguousarray(rgb).copy()
    h, w = img.shape[:2]
    thick = max(1, round(min(h, w) / 240))
    font = 0.4 * max(1.0, min(h, w) / 360)
    for r, name in zip(rows, names_of(rows, classes)):
        x, y, bw, bh = (float(v) * scale for v in r[2:])
        p1, p2 = (int(x), int(y)), (int(x + bw), int(y + bh))
        c = _colour(name)
        cv2.rectangle(img, p1, p2, c, thick)
        text = f"{name} {float(r[1]):.2f}"
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font, 1)
        ty = p1[1] - 2 if p1[1] - th - base - 2 >= 0 else min(h - 1, p1[1] + th + 2)  # above the box, else inside
        cv2.rectangle(img, (p1[0], ty - th - base + 1), (p1[0] + tw + 2, ty + base - 1), c, -1)
        cv2.putText(img, text, (p1[0] + 1, ty - 1), cv2.FONT_HERSHEY_SIMPLEX, font, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _partial(target: Path) -> Path:
    """Where an overlay is written before it is renamed to ``target`` (same suffix: the writers go by it)."""
    return target.with_name(f".{target.stem}.part{target.suffix}")


def _write_image(target: Path, rgb: np.ndarray) -> None:
    import cv2

    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _partial(target)
    try:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[..., ::-1])):
            raise BadInputError(f"{target}: OpenCV cannot write this image format")
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


@dataclass
class FileDetector:
    """A backend's detector with the run's options (``backend.detector(**options)``) and its class names."""

    backend: object
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        self.perception = self.backend.detector(**self.options)
        self.classes = list(self.backend.meta.get("classes") or _voc())

    def result(self, rgb: np.ndarray) -> dict:
        rows = self.perception.rows(rgb, "rgb8")
        return {"width": int(rgb.shape[1]), "height": int(rgb.shape[0]), "rows": rows_json(rows),
                "names": names_of(rows, self.classes), "_rows": rows}


MAX_BAD_RUN = 25  # this many unreadable frames in a row: the video's end (or nothing more that can be read)


class SkippingFrames(SampledFrames):
    """``SampledFrames`` that reads on past an undecodable frame (damaged data mid-video) and yields it as
    (index, None), so it is reported and skipped, not the end of the video. Unreadable frames at the end
    (more than ``MAX_BAD_RUN`` in a row, or past the frames the container declares) end the iteration
    silently: ``short_read`` says so."""

    def __init__(self, cap, every: int = 1, limit: int | None = None, declared: int | None = None):
        super().__init__(cap, every, limit)
        self.declared = declared

    def __iter__(self):
        self.taken = 0
        pending: list[int] = []
        while self.limit is None or self.taken < self.limit:
            ok, bgr = self.cap.read()
            if not ok or bgr is None:
                if (self.declared is not None and self.decoded + len(pending) >= self.declared) \
                        or len(pending) >= MAX_BAD_RUN:
                    return
                pending.append(self.decoded + len(pending))
                continue
            for index in pending:  # a frame was read after them: they were damaged, not the end
                yield index, None
            self.decoded += len(pending)
            pending = []
            index, self.decoded = self.decoded, self.decoded + 1
            if index % self.every == 0:
                self.taken += 1
                yield index, bgr


def _voc():
    from ..perception.detect import VOC_CLASSES

    return VOC_CLASSES


def _public(r: dict) -> dict:
    return {k: v for k, v in r.items() if not k.startswith("_")}


def _message(e: Exception, where: str) -> str:
    msg = str(e).splitlines()[0] if str(e) else type(e).__name__
    return msg if msg.startswith(where) else f"{where}: {msg}"


def detect_image(det: FileDetector, path: Path, overlay: Path | None = None) -> dict:
    """One image -> {"image", "width", "height", "rows", "names"[, "overlay"]} or {"image", "error"}."""
    try:
        rgb = read_image(path)
        r = det.result(rgb)
    except TrailnavError as e:
        return {"image": str(path), "error": _message(e, str(path))}
    out = {"image": str(path), **_public(r)}
    if overlay is not None:
        _write_image(overlay, draw_detections(rgb, r["_rows"], det.classes))
        out["overlay"] = str(overlay)
    return out


def detect_video(det: FileDetector, path: Path, overlay: Path | None = None, *, every: int = 1,
                 max_frames: int | None = None, progress: bool = True) -> Iterator[dict]:
    """One video -> a result per frame used ({"video", "frame", "t", "width", "height", "rows", "names"}, or
    {"video", "frame", "t", "error"} for a frame that cannot be decoded or that the network cannot take), then a
    summary {"video", "frames" (used, failed ones included), "frames_failed", "frames_with_boxes", "boxes_per_class"[, "overlay"][, "warning"]}; an unreadable video: one
    {"video", "error"}."""
    from tqdm.auto import tqdm

    from ..flight.video import OnboardVideo
    from .video_predict import OVERLAY_WIDTH, _overlay_frame

    try:
        cap = open_video(path)
    except TrailnavError as e:
        yield {"video": str(path), "error": _message(e, str(path))}
        return
    fps, total = video_info(cap)
    frames = SkippingFrames(cap, every, max_frames, declared=total)
    writer, tmp = None, None
    if overlay is not None:
        overlay.parent.mkdir(parents=True, exist_ok=True)
        tmp = _partial(overlay)
        writer = OnboardVideo(tmp, fps=(fps or 30.0) / every)
    done, decoded, failed, with_boxes, per_class = 0, 0, 0, 0, {}  # done: frames used, decoded or not
    finished = False
    bar = tqdm(total=frames.expected(total), desc=path.name, unit="frame", disable=None if progress else True)
    try:
        for index, bgr in frames:
            if bgr is None:
                failed += 1
                done += 1
                yield {"video": str(path), "frame": index, "t": round(index / (fps or 30.0), 4),
                       "error": f"{path} frame {index}: cannot be decoded (damaged data), skipped"}
                continue
            t = round(frame_time_s(cap, index, fps), 4)
            rgb = np.ascontiguousarray(bgr[..., ::-1])
            rows = None
            try:
                r = det.result(rgb)
                rows = r["_rows"]
                yield {"video": str(path), "frame": index, "t": t, **_public(r)}
                with_boxes += bool(len(rows))
                for name in r["names"]:
                    per_class[name] = per_class.get(name, 0) + 1
            except TrailnavError as e:  # skipped and reported; the overlay keeps the frame, unboxed
                failed += 1
                yield {"video": str(path), "frame": index, "t": t,
                       "error": _message(e, f"{path} frame {index}")}
            done += 1
            decoded += 1
            if writer is not None:
                small = _overlay_frame(rgb)
                scale = small.shape[1] / rgb.shape[1] if rgb.shape[1] > OVERLAY_WIDTH else 1.0
                writer.add(draw_detections(small, rows if rows is not None else np.zeros((0, 6)), det.classes,
                                           scale))
            bar.update(1)
        finished = True
    finally:
        bar.close()
        cap.release()
        if writer is not None:
            writer.close()
            if finished and decoded:
                os.replace(tmp, overlay)
            else:
                tmp.unlink(missing_ok=True)
    if not decoded:
        yield {"video": str(path), "error": f"{path}: no frame could be decoded"}
        return
    summary = {"video": str(path), "frames": done, "frames_failed": failed, "frames_with_boxes": with_boxes,
               "boxes_per_class": dict(sorted(per_class.items())), "every": every,
               "fps": round(fps, 3) if fps else None}
    if overlay is not None:
        summary["overlay"] = str(overlay)
    short = frames.short_read(total)
    if short:
        summary["warning"] = f"{path}: {short}"
    yield summary


def detect_inputs(det: FileDetector, items: list[Item], overlays: dict[Path, Path], *, every: int = 1,
                  max_frames: int | None = None, progress: bool = True) -> Iterator[dict]:
    """Every input's results in order (``detect_image`` / ``detect_video``)."""
    for it in items:
        if it.error is not None:
            yield {"image": str(it.path), "error": it.error}
        elif it.kind == "video":
            yield from detect_video(det, it.path, overlays.get(it.path), every=every, max_frames=max_frames,
                                    progress=progress)
        else:
            yield detect_image(det, it.path, overlays.get(it.path))


def format_result(r: dict) -> str | None:
    """One human-readable line (None for a video frame: the video's summary line says it)."""
    where = r.get("image") or r.get("video")
    if "error" in r:
        return None
    if "frames" in r:
        counts = ", ".join(f"{n} {c}" for c, n in r["boxes_per_class"].items()) or "no boxes"
        wrote = f"; wrote {r['overlay']}" if "overlay" in r else ""
        return (f"{where}: {r['frames']} frames ({r['frames_failed']} failed), {r['frames_with_boxes']} with "
                f"boxes: {counts}{wrote}")
    if "frame" in r:
        return None
    boxes = "; ".join(f"{n} {row[1]:.2f} at x {row[2]} y {row[3]} w {row[4]} h {row[5]}"
                      for n, row in zip(r["names"], r["rows"])) or "nothing detected"
    wrote = f" (wrote {r['overlay']})" if "overlay" in r else ""
    return f"{Path(where).name}: {boxes}{wrote}"

