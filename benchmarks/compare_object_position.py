"""How well a box alone tells how far to the side of the drone's heading an object stands: the two estimates of
``trailnav.perception.object_position`` (class height; feet on the ground plane) and their combination, on the
ground-truth boxes of a simulated detection dataset (validation worlds), against the object's true offset.

The camera's height above the ground is taken from the terrain under the camera (what the downward range finder
measures), its attitude from the frame's recorded pose (what the autopilot's estimate gives in flight).

    python benchmarks/compare_object_position.py DATASET_DIR [--classes person,dog,horse] [--limit 2]

Prints, per estimate, the median / p90 absolute error (m), and for the stop rule "offset <= limit": how many
objects truly within 1 m of the axis it keeps (must be all), and how many truly beyond limit + 1 m it drops.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from trailnav.messages import Detection
from trailnav.perception.detect import VOC_CLASSES
from trailnav.perception.object_position import ground_offset_m, height_offset_m
from trailnav.sim.camera import CameraConfig, camera_rotation
from trailnav.sim.dataset import DatasetConfig, trail_world_config
from trailnav.sim.world import generate_world


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--classes", default="person,dog,horse")
    ap.add_argument("--limit", type=float, default=2.0)
    ap.add_argument("--detector", action="store_true",
                    help="use the shipped detector's box matching each ground-truth box (IoU >= 0.3, prob >= 0.3) "
                         "instead of the ground-truth box; unmatched objects are left out")
    ap.add_argument("--max-distance", type=float, default=30.0, help="only objects nearer than this (m)")
    a = ap.parse_args()
    coco = json.loads((a.dataset / "annotations.json").read_text())
    images = {im["id"]: im for im in coco["images"]}
    cfg = DatasetConfig(**json.loads((a.dataset / "dataset.json").read_text())["config"])
    wanted = {VOC_CLASSES.index(c) for c in a.classes.split(",")}
    worlds: dict = {}
    detect = _detector() if a.detector else None
    found: dict = {}
    rows = []
    for ann in coco["annotations"]:
        if ann["category_id"] not in wanted or ann["distance_m"] > a.max_distance:
            continue
        im = images[ann["image_id"]]
        seed = im["world_seed"]
        if seed not in worlds:
            worlds[seed] = generate_world(seed, trail_world_config(cfg, seed))
        world = worlds[seed]
        obj = next(o for o in world.objects if o.id == ann["object"])
        cam = im["camera"]
        pos = np.asarray(cam["position"], float)
        yaw = cam["yaw"]
        rel = obj.position[:2] - pos[:2]
        ahead = math.cos(yaw) * rel[0] + math.sin(yaw) * rel[1]
        true_right = math.sin(yaw) * rel[0] - math.cos(yaw) * rel[1]
        if ahead <= 0:
            continue
        K = CameraConfig(im["width"], im["height"], cam["hfov_deg"]).K
        R_level = camera_rotation(0.0, cam["pitch"], cam["roll"])
        height = pos[2] - world.terrain.height_at(pos[0], pos[1])
        x, y, w, h = ann["bbox"]
        box = Detection(ann["category_id"], VOC_CLASSES[ann["category_id"]], 1.0, x, y, w, h)
        if detect is not None:
            if im["id"] not in found:
                found[im["id"]] = detect(a.dataset / "images" / im["file_name"])
            box = _match(box, found[im["id"]])
            if box is None:
                continue
        hb = height_offset_m(box, im["width"])
        gb = ground_offset_m(box, K, R_level, height)
        known = [e for e in (hb, gb) if e is not None]
        both = min(known, key=abs) if known else None
        rows.append((true_right, hb, gb, both, ann["occlusion"], ann["truncated"]))
    print(f"{len(rows)} boxes of {a.classes} within {a.max_distance:g} m, {len(worlds)} worlds")
    for subset, keep in (("all", lambda r: True), ("not truncated", lambda r: not r[5]),
                         ("not truncated, occlusion < 0.3", lambda r: not r[5] and r[4] < 0.3)):
        sel = [r for r in rows if keep(r)]
        print(f"-- {subset}: {len(sel)} boxes")
        _report(sel, a.limit)


def _detector():
    from trailnav.flight.detection import make_detector
    from trailnav.images import read_image
    from trailnav.messages import CameraFrame

    run, _ = make_detector("auto")
    return lambda path: run(CameraFrame(0.0, read_image(path)))[0].boxes


def _match(gt: Detection, boxes) -> Detection | None:
    from trailnav.perception.detect import STOP_CLASSES, iou

    def overlap(b: Detection) -> float:
        return iou((gt.x, gt.y, gt.w, gt.h), (b.x, b.y, b.w, b.h))

    best = max((b for b in boxes if b.name in STOP_CLASSES and b.prob >= 0.3), key=overlap, default=None)
    return best if best is not None and overlap(best) >= 0.3 else None


def _report(rows, limit):
    true = np.array([r[0] for r in rows])
    for i, name in ((1, "class height"), (2, "ground plane"), (3, "nearer of both")):
        est = np.array([np.nan if r[i] is None else r[i] for r in rows])
        ok = np.isfinite(est)
        err = np.abs(est[ok] - true[ok])
        near = np.abs(true) <= 1.0
        far = np.abs(true) > limit + 1.0
        kept = np.sum(near & (~ok | (np.abs(np.nan_to_num(est, nan=0.0)) <= limit)))
        dropped = np.sum(far & ok & (np.abs(np.nan_to_num(est, nan=0.0)) > limit))
        print(f"{name:15s} estimated {ok.sum():4d}/{len(rows)}  |error| median {np.median(err):.2f} m  "
              f"p90 {np.percentile(err, 90):.2f} m   within 1 m kept {kept}/{near.sum()}   "
              f"beyond {limit + 1:g} m dropped {dropped}/{far.sum()}")


if __name__ == "__main__":
    main()
