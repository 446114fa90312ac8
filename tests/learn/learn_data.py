"""Tiny datasets drawn with numpy/OpenCV in the layouts the loaders read (no simulator needed)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np



def trail_image(cls: int, kind: str = "vo", size=(96, 54), seed: int = 0) -> np.ndarray:
    """A synthetic 'trail' picture whose class is visible: a bright band placed left/centre/right (vo) or a
    green patch in the lower half shifted (lo). Noise makes every frame different."""
    w, h = size
    rng = np.random.default_rng(seed)
    img = (rng.random((h, w, 3)) * 60 + 40).astype(np.uint8)
    x0 = [0, w // 3, 2 * w // 3][cls]
    if kind == "vo":
        img[:, x0:x0 + w // 3] = (200, 220, 180)
    else:
        img[h // 2:, x0:x0 + w // 3] = (10, 200, 10)
    return img


def write_frames(folder: Path, n: int, cls: int, kind: str = "vo", name=lambda k: f"frame{k}.jpg",
                 seed: int = 0) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(n):
        p = folder / name(k)
        cv2.imwrite(str(p), trail_image(cls, kind, seed=seed * 1000 + k))
        out.append(p)
    return out


def make_idsia(root: Path, trails=("001", "002"), n=6, seed=0) -> Path:
    for ti, t in enumerate(trails):
        for cam, cls in (("lc", 0), ("sc", 1), ("rc", 2)):
            write_frames(root / t / "videos" / cam / f"{26804209 + cls}.frames", n, cls, "vo",
                         seed=seed + ti * 7 + cls)
    return root


def make_lateral(root: Path, trails=("001",), n=6, seed=0) -> Path:
    for ti, t in enumerate(trails):
        for pos, cls in (("left", 0), ("centre", 1), ("right", 2)):
            write_frames(root / t / "lateral" / pos / "cam.frames", n, cls, "lo", seed=seed + 50 + ti * 7 + cls)
    return root


def write_geometry_labels(root: Path, offsets: dict[str, float] | None = None) -> None:
    """A simulator-style NNN/labels.csv for every trail of a lateral dataset made by ``make_lateral``: each
    image's lateral offset (camera left +0.5 m / centre 0 / right -0.5 m, as the rig) and a small yaw error."""
    offsets = offsets or {"left": 0.5, "centre": 0.0, "right": -0.5}
    for tdir in sorted(p for p in root.iterdir() if (p / "lateral").is_dir()):
        lines = ["path,yaw_error_rad,lateral_offset_m,pitch"]
        for k, img in enumerate(sorted((tdir / "lateral").rglob("*.jpg"))):
            pos = img.relative_to(tdir / "lateral").parts[0]
            lines.append(f"{img.relative_to(root).as_posix()},{0.01 * (k % 5 - 2):.4f},{offsets[pos]:.4f},0.2")
        (tdir / "labels.csv").write_text("\n".join(lines) + "\n")
