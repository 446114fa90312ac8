"""Reading image files into uint8 RGB arrays, with one clear error per bad file."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .errors import BadInputError, TrailnavError

# what a folder of photos is searched for (predict, the photo demo, calibration frames); read_image reads any
# format OpenCV decodes when a file is named directly
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp")


def read_image(path: str | Path) -> np.ndarray:
    """An image file -> uint8 HxWx3 RGB. Decodes like redtail's tests (``cv::imread``, colour, 8 bit).

    Raises BadInputError naming the file for a missing, unreadable, empty, truncated or undecodable file.
    """
    p = Path(path)
    if not p.exists():
        raise BadInputError(f"{p}: no such file")
    if p.is_dir():
        raise BadInputError(f"{p}: is a directory, not an image")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise BadInputError(f"{p}: cannot read ({e.strerror or e})") from None
    if not data:
        raise BadInputError(f"{p}: empty file")
    if data[:2] == b"\xff\xd8" and b"\xff\xd9" not in data[-1024:]:
        # OpenCV decodes a truncated JPEG with a grey bottom and only a warning; refuse it instead.
        raise BadInputError(f"{p}: truncated JPEG (no end-of-image marker)")
    bgr, complaint = decode_bgr(data)
    if complaint:
        raise BadInputError(f"{p}: damaged JPEG ({complaint.removeprefix('Corrupt JPEG data: ')})")
    if bgr is None:
        raise BadInputError(f"{p}: not an image OpenCV can decode (corrupt or unknown format)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# libjpeg's complaints about damaged data, which it prints on the process's stderr and decodes past (garbage
# or grey where the damage is); libjpeg-turbo's wording
_LIBJPEG_DAMAGE = ("Corrupt JPEG data", "Premature end of JPEG file", "Invalid SOS parameters",
                   "Unsupported marker type", "Bogus ")


def decode_bgr(data: bytes | np.ndarray) -> tuple[np.ndarray | None, str | None]:
    """OpenCV's colour decode -> (BGR uint8 or None, libjpeg's complaint or None).

    A damaged JPEG often decodes, with garbage where the damage is and a line from libjpeg on the C-level stderr
    (before our own one-line error, and saying nothing to a user). For JPEG data, that stream is caught here for
    the decode's few milliseconds and a complaint is returned instead; anything else written there meanwhile is
    passed on."""
    buf = np.frombuffer(data, np.uint8) if isinstance(data, (bytes, bytearray)) else data
    if buf.size < 2 or buf[0] != 0xFF or buf[1] != 0xD8:
        return cv2.imdecode(buf, cv2.IMREAD_COLOR), None
    import sys
    import tempfile

    try:
        sys.stderr.flush()
    except (AttributeError, OSError, ValueError):
        pass
    with tempfile.TemporaryFile() as caught:
        try:
            saved = os.dup(2)
        except OSError:  # no stderr at all (a daemon): nothing to catch
            return cv2.imdecode(buf, cv2.IMREAD_COLOR), None
        try:
            os.dup2(caught.fileno(), 2)
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        caught.seek(0)
        text = caught.read().decode("utf-8", "replace")
    damage = [line for line in text.splitlines() if line.startswith(_LIBJPEG_DAMAGE)]
    rest = "".join(line + "\n" for line in text.splitlines() if line and line not in damage)
    if rest:
        os.write(2, rest.encode())
    return img, ("; ".join(damage) if damage else None)


def encode_jpeg(image: np.ndarray, quality: int = 92, bgr: bool = False) -> bytes:
    """A uint8 HxWx3 RGB (or, ``bgr``, OpenCV's BGR: no channel swap) array -> JPEG bytes."""
    pixels = image if bgr else np.ascontiguousarray(image[..., ::-1])
    ok, buf = cv2.imencode(".jpg", pixels, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise TrailnavError("JPEG encoding failed")
    return buf.tobytes()


def open_video(path: str | Path):
    """A ``cv2.VideoCapture`` on a video file, or a BadInputError naming the file (missing, not a video)."""
    p = Path(path)
    if not p.is_file():
        raise BadInputError(f"{p}: no such video file" if not p.exists() else f"{p}: not a file")
    # FFmpeg's own lines ("moov atom not found") would come before our one-line error and say less; a user who
    # wants them sets OPENCV_FFMPEG_LOGLEVEL (e.g. 24) themselves
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    cap = cv2.VideoCapture(str(p))
    if not cap.isOpened():
        raise BadInputError(f"{p}: cannot open as a video (corrupt, or a format OpenCV's FFmpeg cannot read)")
    return cap


def video_info(cap) -> tuple[float | None, int | None]:
    """(frames per second, frame count) as the container declares them; None where it does not say or says
    nonsense (raw streams report negative counts, some containers no rate)."""
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    count = cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0
    count = int(count) if np.isfinite(count) and 0 < count < 1e9 else None
    return (fps if np.isfinite(fps) and 0 < fps < 1e4 else None), count


def frame_time_s(cap, index: int, fps: float | None) -> float:
    """The decoded frame's timestamp (right for variable-rate phone footage), else index / fps (30 if unknown)."""
    ms = float(cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
    if np.isfinite(ms) and (ms > 0 or index == 0):
        return ms / 1000.0
    return index / (fps or 30.0)


class SampledFrames:
    """Every ``every``-th decoded frame of an open video as (frame index, BGR array), at most ``limit`` of them;
    iteration stops at the end or at an undecodable tail. ``decoded`` counts every frame read so far."""

    def __init__(self, cap, every: int = 1, limit: int | None = None):
        self.cap, self.every, self.limit = cap, every, limit
        self.decoded = self.taken = 0

    def short_read(self, declared: int | None) -> str | None:
        """After iteration: a warning if the video ended well before the frames its container declares (a
        damaged or cut-off end), unless ``limit`` stopped it first; else None."""
        if not declared or (self.limit is not None and self.taken >= self.limit) or self.decoded >= declared * 0.98:
            return None
        return f"decoded {self.decoded} of the {declared} frames the video declares (a damaged end?)"

    def expected(self, declared: int | None) -> int | None:
        """How many frames iteration will give for a video that declares ``declared`` frames (None: unknown)."""
        if not declared:
            return None
        n = -(-declared // self.every)
        return n if self.limit is None else min(n, self.limit)

    def __iter__(self):
        self.taken = 0
        while self.limit is None or self.taken < self.limit:
            ok, bgr = self.cap.read()
            if not ok or bgr is None:
                return
            index, self.decoded = self.decoded, self.decoded + 1
            if index % self.every == 0:
                self.taken += 1
                yield index, bgr
