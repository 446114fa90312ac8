"""The photo demo: TrailNet on redtail's real test photos -> a PNG grid with the six probabilities + JSON.

The photos are redtail's unit-test images, shipped in the package (``trailnav/assets/redtail_photos``, with
redtail's BSD-3 licence), so an installed wheel runs the demo without a checkout. redtail's expected outputs need
its trained weights, which we do not have; they are shown beside ours for reference, never asserted.
"""

from __future__ import annotations

import os
import time
from importlib import resources
from pathlib import Path

import numpy as np

from .. import nets
from ..errors import BadInputError
from ..images import PHOTO_SUFFIXES, read_image
from ..runs import start_run, write_json
from .backends import create_backend
from .weights import shipped_model_or_none

# redtail's tests.cpp expectations with its released TrailNet weights (FP32), realdata/README.md.
REDTAIL_EXPECTED = {
    "rot_l.jpg": [0.932, 0.060, 0.006, 0.080, 0.848, 0.071],
    "rot_c.jpg": [0.040, 0.958, 0.001, 0.488, 0.375, 0.135],
    "rot_r.jpg": [0.000, 0.027, 0.971, 0.036, 0.407, 0.555],
    "tran_l.jpg": [0.011, 0.988, 0.000, 0.981, 0.008, 0.009],
    "tran_r.jpg": [0.000, 0.855, 0.144, 0.013, 0.031, 0.954],
}
LABELS = ("vo L", "vo C", "vo R", "lo L", "lo C", "lo R")


def packaged_photos_dir() -> Path:
    """redtail's five trail photos as installed with the package."""
    return Path(str(resources.files("trailnav") / "assets" / "redtail_photos"))


def default_photos_dir() -> Path:
    """``$TRAILNAV_REALDATA/redtail_tests`` when that is set (a full copy of the real data), else the photos the
    package ships."""
    env = os.environ.get("TRAILNAV_REALDATA")
    return Path(env) / "redtail_tests" if env else packaged_photos_dir()


def run_photo_demo(photos_dir=None, out_dir="runs/demo", model_path=None, backend: str = "torch-fp32",
                   warn=print) -> dict:
    """Predict every photo, draw the grid, write ``photos.png`` + ``predictions.json`` (+ ``run.json``)."""
    photos_dir = Path(photos_dir) if photos_dir else default_photos_dir()
    photos = sorted(p for p in photos_dir.glob("*") if p.suffix.lower() in PHOTO_SUFFIXES and p.is_file()
                    and not p.name.startswith("."))
    if not photos:
        raise BadInputError(f"{photos_dir}: no photos ({', '.join(PHOTO_SUFFIXES)}) found; pass --photos-dir DIR")
    if model_path is None:
        model_path = shipped_model_or_none()
    if model_path is None:
        warn("warning: no trained model (models/trailnet.safetensors) yet: using a RANDOM-INIT TrailNet (seed 0); "
             "its outputs mean nothing")
        be = create_backend(backend, model=nets.build("trailnet", seed=0),
                            meta={"arch": "trailnet", "provenance": {"source": "random-init, seed 0"}})
        model_label = "random-init TrailNet (untrained)"
    else:
        be = create_backend(backend, model_path)
        model_label = f"{be.arch} from {model_path}"
    rows, images = [], []
    for p in photos:
        try:
            img = read_image(p)
        except BadInputError as e:
            warn(f"warning: {e}")
            continue
        t0 = time.perf_counter()
        est = be.predict(img)
        rows.append({"image": str(p), "vo": list(est.vo), "lo": list(est.lo) if est.has_lateral else None,
                     "ms": round((time.perf_counter() - t0) * 1e3, 2),
                     "redtail_reference": REDTAIL_EXPECTED.get(p.name)})
        images.append(img)
    if not rows:  # (before the run folder is made: a failed demo leaves none)
        raise BadInputError(f"{photos_dir}: none of the {len(photos)} photos could be read")
    out = start_run(out_dir, "photo-demo", {"photos_dir": str(photos_dir), "model": str(model_path),
                                            "backend": backend}, seed=0)
    result = {"model": model_label, "trained": model_path is not None, "backend": backend,
              "provenance": be.meta.get("provenance"), "predictions": rows,
              "note": "redtail_reference = redtail's outputs with its released trained weights (not available "
                      "here), for comparison only"}
    write_json(out / "predictions.json", result)
    draw_grid(images, rows, out / "photos.png", title=f"TrailNet on redtail's test photos: {model_label}")
    result["image"] = str(out / "photos.png")
    result["json"] = str(out / "predictions.json")
    return result


def draw_grid(images, rows, path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(images)
    cols = min(3, n)
    grid_rows = (n + cols - 1) // cols
    fig = plt.figure(figsize=(4.2 * cols, 4.4 * grid_rows))
    gs = fig.add_gridspec(2 * grid_rows, cols, height_ratios=[3, 1.4] * grid_rows, hspace=0.35, wspace=0.15)
    colours = ["#4c72b0"] * 3 + ["#dd8452"] * 3
    for i, (img, row) in enumerate(zip(images, rows)):
        r, c = divmod(i, cols)
        ax = fig.add_subplot(gs[2 * r, c])
        ax.imshow(img)
        ax.set_title(Path(row["image"]).name, fontsize=10)
        ax.axis("off")
        bx = fig.add_subplot(gs[2 * r + 1, c])
        probs = row["vo"] + (row["lo"] or [np.nan] * 3)
        bx.bar(range(6), probs, color=colours)
        ref = row.get("redtail_reference")
        if ref:
            bx.scatter(range(6), ref, marker="_", s=200, color="black", zorder=3, label="redtail (its weights)")
            bx.legend(fontsize=6, loc="upper right", frameon=False)
        bx.set_xticks(range(6), LABELS, fontsize=7)
        bx.set_ylim(0, 1.05)
        bx.tick_params(axis="y", labelsize=7)
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
