"""``trailnav train-detector``: an object detector trained on COCO folders, as a self-describing run folder.

The conventions are ``trailnav train``'s (``learn.train``, whose machinery this reuses): Lightning, a run folder
with run.json / data.json / checkpoints (every N steps and every epoch, last.ckpt a link) / metrics.csv /
tb/ / summary.json / model.safetensors (rewritten every epoch, ``deploy.weights`` format with task "detect",
read by ``load_detector`` and every backend), exact mid-epoch ``--resume``, SIGTERM saves, progress bars.

Data: one or more COCO folders (``learn.coco.load_coco``: ``trailnav sim dataset --rig detect`` or a user's
labelled photos), every problem a one-line error before the run folder is written: malformed COCO, missing
images, a set with no images or no boxes, a folder whose images cannot be decoded. An image that fails later
is skipped and counted (bad_images.txt), as in ``train``. The held-out protocol of ``trailnav.splits``: data
whose COCO image entries carry a test-split ``world_seed`` is refused for training and validation, and a world
in both the training and the validation data is refused; images without a seed (real photos) pass as "real".

Loss: ``learn.detector_loss`` (YOLOv1: coord 5, noobj 0.5, sqrt w/h). Augmentation, drawn per step from the run
seed and the global step (so a resume draws what the uninterrupted run would have): a horizontal flip with
probability 0.5 (its boxes mirrored), a random zoom and shift (YOLOv1's "random scaling and translations of up
to 20 % of the original image size": scale in [1/(1 + z), 1 + z], shift up to z/2 of the frame each way, mid
grey beyond the frame; a box cut to less than a third of its area becomes an ignored region) and a colour
jitter (brightness, contrast, saturation each by a factor in [1 - j, 1 + j], in a random order;
``learn.augment``'s enhancers). Validation (``--val-data``) logs the loss
and pycocotools' AP (``learn.detector_eval``) every epoch: val/map50, val/map, val/stop_ap50, val/person_ap50.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import numpy as np
import torch

from .. import config as cfglib
from .. import nets
from ..errors import BadInputError
from ..runs import start_run, write_json
from ..splits import require_split
from . import datasets as D
from . import train as T
from .augment import ENHANCE_FN
from .coco import CocoImage, load_coco, parse_class_map
from .detector_eval import EVAL_IOU, EVAL_NMS, EVAL_THRESHOLD, coco_metrics, image_splits, split_summary
from .detector_loss import YoloLossConfig, yolo_loss
from .module import TrailNetTask

KIND = "train-detector"
JITTER = ("brightness", "contrast", "saturation")


@dataclass
class DetectorTrainConfig:
    data: tuple[str, ...] = ()
    val_data: tuple[str, ...] = ()
    out: str = "runs/train-detector"
    arch: str = "yolo-small"
    init: str | None = None  # detector weights (.safetensors) to start from
    class_map: tuple[str, ...] = ()  # NAME=VOC_NAME or NAME=- (learn.coco.parse_class_map)
    epochs: int = 50
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 5e-4  # Darknet's decay in yolo-relu.cfg
    optimizer: str = "adamw"
    warmup_steps: int = 100
    coord_scale: float = 5.0
    noobj_scale: float = 0.5
    hflip: bool = True
    jitter: float = 0.3  # colour jitter: factors in [1 - jitter, 1 + jitter]; 0 = off
    zoom: float = 0.2  # random scale in [1/(1 + zoom), 1 + zoom] and shift up to zoom/2 of the frame; 0 = off
    precision: str = "auto"
    accelerator: str = "auto"
    devices: str = "auto"
    num_nodes: int = 1
    strategy: str = "auto"
    workers: int = 2
    max_steps: int = -1
    max_minutes: float | None = None
    limit_train_batches: float = 1.0
    limit_val_batches: float = 1.0
    checkpoint_every_steps: int = 100
    log_every_steps: int = 10
    keep_epoch_checkpoints: bool = False
    channels_last: bool = True
    seed: int = 0
    resume: bool = False
    threads: int | None = None


# --- data ----------------------------------------------------------------------------------------------------

def load_folders(roots: tuple[str, ...], class_map: dict, what: str) -> tuple[list[CocoImage], dict]:
    """Every folder's images (ids renumbered where folders share them), and per folder its summary and splits."""
    images, info, seen = [], {}, set()
    for root in roots:
        ds = load_coco(root, class_map)
        splits = image_splits(root)
        info[str(root)] = {**ds.summary(), "splits": split_summary(splits)}
        for im in ds.images:
            if im.image_id in seen:
                im = dataclasses.replace(im, image_id=max(seen) + 1)
            seen.add(im.image_id)
            images.append(im)
        info[str(root)]["_seeds"] = sorted({v["world_seed"] for v in splits.values() if v["world_seed"] is not None})
    if roots and not sum(len(im.labels) for im in images):
        raise BadInputError(f"{what} {', '.join(roots)}: {len(images)} images but no boxes: nothing to learn from or "
                            "measure (an empty dataset)")
    return images, info


def check_detect_splits(train_info: dict, val_info: dict) -> dict:
    """``learn.train.check_data_splits`` for COCO folders: test worlds refused in either, a world in both
    refused, val worlds in training and train worlds in validation warned about. Returns what data.json keeps."""
    for info, what, hint in ((train_info, "training data", "`trailnav sim dataset --rig detect --split train`"),
                             (val_info, "validation data (--val-data)", "`trailnav sim dataset --rig detect "
                                                                         "--split val`")):
        for root, s in info.items():
            try:
                require_split(s["_seeds"], ("train", "val"), f"{what} {root}")
            except BadInputError as e:
                raise BadInputError(f"{e}; make it with {hint}") from None
    seen = {seed: r for r, s in train_info.items() for seed in s["_seeds"]}
    shared = [(seed, seen[seed], r) for r, s in val_info.items() for seed in s["_seeds"] if seed in seen]
    if shared:
        seed, a, b = shared[0]
        raise BadInputError(f"{len(shared)} world(s) are in both the training and the validation data (e.g. world "
                            f"seed {seed} in {a} and {b}); validate on other worlds: `trailnav sim dataset --rig "
                            "detect --split val`")
    notes = []
    for info, other, what in ((train_info, "val", "training data"), (val_info, "train", "validation data")):
        for root, s in info.items():
            n = s["splits"]["worlds"].get(other, 0)
            if n:
                notes.append(f"{what} {root} holds {n} {other}-split world(s) (trailnav.splits)")
    for w in notes:
        print(f"[trailnav] warning: {w}")
    return {"data": {r: s["splits"] for r, s in train_info.items()},
            "val_data": {r: s["splits"] for r, s in val_info.items()}, "warnings": notes}


def check_images_readable(images: list[CocoImage], where: str, probe: int = 16) -> None:
    """Decode up to ``probe`` images spread over the list: a folder of unreadable files is an error now."""
    if not images:
        return
    picked = images[::max(1, len(images) // probe)][:probe]
    for im in picked:
        try:
            im.read()
            return
        except BadInputError:
            continue
    raise BadInputError(f"{where}: none of the {len(picked)} images tried could be read as an image (first: "
                        f"{picked[0].path}); check the files")


class DetectionDataset(torch.utils.data.Dataset):
    """COCO images -> {"image": (3, H, W) RGB 0..255 at the network's size, "boxes": (N, 4) [x, y, w, h]
    fractions of the image, "labels", "ignore", "index", "ok"}; an unreadable image gives ok False."""

    def __init__(self, images: list[CocoImage], size: tuple[int, int]):
        self.images, self.size = images, tuple(size)  # size: (W, H)

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> dict:
        from ..perception.detect import preprocess

        im = self.images[i]
        try:
            x = torch.from_numpy(preprocess(im.read(), self.size))
        except BadInputError:
            return {"ok": False, "index": i}
        scale = np.array([im.width, im.height, im.width, im.height], np.float32)
        return {"ok": True, "index": i, "image": x, "boxes": torch.from_numpy(im.boxes / scale),
                "labels": torch.from_numpy(im.labels), "ignore": torch.from_numpy(im.ignore / scale)}


def collate_detections(items: list[dict]) -> dict:
    good = [it for it in items if it["ok"]]
    return {"image": torch.stack([it["image"] for it in good]) if good else torch.zeros(0, 3, 1, 1),
            "boxes": [it["boxes"] for it in good], "labels": [it["labels"] for it in good],
            "ignore": [it["ignore"] for it in good],
            "index": torch.tensor([it["index"] for it in good], dtype=torch.long),
            "bad": torch.tensor([it["index"] for it in items if not it["ok"]], dtype=torch.long)}


def flip_boxes(boxes: torch.Tensor) -> torch.Tensor:
    """Normalised [x, y, w, h] boxes of a mirrored image."""
    out = boxes.clone()
    if len(out):
        out[:, 0] = 1.0 - boxes[:, 0] - boxes[:, 2]
    return out


KEEP_AREA = 1 / 3  # a box cut by the zoom to less than this share of its area is ignored, not a target


def zoom_boxes(boxes: torch.Tensor, scale: float, shift: tuple[float, float]) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised [x, y, w, h] boxes after ``zoom_images``' scale and shift, clipped to the frame; and which of
    them keep at least ``KEEP_AREA`` of their area inside it (the rest are for the ignore list)."""
    if not len(boxes):
        return boxes.clone(), torch.zeros(0, dtype=torch.bool)
    c = torch.tensor(shift, dtype=boxes.dtype) / 2  # the shift in normalised units (the grid's are -1..1)
    x0 = (boxes[:, :2] - 0.5 - c) * scale + 0.5
    x1 = x0 + boxes[:, 2:] * scale
    a0, a1 = x0.clamp(0, 1), x1.clamp(0, 1)
    wh = (a1 - a0).clamp(min=0)
    keep = (wh.prod(1) >= KEEP_AREA * (x1 - x0).prod(1)) & (wh.min(1).values > 0)
    return torch.cat([a0, wh], 1), keep


def zoom_images(x: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Each image magnified by ``scale`` about the frame's centre shifted by ``shift`` (grid units, -1..1), mid
    grey where the frame runs out."""
    import torch.nn.functional as F

    n = x.shape[0]
    theta = torch.zeros(n, 2, 3, dtype=x.dtype)
    theta[:, 0, 0] = theta[:, 1, 1] = 1.0 / scale
    theta[:, :, 2] = shift
    grid = F.affine_grid(theta.to(x.device), list(x.shape), align_corners=False)
    return F.grid_sample(x - 128.0, grid, mode="bilinear", padding_mode="zeros", align_corners=False) + 128.0


def augment_batch(batch: dict, generator: torch.Generator, hflip: bool, jitter: float, zoom: float = 0.0) -> dict:
    """Flip (boxes with it), zoom and shift, and colour-jitter a batch; the input is not modified."""
    x = batch["image"].float()
    n = x.shape[0]
    flip = (torch.rand(n, generator=generator) < 0.5) if hflip else torch.zeros(n, dtype=torch.bool)
    factors = {k: 1.0 + jitter * (2 * torch.rand(n, generator=generator) - 1) for k in JITTER}
    order = [JITTER[i] for i in torch.randperm(len(JITTER), generator=generator).tolist()]
    if bool(flip.any()):
        x = torch.where(flip.to(x.device)[:, None, None, None], x.flip(-1), x)
    boxes = [flip_boxes(b) if f else b for b, f in zip(batch["boxes"], flip.tolist())]
    ignore = [flip_boxes(b) if f else b for b, f in zip(batch["ignore"], flip.tolist())]
    labels = list(batch["labels"])
    if zoom > 0:
        scale = torch.exp(math.log(1 + zoom) * (2 * torch.rand(n, generator=generator) - 1))
        shift = zoom * (2 * torch.rand(n, 2, generator=generator) - 1)
        x = zoom_images(x, scale, shift)
        for i in range(n):
            b, keep = zoom_boxes(boxes[i], float(scale[i]), tuple(shift[i].tolist()))
            g, _ = zoom_boxes(ignore[i], float(scale[i]), tuple(shift[i].tolist()))
            boxes[i], labels[i] = b[keep], labels[i][keep]
            cut = torch.cat([g, b[~keep]])
            ignore[i] = cut[cut[:, 2:].min(1).values > 0]  # what is left in the frame of an ignored or cut box
    if jitter > 0:
        x = x.flip(1)  # the enhancers' luma weights are in BGR order
        for name in order:
            x = ENHANCE_FN[name](x, factors[name].to(x.device))
        x = x.flip(1)
    return {**batch, "image": x, "boxes": boxes, "labels": labels, "ignore": ignore, "flip": flip}


# --- the Lightning module ------------------------------------------------------------------------------------

def check_detector_network(arch: str, optimizer: str, init: str | None) -> None:
    nets.check_task(arch, "detect")
    if optimizer not in ("adamw", "sgd"):
        raise BadInputError(f"unknown optimizer {optimizer!r}; choose adamw or sgd")
    if init:
        from ..deploy.weights import read_header

        _, meta = read_header(init)
        if meta.get("arch") != arch:
            raise BadInputError(f"{init}: holds {meta.get('arch')} weights, but --arch is {arch}")


class DetectorTask(L.LightningModule):
    """One detector, the YOLO loss, the augmentation above; resumes mid-epoch exactly as ``TrailNetTask``."""

    def __init__(self, arch: str = "yolo-small", lr: float = 1e-3, weight_decay: float = 5e-4,
                 optimizer: str = "adamw", momentum: float = 0.9, warmup_steps: int = 100,
                 min_lr_ratio: float = 0.05, coord_scale: float = 5.0, noobj_scale: float = 0.5,
                 hflip: bool = True, jitter: float = 0.3, seed: int = 0, channels_last: bool = True,
                 init: str | None = None, zoom: float = 0.0):
        super().__init__()
        from ..perception.detect import layout_of

        check_detector_network(arch, optimizer, init)
        self.save_hyperparameters()
        self.model = nets.build(arch, seed=seed).train()
        self.arch = arch
        if init:
            from ..deploy.weights import load_detector

            src, _ = load_detector(init)
            self.model.load_state_dict(src.state_dict())
        self.layout = layout_of(self.model)
        self.loss_cfg = YoloLossConfig(coord=coord_scale, noobj=noobj_scale)
        if channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.inference = None  # (TrailNetTask's checkpoint hooks keep it; a detector has no inference settings)
        self.bad_images = 0
        self.good_images = 0
        self.bad_indices: set[int] = set()
        self.train_sampler = None
        self.val_images: list[CocoImage] = []
        self._val_rows: dict[int, np.ndarray] = {}
        self._epoch_start_step = 0
        self._data_epoch = 0
        self._batch_size = 1

    # the same resume, epoch-accounting, bad-image and optimiser machinery as the trail networks' task
    on_train_epoch_start = TrailNetTask.on_train_epoch_start
    _batches = TrailNetTask._batches
    epochs_trained = TrailNetTask.epochs_trained
    on_save_checkpoint = TrailNetTask.on_save_checkpoint
    on_load_checkpoint = TrailNetTask.on_load_checkpoint
    _count_bad = TrailNetTask._count_bad
    configure_optimizers = TrailNetTask.configure_optimizers

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.hparams.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.model(x)

    def training_step(self, batch, batch_idx):
        self._count_bad(batch)
        n = int(batch["image"].shape[0])
        self.good_images += n
        if n == 0:
            return None
        g = torch.Generator().manual_seed(int(self.hparams.seed) * 1_000_003 + int(self.global_step))
        batch = augment_batch(batch, g, self.hparams.hflip, self.hparams.jitter, self.hparams.get("zoom", 0.0))
        out = yolo_loss(self(batch["image"]), self.layout, batch["boxes"], batch["labels"], batch["ignore"],
                        self.loss_cfg)
        self.log("train/loss", out["loss"], prog_bar=True, batch_size=n)
        for k in ("coord", "obj", "noobj", "cls"):
            self.log(f"train/loss_{k}", out[k], batch_size=n)
        self.log("train/bad_images", float(self.bad_images), batch_size=n)
        return out["loss"]

    def on_validation_epoch_start(self) -> None:
        self._val_rows = {}

    def validation_step(self, batch, batch_idx):
        from ..perception.detect import decode

        n = int(batch["image"].shape[0])
        if n == 0:
            return None
        y = self(batch["image"])
        out = yolo_loss(y, self.layout, batch["boxes"], batch["labels"], batch["ignore"], self.loss_cfg)
        self.log("val/loss", out["loss"], prog_bar=True, batch_size=n, sync_dist=True)
        values = y.detach().float().cpu().numpy()
        for i, v in zip(batch["index"].tolist(), values):
            im = self.val_images[i]
            self._val_rows[im.image_id] = decode(v, im.width, im.height, layout=self.layout,
                                                 prob_threshold=EVAL_THRESHOLD, iou_threshold=EVAL_IOU, nms=EVAL_NMS)

    def on_validation_epoch_end(self) -> None:
        rows = self._val_rows
        if self.trainer.world_size > 1:  # under DDP each rank scored its shard: the metrics are over all of them
            import torch.distributed as dist

            parts = [None] * self.trainer.world_size
            dist.all_gather_object(parts, rows)
            rows = {k: v for part in parts for k, v in part.items()}
        scored = [im for im in self.val_images if im.image_id in rows]
        if not scored or not any(len(im.labels) for im in scored):
            return
        m = coco_metrics(scored, rows)
        sync = self.trainer.world_size > 1  # the same value on every rank: Lightning asks for it to be said so
        self.log("val/map50", m["map50"], prog_bar=True, sync_dist=sync)
        self.log("val/map", m["map"], sync_dist=sync)
        if m["stop_classes_ap50"] is not None:
            self.log("val/stop_ap50", m["stop_classes_ap50"], sync_dist=sync)
        if m["person_ap50"] is not None:
            self.log("val/person_ap50", m["person_ap50"], sync_dist=sync)


class ExportDetector(T.ExportWeights):
    """``learn.train.ExportWeights`` (every epoch end, the end, a SIGTERM) writing a detector's weights file."""

    def _export(self, trainer, task) -> None:
        if trainer.global_rank != 0:
            return
        from ..deploy.weights import save_weights

        model = task.model.to(memory_format=torch.contiguous_format)
        prov = {"trained_by": "trailnav train-detector", "data": list(self.cfg.data), "init": self.cfg.init,
                "global_step": int(trainer.global_step), **T._epochs(task), "seed": self.cfg.seed,
                "run": str(self.out), "data_splits": {k: v for k, v in (self.splits or {}).items() if k != "warnings"},
                "recipe": {k: getattr(self.cfg, k) for k in ("lr", "batch_size", "epochs", "max_steps", "coord_scale",
                                                             "noobj_scale", "hflip", "jitter", "zoom", "precision")}}
        save_weights(self.out / "model.safetensors", model, task.arch, provenance=prov)
        if self.cfg.channels_last:
            task.model.to(memory_format=torch.channels_last)
        self._write_bad_list(task)


# --- the run ---------------------------------------------------------------------------------------------------

def _loader(images: list[CocoImage], size, cfg: DetectorTrainConfig, shuffle: bool):
    ds = DetectionDataset(images, size)
    sampler = D.ResumableSampler(len(ds), seed=cfg.seed, shuffle=shuffle)
    return torch.utils.data.DataLoader(ds, batch_size=cfg.batch_size, sampler=sampler, num_workers=cfg.workers,
                                       collate_fn=collate_detections, persistent_workers=cfg.workers > 0)


def _clear_failed_run(out: Path) -> None:
    """A detector run folder without a checkpoint holds a run that stopped before its first: clear its records
    so that the fresh run's are not merged into them (as ``learn.train`` does for its runs)."""
    try:
        kind = json.loads((out / "run.json").read_text()).get("kind")
    except (OSError, ValueError, AttributeError):
        return
    if kind != KIND or any((out / "checkpoints").glob("*.ckpt")):
        return
    for folder in ("logs", "tb"):
        shutil.rmtree(out / folder, ignore_errors=True)
    for name in ("metrics.csv", "curves.png", "bad_images.txt", "summary.json"):
        (out / name).unlink(missing_ok=True)


def prepare(cfg: DetectorTrainConfig) -> tuple[list, list, dict]:
    """Every check that reads no image pixels but the probes: options, folders, splits. (train, val, data.json)"""
    if not cfg.data:
        raise BadInputError("no training data: pass --data DIR (a COCO folder; `trailnav sim dataset --rig detect`)")
    class_map = parse_class_map(list(cfg.class_map))
    train, train_info = load_folders(cfg.data, class_map, "training data")
    val, val_info = load_folders(cfg.val_data, class_map, "validation data")
    splits = check_detect_splits(train_info, val_info)
    check_images_readable(train, ", ".join(cfg.data))
    check_images_readable(val, ", ".join(cfg.val_data))
    for info in (train_info, val_info):
        for s in info.values():
            s.pop("_seeds")
    return train, val, {"train": train_info, "val": val_info or None, "splits": splits}


def train_detector(cfg: DetectorTrainConfig, progress: bool = True) -> Path:
    """Train a detector; returns the run folder. ``cfg.resume`` continues from RUN_DIR/checkpoints/last.ckpt."""
    from lightning.pytorch.utilities.exceptions import SIGTERMException

    T.check_numbers(cfg)
    check_detector_network(cfg.arch, cfg.optimizer, None if cfg.resume else cfg.init)
    for name in ("coord_scale", "noobj_scale", "jitter", "zoom"):
        v = getattr(cfg, name)
        below_one = name in ("jitter", "zoom")
        if not (isinstance(v, (int, float)) and 0 <= v < float("inf")) or (below_one and v >= 1):
            raise BadInputError(f"--{name.replace('_', '-')} must be >= 0{' and < 1' if below_one else ''}, "
                                f"got {v}")
    max_time = T._max_time(cfg.max_minutes)
    cfg = dataclasses.replace(cfg, precision=T._precision(cfg))
    out = Path(cfg.out)
    last = out / "checkpoints" / "last.ckpt"
    T._check_run_folder(out, last, cfg)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    train, val, info = prepare(cfg)

    if cfg.resume:
        prev = out / "run.json"
        if prev.is_file():
            shutil.copyfile(prev, out / f"run.resume-{int(time.time())}.json")
    else:
        _clear_failed_run(out)
    start_run(out, KIND, cfglib.to_dict(cfg), seed=cfg.seed)
    write_json(out / "data.json", info)
    L.seed_everything(cfg.seed, workers=True, verbose=False)

    task = DetectorTask(arch=cfg.arch, lr=cfg.lr, weight_decay=cfg.weight_decay, optimizer=cfg.optimizer,
                        warmup_steps=cfg.warmup_steps, coord_scale=cfg.coord_scale, noobj_scale=cfg.noobj_scale,
                        hflip=cfg.hflip, jitter=cfg.jitter, seed=cfg.seed, channels_last=cfg.channels_last,
                        init=None if cfg.resume else cfg.init, zoom=cfg.zoom)
    task.val_images = val
    callbacks = [*T._checkpoint_callbacks(cfg, out / "checkpoints"), ExportDetector(out, cfg, train, info["splits"])]
    trainer = T._make_trainer(cfg, out, callbacks, max_time, progress)
    _, h, w = task.model.input_shape
    train_loader = _loader(train, (w, h), cfg, shuffle=True)
    task.train_sampler = train_loader.sampler
    task._batch_size = cfg.batch_size
    val_loader = _loader(val, (w, h), cfg, shuffle=False) if val else None
    t0 = time.time()
    warnings.filterwarnings("ignore", message=".*your dataloader is not resumable.*")
    warnings.filterwarnings("ignore", message=".*litlogger.*")
    try:
        trainer.fit(task, train_loader, val_loader, ckpt_path=str(last) if cfg.resume else None)
    except SIGTERMException:
        if trainer.global_rank == 0:
            T._write_summary(out, task, trainer, time.time() - t0, train, stopped="SIGTERM")
            T.refresh_metrics(out)
        raise SystemExit(128 + 15) from None
    if trainer.global_rank == 0:
        T._write_summary(out, task, trainer, time.time() - t0, train)
        T.refresh_metrics(out)
    return out


def config_from_args(**kw) -> DetectorTrainConfig:
    names = {f.name for f in dataclasses.fields(DetectorTrainConfig)}
    return DetectorTrainConfig(**{k: v for k, v in kw.items() if k in names and v is not None})
