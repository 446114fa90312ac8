"""Where a data folder's trails come from: which split of simulated worlds (trailnav.splits), or real footage.

Every trail folder NNN of a data root has one origin:

* ``train`` / ``val`` / ``test``: a simulator trail; its world seed (``trailnav.sim.dataset.recorded_world_seed``:
  the trail's ``.done`` marker, else the dataset.json plan) says the split. A dataset made before splits were
  recorded is read the same way: its seeds say which split it holds.
* ``video``: footage imported by ``trailnav data import-video`` (the root's import.json records the trail).
* ``real``: anything else without a world seed, e.g. the IDSIA dataset's photos.

Training refuses test worlds (``trailnav.learn.train``); evaluation reports the origins of what it measured.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Iterable, Sequence

from ..splits import SPLITS, split_of
from .datasets import trail_folders
from .video_import import imported_trails

WORLDLESS = ("video", "real")  # origins of trails without a simulated world
ORIGINS = SPLITS + WORLDLESS


def trail_origins(root: str | Path, trails: Iterable[str] | None = None) -> dict[str, dict]:
    """{trail folder name: {"split": one of ORIGINS, "world_seed": int or None}} for the trail folders under
    ``root`` (only ``trails``, when given: the names a trail split preset keeps, as ``datasets.scan``)."""
    from ..sim.dataset import recorded_world_seed  # the simulator package (~0.7 s to import) only when asked

    want = set(trails) if trails is not None else None
    out: dict[str, dict] = {}
    if not Path(root).is_dir():
        return out  # nothing to record: reading the data says that the folder is missing
    for tdir in trail_folders(Path(root)):
        if want is not None and tdir.name not in want:
            continue
        seed = recorded_world_seed(tdir)
        if seed is not None:
            out[tdir.name] = {"split": split_of(seed), "world_seed": seed}
            continue
        footage = imported_trails(tdir.parent)  # the import record sits in the root the trails are under
        video = footage is None or tdir.name in footage
        out[tdir.name] = {"split": "video" if video else "real", "world_seed": None}
    return out


def split_counts(origins: dict[str, dict]) -> dict[str, int]:
    """Trails per origin, in ORIGINS order: {"test": 13} or {"train": 40, "real": 2}."""
    counts = Counter(o["split"] for o in origins.values())
    return {k: counts[k] for k in ORIGINS if counts[k]}


def data_splits(roots: Sequence[str | Path], trails: Iterable[str] | None = None) -> dict[str, dict[str, int]]:
    """Per data folder (as given), its trails per origin: what an evaluation or a run records."""
    trails = list(trails) if trails is not None else None
    return {str(r): split_counts(trail_origins(r, trails)) for r in roots}


def describe_splits(splits: dict[str, dict[str, int]]) -> str:
    """One line for a printed header: 'DIR: test (13 trails); DIR2: real (3 trails)'."""
    parts = []
    for root, counts in splits.items():
        what = ", ".join(f"{k} ({n} trail{'s' if n != 1 else ''})" for k, n in counts.items()) or "no trails"
        parts.append(f"{root}: {what}")
    return "; ".join(parts)


def world_seeds(origins: dict[str, dict]) -> list[int]:
    """The world seeds of the simulator trails among ``origins``."""
    return [o["world_seed"] for o in origins.values() if o["world_seed"] is not None]

