"""A picture of what augmentation does: rows of frames, each original followed by augmented copies."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import torch

from ..errors import BadInputError
from ..runs import check_output_file
from . import augment as A
from . import datasets as D

NAMES = ("L", "C", "R")
MAX_ROWS, MAX_COLUMNS = 64, 16  # a grid past this is megapixels nobody looks at


def _label(vo: int, lo: int) -> str:
    parts = []
    if vo >= 0:
        parts.append(f"vo {NAMES[vo]}")
    if lo >= 0:
        parts.append(f"lo {NAMES[lo]}")
    return " ".join(parts)


def augment_preview(data: str | Path, out: str | Path, n: int = 6, per_image: int = 5, preset: str = "paper",
                    seed: int = 0) -> Path:
    if not 1 <= n <= MAX_ROWS or not 1 <= per_image <= MAX_COLUMNS:
        raise BadInputError(f"--n must be 1-{MAX_ROWS} and --per-image 1-{MAX_COLUMNS}, got {n} and {per_image}")
    check_output_file(out, D.IMAGE_SUFFIXES)  # before reading and augmenting the frames
    cfg = A.augment_preset(preset)
    samples = D.scan(data)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(samples))
    pick, skipped = [], 0  # the first n readable frames of a random order: one corrupt file is not fatal
    for i in order:
        x = D.load_network_input(samples[i].path)
        if x is None:
            skipped += 1
        else:
            pick.append((int(i), x))
        if len(pick) == n:
            break
    if not pick:
        raise BadInputError(f"{data}: none of the {skipped} images could be read")
    if skipped:
        print(f"warning: skipped {skipped} unreadable image(s)", file=sys.stderr)
    g = torch.Generator().manual_seed(seed)
    rows = []
    for i, x in sorted(pick, key=lambda p: p[0]):
        s = samples[i]
        base = torch.from_numpy(x)[None].repeat(per_image, 1, 1, 1)
        vo = torch.full((per_image,), s.vo)
        lo = torch.full((per_image,), s.lo)
        p = A.sample_params(per_image, cfg, g)
        aug, vo2, lo2 = A.apply(base, vo, lo, p)
        tiles = [_tile(x, "original " + _label(s.vo, s.lo))]
        for j in range(per_image):
            # whole degrees as integers: "+0", never "-0" (lateral frames only: the virtual yaw)
            yaw = f" y{round(float(p.yaw_deg[j])):+d}" if p.yaw_deg is not None and s.vo < 0 else ""
            cap = (f"{_label(int(vo2[j]), int(lo2[j]))} s{p.scale[j]:.2f} r{round(float(p.angle_deg[j])):+d}{yaw}"
                   f"{' flip' if p.flip[j] else ''}{' blur' if p.blur[j] else ''}")
            tiles.append(_tile(aug[j].numpy(), cap))
        rows.append(np.concatenate(tiles, axis=1))
    grid = np.concatenate(rows, axis=0)
    out = Path(out)
    if not cv2.imwrite(str(out), grid):
        raise BadInputError(f"{out}: cannot write image")
    return out


def _tile(chw: np.ndarray, caption: str) -> np.ndarray:
    img = np.clip(chw.transpose(1, 2, 0), 0, 255).astype(np.uint8).copy()  # BGR, as OpenCV writes
    img = cv2.copyMakeBorder(img, 0, 18, 1, 1, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    cv2.putText(img, caption, (3, img.shape[0] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (0, 0, 0), 1, cv2.LINE_AA)
    return img
