"""Where a model errs on simulator datasets: error rates binned by each frame's continuous labels.

``trailnav sim dataset`` writes ``NNN/labels.csv`` with each image's true yaw error, lateral offset and camera
pitch. Joined with the predictions, they show *why* a head misses. Examples are frames near a class border
(label noise), a nuisance variable the head confuses with its own (a small turn read as a shift), and whole
worlds. Folders without labels.csv (real IDSIA footage) have no breakdown.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import BadInputError
from ..sim.rigs import POS_LABEL, POS_OFFSET, VIEW_LABEL, VIEW_YAW
from . import datasets as D

# Each class's nominal value of its own axis, by class index (the rig geometry): orientation cameras aimed
# +30 / 0 / -30 deg (CCW), lateral cameras 0.5 m left / 0 / 0.5 m right of the rig centre.
NOMINAL = {"vo": tuple(math.degrees(VIEW_YAW[v]) for v in sorted(VIEW_LABEL, key=VIEW_LABEL.get)),
           "lo": tuple(POS_OFFSET[p] for p in sorted(POS_LABEL, key=POS_LABEL.get))}

# Bin edges per quantity. Each head is binned by its distance from the nominal value, by the other head's axis
# (the nuisance it might confuse with its own), by camera pitch and by camera roll.
EDGES = {
    "off_nominal_deg": (1.0, 2.0, 4.0, 6.0, 10.0),
    "off_nominal_m": (0.05, 0.10, 0.15, 0.20, 0.25),
    "abs_yaw_error_deg": (2.0, 4.0, 6.0, 10.0),
    "abs_lateral_m": (0.1, 0.2, 0.3, 0.5),
    "pitch_down_deg": (8.0, 10.0, 12.0, 15.0),
    "abs_roll_deg": (1.0, 2.0, 3.0, 4.0),  # the rigs draw roll ~ N(0, 2 deg)
    "turn_ahead_deg": (5.0, 10.0, 20.0, 40.0),
}
TURN_AHEAD_M = 6.0  # how far ahead of the frame's trail point the trail's heading change is measured


LABEL_COLUMNS = ("path", "yaw_error_rad", "lateral_offset_m", "pitch")
OPTIONAL_COLUMNS = ("roll",)  # binned when every row has it


def read_labels_file(lf: Path, hint: str = "run eval without --breakdown") -> list[dict]:
    """One NNN/labels.csv -> its rows, with the label columns as floats; a clear error for a file that is not
    a trailnav sim labels file or has an unreadable number (``hint`` says what to do instead)."""
    try:
        with open(lf, newline="") as f:
            reader = csv.DictReader(f)
            missing = set(LABEL_COLUMNS) - set(reader.fieldnames or ())
            if missing:
                raise BadInputError(f"{lf}: no column(s) {', '.join(sorted(missing))}; not a trailnav sim "
                                    f"dataset? ({hint})")
            rows = []
            for line, r in enumerate(reader, start=2):
                try:
                    for k in LABEL_COLUMNS[1:] + tuple(c for c in OPTIONAL_COLUMNS if c in r):
                        r[k] = float(r[k])
                except (TypeError, ValueError):
                    raise BadInputError(f"{lf}:{line}: unreadable number in {k!r}") from None
                rows.append(r)
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise BadInputError(f"{lf}: unreadable labels file ({e})") from None
    return rows


def read_frame_labels(roots: Sequence[str | Path]) -> dict[Path, dict]:
    """Every NNN/labels.csv row under the roots, keyed by the image's resolved path; ``_trail`` names the
    trail as ROOT/NNN."""
    rows: dict[Path, dict] = {}
    for root in map(Path, roots):
        for lf in sorted(root.glob("*/labels.csv")):
            for r in read_labels_file(lf):
                r["_trail"] = f"{root.name}/{lf.parent.name}"
                r["_root"], r["_trail_id"] = root, lf.parent.name
                rows[(root / r["path"]).resolve()] = r
    return rows


def _dataset_meta(root) -> dict | None:
    """A dataset folder's dataset.json, if it is of the current ``WORLD_REVISION`` (its worlds regenerate)."""
    import json

    from ..sim.world import WORLD_REVISION

    try:
        meta = json.loads((Path(root) / "dataset.json").read_text())
    except (OSError, ValueError, TypeError):
        return None
    return meta if isinstance(meta, dict) and meta.get("world_revisions") == [WORLD_REVISION] else None


def _regenerated_trail(meta: dict | None, trail_id: str):
    """The centre line trail ``trail_id`` was rendered on, from its world seed; None if it cannot be rebuilt."""
    from ..sim.dataset import DatasetConfig, trail_world_config
    from ..sim.world import generate_trail

    if meta is None:
        return None
    try:
        fields = DatasetConfig.__dataclass_fields__
        dc = DatasetConfig(**{k: v for k, v in meta["config"].items() if k in fields})
        ws = int(meta["world_seeds"][trail_id])
        return generate_trail(ws, trail_world_config(dc, ws))
    except (ValueError, KeyError, TypeError, AttributeError, BadInputError):
        return None


def turn_ahead_deg(rows: list[dict], ahead_m: float = TURN_AHEAD_M) -> np.ndarray | None:
    """|trail heading change| over the ``ahead_m`` past each frame's nearest trail point, in degrees, from the
    trails regenerated by their world seeds (dataset.json). None when any row's trail cannot be regenerated
    as rendered: no dataset.json, no s_m column, or worlds of another ``WORLD_REVISION``."""
    metas: dict = {}
    trails: dict = {}
    out = np.empty(len(rows))
    for k, r in enumerate(rows):
        key = (r.get("_root"), r.get("_trail_id"))
        if key not in trails:
            if key[0] not in metas:
                metas[key[0]] = _dataset_meta(key[0])
            trails[key] = _regenerated_trail(metas[key[0]], key[1])
        try:
            s = float(r.get("s_m"))
        except (TypeError, ValueError):
            return None
        if trails[key] is None:
            return None
        turn = float(trails[key].pose_at(s + ahead_m)[1] - trails[key].pose_at(s)[1])
        out[k] = abs(math.degrees(math.remainder(turn, 2 * math.pi)))
    return out


def _bins(values: np.ndarray, wrong: np.ndarray, edges: Sequence[float]) -> list[dict]:
    """Error rate per bin; frames whose value is not a number (NaN in labels.csv) are in no bin (np.digitize
    would put them in the top one)."""
    values = np.asarray(values, dtype=float)
    idx = np.where(np.isfinite(values), np.digitize(values, edges), -1)
    out = []
    for k in range(len(edges) + 1):
        sel = idx == k
        if sel.any():
            lo = edges[k - 1] if k else None
            hi = edges[k] if k < len(edges) else None
            out.append({"from": lo, "to": hi, "n": int(sel.sum()), "error": round(float(wrong[sel].mean()), 4)})
    return out


def head_breakdown(head: str, pred: np.ndarray, labels: np.ndarray, rows: list[dict]) -> dict:
    """Error rates of one head binned by the frames' continuous labels (rows aligned with pred / labels)."""
    wrong = pred != labels
    yaw = np.degrees([r["yaw_error_rad"] for r in rows])
    lat = np.array([r["lateral_offset_m"] for r in rows], dtype=float)
    pitch = np.degrees([r["pitch"] for r in rows])
    nominal = np.array(NOMINAL[head])[labels]
    if head == "vo":
        own = ("off_nominal_deg", np.abs(yaw - nominal))
        other = ("abs_lateral_m", np.abs(lat))
    else:
        own = ("off_nominal_m", np.abs(lat - nominal))
        other = ("abs_yaw_error_deg", np.abs(yaw))
    out = {name: _bins(v, wrong, EDGES[name]) for name, v in (own, other, ("pitch_down_deg", pitch))}
    if rows and all("roll" in r for r in rows):
        out["abs_roll_deg"] = _bins(np.abs(np.degrees([r["roll"] for r in rows])), wrong, EDGES["abs_roll_deg"])
    turn = turn_ahead_deg(rows) if rows else None
    if turn is not None:  # corners: where a lateral label and the view ahead disagree most (model card)
        out["turn_ahead_deg"] = _bins(turn, wrong, EDGES["turn_ahead_deg"])
    trails: dict[str, list] = {}
    for r, w in zip(rows, wrong):
        trails.setdefault(r["_trail"], []).append(w)
    out["trail"] = {t: {"n": len(ws), "error": round(float(np.mean(ws)), 4)} for t, ws in sorted(trails.items())}
    return out


def breakdown(samples: Sequence[D.Sample], probs: np.ndarray, labels: dict[str, np.ndarray],
              roots: Sequence[str | Path], table: dict[Path, dict] | None = None) -> dict:
    """{head: breakdown} for the heads in ``labels`` (name -> per-sample class, IGNORE where absent);
    ``samples`` are the frames ``probs`` rows belong to. Frames without a labels.csv row are left out and
    counted under ``"no_labels"``."""
    from .evaluate import HEAD_SLICES

    if table is None:
        table = read_frame_labels(roots)
    rows, keep = [], []
    for i, s in enumerate(samples):
        r = table.get(Path(s.path).resolve())
        if r is not None:
            rows.append(r)
            keep.append(i)
    result: dict = {"no_labels": len(samples) - len(keep)}
    if not keep:
        return result
    keep_a = np.array(keep)
    for head, y in labels.items():
        y = y[keep_a]
        has = y != D.IGNORE
        if not has.any():
            continue
        pred = probs[keep_a][:, HEAD_SLICES[head]].argmax(1)
        result[head] = head_breakdown(head, pred[has], y[has], [rows[i] for i in np.flatnonzero(has)])
    return result


def format_breakdown(result: dict) -> str:
    """Plain-text lines: for each head and quantity, 'range: error (n)'."""
    lines = []
    for head in ("vo", "lo"):
        if head not in result:
            continue
        for name, bins in result[head].items():
            if name == "trail":
                errs = sorted(v["error"] for v in bins.values())
                lines.append(f"{head} by trail: {len(errs)} trails, error min {errs[0]:.3f} median "
                             f"{errs[len(errs) // 2]:.3f} max {errs[-1]:.3f}")
                continue
            cells = []
            for b in bins:
                lo = "" if b["from"] is None else f"{b['from']:g}"
                hi = "" if b["to"] is None else f"{b['to']:g}"
                cells.append(f"[{lo},{hi}) {b['error']:.3f} ({b['n']})")
            lines.append(f"{head} by {name}: " + "  ".join(cells))
    if result.get("no_labels"):
        lines.append(f"{result['no_labels']} frames have no labels.csv row (not in the breakdown)")
    return "\n".join(lines)
