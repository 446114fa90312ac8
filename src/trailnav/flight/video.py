"""The onboard video: camera frames with TrailNet's predictions and the steering drawn on them (H.264 mp4)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import imageio_ffmpeg
import numpy as np

from ..errors import TrailnavError
from ..messages import TrailEstimate

_HEAD_COLOURS = ((60, 170, 255), (230, 230, 230), (255, 140, 60))  # RGB bars for left, centre, right


def draw_overlay(frame_rgb: np.ndarray, est: TrailEstimate | None, *, turn_rad: float | None = None,
                 overriding: bool = False, text: str = "") -> np.ndarray:
    """A copy of the frame with both heads' probabilities as bars, the turn as an arrow, and a status line."""
    img = np.ascontiguousarray(frame_rgb[..., :3]).copy()
    h, w = img.shape[:2]
    u = max(1, round(w / 320))  # scale line widths and text with the frame size
    bar_w, bar_h, gap = 12 * u, 30 * u, 3 * u
    if est is not None:
        heads = [("vo", est.vo)] + ([("lo", est.lo)] if est.has_lateral else [])
        for row, (name, probs) in enumerate(heads):
            y0 = 4 * u + row * (bar_h + 10 * u)
            cv2.putText(img, name, (4 * u, y0 + bar_h), cv2.FONT_HERSHEY_SIMPLEX, 0.35 * u, (255, 255, 255), u,
                        cv2.LINE_AA)
            for i, p in enumerate(probs):
                x0 = 22 * u + i * (bar_w + gap)
                cv2.rectangle(img, (x0, y0), (x0 + bar_w, y0 + bar_h), (40, 40, 40), -1)
                top = y0 + bar_h - int(round(max(0.0, min(1.0, p)) * bar_h))
                cv2.rectangle(img, (x0, top), (x0 + bar_w, y0 + bar_h), _HEAD_COLOURS[i], -1)
    if turn_rad is not None and math.isfinite(turn_rad):
        cx, cy, r = w // 2, h - 8 * u, 40 * u
        tip = (int(cx - r * math.sin(turn_rad)), int(cy - r * math.cos(turn_rad)))  # CCW positive = left
        cv2.arrowedLine(img, (cx, cy), tip, (255, 255, 0), 2 * u, cv2.LINE_AA, tipLength=0.25)
    if overriding:
        cv2.rectangle(img, (0, 0), (w - 1, h - 1), (255, 40, 40), 3 * u)
        cv2.putText(img, "SAFETY PILOT", (w - 110 * u, 14 * u), cv2.FONT_HERSHEY_SIMPLEX, 0.45 * u,
                    (255, 60, 60), u, cv2.LINE_AA)
    if text:
        cv2.putText(img, text, (4 * u, h - 4 * u), cv2.FONT_HERSHEY_SIMPLEX, 0.32 * u, (255, 255, 255), u,
                    cv2.LINE_AA)
    return img


def draw_depth(frame_rgb: np.ndarray, pixels: np.ndarray, depth_m: np.ndarray, far_m: float = 12.0) -> np.ndarray:
    """A copy of the frame with each odometry point drawn as a dot in the jet colour map of its metric depth (red
    near, blue at ``far_m`` and beyond), as the paper's DSO figure shows depth."""
    img = np.ascontiguousarray(frame_rgb[..., :3]).copy()
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(depth_m, dtype=np.float64).reshape(-1)
    ok = np.isfinite(d) & np.isfinite(px).all(axis=1)
    if not ok.any():
        return img
    level = np.clip(255.0 * (1.0 - d[ok] / far_m), 0, 255).astype(np.uint8)  # near -> 255 -> red in COLORMAP_JET
    colours = cv2.applyColorMap(level.reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)[:, ::-1]  # BGR -> RGB
    r = max(1, round(img.shape[1] / 320))
    for (u, v), c in zip(px[ok].astype(int), colours):
        cv2.circle(img, (int(u), int(v)), r, tuple(int(x) for x in c), -1, cv2.LINE_AA)
    return img


class OnboardVideo:
    """Writes RGB frames to an H.264 mp4 through imageio-ffmpeg. Frames smaller than ``min_width`` are
    enlarged (so the overlay text is readable); sizes are rounded to even numbers for yuv420p.

    With ``background=True`` the enlarging and the pipe to the encoder run on a thread of their own
    (``SerialWorker``, in order, nothing dropped): a flight's main thread then only hands the frame over.
    ``add`` must then get a frame nobody modifies afterwards (``draw_overlay`` returns a fresh one)."""

    def __init__(self, path, fps: float, *, min_width: int = 640, quality: int = 5, background: bool = False) -> None:
        self.path = Path(path)
        self.fps = fps
        self.min_width = min_width
        self.quality = quality
        self._gen = None
        self._size: tuple[int, int] | None = None
        self.frames = 0
        self._worker = None
        if background:
            from .background import SerialWorker

            self._worker = SerialWorker(name="video")

    def _open(self, w: int, h: int) -> None:
        scale = max(1, math.ceil(self.min_width / w))
        self._size = ((w * scale) // 2 * 2, (h * scale) // 2 * 2)
        self._gen = imageio_ffmpeg.write_frames(
            str(self.path), self._size, fps=self.fps, codec="libx264", macro_block_size=1, quality=self.quality,
            ffmpeg_log_level="error", output_params=["-preset", "ultrafast"])
        self._gen.send(None)

    def add(self, frame_rgb: np.ndarray) -> None:
        if self._worker is not None:
            self._worker.submit(self._add, frame_rgb)
        else:
            self._add(frame_rgb)

    def _add(self, frame_rgb: np.ndarray) -> None:
        if self._gen is None:
            self._open(frame_rgb.shape[1], frame_rgb.shape[0])
        if (frame_rgb.shape[1], frame_rgb.shape[0]) != self._size:
            frame_rgb = cv2.resize(frame_rgb, self._size, interpolation=cv2.INTER_LINEAR)
        try:
            self._gen.send(np.ascontiguousarray(frame_rgb[..., :3]))
        except (OSError, StopIteration, RuntimeError) as e:
            first_line = str(e).partition("\n")[0] or type(e).__name__  # imageio appends ffmpeg's whole stderr
            raise TrailnavError(f"{self.path}: the video encoder failed ({first_line})") from None
        self.frames += 1

    def close(self) -> None:
        """Encode what is still queued and finish the file (raises the encoder's error, if any)."""
        try:
            if self._worker is not None:
                self._worker.close()
        finally:
            if self._gen is not None:
                self._gen.close()
                self._gen = None


def read_video_frames(path) -> tuple[int, tuple[int, int]]:
    """Decode a video to count its frames (used to check what we wrote): (frames, (width, height))."""
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = gen.__next__()
    n = sum(1 for _ in gen)
    return n, tuple(meta["size"])
