"""Predictions on image files: one result (or one clear error) per file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import TrailnavError
from ..images import PHOTO_SUFFIXES, read_image
from ..messages import TrailEstimate


@dataclass(frozen=True)
class FileResult:
    image: str
    estimate: TrailEstimate | None = None
    error: str | None = None

    def to_json(self) -> dict:
        if self.estimate is None:
            return {"image": self.image, "error": self.error}
        e = self.estimate
        out = {"image": self.image, "vo": [round(v, 6) for v in e.vo]}
        if e.has_lateral:
            out["lo"] = [round(v, 6) for v in e.lo]
        return out


def expand_folders(paths) -> list:
    """Each folder -> the images directly inside it (.jpg, .jpeg, .png, .bmp, .webp, in name order, hidden files
    left out); files stay as they are.
    A folder without images stays too, so that it gets its own error line."""
    out = []
    for p in map(Path, paths):
        found = sorted(f for f in p.iterdir() if f.suffix.lower() in PHOTO_SUFFIXES and f.is_file()
                       and not f.name.startswith(".")) if p.is_dir() else []  # not macOS's ._x.jpg
        out.extend(found or [p])
    return out


def predict_files(backend, paths) -> list[FileResult]:
    """Run ``backend`` on each image file (a folder: on its images); a missing or corrupt file, or a folder
    without images, gives an error result, not an exception."""
    results = []
    for p in expand_folders(paths):
        if p.is_dir():
            results.append(FileResult(str(p), error=f"{p}: a folder without images ({', '.join(PHOTO_SUFFIXES)})"))
            continue
        try:
            est = backend.predict(read_image(p), "rgb8")
            results.append(FileResult(str(p), est))
        except TrailnavError as e:
            msg = str(e)
            results.append(FileResult(str(p), error=msg if msg.startswith(str(p)) else f"{p}: {msg}"))
    return results


def format_result(r: FileResult) -> str:
    """One human-readable line."""
    if r.estimate is None:
        return f"{r.image}: error: {r.error}"
    e = r.estimate

    def head(name, v):
        best = ("left", "centre", "right")[max(range(3), key=lambda i: v[i])]
        return f"{name} L {v[0]:.3f} C {v[1]:.3f} R {v[2]:.3f} ({best})"

    parts = [head("orientation", e.vo)] + ([head("lateral", e.lo)] if e.has_lateral else [])
    return f"{Path(r.image).name}: " + " | ".join(parts)
