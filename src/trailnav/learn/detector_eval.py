"""``trailnav eval-detector``: COCO metrics of an object detector on COCO folders, by pycocotools.

The numbers are pycocotools' ``COCOeval`` (bbox), not a re-implementation: AP@0.5 per class (the PASCAL VOC
measure, 101-point interpolated as COCO computes it), AP@0.75, and COCO's mAP@[.5:.95] (IoU 0.50, 0.55, ...,
0.95), all areas, up to 100 detections per image. Ground truth is the folder as ``learn.coco.load_coco`` reads
it (boxes clipped to the image; ``iscrowd`` and the simulator's ``ignored_boxes`` as crowd regions, whose
detections neither count for nor against). Only classes with ground truth are scored; "mean" averages are over
those. ``stop_classes`` is the mean AP@0.5 over the pilot's stop classes present (``perception.detect
.STOP_CLASSES``: people and animals).

Detections come from ``perception.detect.decode`` at a low threshold (0.005) with per-class standard NMS
(IoU 0.5), the usual way to trace a whole precision-recall curve; for each class the result also gives the
precision and recall reached at the deployed threshold (the weights' own, redtail's 0.2).

Every result says which worlds it was measured on (``splits``: images per split from the COCO entries'
``world_seed``; images without one are "real"), because a number on train worlds says little.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections import Counter
from pathlib import Path

import numpy as np

from ..errors import BadInputError
from ..perception.detect import STOP_CLASSES, VOC_CLASSES
from ..splits import split_of
from .coco import CocoImage, find_annotations

EVAL_THRESHOLD = 0.005
EVAL_NMS = "standard"
EVAL_IOU = 0.5


def image_splits(root: str | Path) -> dict[int, dict]:
    """{image id: {"split", "world_seed"}} from a COCO file's image entries (``sim dataset --rig detect`` records
    each image's world seed; an entry without one is a real photo: split "real"). Call after ``load_coco``
    accepted the file; a seed outside every split is a one-line error."""
    ann = find_annotations(root)
    data = json.loads(ann.read_text())
    out = {}
    for im in data["images"]:
        seed = im.get("world_seed")
        if isinstance(seed, int) and not isinstance(seed, bool):
            try:
                out[im["id"]] = {"split": split_of(seed), "world_seed": seed}
            except BadInputError as e:
                raise BadInputError(f"{ann}: image {im['id']}: {e}") from None
        else:
            out[im["id"]] = {"split": "real", "world_seed": None}
    return out


def split_summary(per_image: dict[int, dict]) -> dict:
    """{"images": {split: n}, "worlds": {split: n distinct world seeds}}."""
    images = Counter(v["split"] for v in per_image.values())
    worlds: dict[str, set] = {}
    for v in per_image.values():
        if v["world_seed"] is not None:
            worlds.setdefault(v["split"], set()).add(v["world_seed"])
    return {"images": dict(images), "worlds": {k: len(s) for k, s in worlds.items()}}


def describe(splits: dict[str, dict]) -> str:
    """'DIR: test (400 images, 12 worlds)' for every folder."""
    parts = []
    for root, s in splits.items():
        what = ", ".join(f"{k} ({n} images" + (f", {s['worlds'][k]} worlds)" if k in s["worlds"] else ")")
                         for k, n in s["images"].items())
        parts.append(f"{root}: {what}")
    return "; ".join(parts)


def _gt_json(images: list[CocoImage]) -> dict:
    anns, k = [], 1
    for im in images:
        for b, c in zip(im.boxes.tolist(), im.labels.tolist()):
            anns.append({"id": k, "image_id": im.image_id, "category_id": int(c), "bbox": b, "area": b[2] * b[3],
                         "iscrowd": 0})
            k += 1
        for b in im.ignore.tolist():
            anns.append({"id": k, "image_id": im.image_id, "category_id": -1, "bbox": b, "area": b[2] * b[3],
                         "iscrowd": 1})
            k += 1
    return {"images": [{"id": im.image_id, "width": im.width, "height": im.height} for im in images],
            "annotations": anns, "categories": [{"id": i, "name": n} for i, n in enumerate(VOC_CLASSES)]}


def _expand_crowd(gt: dict) -> dict:
    """An ignore region holds no class: one crowd annotation per class, so that a detection of any class inside
    it is ignored (pycocotools matches crowds within a category)."""
    out = []
    for a in gt["annotations"]:
        if a["category_id"] == -1:
            out += [{**a, "id": a["id"] * 100 + c, "category_id": c} for c in range(len(VOC_CLASSES))]
        else:
            out.append({**a, "id": a["id"] * 100 + 99})
    return {**gt, "annotations": out}


def coco_metrics(images: list[CocoImage], rows: dict[int, np.ndarray], deployed_threshold: float = 0.2) -> dict:
    """pycocotools' bbox evaluation of ``rows`` ({image id: (K, 6) [label, prob, x, y, w, h] pixels}) against
    the images' ground truth. Returns the module docstring's numbers and the PR curves at IoU 0.5."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    if not images:
        raise BadInputError("no images to evaluate")
    present = sorted({int(c) for im in images for c in im.labels})
    if not present:
        raise BadInputError(f"the {len(images)} images hold no boxes: nothing to measure AP on")
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        gt = COCO()
        gt.dataset = _expand_crowd(_gt_json(images))
        gt.createIndex()
        dets = [{"image_id": int(i), "category_id": int(r[0]), "bbox": [float(v) for v in r[2:6]],
                 "score": float(r[1])} for i, rr in rows.items() for r in np.asarray(rr).reshape(-1, 6)]
        dt = gt.loadRes(dets) if dets else COCO()
        if not dets:
            dt.dataset = {"images": gt.dataset["images"], "annotations": [], "categories": gt.dataset["categories"]}
            dt.createIndex()
        ev = COCOeval(gt, dt, "bbox")
        ev.params.catIds = present
        ev.params.imgIds = [im.image_id for im in images]
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    prec = ev.eval["precision"]  # (T iou thresholds, R recall points, K classes, A areas, M max dets)
    scores = ev.eval["scores"]
    recall_points = ev.params.recThrs
    iou_thrs = ev.params.iouThrs
    t50, t75 = int(np.argmin(np.abs(iou_thrs - 0.5))), int(np.argmin(np.abs(iou_thrs - 0.75)))
    a_all, m_100 = 0, len(ev.params.maxDets) - 1

    def ap(t: int | slice, k: int) -> float:
        p = prec[t, :, k, a_all, m_100]
        p = p[p > -1]
        return float(p.mean()) if p.size else 0.0

    per_class, curves = {}, {}
    counts = Counter(int(c) for im in images for c in im.labels)
    for k, c in enumerate(present):
        name = VOC_CLASSES[c]
        p50, s50 = prec[t50, :, k, a_all, m_100], scores[t50, :, k, a_all, m_100]
        at = np.flatnonzero((p50 > -1) & (s50 >= deployed_threshold))  # recall points reached at the threshold
        per_class[name] = {"ap50": round(ap(t50, k), 4), "ap75": round(ap(t75, k), 4),
                           "ap": round(ap(slice(None), k), 4), "boxes": counts[c],
                           "recall_at_threshold": round(float(recall_points[at[-1]]), 4) if at.size else 0.0,
                           "precision_at_threshold": round(float(p50[at[-1]]), 4) if at.size else 0.0}
        curves[name] = {"recall": recall_points.tolist(), "precision": np.clip(p50, 0, 1).tolist(),
                        "precision75": np.clip(prec[t75, :, k, a_all, m_100], 0, 1).tolist()}
    stop = [per_class[n]["ap50"] for n in STOP_CLASSES if n in per_class]
    return {"map": round(float(ev.stats[0]), 4), "map50": round(float(ev.stats[1]), 4),
            "map75": round(float(ev.stats[2]), 4),
            "stop_classes_ap50": round(float(np.mean(stop)), 4) if stop else None,
            "person_ap50": per_class.get("person", {}).get("ap50"),
            "per_class": per_class, "images": len(images), "detections": len(dets),
            "deployed_threshold": deployed_threshold, "curves": curves}


def pr_plot(result: dict, path: str | Path, title: str = "") -> Path:
    """One panel per stop class present (all classes present when none is): precision over recall at IoU 0.5
    (solid) and 0.75 (dashed), the deployed threshold's operating point marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in STOP_CLASSES if n in result["curves"]] or list(result["curves"])
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False)
    for ax, name in zip(axes.ravel(), names):
        c, r = result["curves"][name], result["per_class"][name]
        ax.plot(c["recall"], c["precision"], label=f"IoU 0.5: AP {r['ap50']:.3f}")
        ax.plot(c["recall"], c["precision75"], "--", label=f"IoU 0.75: AP {r['ap75']:.3f}")
        if r["recall_at_threshold"] > 0:
            ax.plot([r["recall_at_threshold"]], [r["precision_at_threshold"]], "o", color="k",
                    label=f"threshold {result['deployed_threshold']}")
        ax.set(title=f"{name} ({r['boxes']} boxes)", xlabel="recall", ylabel="precision", xlim=(0, 1),
               ylim=(0, 1.02))
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def predict_rows(backend, images: list[CocoImage], *, threshold: float = EVAL_THRESHOLD, nms: str = EVAL_NMS,
                 iou: float = EVAL_IOU, batch_size: int = 16, progress: bool = False) -> tuple[dict, list[str]]:
    """A detector backend (``deploy.backends``) over the images -> ({image id: rows}, unreadable image paths)."""
    from ..perception.detect import decode, preprocess

    size = tuple(backend.input_shape[:0:-1])  # (W, H)
    rows: dict[int, np.ndarray] = {}
    bad: list[str] = []
    it = range(0, len(images), batch_size)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="eval-detector", unit="batch")
    for start in it:
        part, frames = [], []
        for im in images[start:start + batch_size]:
            try:
                frames.append(preprocess(im.read(), size))
                part.append(im)
            except BadInputError:
                bad.append(str(im.path))
        if not part:
            continue
        out = np.asarray(backend.infer(np.stack(frames)), np.float32)
        for im, o in zip(part, out):
            rows[im.image_id] = decode(o, im.width, im.height, layout=backend.layout, prob_threshold=threshold,
                                       iou_threshold=iou, nms=nms)
    return rows, bad


def load_eval_data(roots: list[str], class_map: dict | None = None, max_distance_m: float | None = None,
                   person_pose: str | None = None) -> tuple[list[CocoImage], dict]:
    """COCO folders -> (their images, ids renumbered where folders share them; per folder its split_summary).
    ``max_distance_m``, ``person_pose``: boxes farther away, people in another pose are ignored (``load_coco``). Every problem is a one-line error, before
    any network is loaded."""
    from .coco import load_coco

    if not roots:
        raise BadInputError("no evaluation data: pass --data DIR (a COCO folder)")
    images, splits, seen = [], {}, set()
    for root in roots:
        ds = load_coco(root, class_map, max_distance_m=max_distance_m, person_pose=person_pose)
        splits[str(root)] = split_summary(image_splits(root))
        for im in ds.images:
            if im.image_id in seen:  # the metric needs unique image ids
                im = CocoImage(max(seen) + 1, im.path, im.width, im.height, im.boxes, im.labels, im.ignore)
            seen.add(im.image_id)
            images.append(im)
    if not any(len(im.labels) for im in images):
        raise BadInputError(f"{', '.join(map(str, roots))}: {len(images)} images but no boxes: nothing to measure "
                            "AP on (an empty dataset)")
    return images, splits


def evaluate_detector(backend, images: list[CocoImage], splits: dict, *, threshold: float = EVAL_THRESHOLD,
                      nms: str = EVAL_NMS, iou: float = EVAL_IOU, batch_size: int = 16,
                      progress: bool = False) -> dict:
    """``backend``'s detections on ``load_eval_data``'s images -> coco_metrics, with the data's splits and the
    unreadable images (skipped and counted)."""
    rows, bad = predict_rows(backend, images, threshold=threshold, nms=nms, iou=iou, batch_size=batch_size,
                             progress=progress)
    if not rows:
        raise BadInputError(f"none of the {len(images)} images could be read (first: {bad[0] if bad else '?'})")
    good = [im for im in images if im.image_id in rows]
    deployed = float((getattr(backend, "decode", None) or {}).get("prob_threshold", 0.2))
    result = coco_metrics(good, rows, deployed_threshold=deployed)
    result.update({"splits": splits, "bad_images": len(bad), "bad_image_paths": bad[:20],
                   "decode": {"prob_threshold": threshold, "nms": nms, "iou_threshold": iou}})
    return result
