"""Your own trail footage as training data: video files -> the folder layouts `trailnav train` and `eval` read.

One call imports the videos of one camera of one trail (a label): ``lc`` / ``sc`` / ``rc`` (the IDSIA rig's
left-, straight- and right-looking cameras: orientation) go to ``NNN/videos/<label>/<video>.frames/``,
``left`` / ``centre`` / ``right`` (a camera shifted left of, onto or right of the trail centre: lateral offset)
to ``NNN/lateral/<label>/...``, and ``<pos>_<view>`` (e.g. ``left_sc``, both) to ``NNN/nine/<label>/...``, the
simulator's layouts (docs/training.md). Frames are written as JPEG through a rename, so a killed import leaves
no half file, and a rerun with the same settings keeps what is there and writes the rest. ``import.json`` in
the output root holds one record per frames folder (video, label, settings, frame counts; ``complete`` false
from before the first frame until the last), kept under a lock, so imports of several cameras into one root
may run side by side.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import re
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BadInputError
from ..images import SampledFrames, encode_jpeg, open_video, video_info
from ..runs import process_alive, process_identity, write_bytes_atomic, write_json
from .datasets import LO_CLASSES, VO_CLASSES

MANIFEST = "import.json"
LOCK = ".import.lock"
_NINE = re.compile(r"^(left|centre|right)_(lc|sc|rc)$")


@dataclass(frozen=True)
class ImportSettings:
    trail: int
    label: str
    every: int = 1  # keep every Nth frame (neighbouring video frames are near duplicates)
    size: tuple[int, int] | None = (320, 180)  # None: the video's own size; default: the network's input
    max_frames: int | None = None  # at most this many frames per video
    quality: int = 92

    @property
    def layout(self) -> str:
        if self.label in VO_CLASSES:
            return "videos"
        if self.label in LO_CLASSES:
            return "lateral"
        return "nine"

    def validate(self) -> "ImportSettings":
        if not (1 <= self.trail <= 999):
            raise BadInputError(f"--trail must be 1-999 (folders are NNN), got {self.trail}")
        if self.label not in VO_CLASSES and self.label not in LO_CLASSES and not _NINE.match(self.label):
            raise BadInputError(f"--label {self.label!r}: choose lc, sc or rc (orientation), left, centre or right "
                                f"(lateral offset), or POS_VIEW such as left_sc (both)")
        if self.every < 1:
            raise BadInputError(f"--every must be >= 1, got {self.every}")
        if self.max_frames is not None and self.max_frames < 1:
            raise BadInputError(f"--max-frames must be >= 1, got {self.max_frames}")
        if not (1 <= self.quality <= 100):
            raise BadInputError(f"--quality must be 1-100, got {self.quality}")
        return self

    def recorded(self) -> dict:
        """What must match for a rerun to add to an earlier import of the same video."""
        return {"every": self.every, "size": list(self.size) if self.size else "native",
                "max_frames": self.max_frames, "quality": self.quality}


def canonical_label(label: str) -> str:
    return label.strip().lower().replace("center", "centre")


def frames_folder(out: Path, s: ImportSettings, video: Path) -> Path:
    return Path(out) / f"{s.trail:03d}" / s.layout / s.label / f"{video.name}.frames"


def _read_manifest(out: Path) -> dict:
    p = Path(out) / MANIFEST
    if not p.is_file():
        return {"format": "trailnav video import", "imports": []}
    try:
        m = json.loads(p.read_text())
        if not isinstance(m.get("imports"), list):
            raise ValueError("no imports list")
        return m
    except (OSError, ValueError, AttributeError) as e:
        raise BadInputError(f"{p}: unreadable import record ({e}); move it away to start the record afresh") from None


@contextlib.contextmanager
def _locked_manifest(out: Path):
    """The import record, read under an exclusive lock and written back on leaving: imports of other cameras
    into the same root may run side by side."""
    import fcntl  # POSIX (the project's platforms); imported here so the module itself loads anywhere

    out.mkdir(parents=True, exist_ok=True)
    with open(out / LOCK, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            manifest = _read_manifest(out)
            yield manifest
            write_json(out / MANIFEST, manifest)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def fingerprint(video: Path) -> str:
    """Who a video is, wherever it lies: its size and the hash of its first MiB (a card remounted elsewhere, a
    copy, keep their frames folder; another clip of the same file name does not)."""
    with open(video, "rb") as f:
        head = f.read(1 << 20)
    return f"{video.stat().st_size}:{hashlib.sha256(head).hexdigest()[:16]}"


def _has_frames(out: Path, rec: dict) -> bool:
    folder = out / str(rec.get("folder", ""))
    return folder.is_dir() and any(folder.glob("frame*.jpg"))


def _put(manifest: dict, folder: str, rec: dict | None) -> None:
    """Replace (``rec``) or drop (None) the record of one frames folder."""
    manifest["imports"] = [r for r in manifest["imports"] if r.get("folder") != folder] + ([rec] if rec else [])


def _owner() -> dict:
    """Who is importing: a record carries it until it is complete, so a side-by-side import can see it is live."""
    return {**process_identity(), "call": uuid.uuid4().hex[:12]}


def _running(rec: dict, me: dict | None) -> bool:
    """Whether another import call is writing ``rec`` now (its process alive, not this call); a killed import's
    record binds only through its frames."""
    o = rec.get("owner")
    if rec.get("complete") or not isinstance(o, dict):
        return False
    if me is not None and o.get("call") == me.get("call"):
        return False
    return process_alive(o)


def _check_against_earlier(manifest: dict, s: ImportSettings, v: Path, out: Path, print_: str,
                           me: dict | None = None) -> None:
    folder = str(frames_folder(out, s, v).relative_to(out))
    for rec in manifest["imports"]:
        # a record whose frames are gone (or never came) binds nothing, unless its import is running now (it
        # has not written a frame yet): two imports of one video under two labels side by side must not both pass
        if not _has_frames(out, rec) and not _running(rec, me):
            continue
        if rec.get("folder") == folder and rec.get("fingerprint") != print_:
            raise BadInputError(f"{v}: {folder} holds the frames of another video of the same name, "
                                f"{rec.get('video')}; rename one of them, or import it as another --trail")
        if rec.get("folder") == folder and rec.get("settings") != s.recorded():
            raise BadInputError(f"{v}: already imported to {folder} with {rec.get('settings')}; rerun with those "
                                f"settings to finish it, or delete {out / folder} to redo it")
        if rec.get("fingerprint") == print_ and rec.get("trail") == s.trail and rec.get("label") != s.label:
            now = " (being imported now)" if _running(rec, me) else ""
            raise BadInputError(f"{v}: already imported as {rec.get('label')!r} of trail {s.trail:03d} "
                                f"({rec.get('folder')}){now}; one camera, one label")


def incomplete_imports(root: str | Path) -> list[str]:
    """Frames folders under ``root`` whose import did not finish (killed, or still running), per import.json."""
    root = Path(root)
    if not (root / MANIFEST).is_file():
        return []
    try:
        manifest = _read_manifest(root)
    except BadInputError:
        return []
    return [str(r.get("folder")) for r in manifest["imports"] if not r.get("complete") and _has_frames(root, r)]


def running_imports(root: str | Path) -> set[str]:
    """Frames folders under ``root`` that a live import is writing now (a subset of ``incomplete_imports``)."""
    try:
        manifest = _read_manifest(Path(root))
    except BadInputError:
        return set()
    return {str(r.get("folder")) for r in manifest["imports"] if _running(r, None)}


def _resized(frame: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    import cv2

    if size is None or (frame.shape[1], frame.shape[0]) == tuple(size):
        return frame
    return cv2.resize(frame, tuple(size), interpolation=cv2.INTER_AREA)  # area: no aliasing when shrinking


def import_videos(videos, out: str | Path, settings: ImportSettings, progress: bool = True) -> dict:
    """Import ``videos`` (one camera of one trail) into ``out``; returns a summary (also in import.json)."""
    from tqdm.auto import tqdm

    s = settings.validate()
    out = Path(out)
    videos = [Path(v) for v in videos]
    if not videos:
        raise BadInputError("no videos given")
    if out.exists() and not out.is_dir():
        raise BadInputError(f"{out}: is a file; --out names a folder")
    names = [v.name for v in videos]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise BadInputError(f"{', '.join(twice)}: two videos of one name would share a frames folder; rename one, "
                            f"or import it as another --trail")
    for v in videos:  # every video opens before anything is written
        open_video(v).release()
    prints = {v: fingerprint(v) for v in videos}
    me = _owner()
    if (out / MANIFEST).is_file():
        manifest = _read_manifest(out)
        for v in videos:
            _check_against_earlier(manifest, s, v, out, prints[v], me)
    summary = []
    for v in videos:
        dest = frames_folder(out, s, v)
        rec = {"video": str(v.resolve()), "fingerprint": prints[v], "trail": s.trail, "label": s.label,
               "layout": s.layout, "folder": str(dest.relative_to(out)), "settings": s.recorded(), "complete": False,
               "owner": me}
        with _locked_manifest(out) as manifest:  # recorded before the first frame: a killed import is known
            _check_against_earlier(manifest, s, v, out, prints[v], me)
            finished = next((r for r in manifest["imports"] if r.get("folder") == rec["folder"] and r.get("complete")),
                            None)
            if finished is not None:  # a failed rerun must not lose the counts of the import that finished
                rec = {**finished, "video": rec["video"], "fingerprint": rec["fingerprint"], "complete": False,
                       "owner": me, "rerun": True}
            _put(manifest, rec["folder"], rec)
        cap = bar = None
        try:
            cap = open_video(v)
            fps, total = video_info(cap)
            dest.mkdir(parents=True, exist_ok=True)
            frames = SampledFrames(cap, s.every, s.max_frames)
            written = kept = 0
            bar = tqdm(total=frames.expected(total), desc=f"{v.name} -> {dest.relative_to(out)}", unit="frame",
                       disable=not progress)
            for index, bgr in frames:
                path = dest / f"frame{index:06d}.jpg"
                if path.is_file():
                    kept += 1
                else:
                    write_bytes_atomic(path, encode_jpeg(_resized(bgr, s.size), s.quality, bgr=True))
                    written += 1
                bar.update(1)
        except BaseException:  # stopped (Ctrl-C, a full disk): the record stays, no longer held by a live import
            with contextlib.suppress(Exception), _locked_manifest(out) as manifest:
                for r in manifest["imports"]:
                    if r.get("folder") == rec["folder"]:
                        r.pop("owner", None)
            raise
        finally:
            if bar is not None:
                bar.close()
            if cap is not None:
                cap.release()
        read = frames.decoded
        if written + kept == 0:  # nothing imported: no record and no empty folder to bind a retry
            with _locked_manifest(out) as manifest:  # (a finished import's record stays as it was)
                _put(manifest, rec["folder"], finished)
            with contextlib.suppress(OSError):
                dest.rmdir()
            raise BadInputError(f"{v}: no frame could be decoded")
        rec.pop("rerun", None)
        rec.pop("owner", None)
        rec.update({"complete": True, "frames": written + kept, "frames_written": written, "frames_kept": kept,
                    "video_frames_read": read, "video_frames_said": total,
                    "fps": round(fps, 3) if fps else None,
                    "imported": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")})
        short = frames.short_read(total)
        if short:
            rec["warning"] = short
            print(f"[trailnav] warning: {v}: {short}")
        with _locked_manifest(out) as manifest:  # re-read: another camera's import may have added its records
            _put(manifest, rec["folder"], rec)
        summary.append(rec)
    return {"out": str(out), "imports": summary, "frames": sum(r["frames"] for r in summary)}


def warn_incomplete(roots) -> None:
    """One warning line per frames folder whose import did not finish (what train and data inspect print)."""
    import sys

    for root in roots:
        running = running_imports(root)
        for folder in incomplete_imports(root):
            if folder in running:
                print(f"[trailnav] warning: {Path(root) / folder}: is being imported now (import.json); its frames "
                      f"are not all there yet", file=sys.stderr)
            else:
                print(f"[trailnav] warning: {Path(root) / folder}: its import did not finish (import.json); rerun "
                      f"`trailnav data import-video` with the same settings to complete it", file=sys.stderr)


def imported_trails(root: str | Path) -> set[str] | None:
    """The trail folders (NNN) under ``root`` that import.json records footage for: an empty set without
    import.json, None when it exists but cannot be read (every trail of the root may be footage then)."""
    try:
        manifest = _read_manifest(Path(root))
    except BadInputError:
        return None
    return {str(r.get("folder", "")).split("/")[0] for r in manifest["imports"] if isinstance(r, dict)}
