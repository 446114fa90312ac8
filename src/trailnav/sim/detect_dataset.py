"""The detection rig (``trailnav sim dataset --rig detect``): frames of people, animals and vehicles on and beside
the trail, labelled in COCO JSON with the boxes of their visible parts from the segmentation camera.

Layout under DIR (next to the common DIR/dataset.json and DIR/NNN/.done of ``trailnav.sim.dataset``):
  DIR/images/NNN/frame<k>.jpg    one forward camera, k = 0-based frame index of trail NNN
  DIR/NNN/coco.json              the trail's images and annotations (written after its images, before .done)
  DIR/annotations.json           COCO: every finished trail's images and annotations, rewritten after each run

Each frame is planned from the world (``plan_frames``): most look at one person, animal or vehicle from 2-30 m
along the trail (from behind or ahead, the object anywhere across the view or wherever the trail's direction
puts it), the rest (``empty_fraction``) look where no such object is in view. The labels never come from the plan:
every box is the segmentation camera's visible pixels of one object, so a frame planned empty that still shows
an object gets its box, and a target hidden behind a tree gets none.

Per box: ``bbox`` [x, y, w, h] in pixels (the tightest box around the visible pixels), ``area`` = visible pixels,
``iscrowd`` 0, and extra fields ``occlusion`` (the share of the object's in-image silhouette hidden by scenery:
the silhouette comes from a second segmentation pass with everything else hidden), ``truncated`` (the silhouette
reaches the image border), ``distance_m`` (median depth of the visible pixels along the optical axis), ``fog``
(the linear fog factor at that depth, 0 = clear, 1 = fog colour), ``pose`` of a person (standing |
crouching), ``sim_class`` / ``sim_kind`` and ``object``
(the world's object id). An object with fewer than ``MIN_PIXELS`` visible pixels, a visible fraction below
``min_visible`` or fog of ``MAX_FOG`` or more gets no annotation; its box goes to the image's ``ignored_boxes``
(regions a trainer should neither reward nor punish).
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..perception.detect import VOC_CLASSES
from ..runs import write_bytes_atomic
from .camera import CameraConfig, camera_rotation, project
from .world import World, WorldObject

DETECT_RIG = "detect"
DETECT_CLASSES = ("person", "animal", "vehicle")  # the world's classes that get boxes
# The simulator's kinds as PASCAL VOC classes. VOC has no deer: the deer-sized quadruped is labelled "horse", the
# VOC class of a long-legged animal of that size (both are stop classes); ``sim_kind`` keeps "deer" for remapping.
SIM_TO_VOC = {"person": "person", "dog": "dog", "deer": "horse", "vehicle": "car"}
TARGET_WEIGHTS = {"person": 0.5, "animal": 0.3, "vehicle": 0.2}  # which class a non-empty frame looks at
DISTANCE_M = (2.0, 30.0)
MIN_PIXELS = 16
MAX_FOG = 0.85
COCO_FILE = "annotations.json"
TRAIL_COCO = "coco.json"


def sim_kind(obj: WorldObject) -> str:
    """person | dog | deer | vehicle: the world names its animals by kind."""
    if obj.cls == "animal":
        return "deer" if obj.name.startswith("deer") else "dog"
    return obj.cls


def categories() -> list[dict]:
    """All 20 VOC classes, category id = the class's index in ``VOC_CLASSES`` (person 14, as redtail's rows)."""
    return [{"id": i, "name": n, "supercategory": "voc"} for i, n in enumerate(VOC_CLASSES)]


def object_counts(length_m: float) -> dict:
    """People, animals and vehicles a detect-rig world of this trail length gets (``--set people=N`` overrides)."""
    return {"people": max(2, round(length_m / 20)), "animals": max(1, round(length_m / 35)),
            "vehicles": max(1, round(length_m / 60))}


@dataclass(frozen=True)
class FramePlan:
    position: np.ndarray
    yaw: float
    pitch: float
    roll: float
    target: int  # object id the frame was aimed at; 0 = a frame meant to show no object


def _normal(yaw: float) -> np.ndarray:
    return np.array([-math.sin(yaw), math.cos(yaw), 0.0])


def _in_view(objs: list[WorldObject], pos, R, cam: CameraConfig, far: float) -> bool:
    """Whether any of ``objs`` (its base, its top at +2 m, and its sides) projects into the image within ``far``."""
    if not objs:
        return False
    pts = []
    for o in objs:
        for dz in (0.0, 1.0, 2.0):
            for dx, dy in ((0, 0), (o.radius, 0), (-o.radius, 0), (0, o.radius), (0, -o.radius)):
                pts.append(o.position + [dx, dy, dz])
    uv, depth = project(cam.K, R, np.asarray(pos, float), np.array(pts))
    m = 0.1 * cam.width
    ok = (depth > 0.2) & (depth < far) & (uv[:, 0] > -m) & (uv[:, 0] < cam.width + m) & (uv[:, 1] > -m) \
        & (uv[:, 1] < cam.height + m)
    return bool(ok.any())


def plan_frames(world: World, n: int, rng: np.random.Generator, cam: CameraConfig,
                empty_fraction: float) -> list[FramePlan]:
    """``n`` camera poses on the trail, 1-2.5 m up: mostly aimed at one object 2-30 m away, some at none."""
    trail = world.trail
    objs = world.objects_of(*DETECT_CLASSES)
    by_cls = {c: [o for o in objs if o.cls == c] for c in DETECT_CLASSES}
    kinds = [c for c in DETECT_CLASSES if by_cls[c]]
    p_kind = np.array([TARGET_WEIGHTS[c] for c in kinds])
    hfov = math.radians(cam.hfov_deg)
    far = world.look.fog_end_m if world.look.fog else 80.0
    centres = np.array([o.position for o in objs]).reshape(-1, 3)
    plans = []

    def pose(s: float, height: float):
        p, tyaw = trail.pose_at(float(np.clip(s, 0.3, trail.length - 0.3)))
        half = trail.width_at(float(np.clip(s, 0.3, trail.length - 0.3))) / 2
        lat = float(np.clip(rng.normal(0, 0.25), -max(half - 0.2, 0.0), max(half - 0.2, 0.0)))
        return p + lat * _normal(tyaw) + [0, 0, height], tyaw

    def clear(pos) -> bool:  # not standing inside or against an object
        return not len(centres) or float(np.min(np.linalg.norm(centres[:, :2] - pos[:2], axis=1))) > 1.5

    for _ in range(n):
        pitch = math.radians(float(rng.uniform(0.0, 15.0)))
        roll = float(rng.normal(0, math.radians(2)))
        height = float(rng.uniform(1.0, 2.5))
        if not kinds or rng.random() < empty_fraction:
            for _ in range(30):
                pos, tyaw = pose(float(rng.uniform(0, trail.length)), height)
                yaw = tyaw + (math.pi if rng.random() < 0.25 else 0.0) + float(rng.normal(0, math.radians(10)))
                if clear(pos) and not _in_view(objs, pos, camera_rotation(yaw, pitch, roll), cam, far):
                    break
            plans.append(FramePlan(pos, yaw, pitch, roll, 0))
            continue
        cls = kinds[int(rng.choice(len(kinds), p=p_kind / p_kind.sum()))]
        obj = by_cls[cls][int(rng.integers(len(by_cls[cls])))]
        s_obj = trail.nearest(obj.position[:2]).s
        for _ in range(30):
            ahead = rng.random() < 0.25  # the camera beyond the object, looking back along the trail
            s = s_obj + (1 if ahead else -1) * float(rng.uniform(*DISTANCE_M))
            pos, tyaw = pose(s, height)
            if clear(pos) and np.linalg.norm(obj.position[:2] - pos[:2]) >= DISTANCE_M[0]:
                break
        d = obj.position[:2] - pos[:2]
        # looking along the trail where that shows the object (a drone's view), else the object anywhere across
        # the middle 70 % of the view
        yaw = tyaw + (math.pi if ahead else 0.0) + float(rng.normal(0, math.radians(5)))
        if rng.random() < 0.5 or not _in_view([obj], pos, camera_rotation(yaw, pitch, roll), cam, far):
            yaw = math.atan2(d[1], d[0]) + float(rng.uniform(-0.35, 0.35)) * hfov
        plans.append(FramePlan(pos, float(yaw), pitch, roll, obj.id))
    return plans


def frame_boxes(world: World, out: dict, full: dict[int, np.ndarray], min_visible: float) -> tuple[list, list]:
    """(kept boxes, ignored boxes) of one rendered frame: ``out`` from ``WorldRenderer.render(..., depth=True,
    segmentation=True)``, ``full`` each object's whole silhouette (``WorldRenderer.object_masks``)."""
    seg, depth = out["seg_object"], out["depth"]
    h, w = seg.shape
    by_id = {o.id: o for o in world.objects_of(*DETECT_CLASSES)}
    look = world.look
    kept, ignored = [], []
    for oid in sorted(int(i) for i in np.unique(seg) if int(i) in by_id):
        obj = by_id[oid]
        vis = seg == oid
        n = int(vis.sum())
        ys, xs = np.nonzero(vis)
        bbox = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
        sil = full.get(oid)
        whole = max(int(sil.sum()) if sil is not None else n, n)
        border = sil if sil is not None else vis
        truncated = bool(border[0].any() or border[-1].any() or border[:, 0].any() or border[:, -1].any())
        dist = float(np.median(depth[vis]))
        fog = float(np.clip((dist - look.fog_start_m) / max(look.fog_end_m - look.fog_start_m, 1e-6), 0, 1)) \
            if look.fog else 0.0
        kind = sim_kind(obj)
        box = {"bbox": bbox, "voc": SIM_TO_VOC[kind], "area": n, "occlusion": round(1.0 - n / whole, 4),
               "truncated": truncated, "distance_m": round(dist, 3), "fog": round(fog, 3), "sim_class": obj.cls,
               "sim_kind": kind, "object": oid}
        if obj.cls == "person":
            box["pose"] = "crouching" if obj.name.startswith("crouching") else "standing"
        good = n >= MIN_PIXELS and n / whole >= min_visible and fog < MAX_FOG
        (kept if good else ignored).append(box)
    return kept, ignored


def render_detect_trail(out: Path, cfg, i: int, world: World, response, progress=None) -> int:
    """Render trail i of a detect-rig dataset (images, then NNN/coco.json); returns the number of images."""
    from ..images import encode_jpeg
    from .render import WorldRenderer

    idir = out / "images" / f"{i:03d}"
    idir.mkdir(parents=True, exist_ok=True)
    for stray in idir.glob(".*.tmp*"):
        stray.unlink(missing_ok=True)
    cam = CameraConfig(cfg.width, cfg.height, cfg.hfov_deg)
    plans = plan_frames(world, cfg.frames_per_trail, np.random.default_rng([world.seed, 7]), cam,
                        cfg.detect_empty_fraction)
    renderer = WorldRenderer(world, cam)
    images, anns = [], []
    boxed = {o.id for o in world.objects_of(*DETECT_CLASSES)}
    try:
        for k, fp in enumerate(plans):
            R = camera_rotation(fp.yaw, fp.pitch, fp.roll)
            r = renderer.render(fp.position, R, depth=True, segmentation=True)
            full = renderer.object_masks(fp.position, R, [int(v) for v in np.unique(r["seg_object"]) if v in boxed])
            kept, ignored = frame_boxes(world, r, full, cfg.detect_min_visible)
            rel = f"{i:03d}/frame{k}.jpg"
            write_bytes_atomic(out / "images" / rel, encode_jpeg(response.apply(r["rgb"]), cfg.jpeg_quality))
            image_id = i * 100_000 + k
            images.append({"id": image_id, "file_name": rel, "width": cfg.width, "height": cfg.height,
                           "trail": i, "frame": k, "world_seed": world.seed, "split": cfg.split,
                           "camera": {"position": [round(float(v), 4) for v in fp.position],
                                      "yaw": round(fp.yaw, 6), "pitch": round(fp.pitch, 6),
                                      "roll": round(fp.roll, 6), "hfov_deg": cfg.hfov_deg},
                           "target_object": fp.target,
                           "ignored_boxes": [{"bbox": b["bbox"], "voc": b["voc"], "object": b["object"]}
                                             for b in ignored]})
            for j, b in enumerate(kept[:100]):
                anns.append({"id": image_id * 100 + j, "image_id": image_id,
                             "category_id": VOC_CLASSES.index(b.pop("voc")), "iscrowd": 0, **b})
            if progress is not None:
                progress(1)
    finally:
        renderer.close()
    write_bytes_atomic(out / f"{i:03d}" / TRAIL_COCO, json.dumps({"images": images, "annotations": anns}).encode())
    return len(images)


def write_coco(out: Path, summary: dict) -> dict:
    """Merge the finished trails' NNN/coco.json into DIR/annotations.json (atomically); returns its counts."""
    images, anns = [], []
    for marker in sorted(out.glob("[0-9][0-9][0-9]/.done")):
        part = marker.parent / TRAIL_COCO
        try:
            data = json.loads(part.read_text())
        except (OSError, ValueError):
            continue  # a trail finished without one is no detect trail
        images += data.get("images", [])
        anns += data.get("annotations", [])
    coco = {"info": {"description": "trailnav sim dataset --rig detect", "split": summary.get("split"),
                     "seed": summary.get("seed"),
                     "bbox": "[x, y, w, h] pixels around the visible pixels of one object (segmentation camera)",
                     "category_ids": "index in PASCAL VOC's class order (trailnav.perception.detect.VOC_CLASSES)"},
            "licenses": [], "categories": categories(), "images": images, "annotations": anns}
    buf = io.StringIO()
    json.dump(coco, buf)
    write_bytes_atomic(out / COCO_FILE, buf.getvalue().encode())
    per = {}
    for a in anns:
        name = VOC_CLASSES[a["category_id"]]
        per[name] = per.get(name, 0) + 1
    return {"images": len(images), "boxes": len(anns), "images_without_boxes":
            len({im["id"] for im in images} - {a["image_id"] for a in anns}), "boxes_per_class": per}
