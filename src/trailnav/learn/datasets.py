"""Training data: the IDSIA layout (every naming scheme of trails 001-014), the simulator's rigs, balancing.

Layouts (one folder per trail ``NNN`` under a root; a root may also be a single trail folder):

* IDSIA (and the simulator's ``idsia`` rig): ``NNN/videos/.../{lc,sc,rc}/.../<frame>.jpg`` -- the class is the
  last ``lc``/``sc``/``rc`` folder of the path (vo labels 0, 1, 2). The real trails name their videos and
  frames differently (``GOPR0006.MP4.frames/00000001.jpg``, ``20131019_133839.mp4.frames/...``,
  ``26804209.frames/frame0.jpg``, ``014/videos/05/videos/sc/...``); trail 013 (``013/videos/01/frames/``) has no
  class in its paths, so its labels must come from a file list (``<path> <label>`` lines, as published).
* lateral rig: ``NNN/lateral/{left,centre,right}/.../<frame>.jpg`` (lo labels 0, 1, 2; no vo label).
* nine views: ``NNN/nine/<pos>_<view>/.../<frame>.jpg``, pos in left/centre/right (lo), view in lc/sc/rc (vo).

Images are decoded with OpenCV and go through redtail's preprocessing
(``trailnav.perception.trail.preprocess``) to float32 (3, 180, 320) BGR 0..255. A corrupt or unreadable
image never stops an epoch: the loader marks it, the collate function drops it, and the training loop
counts and reports it. Problems with a folder as a whole (empty, unlabelled, unknown class folders,
a class missing) are a ``BadInputError`` before training starts.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch

from ..errors import BadInputError
from ..images import decode_bgr
from .loss import IGNORE

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
VO_CLASSES = {"lc": 0, "sc": 1, "rc": 2}
LO_CLASSES = {"left": 0, "centre": 1, "center": 1, "right": 2}
RIGS = ("idsia", "lateral", "nine")

# Trail splits (spec 2.5 and section 9.2): the paper's, and redtail's code, which adds 005 and 006.
SPLITS: dict[str, dict[str, tuple[str, ...]]] = {
    "paper": {"train": ("001", "002", "004", "007", "009"), "test": ("003", "008", "010")},
    "redtail": {"train": ("001", "002", "004", "005", "006", "007", "009"), "test": ("003", "008", "010")},
}


@dataclass(frozen=True)
class Sample:
    """One labelled frame. ``vo``/``lo`` are 0..2, or -1 (IGNORE) when the frame has no label for that head."""

    path: Path
    vo: int
    lo: int
    trail: str
    rig: str
    video: str  # the folder the frame sits in (a video or camera), for ordering
    frame: int
    # (lateral offset m, yaw error rad) from the simulator's labels.csv, when asked for (auxiliary targets)
    geometry: tuple[float, float] | None = None

    @property
    def key(self) -> tuple[int, int]:
        return (self.vo, self.lo)


# --- path parsing ------------------------------------------------------------------------------------------

_FRAME_RE = re.compile(r"(\d+)(?!.*\d)")


def frame_number(name: str) -> int:
    """The frame index in a file name: ``frame12.jpg`` -> 12, ``00000001.jpg`` -> 1 (numeric, not lexical)."""
    m = _FRAME_RE.search(Path(name).stem)
    return int(m.group(1)) if m else -1


def parse_idsia_path(rel: str | Path) -> tuple[str, int | None, str, int]:
    """``NNN/videos/.../{lc,sc,rc}/.../frame.jpg`` -> (trail, vo class or None if unlabelled, video, frame)."""
    parts = Path(rel).parts
    if len(parts) < 2:
        raise BadInputError(f"{rel}: not an IDSIA path (want NNN/videos/.../<frame>.jpg)")
    label = None
    for part in parts[1:-1]:
        if part in VO_CLASSES:
            label = VO_CLASSES[part]
    return parts[0], label, "/".join(parts[1:-1]), frame_number(parts[-1])


def parse_rig_path(rel: str | Path) -> tuple[str, str, int, int, str, int]:
    """A path under a trail of any layout -> (trail, rig, vo, lo, video, frame); vo/lo -1 if not given.

    Raises BadInputError for a class folder that is not one of the layout's names.
    """
    parts = Path(rel).parts
    if len(parts) < 3:
        raise BadInputError(f"{rel}: too short for a trail dataset path")
    trail, kind = parts[0], parts[1]
    video, frame = "/".join(parts[1:-1]), frame_number(parts[-1])
    if kind == "videos":
        _, vo, _, _ = parse_idsia_path(rel)
        return trail, "idsia", IGNORE if vo is None else vo, IGNORE, video, frame
    if kind == "lateral":
        if parts[2] not in LO_CLASSES:
            raise BadInputError(f"{rel}: lateral class folder {parts[2]!r} is not left/centre/right")
        return trail, "lateral", IGNORE, LO_CLASSES[parts[2]], video, frame
    if kind == "nine":
        m = re.fullmatch(r"(left|centre|center|right)_(lc|sc|rc)", parts[2])
        if not m:
            raise BadInputError(f"{rel}: nine-view folder {parts[2]!r} is not <left|centre|right>_<lc|sc|rc>")
        return trail, "nine", VO_CLASSES[m.group(2)], LO_CLASSES[m.group(1)], video, frame
    raise BadInputError(f"{rel}: unknown layout folder {kind!r} (want videos/, lateral/ or nine/)")


# --- scanning folders --------------------------------------------------------------------------------------

def read_filelist(path: str | Path) -> dict[str, int]:
    """A published IDSIA map file (``<relative path> <label>`` a line) -> {path: label}."""
    out: dict[str, int] = {}
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise BadInputError(f"{p}: cannot read file list ({e.strerror})") from None
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        bits = line.split()
        if len(bits) != 2 or not bits[1].isdigit() or int(bits[1]) > 2:
            raise BadInputError(f"{p}:{i}: want '<path> <label 0..2>', got {line.strip()!r}")
        out[bits[0].lstrip("/")] = int(bits[1])
    return out


def trail_folders(root: Path) -> list[Path]:
    """The trail folders under ``root``; ``root`` itself if it is one (holds videos/, lateral/ or nine/)."""
    if not root.is_dir():
        raise BadInputError(f"{root}: no such data folder")
    layout_names = ("videos", "lateral", "nine")
    if any((root / n).is_dir() for n in layout_names):
        return [root]
    return sorted(d for d in root.iterdir() if d.is_dir() and any((d / n).is_dir() for n in layout_names))


# The columns of the simulator's NNN/labels.csv (trailnav.sim.dataset.LABEL_COLUMNS) that its readers need
# (the auxiliary geometry targets here, the error breakdown); roll is read where present.
LABELS_FILE_COLUMNS = ("path", "yaw_error_rad", "lateral_offset_m", "pitch")
LABELS_FILE_OPTIONAL = ("roll",)


def read_labels_file(lf: Path, hint: str) -> list[dict]:
    """One NNN/labels.csv -> its rows, with the label columns as floats; a clear error for a file that is not
    a trailnav sim labels file or has an unreadable number (``hint`` says what to do instead)."""
    try:
        with open(lf, newline="") as f:
            reader = csv.DictReader(f)
            missing = set(LABELS_FILE_COLUMNS) - set(reader.fieldnames or ())
            if missing:
                raise BadInputError(f"{lf}: no column(s) {', '.join(sorted(missing))}; not a trailnav sim "
                                    f"dataset? ({hint})")
            rows = []
            for line, r in enumerate(reader, start=2):
                try:
                    for k in LABELS_FILE_COLUMNS[1:] + tuple(c for c in LABELS_FILE_OPTIONAL if c in r):
                        r[k] = float(r[k])
                except (TypeError, ValueError):
                    raise BadInputError(f"{lf}:{line}: unreadable number in {k!r}") from None
                rows.append(r)
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise BadInputError(f"{lf}: unreadable labels file ({e})") from None
    return rows


def read_geometry(trail_dir: Path) -> dict[str, tuple[float, float]]:
    """A simulator trail folder's labels.csv -> {image path relative to the dataset root: (lateral_offset_m,
    yaw_error_rad)}; {} when the folder has none (real footage)."""
    f = trail_dir / "labels.csv"
    if not f.is_file():
        return {}
    rows = read_labels_file(f, hint="train without --aux-geometry")
    return {r["path"]: (r["lateral_offset_m"], r["yaw_error_rad"]) for r in rows
            if math.isfinite(r["lateral_offset_m"]) and math.isfinite(r["yaw_error_rad"])}


RIG_LABELS = {"idsia": "orientation (IDSIA videos/lc,sc,rc)", "lateral": "lateral-offset (lateral/left,centre,right)",
              "nine": "nine-view (nine/)"}


def scan(root: str | Path, *, trails: Iterable[str] | None = None, rigs: Iterable[str] | None = None,
         filelist: dict[str, int] | None = None, geometry: bool = False) -> list[Sample]:
    """Every labelled image under ``root`` (sorted by trail, video and numeric frame index).

    ``trails``: keep only these trail names (e.g. a split). ``rigs``: keep only these layouts.
    ``filelist``: labels for IDSIA paths without a class folder (trail 013), keyed by path relative to root.
    ``geometry``: also attach each frame's continuous offset and yaw error from its trail's labels.csv.
    Raises BadInputError naming the folder if nothing usable is found.
    """
    root = Path(root)
    if not root.is_dir():
        raise BadInputError(f"{root}: no such data folder")
    want = set(trails) if trails is not None else None
    want_rigs = set(rigs) if rigs is not None else None
    roots = trail_folders(root)
    if not roots:
        raise BadInputError(f"{root}: no trail folders (want NNN/videos/, NNN/lateral/ or NNN/nine/ inside)")
    samples: list[Sample] = []
    unlabelled: list[str] = []
    other_rigs: Counter = Counter()  # images of layouts the caller did not ask for (e.g. IDSIA data for stage lo)
    for tdir in roots:
        base = tdir.parent
        if want is not None and tdir.name not in want:
            continue
        geo = read_geometry(tdir) if geometry else {}
        for f in sorted(tdir.rglob("*")):
            if f.suffix.lower() not in IMAGE_SUFFIXES or f.name.startswith(".") or not f.is_file():
                continue  # hidden files: macOS's ._x.jpg resource forks are no frames
            rel = f.relative_to(base).as_posix()
            try:
                trail, rig, vo, lo, video, frame = parse_rig_path(rel)
            except BadInputError as e:  # the path parser knows the trail-relative path; the user, the folder
                raise BadInputError(f"{base}/{e}") from None
            if want_rigs is not None and rig not in want_rigs:
                other_rigs[rig] += 1
                continue
            if rig == "idsia" and vo == IGNORE:
                if filelist and rel in filelist:
                    vo = filelist[rel]
                else:
                    unlabelled.append(rel)
                    continue
            samples.append(Sample(f, vo, lo, tdir.name, rig, video, frame, geo.get(rel)))
    if unlabelled and not samples:
        raise BadInputError(f"{root}: {len(unlabelled)} images but none labelled (e.g. {unlabelled[0]}: no "
                            f"lc/sc/rc folder in the path; pass a file list with the labels)")
    if not samples and other_rigs:
        have = ", ".join(f"{n} {RIG_LABELS.get(r, r)} images" for r, n in sorted(other_rigs.items()))
        need = " or ".join(RIG_LABELS.get(r, r) for r in sorted(want_rigs))
        raise BadInputError(f"{root}: holds {have} but this stage needs {need} images")
    if not samples:
        which = f" for trails {sorted(want)}" if want is not None else ""
        raise BadInputError(f"{root}: no labelled images{which}")
    samples.sort(key=lambda s: (s.trail, s.rig, s.video, s.frame, s.path.name))
    return samples


def scan_many(roots: Sequence[str | Path], **kw) -> list[Sample]:
    """scan() over several folders. With more than one, trail names are qualified by their folder
    (``train_b/001``): two datasets' trail 001 are different trails, and balancing is per trail."""
    out: list[Sample] = []
    names = [Path(r).name for r in roots]
    unique = len(set(names)) == len(names)
    for r, name in zip(roots, names):
        found = scan(r, **kw)
        if len(roots) > 1:
            prefix = name if unique else str(r)
            found = [dataclasses.replace(s, trail=f"{prefix}/{s.trail}") for s in found]
        out.extend(found)
    return out


def check_for_stage(samples: Sequence[Sample], heads: Sequence[str], where: str = "data") -> None:
    """A clear error before training if a needed head has no labels or misses a class."""
    for head in heads:
        labels = Counter(getattr(s, head) for s in samples if getattr(s, head) != IGNORE)
        if not labels:
            need = "IDSIA-layout videos/{lc,sc,rc}" if head == "vo" else "lateral/{left,centre,right} or nine/"
            raise BadInputError(f"{where}: no {head} labels (stage needs {need} folders)")
        missing = [c for c in range(3) if labels.get(c, 0) == 0]
        if missing:
            names = ["left", "centre", "right"]
            raise BadInputError(f"{where}: inconsistent {head} labels: no {', '.join(names[c] for c in missing)} "
                                f"images (have {dict(sorted(labels.items()))})")


def summary(samples: Sequence[Sample]) -> dict:
    """Counts per trail, rig and class: what a run folder records about its data."""
    out: dict = {"n": len(samples), "trails": {}}
    by_trail: dict[str, Counter] = defaultdict(Counter)
    for s in samples:
        by_trail[s.trail][f"{s.rig}:vo{s.vo}:lo{s.lo}"] += 1
    out["trails"] = {t: dict(sorted(c.items())) for t, c in sorted(by_trail.items())}
    out["vo"] = dict(sorted(Counter(s.vo for s in samples if s.vo != IGNORE).items()))
    out["lo"] = dict(sorted(Counter(s.lo for s in samples if s.lo != IGNORE).items()))
    return out


# --- balancing (spec 2.5: redtail's idsia_trails_dataset_digits.py) ----------------------------------------

def balance(samples: Sequence[Sample], mode: str = "undersample", max_items: int | None = None,
            interval: int = 1) -> list[Sample]:
    """Equal counts per (trail, class), as the paper's under- and oversampling.

    undersample: per trail, n_min = the smallest class; each class keeps its centred window of n_min frames
    (stride ``interval``); then k = min(max_items // (n_trails * n_classes), smallest kept list) and the first
    k of every (trail, class) are used. oversample: k = min(max_items // (n_trails * n_classes), largest list);
    longer lists are cut to k, shorter ones repeated cyclically. A class is (vo, lo), so 3 per rig (9 for nine).
    """
    if mode not in ("undersample", "oversample", "none"):
        raise BadInputError(f"unknown balancing {mode!r}; choose undersample, oversample or none")
    if mode == "none" or not samples:
        return list(samples)
    groups: dict[tuple, list[Sample]] = defaultdict(list)
    for s in samples:
        groups[(s.trail, s.rig, s.key)].append(s)
    by_trail: dict[tuple, list[tuple]] = defaultdict(list)
    for g in groups:
        by_trail[g[:2]].append(g)
    n_classes = max(len(v) for v in by_trail.values())
    lists: dict[tuple, list[Sample]] = {}
    if mode == "undersample":
        for trail_key, keys in by_trail.items():
            if len(keys) < n_classes:  # a class missing in this trail: it cannot contribute balanced data
                continue
            n_min = min(len(groups[k]) for k in keys)
            for k in keys:
                g = groups[k]
                start = (len(g) - n_min) // 2
                lists[k] = g[start:start + n_min:interval]
        if not lists:
            raise BadInputError("balancing: no trail has frames of every class")
        k = min(len(v) for v in lists.values())
    else:
        lists = {k: v[::interval] for k, v in groups.items()}
        k = max(len(v) for v in lists.values())
    if max_items is not None:
        n_trails = len({key[:2] for key in lists})
        k = min(k, max_items // (n_trails * n_classes))
    out: list[Sample] = []
    for key in sorted(lists):
        g = lists[key]
        out.extend(g[i % len(g)] for i in range(k))
    return out


# --- loading -----------------------------------------------------------------------------------------------

def decode_image(path: str | Path) -> np.ndarray | None:
    """OpenCV decode to BGR uint8, or None for a missing, unreadable, corrupt or truncated file."""
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError:
        return None
    if data.size == 0:
        return None
    if Path(path).suffix.lower() in (".jpg", ".jpeg"):
        tail = data[-64:].tobytes().rstrip(b"\x00\r\n ")
        if not tail.endswith(b"\xff\xd9"):  # libjpeg decodes a truncated file with only a warning
            return None
    img, complaint = decode_bgr(data)  # a JPEG libjpeg decodes past damage is corrupt too: skipped, counted
    if complaint or img is None or img.ndim != 3 or img.shape[0] < 2 or img.shape[1] < 2:
        return None
    return img


def load_network_input(path: str | Path) -> np.ndarray | None:
    """An image file -> the networks' input form (float32 (3, 180, 320) BGR 0..255), or None if unreadable."""
    from ..perception.trail import preprocess

    img = decode_image(path)
    return None if img is None else preprocess(img, encoding="bgr8")


class FrameDataset(torch.utils.data.Dataset):
    """Samples -> dicts {image, vo, lo, ok, index}; a bad image gives ok=False (dropped by ``collate``)."""

    def __init__(self, samples: Sequence[Sample]):
        self.samples = list(samples)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict:
        s = self.samples[i]
        x = load_network_input(s.path)
        ok = x is not None
        if x is None:
            x = np.zeros((3, 180, 320), np.float32)
        geo = s.geometry if s.geometry is not None else (float("nan"), float("nan"))
        return {"image": torch.from_numpy(x), "vo": s.vo, "lo": s.lo, "ok": ok, "index": i, "geometry": geo}


def collate(items: list[dict]) -> dict:
    """Stack the good items; report the indices of the bad ones (``bad``), which the trainer counts."""
    good = [it for it in items if it["ok"]]
    bad = [it["index"] for it in items if not it["ok"]]
    if good:
        images = torch.stack([it["image"] for it in good])
    else:
        images = torch.zeros((0, 3, 180, 320), dtype=torch.float32)
    return {
        "image": images,
        "vo": torch.tensor([it["vo"] for it in good], dtype=torch.long),
        "lo": torch.tensor([it["lo"] for it in good], dtype=torch.long),
        "index": torch.tensor([it["index"] for it in good], dtype=torch.long),
        "geometry": torch.tensor([it.get("geometry", (float("nan"),) * 2) for it in good],
                                 dtype=torch.float32).reshape(-1, 2),
        "bad": torch.tensor(bad, dtype=torch.long),
    }


class ResumableSampler(torch.utils.data.Sampler):
    """A shuffling sampler whose order is a function of (seed, epoch) and that can skip the batches of an
    epoch already trained, so a run resumed from a mid-epoch checkpoint sees exactly the data it would have.

    Under DDP (torch.distributed initialised) each rank takes every world-th item of the same epoch order,
    padded to a multiple of the world size, so the ranks see disjoint shards and a resume skips the same number
    of batches on every rank. The trainer must then not wrap it (Trainer(use_distributed_sampler=False))."""

    def __init__(self, n: int, seed: int = 0, shuffle: bool = True):
        self.n, self.seed, self.shuffle = n, seed, shuffle
        self.epoch = 0
        self._skip: tuple[int, int] | None = None  # (epoch, samples of this rank's shard to skip)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def skip(self, epoch: int, samples: int) -> None:
        self._skip = (epoch, max(0, samples))

    @staticmethod
    def world() -> tuple[int, int]:
        """(rank, world size) of the running process group, (0, 1) without one."""
        import torch.distributed as dist

        if dist.is_available() and dist.is_initialized():
            return dist.get_rank(), dist.get_world_size()
        return 0, 1

    def order(self, epoch: int) -> list[int]:
        if not self.shuffle:
            return list(range(self.n))
        return torch.randperm(self.n, generator=torch.Generator().manual_seed(self.seed * 7919 + epoch)).tolist()

    def shard(self, epoch: int, rank: int, world: int) -> list[int]:
        idx = self.order(epoch)
        if world > 1 and idx:
            per = -(-len(idx) // world)
            idx = (idx * world)[:per * world][rank::world]  # pad by wrapping around, like DistributedSampler
        return idx

    def __iter__(self):
        idx = self.shard(self.epoch, *self.world())
        if self._skip is not None and self._skip[0] == self.epoch:
            idx = idx[self._skip[1]:]
            self._skip = None
        return iter(idx)

    def __len__(self) -> int:
        _, world = self.world()
        return -(-self.n // world)


def resolve_split(split: str | None, part: str) -> tuple[str, ...] | None:
    """``paper`` / ``redtail`` (with ``part`` train or test) -> trail names; None -> all trails."""
    if split is None:
        return None
    if split not in SPLITS:
        raise BadInputError(f"unknown split {split!r}; choose one of {sorted(SPLITS)}")
    return SPLITS[split][part]
