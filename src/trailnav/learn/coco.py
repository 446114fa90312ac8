"""Detection data in COCO JSON: a folder of images and one annotations file -> (image, boxes, VOC class ids).

What is read (https://cocodataset.org/#format-data, object detection): ``images`` (``id``, ``file_name``,
``width``, ``height``), ``categories`` (``id``, ``name``) and ``annotations`` (``image_id``, ``category_id``,
``bbox`` = [x, y, w, h] in pixels, x and y the top-left corner; ``iscrowd`` optional). Other fields are kept in
the JSON and ignored here. The folder is the one ``trailnav sim dataset --rig detect`` writes, or a user's:

  FOLDER/annotations.json            (or FOLDER/annotations/<one>.json, or the JSON file itself)
  FOLDER/images/<file_name>          (or FOLDER/<file_name>)

Categories are matched by NAME to PASCAL VOC's classes (``trailnav.perception.detect.VOC_CLASSES``; their COCO
spellings such as "airplane", "motorcycle", "couch", "tv" are accepted too), so a file's own category ids do not
matter; ``class_map`` renames others ({"deer": "horse"}) or drops them ({"truck": "-"}).

Boxes: one that extends past the image border is CLIPPED to the image (labelling tools round outwards; the
count is reported as ``clipped``); one with zero or negative width or height, or with no part inside the image,
is REFUSED. ``iscrowd`` 1 annotations and the simulator's ``ignored_boxes`` become ignore regions, not boxes.

Refused with one line naming the file (and the image or annotation): malformed JSON or a missing or mistyped
field, an annotation naming an unknown image or category id, a category name that is no VOC class, an image
file that is missing or whose size differs from its entry, and a file with no images.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BadInputError
from ..perception.detect import VOC_CLASSES

# COCO's names for the 20 VOC classes, where they differ
COCO_ALIASES = {"airplane": "aeroplane", "motorcycle": "motorbike", "dining table": "diningtable",
                "potted plant": "pottedplant", "couch": "sofa", "tv": "tvmonitor"}
DROP = "-"


@dataclass(frozen=True)
class CocoImage:
    image_id: int
    path: Path
    width: int
    height: int
    boxes: np.ndarray  # (N, 4) float32 [x, y, w, h] pixels, inside the image
    labels: np.ndarray  # (N,) int64 index in VOC_CLASSES
    ignore: np.ndarray  # (M, 4) float32 [x, y, w, h]: crowd / ignored regions

    def read(self) -> np.ndarray:
        """The image as uint8 HxWx3 RGB (a one-line error for a corrupt file or one of another size)."""
        from ..images import read_image

        img = read_image(self.path)
        if img.shape[:2] != (self.height, self.width):
            raise BadInputError(f"{self.path}: is {img.shape[1]}x{img.shape[0]}, but its COCO entry (image id "
                                f"{self.image_id}) says {self.width}x{self.height}: the boxes would be misplaced")
        return img


@dataclass
class CocoDataset:
    annotations: Path
    images: list[CocoImage]
    clipped: int = 0  # boxes clipped to their image
    dropped: int = 0  # annotations of categories mapped to "-"
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(RGB image, boxes (N, 4) [x, y, w, h] pixels, VOC class ids (N,))."""
        im = self.images[k]
        return im.read(), im.boxes, im.labels

    def summary(self) -> dict:
        boxes = {n: 0 for n in VOC_CLASSES}
        images = {n: 0 for n in VOC_CLASSES}
        for im in self.images:
            for c in im.labels:
                boxes[VOC_CLASSES[c]] += 1
            for c in set(im.labels.tolist()):
                images[VOC_CLASSES[c]] += 1
        return {"annotations": str(self.annotations), "images": len(self.images),
                "images_without_boxes": sum(1 for im in self.images if not len(im.labels)),
                "boxes": sum(boxes.values()),
                "boxes_per_class": {n: v for n, v in boxes.items() if v},
                "images_per_class": {n: v for n, v in images.items() if v},
                "ignore_regions": sum(len(im.ignore) for im in self.images),
                "clipped": self.clipped, "dropped": self.dropped, **self.info}


def find_annotations(path: str | Path) -> Path:
    """The COCO JSON of a folder (annotations.json, or the one JSON in annotations/), or the file itself."""
    p = Path(path)
    if p.is_file():
        return p
    if not p.is_dir():
        raise BadInputError(f"{p}: no such file or folder")
    if (p / "annotations.json").is_file():
        return p / "annotations.json"
    found = sorted((p / "annotations").glob("*.json")) if (p / "annotations").is_dir() else []
    if len(found) == 1:
        return found[0]
    if found:
        raise BadInputError(f"{p}/annotations holds {len(found)} JSON files ({', '.join(f.name for f in found[:3])}"
                            f"{', ...' if len(found) > 3 else ''}); name the one to read")
    raise BadInputError(f"{p}: no annotations.json (nor annotations/<file>.json): not a COCO folder")


def is_coco_folder(path: str | Path) -> bool:
    p = Path(path)
    return (p.is_file() and p.suffix.lower() == ".json") or (p / "annotations.json").is_file() or (
        (p / "annotations").is_dir() and any((p / "annotations").glob("*.json")))


def voc_index(name: str, class_map: dict | None = None) -> int | None:
    """VOC class id of a category name (None = dropped); a one-line error for a name that is no VOC class."""
    mapped = (class_map or {}).get(name, name)
    if mapped == DROP:
        return None
    key = str(mapped).strip().lower()
    key = COCO_ALIASES.get(key, key)
    if key in VOC_CLASSES:
        return VOC_CLASSES.index(key)
    raise BadInputError(f"category {name!r} is no PASCAL VOC class ({', '.join(VOC_CLASSES)}); rename it, or map "
                        f"it with --map {name}=<voc name> (--map {name}=- drops it)")


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _image_path(base: Path, name: str) -> Path | None:
    for p in (base / "images" / name, base / name):
        if p.is_file():
            return p
    return None


def load_coco(path: str | Path, class_map: dict | None = None, check_files: bool = True,
              max_distance_m: float | None = None, person_pose: str | None = None) -> CocoDataset:
    """Read a COCO folder or file (see the module's doc); every problem is a one-line BadInputError.
    ``max_distance_m``: a box whose ``distance_m`` (the simulator's) is farther becomes an ignore region, so an
    evaluation scores the range that matters (boxes without a distance are kept). ``person_pose``: likewise a
    box whose ``pose`` (the simulator's people: standing | crouching) is another one."""
    ann = find_annotations(path)
    where = str(ann)
    try:
        data = json.loads(ann.read_text())
    except OSError as e:
        raise BadInputError(f"{where}: cannot read ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise BadInputError(f"{where}: not a text (JSON) file") from None
    except ValueError as e:
        raise BadInputError(f"{where}: not valid JSON ({e})".splitlines()[0]) from None
    if not isinstance(data, dict):
        raise BadInputError(f"{where}: a COCO file is a JSON object with images, annotations and categories, "
                            f"not a {type(data).__name__}")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise BadInputError(f"{where}: {key!r} is {'missing' if key not in data else 'not a list'}")
    if not data["images"]:
        raise BadInputError(f"{where}: holds no images: an empty dataset")
    # the images' folder: the JSON's own, or its parent when it sits in annotations/
    if Path(path).is_dir():
        base = Path(path)
    else:
        base = ann.parent.parent if ann.parent.name == "annotations" else ann.parent

    cats = {}
    for k, c in enumerate(data["categories"]):
        if not isinstance(c, dict) or not _int(c.get("id")) or not isinstance(c.get("name"), str):
            raise BadInputError(f"{where}: categories[{k}] needs an integer 'id' and a string 'name', got {c!r}"[:300])
        if c["id"] in cats:
            raise BadInputError(f"{where}: category id {c['id']} appears twice")
        cats[c["id"]] = c["name"]

    entries = {}
    for k, im in enumerate(data["images"]):
        ok = isinstance(im, dict) and _int(im.get("id")) and isinstance(im.get("file_name"), str) \
            and _int(im.get("width")) and _int(im.get("height"))
        if not ok or im["width"] < 1 or im["height"] < 1:
            raise BadInputError(f"{where}: images[{k}] needs an integer 'id', a 'file_name' and positive integer "
                                f"'width' and 'height', got {im!r}"[:300])
        if im["id"] in entries:
            raise BadInputError(f"{where}: image id {im['id']} appears twice")
        entries[im["id"]] = im

    used: dict[int, int | None] = {}
    boxes: dict[int, list] = {i: [] for i in entries}
    labels: dict[int, list] = {i: [] for i in entries}
    ignore: dict[int, list] = {i: [] for i in entries}
    clipped = dropped = 0
    for k, a in enumerate(data["annotations"]):
        if not isinstance(a, dict) or not _int(a.get("image_id")) or not _int(a.get("category_id")):
            raise BadInputError(f"{where}: annotations[{k}] needs integer 'image_id' and 'category_id', got "
                                f"{a!r}"[:300])
        aid = a.get("id", k)
        b = a.get("bbox")
        if not isinstance(b, list) or len(b) != 4 or not all(_num(v) for v in b):
            raise BadInputError(f"{where}: annotation {aid}: 'bbox' must be [x, y, w, h] (4 numbers), got {b!r}"[:300])
        im = entries.get(a["image_id"])
        if im is None:
            raise BadInputError(f"{where}: annotation {aid} names image id {a['image_id']}, which is not in 'images'")
        if a["category_id"] not in cats:
            raise BadInputError(f"{where}: annotation {aid} names category id {a['category_id']}, which is not in "
                                f"'categories'")
        cid = a["category_id"]
        if cid not in used:
            try:
                used[cid] = voc_index(cats[cid], class_map)
            except BadInputError as e:
                raise BadInputError(f"{where}: {e}") from None
        if used[cid] is None:
            dropped += 1
            continue
        box, was_clipped = _clip(b, im, where, aid)
        far = max_distance_m is not None and _num(a.get("distance_m")) and a["distance_m"] > max_distance_m
        other_pose = person_pose is not None and a.get("pose") not in (None, person_pose)
        if a.get("iscrowd", 0) or far or other_pose:
            ignore[im["id"]].append(box)
            continue
        clipped += was_clipped
        boxes[im["id"]].append(box)
        labels[im["id"]].append(used[cid])

    images, missing = [], []
    for i, im in entries.items():
        p = _image_path(base, im["file_name"])
        if p is None:
            if check_files:
                missing.append(im["file_name"])
            p = base / "images" / im["file_name"]
        for r in im.get("ignored_boxes") or []:  # the simulator's regions too occluded or fogged for a box
            if isinstance(r, dict) and isinstance(r.get("bbox"), list) and len(r["bbox"]) == 4:
                try:
                    ignore[i].append(_clip(r["bbox"], im, where, f"ignored in image {i}")[0])
                except BadInputError:
                    pass
        images.append(CocoImage(i, p, im["width"], im["height"], np.array(boxes[i], np.float32).reshape(-1, 4),
                                np.array(labels[i], np.int64), np.array(ignore[i], np.float32).reshape(-1, 4)))
    if missing:
        raise BadInputError(f"{where}: {len(missing)} of {len(entries)} image files are missing (first: "
                            f"{missing[0]!r}; looked in {base / 'images'} and {base})")
    info = {}
    meta = base / "dataset.json"  # a simulated set records its split (trailnav.splits)
    if meta.is_file():
        try:
            m = json.loads(meta.read_text())
            if isinstance(m, dict) and "split" in m:
                info = {"split": m["split"], "world_seeds": m.get("world_seeds")}
        except (OSError, ValueError):
            pass
    return CocoDataset(ann, images, clipped, dropped, info)


def _clip(b, im: dict, where: str, aid) -> tuple[list[float], bool]:
    """[x, y, w, h] clipped to the image; refused if empty or wholly outside it."""
    x, y, w, h = (float(v) for v in b)
    W, H = im["width"], im["height"]
    if w <= 0 or h <= 0:
        raise BadInputError(f"{where}: annotation {aid}: box {b} has no area (width and height must be > 0)")
    x0, y0, x1, y1 = max(x, 0.0), max(y, 0.0), min(x + w, float(W)), min(y + h, float(H))
    if x1 <= x0 or y1 <= y0:
        raise BadInputError(f"{where}: annotation {aid}: box {b} lies wholly outside its {W}x{H} image "
                            f"{im['file_name']!r}")
    return [x0, y0, x1 - x0, y1 - y0], (x0, y0, x1, y1) != (x, y, x + w, y + h)


def parse_class_map(items: list[str]) -> dict:
    """--map NAME=VOC_NAME (or NAME=-) items -> a dict, with a one-line error for a malformed item."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise BadInputError(f"--map {it!r} is not NAME=VOC_NAME (or NAME=- to drop it)")
        k, v = (s.strip() for s in it.split("=", 1))
        if v != DROP:
            voc_index(v)
        out[k] = v
    return out
