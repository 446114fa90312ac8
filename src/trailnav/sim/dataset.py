"""Writing rig datasets: one world per trail, rendered by a pool of processes, resumable after a kill.

Layout under DIR (see docs/simulator.md):
  DIR/dataset.json                                  config, seed, world seeds, counts
  DIR/NNN/videos/{lc,sc,rc}/<name>.frames/frame<k>.jpg            rig idsia
  DIR/NNN/lateral/{left,centre,right}/<name>.frames/frame<k>.jpg  rig lateral
  DIR/NNN/nine/<pos>_<view>/<name>.frames/frame<k>.jpg            rig nine
  DIR/images/NNN/frame<k>.jpg, DIR/NNN/coco.json, DIR/annotations.json  rig detect (trailnav.sim.detect_dataset)
  DIR/NNN/labels.csv                                one row per image (continuous labels; not rig detect)
  DIR/NNN/.done                                     written last: the trail is complete

Seeds: trail i (1-based, folder NNN = i) of a dataset with seed S and split X (train, val or test) uses world
seed ``trail_world_seed(S, i, X) = BASES[X] + SeedSequence([S, i]).generate_state(1)[0]`` (trailnav.splits:
train worlds start at 0, so a train dataset keeps the worlds it had before splits were recorded), so trail i is
the same world whatever N or the worker count, and a validation or test set can never share a world with a
training set, whatever S. dataset.json and every trail's ``.done`` record the split; ``recorded_world_seed``
reads a trail's world seed back (also from datasets made before the split was recorded: the seed says it).

Crash safety: every file is written to a temporary name and renamed into place; a trail's labels.csv and .done
marker are written only after all its images. A rerun skips trails with .done and redoes any other trail from
scratch (same names, so nothing is duplicated), after removing its stray temporary files. A rerun with fewer
trails than the highest finished one is refused (see ``_check_trails``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import cluster
from ..config import override, to_dict
from ..errors import BadInputError, TrailnavError
from ..runs import write_bytes_atomic
from ..splits import BASES, SPAN, check_split, split_of
from .camera import CameraConfig, CameraResponse, camera_rotation
from .detect_dataset import DETECT_RIG, object_counts, render_detect_trail, write_coco
from .labels import ground_truth
from .rigs import RIGS, camera_pose, rig_cameras, rig_poses
from .world import MAX_LENGTH_M, WORLD_REVISION, WorldConfig, generate_world

LABEL_COLUMNS = ("path", "rig", "camera", "yaw_error_rad", "lateral_offset_m", "x", "y", "z", "yaw",
                 "pitch", "roll", "s_m", "vo", "lo", "obstacle_m")
DONE = ".done"
TRAIL_MARGIN_M = 12.0  # trail beyond the rig poses (start offset and the view ahead of the last pose)


@dataclass
class DatasetConfig:
    rig: str = "idsia"
    trails: int = 1
    seed: int = 0
    frames_per_trail: int = 300  # rig poses per trail; each gives one image per rig camera
    width: int = 320
    height: int = 180
    hfov_deg: float = 60.0
    spacing_m: float = 0.4  # distance between rig poses along the trail
    jpeg_quality: int = 92
    world_preset: str = "default"
    randomize_trail: bool = True  # vary kind, turns, width, hills and density per trail
    world_overrides: dict = dataclasses.field(default_factory=dict)  # WorldConfig key -> value, applied last
    camera_response: bool = True  # random exposure / gamma / white balance per trail (CameraResponse.random)
    split: str = "train"  # which world seeds the trails draw (trailnav.splits): train, val or test
    detect_min_visible: float = 0.25  # rig detect: an object less visible than this gets no box (ignored region)
    detect_empty_fraction: float = 0.15  # rig detect: share of frames aimed where no object is in view

    def world_seed(self, i: int) -> int:
        """The world seed of trail i (1-based)."""
        return trail_world_seed(self.seed, i, self.split)

    def validate(self) -> "DatasetConfig":
        if self.rig not in RIGS + (DETECT_RIG,):
            raise BadInputError(f"rig {self.rig!r} is not one of {', '.join(RIGS + (DETECT_RIG,))}")
        if not 0.0 < self.detect_min_visible <= 1.0:
            raise BadInputError(f"detect_min_visible must be in (0, 1], got {self.detect_min_visible}")
        if not 0.0 <= self.detect_empty_fraction <= 1.0:
            raise BadInputError(f"detect_empty_fraction must be in [0, 1], got {self.detect_empty_fraction}")
        if self.trails < 1 or self.trails > 999:
            raise BadInputError("trails must be 1..999 (folders are NNN)")
        if self.frames_per_trail < 1:
            raise BadInputError("frames_per_trail must be at least 1")
        if not self.spacing_m > 0:
            raise BadInputError(f"spacing_m must be > 0, got {self.spacing_m}")
        most = int((MAX_LENGTH_M - TRAIL_MARGIN_M) / self.spacing_m)
        if self.frames_per_trail > most:  # the trail is made long enough for the poses; say so in these terms
            raise BadInputError(f"frames_per_trail must be at most {most} ({self.spacing_m} m apart on trails of "
                                f"at most {MAX_LENGTH_M / 1000:g} km), got {self.frames_per_trail}")
        if self.seed < 0:
            raise BadInputError("seed must be non-negative")
        check_split(self.split, "split")
        if self.seed >= SPAN and self.split == "train":  # e.g. splits.world_seed("test", k) taken for a test set
            raise BadInputError(f"seed {self.seed} is no train world's number, but a dataset's seed does not pick its "
                                f"worlds: the split does (--split val | test); train datasets take seeds below "
                                f"{SPAN:,}")
        CameraConfig(self.width, self.height, self.hfov_deg).validate()
        trail_world_config(self, 1)  # unknown or bad world overrides fail here, before any work
        return self


def trail_world_seed(seed: int, i: int, split: str = "train") -> int:
    """The world seed of trail i (1-based) in a dataset with seed ``seed`` drawing ``split`` worlds."""
    return BASES[check_split(split, "split")] + int(np.random.SeedSequence([int(seed), int(i)]).generate_state(1)[0])


def trail_world_config(cfg: DatasetConfig, world_seed: int) -> WorldConfig:
    """The world of one trail: long enough for the rig walk, with per-trail variety."""
    length = max(30.0, cfg.frames_per_trail * cfg.spacing_m + TRAIL_MARGIN_M)
    wc = WorldConfig.preset(cfg.world_preset, length_m=length)
    if cfg.rig == DETECT_RIG:  # people, animals and vehicles to look at; --set people=N etc. still win
        wc = dataclasses.replace(wc, **object_counts(length))
    if not cfg.randomize_trail:
        return override(wc, dict(cfg.world_overrides)).validate()
    r = np.random.default_rng([world_seed, 99])
    lo = float(r.uniform(1.2, 2.0))
    wc = dataclasses.replace(
        wc, trail_kind=str(r.choice(["mixed", "gentle", "zigzag", "straight"], p=[0.4, 0.25, 0.25, 0.1])),
        width_min_m=lo, width_max_m=float(min(2.5, lo + r.uniform(0.2, 0.8))),
        hill_amplitude_m=float(r.choice([0.0, r.uniform(1.0, 5.0)])),
        tree_density=float(r.uniform(0.06, 0.12)), undergrowth_density=float(r.uniform(1.0, 2.2)),
        branch_density=float(r.uniform(0.01, 0.05)), rock_density=float(r.uniform(0.005, 0.04)))
    return override(wc, dict(cfg.world_overrides)).validate()


def images_per_pose(rig: str) -> int:
    return 1 if rig == DETECT_RIG else len(rig_cameras(rig))


def _camera_names(rig: str) -> list[str]:
    return [DETECT_RIG] if rig == DETECT_RIG else [c.name for c in rig_cameras(rig)]


def render_trail(out: Path, cfg: DatasetConfig, i: int, progress=None) -> int:
    """Render trail i into out/NNN; returns the number of images. Idempotent: redoes an unfinished trail."""
    from ..images import encode_jpeg
    from .render import WorldRenderer

    tdir = out / f"{i:03d}"
    if (tdir / DONE).exists():
        return 0
    tdir.mkdir(parents=True, exist_ok=True)
    for stray in tdir.rglob(".*.tmp*"):
        stray.unlink(missing_ok=True)
    wseed = cfg.world_seed(i)
    world = generate_world(wseed, trail_world_config(cfg, wseed))
    response = CameraResponse.random(np.random.default_rng([wseed, 11])) if cfg.camera_response else CameraResponse()
    if cfg.rig == DETECT_RIG:
        n = render_detect_trail(out, cfg, i, world, response, progress)
        write_bytes_atomic(tdir / DONE, json.dumps({"images": n, "world_seed": wseed, "split": cfg.split,
                                                    "world_revision": WORLD_REVISION,
                                                    "camera_response": dataclasses.asdict(response)}).encode())
        return n
    cam_cfg = CameraConfig(cfg.width, cfg.height, cfg.hfov_deg)
    renderer = WorldRenderer(world, cam_cfg)
    rng = np.random.default_rng([wseed, 7])
    poses = rig_poses(world.trail, cfg.frames_per_trail, rng, cfg.spacing_m)
    cams = rig_cameras(cfg.rig)
    name = f"sim{wseed:010d}"
    for c in cams:
        (tdir / c.folder / f"{name}.frames").mkdir(parents=True, exist_ok=True)
    rows = []
    n = 0
    try:
        for k, pose in enumerate(poses):
            for c in cams:
                pos, yaw = camera_pose(pose, c)
                R = camera_rotation(yaw, pose.pitch, pose.roll)
                rgb = response.apply(renderer.render(pos, R)["rgb"])
                rel = f"{i:03d}/{c.folder}/{name}.frames/frame{k}.jpg"
                write_bytes_atomic(out / rel, encode_jpeg(rgb, cfg.jpeg_quality))
                gt = ground_truth(world, pos, yaw)
                rows.append((rel, cfg.rig, c.name, f"{gt.yaw_error:.6f}", f"{gt.lateral_offset:.4f}",
                             f"{pos[0]:.4f}", f"{pos[1]:.4f}", f"{pos[2]:.4f}", f"{yaw:.6f}", f"{pose.pitch:.5f}",
                             f"{pose.roll:.5f}", f"{gt.s:.3f}", c.vo, c.lo, f"{min(gt.obstacle_distance, 999):.3f}"))
                n += 1
            if progress is not None:
                progress(len(cams))
    finally:
        renderer.close()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LABEL_COLUMNS)
    w.writerows(rows)
    write_bytes_atomic(tdir / "labels.csv", buf.getvalue().encode())
    write_bytes_atomic(tdir / DONE, json.dumps({"images": n, "world_seed": wseed, "split": cfg.split,
                                                "world_revision": WORLD_REVISION,
                                                "camera_response": dataclasses.asdict(response)}).encode())
    return n


# ---------------------------------------------------------------------- process pool
_queue = None
MAX_POOL_RESTARTS = 3


def _init_worker(queue, single_thread: bool):
    global _queue
    _queue = queue
    import faulthandler

    faulthandler.enable()  # a native crash (see _render_pool) prints the worker's Python stack: where it happened
    if single_thread:  # one llvmpipe thread per process: the pool already uses every core
        os.environ["LP_NUM_THREADS"] = "1"
    os.environ.setdefault("MUJOCO_GL", "egl")


def _worker(args):
    out, cfg_dict, i = args
    cfg = DatasetConfig(**cfg_dict)
    cluster.maybe_crash_for_test(f"trail-{i}")
    try:
        return i, render_trail(Path(out), cfg, i, progress=lambda k: _queue.put(k)), None
    except Exception as e:  # reported by the parent after the other trails finish
        return i, 0, f"{type(e).__name__}: {e}".splitlines()[0]


def _render_pool(out: Path, cfg: DatasetConfig, todo: list[int], workers: int, bar) -> list[tuple[int, str]]:
    """Render ``todo`` in ``workers`` processes; returns the trails that raised, with their errors.

    A worker that dies outright (a rare native crash in the GL driver; ``sim.render``'s one GL context per thread
    avoids the cause known, context churn) breaks the pool; the trails not finished are rendered again in a fresh pool. Only pools that die without finishing
    a single trail count against ``MAX_POOL_RESTARTS`` (in a row), so a long dataset survives any number of rare crashes
    while a trail that crashes every time still ends the run."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")
    failed: list[tuple[int, str]] = []
    stalled = 0  # pools in a row that died without finishing a trail
    while True:
        queue = ctx.Queue()
        broken = False
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(queue, True)) as pool:
            futures = [pool.submit(_worker, (str(out), to_dict(cfg), i)) for i in todo]
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=0.2)
                while not queue.empty():
                    try:
                        bar.update(queue.get_nowait())
                    except Exception:  # queue.Empty
                        break
                for f in done:
                    try:
                        i, _, err = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    if err:
                        failed.append((i, err))
        raised = {j for j, _ in failed}
        left = [i for i in todo if not (out / f"{i:03d}" / DONE).exists() and i not in raised]
        if not broken or not left:
            return failed
        stalled = 0 if len(left) < len(todo) else stalled + 1
        todo = left
        if stalled > MAX_POOL_RESTARTS:
            raise TrailnavError(f"{out}: dataset workers kept dying ({stalled} pools in a row finished no trail); "
                                f"{len(todo)} trail(s) unfinished; rerun the same command to resume, or use --workers 1")
        print(f"[trailnav] a dataset worker died; rendering {len(todo)} unfinished trail(s) again", flush=True)


def _ray_trail(out: str, cfg_dict: dict, i: int) -> tuple[int, int]:
    """One trail as a Ray task (``trailnav.cluster``): the same files as a local worker writes."""
    cluster.maybe_crash_for_test(f"trail-{i}")
    return i, render_trail(Path(out), DatasetConfig(**cfg_dict), i)


def _render_ray(out: Path, cfg: DatasetConfig, todo: list[int], address: str, bar) -> None:
    cluster.run_tasks(address, _ray_trail, [(str(out.resolve()), to_dict(cfg), i) for i in todo],
                      on_done=lambda r: bar.update(r[1]))


def _check_existing(out: Path, cfg: DatasetConfig):
    meta = out / "dataset.json"
    if not meta.exists():
        return
    try:
        data = json.loads(meta.read_text())
    except (OSError, ValueError):
        return  # a torn or foreign file: rewritten below
    old = data.get("config") if isinstance(data, dict) else None
    if not isinstance(old, dict):  # a list, a number, no config: foreign too
        return
    mine, defaults = to_dict(cfg), to_dict(DatasetConfig())
    keys = [k for k in mine if k != "trails"]
    diff = [k for k in keys if old.get(k, defaults[k]) != mine[k]]  # settings added later count as defaults
    if diff:
        raise BadInputError(f"{out} holds a dataset made with other settings ({', '.join(diff)}); "
                            f"use another --out or the same settings to resume")
    older = sorted({r for r in _world_revisions(_done_markers(out)).values() if r != WORLD_REVISION})
    if older:  # resuming would mix two simulators' worlds in one dataset
        raise BadInputError(f"{out} holds trails rendered by another simulator version (world revision "
                            f"{', '.join(map(str, older))}; now {WORLD_REVISION}); use another --out or delete it")


def _check_trails(out: Path, cfg: DatasetConfig):
    """A smaller --trails than the finished trails in ``out`` is refused: dataset.json would record N trails (and
    their world seeds) while counting the finished ones beyond N. Shrinking an unfinished plan is fine."""
    done = [int(t) for t in _done_markers(out)]
    if done and max(done) > cfg.trails:
        raise BadInputError(f"{out} holds {len(done)} finished trail(s), up to {max(done):03d}; --trails "
                            f"{cfg.trails} would drop them: use --trails {max(done)} or more to resume or extend it, "
                            f"or another --out")


def _done_markers(out: Path) -> dict[str, dict | None]:
    """Each finished trail's ``.done`` contents (None if unreadable), by trail folder name."""
    markers = {}
    for p in sorted(out.glob(f"[0-9][0-9][0-9]/{DONE}")):
        try:
            meta = json.loads(p.read_text())
            markers[p.parent.name] = meta if isinstance(meta, dict) else None
        except (OSError, ValueError):
            markers[p.parent.name] = None
    return markers


def _world_revisions(markers: dict[str, dict | None]) -> dict[str, int]:
    """World revision each finished trail was rendered under (none recorded = 2, the last one before it was)."""
    revs = {}
    for t, m in markers.items():
        if m is None:  # unreadable: counted as done without images, as before revisions were recorded
            continue
        rev = m.get("world_revision", 2)
        revs[t] = rev if isinstance(rev, int) else -1  # a torn or hand-edited marker counts as another revision
    return revs


def summarize(out: Path, cfg: DatasetConfig) -> dict:
    markers = _done_markers(out)
    counts = {t: (m or {}).get("images") for t, m in markers.items()}
    revisions = sorted(set(_world_revisions(markers).values()))
    return {"config": to_dict(cfg), "seed": cfg.seed, "rig": cfg.rig,
            "cameras": _camera_names(cfg.rig),
            "split": cfg.split,
            "world_seeds": {f"{i:03d}": cfg.world_seed(i) for i in range(1, cfg.trails + 1)},
            "trails_done": len(markers), "images": int(sum(v or 0 for v in counts.values())), "per_trail": counts,
            "world_revisions": revisions,
            "seed_rule": "trail i uses world seed BASES[split] + numpy SeedSequence([seed, i]).generate_state(1)[0] "
                         "(trailnav.splits.BASES: train 0, val 10,000,000,000, test 20,000,000,000)"}


def write_dataset(out: str | Path, cfg: DatasetConfig, workers: int = 0, progress: bool = True,
                  ray: str | None = None) -> dict:
    """Render (or finish) a dataset; returns the summary also written to DIR/dataset.json. ``ray``: a Ray
    address (``trailnav.cluster``): one task per trail there instead of ``workers`` local processes."""
    ray = cluster.check_address(ray)
    from tqdm import tqdm

    cfg.validate()
    if workers < 0:
        raise BadInputError(f"workers must be >= 0 (0 = one per core), got {workers}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_existing(out, cfg)
    _check_trails(out, cfg)
    from ..runs import write_json

    write_json(out / "dataset.json", summarize(out, cfg))
    todo = [i for i in range(1, cfg.trails + 1) if not (out / f"{i:03d}" / DONE).exists()]
    per_trail = cfg.frames_per_trail * images_per_pose(cfg.rig)
    workers = workers or (os.cpu_count() or 1)
    workers = max(1, min(workers, len(todo) or 1))
    t0 = time.perf_counter()
    bar = tqdm(total=len(todo) * per_trail, unit="img", desc=f"sim dataset {cfg.rig}", disable=not progress)
    try:
        if ray is not None and todo:
            _render_ray(out, cfg, todo, ray, bar)
        elif workers == 1:
            for i in todo:
                render_trail(out, cfg, i, progress=bar.update)
        else:
            failed = _render_pool(out, cfg, todo, workers, bar)
            if failed:
                which = ", ".join(f"{i:03d}: {e}" for i, e in failed[:3])
                raise TrailnavError(f"{len(failed)} trail(s) failed ({which}); the others are done; "
                                    f"rerun the same command to retry")
    finally:
        bar.close()
    summary = summarize(out, cfg)
    if cfg.rig == DETECT_RIG:
        summary["coco"] = write_coco(out, summary)
    summary["last_run_s"] = round(time.perf_counter() - t0, 2)
    write_json(out / "dataset.json", summary)
    return summary





def _json_or_none(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def recorded_world_seed(trail_dir: str | Path) -> int | None:
    """The world seed a dataset records for its trail folder ``trail_dir`` (DIR/NNN): the trail's ``.done``
    marker's (written with its images), else the plan in DIR/dataset.json (a trail still being rendered); None
    when neither records one (real or imported footage). A seed that is no integer or lies outside every split,
    or a recorded split that the seed contradicts, is a one-line error: such a record was edited by hand."""
    tdir = Path(trail_dir)
    marker = _json_or_none(tdir / DONE)
    if isinstance(marker, dict) and "world_seed" in marker:
        where, seed, split = tdir / DONE, marker["world_seed"], marker.get("split")
    else:
        meta = _json_or_none(tdir.parent / "dataset.json")
        seeds = meta.get("world_seeds") if isinstance(meta, dict) else None
        if not isinstance(seeds, dict) or tdir.name not in seeds:
            return None
        where, seed, split = tdir.parent / "dataset.json", seeds[tdir.name], meta.get("split")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise BadInputError(f"{where}: the world seed of trail {tdir.name} is {seed!r}, not an integer")
    try:
        actual = split_of(seed)
    except BadInputError as e:
        raise BadInputError(f"{where}: trail {tdir.name}: {e}") from None
    if split is not None and split != actual:
        raise BadInputError(f"{where}: records split {split!r}, but world seed {seed} of trail {tdir.name} is a "
                            f"{actual} world (trailnav.splits)")
    return seed
