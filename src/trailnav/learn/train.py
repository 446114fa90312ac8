"""``trailnav train``: one stage of the two-stage recipe, as a self-describing run folder.

RUN_DIR/
  run.json              config, seed, code version, machine (trailnav.runs.start_run)
  data.json             what was found and used: counts per trail / rig / class, balancing, bad images, and the
                        origin of every data folder's trails (world split, or real / video footage)
  checkpoints/          step*.ckpt (every ``checkpoint_every_steps`` steps), epoch*.ckpt (every epoch), and
                        last.ckpt, a link to the newer (a file of its own after a SIGTERM)
  metrics.csv           Lightning CSV logger (appended across resumes)
  tb/                   TensorBoard events
  model.safetensors     the latest weights (trailnav.deploy.weights format), rewritten every epoch
  bad_images.txt        paths of images that could not be read (skipped, never fatal)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .. import config as cfglib
from ..cpu import training_precision, warn_if_bf16_emulated
from ..errors import BadInputError
from ..runs import live_owner, start_run, write_json
from ..splits import require_split
from . import datasets as D
from . import origins as O
from .module import STAGE_HEADS, STAGES, TrailNetTask, check_network, check_recipe, init_inference
from .video_import import warn_incomplete

STAGE_RIGS = {"vo": ("idsia", "nine"), "lo": ("lateral", "nine"), "joint": ("idsia", "lateral", "nine")}


@dataclass
class TrainConfig:
    stage: str = "vo"
    data: tuple[str, ...] = ()
    val_data: tuple[str, ...] = ()
    out: str = "runs/train"
    arch: str = "trailnet"
    init: str | None = None  # weights (.safetensors) to start from, e.g. the stage-vo model for stage lo
    epochs: int = 10
    batch_size: int = 32
    lr: float = 3e-4
    weight_decay: float = 1e-4
    optimizer: str = "adamw"
    warmup_steps: int = 100
    loss: str = "paper"  # loss preset: paper | redtail
    augment: str = "paper"  # augmentation preset (augment.AUGMENT_PRESETS), e.g. paper, photometric
    aux_geometry: float = 0.0  # weight of the auxiliary offset/yaw regression (simulator labels.csv); 0 = off
    balance: str = "undersample"  # paper: under- and oversampling to balance trails and classes
    max_items: int | None = None
    split: str | None = None  # paper | redtail: use that preset's train trails (and test trails for val)
    filelist: str | None = None  # labels for IDSIA paths without a class folder (trail 013)
    precision: str = "auto"  # auto: bf16-mixed where bf16 is native (AMX / AVX512-BF16 CPUs, GPUs), else 32-true
    accelerator: str = "auto"
    devices: str = "auto"
    num_nodes: int = 1
    strategy: str = "auto"
    workers: int = 2
    max_steps: int = -1
    max_minutes: float | None = None  # wall-clock budget: stop (and write the weights) after this long
    limit_train_batches: float = 1.0
    limit_val_batches: float = 1.0
    checkpoint_every_steps: int = 100
    log_every_steps: int = 10
    keep_epoch_checkpoints: bool = False
    channels_last: bool = True
    seed: int = 0
    resume: bool = False
    threads: int | None = None  # torch intra-op threads (None: torch's default)


def _loader(samples, cfg: TrainConfig, shuffle: bool, seed: int):
    ds = D.FrameDataset(samples)
    sampler = D.ResumableSampler(len(ds), seed=seed, shuffle=shuffle)
    return torch.utils.data.DataLoader(
        ds, batch_size=cfg.batch_size, sampler=sampler, num_workers=cfg.workers, collate_fn=D.collate,
        persistent_workers=cfg.workers > 0, drop_last=False, pin_memory=torch.cuda.is_available())


def check_data_splits(cfg: TrainConfig) -> dict:
    """The held-out protocol (trailnav.splits, docs/training.md), from the datasets' records before any image is
    read. Refused, in one line: training or validation data holding any test-split world (the test worlds
    measure a released model once; choosing checkpoints on them spends them), and a world in both the training
    and the validation data (validation would score worlds the network trained on). Warned about: training
    data holding val-split worlds (a final fit on train + val worlds once a candidate is chosen; nothing
    validates it afterwards) and validation data holding train-split worlds (other train worlds measure
    little of what choosing on val worlds measures). Data without world seeds (real photos, imported video)
    has no world split: it passes, recorded as "real" / "video". Returns what data.json records."""
    if not cfg.data:
        raise BadInputError("no training data: pass --data DIR (one or more)")
    found = {"data": {r: O.trail_origins(r, D.resolve_split(cfg.split, "train")) for r in cfg.data},
             "val_data": {r: O.trail_origins(r, D.resolve_split(cfg.split, "test")) for r in cfg.val_data}}
    hints = {"data": "make training data with `trailnav sim dataset --split train`",
             "val_data": "make validation data with `trailnav sim dataset --split val`"}
    for part, what in (("data", "training data"), ("val_data", "validation data (--val-data)")):
        for root, origins in found[part].items():
            try:
                require_split(O.world_seeds(origins), ("train", "val"), f"{what} {root}")
            except BadInputError as e:
                raise BadInputError(f"{e}; {hints[part]}") from None
    seen = {s: r for r, o in found["data"].items() for s in O.world_seeds(o)}
    shared = [(s, seen[s], r) for r, o in found["val_data"].items() for s in O.world_seeds(o) if s in seen]
    if shared:
        s, a, b = shared[0]
        raise BadInputError(f"{len(shared)} world(s) are in both the training and the validation data (e.g. world "
                            f"seed {s} in {a} and {b}); validate on other worlds: `trailnav sim dataset --split val`")
    warnings = []
    for part, other, what in (("data", "val", "training data"), ("val_data", "train", "validation data")):
        for root, origins in found[part].items():
            n = sum(o["split"] == other for o in origins.values())
            if n:
                warnings.append(f"{what} {root} holds {n} {other}-split world(s) (trailnav.splits); "
                                + (hints[part] if part == "val_data" else "the val worlds no longer measure this "
                                   "model"))
    for w in warnings:
        print(f"[trailnav] warning: {w}")
    record = {part: {r: O.split_counts(o) for r, o in roots.items()} for part, roots in found.items()}
    record["warnings"] = warnings
    return record


def prepare_data(cfg: TrainConfig, splits: dict | None = None) -> tuple[list, list, dict]:
    """Scan, check and balance the data -- every folder problem is an error here, before any training.
    ``splits``: what ``check_data_splits`` returned, when the caller checked it already."""
    if splits is None:
        splits = check_data_splits(cfg)
    heads = STAGE_HEADS[cfg.stage]
    filelist = D.read_filelist(cfg.filelist) if cfg.filelist else None
    rigs = STAGE_RIGS[cfg.stage]
    train_trails = D.resolve_split(cfg.split, "train")
    found = D.scan_many(cfg.data, trails=train_trails, rigs=rigs, filelist=filelist, geometry=cfg.aux_geometry > 0)
    D.check_for_stage(found, heads, where=", ".join(cfg.data))
    warn_incomplete(cfg.data)  # half-imported footage trains, but not unnoticed
    if cfg.aux_geometry:
        without = sum(s.geometry is None for s in found)
        if without == len(found):
            raise BadInputError(f"{', '.join(cfg.data)}: --aux-geometry needs the simulator's NNN/labels.csv "
                                f"(lateral_offset_m, yaw_error_rad); none of the {len(found)} images has one")
    train = D.balance(found, cfg.balance, cfg.max_items)
    if not train:
        raise BadInputError(f"{', '.join(cfg.data)}: nothing left after {cfg.balance} balancing")
    check_readable(train, ", ".join(cfg.data))
    val: list = []
    if cfg.val_data:
        val_trails = D.resolve_split(cfg.split, "test")
        val = D.scan_many(cfg.val_data, trails=val_trails, rigs=rigs, filelist=filelist)
        D.check_for_stage(val, heads, where=", ".join(cfg.val_data))
        check_readable(val, ", ".join(cfg.val_data))
    info = {"found": D.summary(found), "train": D.summary(train), "val": D.summary(val) if val else None,
            "balance": cfg.balance, "max_items": cfg.max_items, "splits": splits}
    if cfg.aux_geometry:
        info["with_geometry"] = sum(s.geometry is not None for s in train)
    return train, val, info


def _max_time(minutes: float | None):
    """Lightning's wall-clock limit. The learning-rate schedule still follows max_steps / epochs, so a run
    stopped by time ends with the rate it had then (choose max_steps to fit the time when that matters)."""
    if minutes is None:
        return None
    if not minutes > 0:
        raise BadInputError(f"--max-minutes must be > 0, got {minutes}")
    import datetime

    return datetime.timedelta(minutes=float(minutes))


def _precision(cfg: TrainConfig) -> str:
    import typing

    precision = training_precision(cfg.precision, cfg.accelerator)
    try:  # Lightning's own list (private): a wrong value is one line before the run folder, not a traceback
        from lightning.fabric.connector import _PRECISION_INPUT

        valid = [str(v) for arg in typing.get_args(_PRECISION_INPUT) for v in typing.get_args(arg)]
    except ImportError:
        valid = []
    if valid and precision not in valid:
        raise BadInputError(f"--precision {cfg.precision!r}: choose auto or one of {', '.join(sorted(set(valid)))}")
    on_cpu = cfg.accelerator == "cpu" or not torch.cuda.is_available()
    if on_cpu and precision.startswith("bf16"):
        warn_if_bf16_emulated(f"--precision {precision}", "--precision auto picks 32-true here")
    return precision


def check_numbers(cfg: TrainConfig) -> None:
    """The numeric options, before any data is read: Lightning and torch would stop with a traceback minutes in,
    and --epochs 0 would write untrained weights and say nothing."""
    def finite(v):
        return isinstance(v, (int, float)) and math.isfinite(v)

    problems = []
    if not (cfg.epochs >= 1 or (cfg.epochs == -1 and cfg.max_steps > 0)):
        problems.append(f"--epochs must be >= 1 (or -1 with --max-steps), got {cfg.epochs}")
    if not (cfg.max_steps == -1 or cfg.max_steps >= 1):
        problems.append(f"--max-steps must be >= 1 (or -1: epochs decide), got {cfg.max_steps}")
    if not (finite(cfg.lr) and cfg.lr > 0):
        problems.append(f"--lr must be > 0, got {cfg.lr}")
    if not (finite(cfg.weight_decay) and cfg.weight_decay >= 0):
        problems.append(f"--weight-decay must be >= 0, got {cfg.weight_decay}")
    if cfg.warmup_steps < 0:
        problems.append(f"--warmup-steps must be >= 0, got {cfg.warmup_steps}")
    if cfg.batch_size < 1 or cfg.workers < 0 or cfg.num_nodes < 1:
        problems.append("--batch-size and --num-nodes must be >= 1, --workers >= 0")
    for name in ("limit_train_batches", "limit_val_batches"):
        v = getattr(cfg, name)
        if not (finite(v) and (0 < v <= 1 or (v > 1 and float(v).is_integer()))):
            problems.append(f"--{name.replace('_', '-')} must be a fraction in (0, 1] or a batch count, got {v}")
    if cfg.checkpoint_every_steps < 1 or cfg.log_every_steps < 1:
        problems.append(f"--checkpoint-every and --log-every must be >= 1, got {cfg.checkpoint_every_steps} and "
                        f"{cfg.log_every_steps}")
    devices = _devices(cfg.devices)
    if not (devices == "auto" or (isinstance(devices, int) and (devices >= 1 or devices == -1))):
        problems.append(f"--devices must be auto, a count >= 1 or -1 (all), got {cfg.devices!r}")
    if cfg.accelerator not in ("auto", "cpu", "gpu", "cuda", "mps", "tpu", "xla"):
        problems.append(f"--accelerator must be auto, cpu or gpu, got {cfg.accelerator!r}")
    strategies = _strategies()
    if strategies and cfg.strategy not in strategies:
        problems.append(f"--strategy must be auto or one of Lightning's ({', '.join(sorted(strategies - {'auto'}))}), "
                        f"got {cfg.strategy!r}")
    if problems:
        raise BadInputError("; ".join(problems))


def _strategies() -> set[str]:
    try:
        from lightning.pytorch.strategies import StrategyRegistry
    except ImportError:
        return set()
    return {"auto", *StrategyRegistry.available_strategies()}


def check_readable(samples, where: str, probe: int = 64) -> None:
    """Decode up to ``probe`` images spread over the list: a folder whose images are all unreadable (the wrong
    files, a failed copy) is an error now, not an epoch of skipped batches that then writes untrained weights.
    Some unreadable images are fine: training skips, counts and lists them."""
    if not samples:
        return
    step = max(1, len(samples) // probe)
    picked = list(samples)[::step][:probe]
    if all(D.decode_image(s.path) is None for s in picked):
        raise BadInputError(f"{where}: none of the {len(picked)} images tried could be read as an image "
                            f"(first: {picked[0].path}); check the files")


# What a resumed run cannot change: the network's and the optimiser's shapes (Lightning would fail with a
# traceback over the state dict or the parameter groups). Other settings given again take effect.
# (--aux-geometry: on or off, which adds or removes its head; its weight may change.)
RESUME_FIXED = {"arch": ("--arch", str), "stage": ("--stage", str), "optimizer": ("--optimizer", str),
                "aux_geometry": ("--aux-geometry", lambda w: "on" if w else "off")}


def resumed_settings(out: str | Path) -> dict:
    """The RESUME_FIXED settings a run in ``out`` was started with, from its last checkpoint ({} if there is none
    or it does not load: ``train`` then says why), so that ``--resume`` needs none of them repeated."""
    try:
        ckpt = torch.load(Path(out) / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False, mmap=True)
        hp = ckpt.get("hyper_parameters") or {}
    except Exception:  # noqa: BLE001 - check_checkpoint reports a broken checkpoint in one line
        return {}
    return {k: hp[k] for k in RESUME_FIXED if k in hp}


def run_started(out: str | Path) -> bool:
    """Whether a run folder holds a training to resume: a last.ckpt, even one linking to nothing (Lightning
    re-points it by delete-then-link), or any checkpoint."""
    ckpt_dir = Path(out) / "checkpoints"
    last = ckpt_dir / "last.ckpt"
    return last.is_symlink() or last.exists() or any(ckpt_dir.glob("*.ckpt"))


def _refuse_a_live_run(out: Path) -> None:
    """A second training in a folder whose run is still going (its run.json's process alive) would train beside
    it and rewrite its records: one line instead."""
    if os.environ.get("LOCAL_RANK", "0") != "0" or os.environ.get("NODE_RANK", "0") != "0":
        return  # a DDP worker process of this very run (rank 0 started it and wrote run.json)
    owner = live_owner(out)
    if owner is not None:
        raise BadInputError(f"{out}: a training is running there now (process {owner.get('pid')}); wait for it, "
                            "stop it (SIGTERM saves a checkpoint), or choose another --out")


def check_checkpoint(path: Path, cfg: TrainConfig | None = None) -> None:
    """A checkpoint to resume from must load (a kill during a write, a full disk); if it does not, say which
    intact checkpoints lie beside it, rather than Lightning's traceback after the data is read. With ``cfg``,
    the settings the run cannot change (RESUME_FIXED) must be those it was started with."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False, mmap=True)
        if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
            raise ValueError("no state_dict")
    except Exception as e:  # torch raises RuntimeError, pickle errors, EOFError, KeyError ... for a broken file
        others = sorted((p for p in path.parent.glob("*.ckpt")  # (last.ckpt may be a link to nothing)
                         if p.name != path.name and p.exists() and p.resolve() != path.resolve()),
                        key=lambda p: p.stat().st_mtime)
        hint = (f"; to resume from the newest other, point last.ckpt at it: ln -sfn {others[-1].name} {path}"
                if others
                else "; no other checkpoint in the folder")
        raise BadInputError(f"{path}: cannot resume, the checkpoint does not load ({type(e).__name__}){hint}") \
            from None
    hp = ckpt.get("hyper_parameters") or {}
    if cfg is not None:
        changed = [f"{flag} {shown(hp[k])} (not {shown(getattr(cfg, k))})"
                   for k, (flag, shown) in RESUME_FIXED.items() if k in hp and shown(hp[k]) != shown(getattr(cfg, k))]
        if changed:
            raise BadInputError(f"{path.parent.parent}: this run was started with {', '.join(changed)}; resume it "
                                f"with the same, or start a new run in another --out")


def _devices(value: str):
    try:
        return int(value)
    except (TypeError, ValueError):
        return value


def train(cfg: TrainConfig, progress: bool = True) -> Path:
    """Run one stage; returns the run folder. ``cfg.resume`` continues from RUN_DIR/checkpoints/last.ckpt."""
    import lightning as L

    cfg, splits, max_time = _checked_config(cfg)
    out = Path(cfg.out)
    ckpt_dir = out / "checkpoints"
    last = ckpt_dir / "last.ckpt"
    _check_run_folder(out, last, cfg)
    check_network(cfg.arch, cfg.stage, cfg.optimizer, None if cfg.resume else cfg.init)
    _warn_about_init(cfg)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    train_samples, val_samples, info = prepare_data(cfg, splits)

    _begin_run_folder(out, cfg, info)
    L.seed_everything(cfg.seed, workers=True, verbose=False)

    task = TrailNetTask(arch=cfg.arch, stage=cfg.stage, lr=cfg.lr, weight_decay=cfg.weight_decay,
                        optimizer=cfg.optimizer, warmup_steps=cfg.warmup_steps, loss=cfg.loss, augment=cfg.augment,
                        seed=cfg.seed, channels_last=cfg.channels_last,
                        init=None if cfg.resume else cfg.init, aux_geometry=cfg.aux_geometry)
    callbacks = [*_checkpoint_callbacks(cfg, ckpt_dir), ExportWeights(out, cfg, train_samples, splits)]
    trainer = _make_trainer(cfg, out, callbacks, max_time, progress)
    _fit(trainer, task, cfg, out, last, train_samples, val_samples)
    return out


def _checked_config(cfg: TrainConfig) -> tuple[TrainConfig, dict, object]:
    """The options checked before anything reads or writes (a refused run does no work): (the config with the
    precision that will run, the data splits, Lightning's wall-clock limit)."""
    if cfg.stage not in STAGES:
        raise BadInputError(f"unknown stage {cfg.stage!r}; choose one of {', '.join(STAGES)}")
    check_numbers(cfg)
    splits = check_data_splits(cfg)  # before anything else reads or writes: a refused run does no work
    max_time = _max_time(cfg.max_minutes)
    check_recipe(cfg.stage, cfg.aux_geometry, cfg.augment, cfg.loss)
    cfg = dataclasses.replace(cfg, precision=_precision(cfg))  # run.json and the weights record what ran
    return cfg, splits, max_time


def _check_run_folder(out: Path, last: Path, cfg: TrainConfig) -> None:
    """A run folder in use is refused; --resume needs a run to resume and a fresh run a folder without one."""
    _refuse_a_live_run(out)
    started = run_started(out)
    if cfg.resume and not started:
        raise BadInputError(f"{out}: nothing to resume (no checkpoints/last.ckpt)")
    if not cfg.resume and started:
        raise BadInputError(f"{out}: already holds a run; pass --resume to continue it or choose another --out")
    if cfg.resume:
        check_checkpoint(last, cfg)  # before anything in the run folder is rewritten


def _warn_about_init(cfg: TrainConfig) -> None:
    """Say when --init is ignored (on --resume) or missing (stage lo on a random trunk)."""
    if cfg.resume and cfg.init:
        print("[trailnav] note: --init is not read on --resume; the run's checkpoint holds its weights")
    if cfg.stage == "lo" and not cfg.init and not cfg.resume:
        print("[trailnav] warning: stage lo trains only the lateral head, on a frozen trunk that without --init is "
              "random; pass --init with stage vo's model.safetensors (the paper's second stage)")


def _begin_run_folder(out: Path, cfg: TrainConfig, info: dict) -> None:
    """Keep a resumed run's previous run.json beside it (or clear a fresh run's failed predecessor), then write
    run.json and data.json."""
    if cfg.resume:
        try:
            prev = json.loads((out / "run.json").read_text()) if (out / "run.json").is_file() else {}
        except (OSError, ValueError):
            prev = {"unreadable": str(out / "run.json")}  # it is rewritten below; the checkpoints hold the run
        (out / f"run.resume-{int(time.time())}.json").write_text(json.dumps(prev, indent=2) + "\n")
    if not cfg.resume:
        _clear_failed_run(out)
    start_run(out, "train", cfglib.to_dict(cfg), seed=cfg.seed)
    write_json(out / "data.json", info)


def _checkpoint_callbacks(cfg: TrainConfig, ckpt_dir: Path) -> list:
    """A checkpoint every N steps and at every epoch end, so a kill loses little; last.ckpt is a link to the newer
    of the two (a copy would be a third file of the size of the network and its optimiser, 135 MB for TrailNet)."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    class StepCheckpoint(ModelCheckpoint):
        def on_train_end(self, trainer, pl_module) -> None:
            """Lightning writes a full last.ckpt here when this callback has saved nothing (a run shorter than
            --checkpoint-every), replacing the epoch callback's link with a 135 MB copy of what it links to."""

    every_steps = StepCheckpoint(dirpath=ckpt_dir, filename="step{step:07d}", save_last="link", save_top_k=1,
                                  every_n_train_steps=cfg.checkpoint_every_steps, auto_insert_metric_name=False,
                                  enable_version_counter=False)
    every_epoch = ModelCheckpoint(dirpath=ckpt_dir, filename="epoch{epoch:03d}", every_n_epochs=1, save_last="link",
                                  save_top_k=-1 if cfg.keep_epoch_checkpoints else 1, auto_insert_metric_name=False,
                                  save_on_train_epoch_end=True, enable_version_counter=False)
    return [every_steps, every_epoch]


def _make_trainer(cfg: TrainConfig, out: Path, callbacks: list, max_time, progress: bool):
    """The Lightning Trainer of a run: its loggers (a CSV per start, a TensorBoard log) and the config's limits."""
    import lightning as L
    from lightning.pytorch.callbacks import TQDMProgressBar
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    if progress:
        callbacks.append(TQDMProgressBar(refresh_rate=10 if os.isatty(1) else 50))
    # One CSV per start or resume of the run (Lightning's CSV logger rewrites its file on resume), merged into
    # metrics.csv.
    loggers = [CSVLogger(save_dir=str(out), name="logs", version=f"{ATTEMPT_LOG}{len(_attempt_logs(out))}"),
               TensorBoardLogger(save_dir=str(out), name="tb", version="", default_hp_metric=False)]
    return L.Trainer(
        max_epochs=cfg.epochs, max_steps=cfg.max_steps, max_time=max_time, precision=cfg.precision,
        accelerator=cfg.accelerator,
        devices=_devices(cfg.devices), num_nodes=cfg.num_nodes, strategy=cfg.strategy, callbacks=callbacks,
        logger=loggers, default_root_dir=str(out), limit_train_batches=cfg.limit_train_batches,
        limit_val_batches=cfg.limit_val_batches, log_every_n_steps=cfg.log_every_steps, enable_progress_bar=progress,
        enable_model_summary=False, num_sanity_val_steps=0, deterministic=False,
        use_distributed_sampler=False)  # the ResumableSampler shards itself under DDP (exact resume)


def _fit(trainer, task, cfg: TrainConfig, out: Path, last: Path, train_samples, val_samples) -> None:
    """Train (from ``last`` on --resume), then write summary.json and metrics.csv on rank 0; a SIGTERM still
    writes them, and exits with the shell's status for it."""
    from lightning.pytorch.utilities.exceptions import SIGTERMException

    train_loader = _loader(train_samples, cfg, shuffle=True, seed=cfg.seed)
    task.train_sampler = train_loader.sampler
    task._batch_size = cfg.batch_size
    val_loader = _loader(val_samples, cfg, shuffle=False, seed=cfg.seed) if val_samples else None
    t0 = time.time()
    # The ResumableSampler makes mid-epoch resume exact, which Lightning cannot see from the DataLoader.
    warnings.filterwarnings("ignore", message=".*your dataloader is not resumable.*")
    warnings.filterwarnings("ignore", message=".*litlogger.*")
    try:
        trainer.fit(task, train_loader, val_loader, ckpt_path=str(last) if cfg.resume else None)
    except SIGTERMException:  # saved by ExportWeights.on_exception; a SystemExit of status 0 unless we say so
        if trainer.global_rank == 0:
            _write_summary(out, task, trainer, time.time() - t0, train_samples, stopped="SIGTERM")
            refresh_metrics(out)
        raise SystemExit(128 + 15) from None  # the shell's status for a SIGTERM: a script sees it did not finish
    if trainer.global_rank == 0:  # under DDP the other ranks ran the same script: one writer
        _write_summary(out, task, trainer, time.time() - t0, train_samples)
        refresh_metrics(out)


def _clear_failed_run(out: Path) -> None:
    """A training run folder without a checkpoint holds a run that stopped before its first one (every image
    failed to decode, or a kill in the first steps): its logs, metrics and bad-image list would otherwise be
    merged into, or mistaken for, those of the fresh run started in the same folder."""
    if not (out / "run.json").is_file():
        return  # not a run folder (or a new one): nothing of ours to clear
    try:
        kind = json.loads((out / "run.json").read_text()).get("kind")
    except (OSError, ValueError, AttributeError):
        kind = None
    if kind != "train" or any((out / "checkpoints").glob("*.ckpt")):
        return  # another command's folder, or a run that can still be resumed: leave it as it is
    for folder in ("logs", "tb"):
        shutil.rmtree(out / folder, ignore_errors=True)
    for name in ("metrics.csv", "curves.png", "bad_images.txt", "summary.json"):
        (out / name).unlink(missing_ok=True)


def refresh_metrics(out: Path) -> None:
    """metrics.csv and curves.png of the run so far. A plot that fails warns; it never stops a training run."""
    merged = merge_metrics(out)
    if merged is None:
        return
    try:
        from .curves import plot_curves

        plot_curves(merged, out / "curves.png", title=str(out))
    except Exception as e:  # noqa: BLE001 - the numbers are in metrics.csv either way
        print(f"[trailnav] warning: could not draw {out / 'curves.png'} ({type(e).__name__}: {e})")


# The log folder of each start or resume of a run: RUN_DIR/logs/attempt<N>/. Run folders written before that name
# call them session<N>; they are read (and counted) alike, so such a run resumes and merges as before.
ATTEMPT_LOG = "attempt"
_LOG_PREFIXES = (ATTEMPT_LOG, "session")


def _attempt_logs(out: Path) -> list[Path]:
    """The run's per-attempt log folders, oldest first."""
    logs = Path(out) / "logs"
    found = []
    for d in (logs.iterdir() if logs.is_dir() else ()):
        for prefix in _LOG_PREFIXES:
            tail = d.name[len(prefix):]
            if d.is_dir() and d.name.startswith(prefix) and (tail == "" or tail.isdigit()):
                found.append((int(tail or 0), d))
    return [d for _, d in sorted(found)]


def merge_metrics(out: Path) -> Path | None:
    """RUN_DIR/logs/attempt*/metrics.csv -> RUN_DIR/metrics.csv (rows in attempt order, union of columns)."""
    import csv

    rows, keys = [], []
    for f in (d / "metrics.csv" for d in _attempt_logs(out) if (d / "metrics.csv").is_file()):
        with open(f, newline="") as fh:
            for r in csv.DictReader(fh):
                rows.append(r)
                keys.extend(k for k in r if k not in keys)
    if not rows:
        return None
    dest = out / "metrics.csv"
    with open(dest, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return dest


def _write_summary(out: Path, task, trainer, seconds: float, samples, stopped: str | None = None) -> None:
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    summary = {"global_step": int(trainer.global_step), **_epochs(task), "seconds_this_attempt": round(seconds, 1),
               "bad_images": task.bad_images, "device": _device_name(trainer), "metrics": metrics}
    if stopped:
        summary["stopped"] = f"{stopped} (continue with --resume)"
    write_json(out / "summary.json", summary)


def _epochs(task) -> dict:
    """The epochs a run has trained, whole and as a fraction (summary.json and the weights' provenance)."""
    trained = task.epochs_trained()
    return {"epoch": math.floor(trained), "epochs_trained": round(trained, 4)}


def _device_name(trainer) -> str:
    root = trainer.strategy.root_device
    if root.type == "cuda":
        return f"{torch.cuda.get_device_name(root)} x{trainer.num_devices} x{trainer.num_nodes} nodes"
    import platform

    procs = trainer.num_devices * trainer.num_nodes
    return (f"cpu ({platform.processor() or platform.machine()}, {torch.get_num_threads()} threads)"
            + (f" x{procs} processes" if procs > 1 else ""))


try:
    from lightning.pytorch.callbacks import Callback as _Callback
except ImportError:  # pragma: no cover
    _Callback = object


class ExportWeights(_Callback):
    """At every epoch end and at the end of training: RUN_DIR/model.safetensors and bad_images.txt."""

    def __init__(self, out: Path, cfg: TrainConfig, samples, splits: dict | None = None):
        self.out, self.cfg, self.samples, self.splits = out, cfg, samples, splits

    def _export(self, trainer, task) -> None:
        if trainer.global_rank != 0:
            return
        from ..deploy.weights import save_weights

        model = task.model.to(memory_format=torch.contiguous_format)
        prov = {"trained_by": "trailnav train", "stage": self.cfg.stage, "data": list(self.cfg.data),
                "init": self.cfg.init, "global_step": int(trainer.global_step), **_epochs(task),
                "seed": self.cfg.seed, "run": str(self.out),
                "data_splits": {k: v for k, v in (self.splits or {}).items() if k != "warnings"},
                # how it was trained, so that a weights file handed on without its run folder still says so
                "recipe": {k: getattr(self.cfg, k) for k in ("augment", "loss", "lr", "batch_size", "epochs",
                                                             "max_steps", "balance", "aux_geometry", "precision")}}
        # the init's inference settings (mirror averaging) travel with a fine-tune, resumed or not
        save_weights(self.out / "model.safetensors", model, task.arch, provenance=prov,
                     **({"inference": task.inference} if task.inference is not None else {}))
        if self.cfg.channels_last:
            task.model.to(memory_format=torch.channels_last)
        self._write_bad_list(task)

    def _write_bad_list(self, task) -> None:
        if task.bad_indices:
            paths = sorted(str(self.samples[i].path) for i in task.bad_indices if i < len(self.samples))
            (self.out / "bad_images.txt").write_text("\n".join(paths) + "\n")

    def _check_trained(self, trainer, task) -> None:
        good = task.good_images
        if trainer.world_size > 1:  # every rank must agree, or one raising alone would hang the others
            good = int(trainer.strategy.reduce(torch.tensor(float(good)), reduce_op="sum"))
        if good == 0:  # every batch was empty: weights "trained" on nothing must not be written
            self._write_bad_list(task)
            if trainer.global_rank == 0:  # nor kept as checkpoints: they hold the initial weights, so a rerun
                for ckpt in (self.out / "checkpoints").glob("*.ckpt"):  # with the same --out can start afresh
                    ckpt.unlink(missing_ok=True)
            raise BadInputError(f"{', '.join(self.cfg.data)}: none of the {task.bad_images} images read so far could "
                                f"be decoded (see {self.out / 'bad_images.txt'}); no weights written")

    def on_train_epoch_end(self, trainer, task) -> None:
        self._check_trained(trainer, task)
        self._export(trainer, task)
        if trainer.global_rank == 0:
            for lg in trainer.loggers:
                lg.save()
            refresh_metrics(self.out)
        if task.bad_images:
            print(f"[trailnav] skipped {task.bad_images} unreadable images so far (see {self.out / 'bad_images.txt'})")

    def on_train_end(self, trainer, task) -> None:
        self._check_trained(trainer, task)
        self._export(trainer, task)

    def on_exception(self, trainer, task, exception) -> None:
        # SIGTERM (kill PID): Lightning stops after the current batch, a clean point, so save everything now.
        # A hard kill (-9) or Ctrl-C loses at most the steps since the last periodic checkpoint.
        from lightning.pytorch.utilities.exceptions import SIGTERMException

        if isinstance(exception, SIGTERMException) and trainer.global_step > 0:
            last = self.out / "checkpoints" / "last.ckpt"
            # a file of its own, not written through the link into an older checkpoint (rank 0 writes it; under
            # DDP the other ranks must not race it to the unlink and miss the save's barrier)
            if trainer.global_rank == 0 and last.is_symlink():
                last.unlink(missing_ok=True)
            trainer.save_checkpoint(str(last))
            self._export(trainer, task)
            print(f"[trailnav] SIGTERM: saved {self.out / 'checkpoints' / 'last.ckpt'}; continue with --resume")


def export_checkpoint(ckpt: str | Path, dest: str | Path, dtype: str = "float32", **provenance) -> Path:
    """A Lightning checkpoint of this trainer -> a trailnav weights file (e.g. fp16 for shipping)."""
    from .. import nets
    from ..deploy.weights import save_weights

    try:
        state = torch.load(str(ckpt), map_location="cpu", weights_only=False)
    except (OSError, RuntimeError, EOFError) as e:
        raise BadInputError(f"{ckpt}: cannot read checkpoint ({e})") from None
    hp = state.get("hyper_parameters", {})
    arch = hp.get("arch", "trailnet")
    model = nets.build(arch)
    weights = {k[len("model."):]: v for k, v in state["state_dict"].items() if k.startswith("model.")}
    model.load_state_dict(weights)
    prov = {"checkpoint": str(ckpt), "stage": hp.get("stage"), "global_step": state.get("global_step"),
            "epoch": state.get("epoch"), **provenance}
    kept = state.get("trailnav") or {}
    # the init's, as the run's own exports carry it (read from the init itself for older checkpoints that lack it)
    inference = kept["inference"] if "inference" in kept else init_inference(hp.get("init"))
    return save_weights(dest, model.eval(), arch, provenance=prov, dtype=dtype,
                        **({"inference": inference} if inference is not None else {}))


def config_from_args(**kw) -> TrainConfig:
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    return TrainConfig(**{k: v for k, v in kw.items() if k in names and v is not None})


__all__ = ["TrainConfig", "train", "prepare_data", "check_data_splits", "config_from_args", "field", "resumed_settings"]
