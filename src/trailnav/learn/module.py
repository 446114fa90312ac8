"""The Lightning module: one network, one training stage of the paper's two-stage transfer learning.

Stages (paper section IV-A; redtail spec 2.1):

* ``vo``: trunk + orientation head (``head_vo``) on orientation data; ``head_lo`` stays as it is.
* ``lo``: everything frozen except the lateral-offset head (``head_lo``), trained on lateral-rig data. The
  frozen weights are excluded from the optimiser and kept in eval mode, so they stay bit-identical.
* ``joint``: everything trainable, both heads' losses (optional final fine-tuning; the paper skipped it).

Optionally (``aux_geometry`` > 0, not the paper's) a linear head on the trunk's features regresses each frame's
continuous lateral offset and yaw error, which the simulator knows, as an extra training signal for the trunk.
That head belongs to the task, not the network, so exported weights never hold it.

Augmentation runs on the batch inside the step (on whatever device the model is on), seeded by the run
seed and the global step, so a resumed run draws what the uninterrupted run would have drawn.
"""

from __future__ import annotations

import math

import lightning as L
import torch
from torch import nn

from .. import nets
from ..errors import BadInputError
from .augment import apply as apply_augment, augment_preset, sample_params
from .loss import HEAD_SLICES, loss_preset, trailnet_loss

STAGES = ("vo", "lo", "joint")
STAGE_HEADS = {"vo": ("vo",), "lo": ("lo",), "joint": ("vo", "lo")}
# Auxiliary targets are (lateral offset / 0.5 m, yaw error / 0.5 rad): about unit scale on both rigs.
GEOMETRY_SCALE = (0.5, 0.5)


def _zero_epoch_counters(fit_loop: dict) -> None:
    """The per-epoch ("current") counters of Lightning's training epoch loop, as at the start of an epoch."""
    def zero(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "current" and isinstance(value, dict):
                    node[key] = {k: 0 for k in value}
                else:
                    zero(value)
    for key in ("epoch_loop.batch_progress", "epoch_loop.scheduler_progress",
                "epoch_loop.automatic_optimization.optim_progress"):
        zero(fit_loop.get(key))
    if isinstance(fit_loop.get("epoch_loop.batch_progress"), dict):
        fit_loop["epoch_loop.batch_progress"]["is_last_batch"] = False


def check_network(arch: str, stage: str, optimizer: str = "adamw", init: str | None = None) -> None:
    """The network options, from the network's shapes and the init's header (no weights built or read): what
    TrailNetTask is made with, and what `train` checks before it writes a run folder."""
    if stage not in STAGES:
        raise BadInputError(f"unknown stage {stage!r}; choose one of {', '.join(STAGES)}")
    outputs = nets.arch_info(arch)["outputs"]  # an unknown network is an error that lists the known ones
    if stage in ("lo", "joint") and outputs != 6:
        raise BadInputError(f"stage {stage} needs a 6-output network; {arch} has only the orientation head")
    if optimizer not in ("adamw", "sgd"):
        raise BadInputError(f"unknown optimizer {optimizer!r}; choose adamw or sgd")
    if init:
        from ..deploy.weights import read_header

        _, meta = read_header(init)
        if meta.get("arch") != arch:
            raise BadInputError(f"{init}: holds {meta.get('arch')} weights, but --arch is {arch}")


def check_recipe(stage: str, aux_geometry: float = 0.0, augment: str = "paper", loss: str = "paper"):
    """Every option of a training stage that can be wrong, checked before a run folder is written. Returns the
    (loss, augmentation) presets."""
    loss_cfg = loss_preset(loss)  # an unknown preset name is an error that lists the known ones
    aug = augment_preset(augment)
    if not aux_geometry:
        return loss_cfg, aug
    # The auxiliary regression trains the trunk through its head, so it needs a stage that trains the trunk.
    if not 0 < aux_geometry < math.inf or stage == "lo":
        raise BadInputError(f"--aux-geometry must be a finite weight > 0 and needs a stage that trains the trunk "
                            f"(vo or joint); got {aux_geometry} with stage {stage}")
    if aug.lateral_yaw_deg > 0:  # the virtual yaw changes each lateral frame's yaw error, the head's target
        raise BadInputError(f"--augment {augment} turns lateral frames by a virtual yaw, which makes "
                            "--aux-geometry's yaw target wrong; use one or the other")
    return loss_cfg, aug


def trainable_names(model: nn.Module, stage: str) -> set[str]:
    """Names of the parameters a stage trains."""
    names = {n for n, _ in model.named_parameters()}
    if stage == "lo":
        return {n for n in names if n.startswith("head_lo.")}
    if stage == "vo":
        return {n for n in names if not n.startswith("head_lo.")}
    return names


def _inference_of(meta: dict) -> dict | None:
    inference = meta.get("inference")
    return dict(inference) if isinstance(inference, dict) else None


def init_inference(init: str | None) -> dict | None:
    """The ``"inference"`` metadata of an init weights file, None if it has none or cannot be read any more."""
    if not init:
        return None
    from ..deploy.weights import read_header

    try:
        return _inference_of(read_header(init)[1])
    except BadInputError:
        return None


class TrailNetTask(L.LightningModule):
    def __init__(self, arch: str = "trailnet", stage: str = "vo", lr: float = 3e-4, weight_decay: float = 1e-4,
                 optimizer: str = "adamw", momentum: float = 0.9, warmup_steps: int = 100,
                 min_lr_ratio: float = 0.05, loss: str = "paper", augment: str = "paper", seed: int = 0,
                 channels_last: bool = True, init: str | None = None, aux_geometry: float = 0.0):
        super().__init__()
        check_network(arch, stage, optimizer, init)
        self.save_hyperparameters()
        self.model = nets.build(arch, seed=seed).train()  # build() returns eval mode
        self.arch = arch
        # the init's "inference" metadata (e.g. mirror averaging): the weights this run writes carry it, and so
        # does every checkpoint, for a resume (which loads no init) and for train.export_checkpoint
        self.inference: dict | None = None
        if init:
            from ..deploy.weights import load_weights

            src, meta = load_weights(init)  # (its network checked above)
            self.model.load_state_dict(src.state_dict())
            self.inference = _inference_of(meta)
        self.aux_head = None
        self.loss_cfg, self.aug_cfg = check_recipe(stage, aux_geometry, augment, loss)
        if aux_geometry:
            if not hasattr(self.model, "features"):
                raise BadInputError(f"--aux-geometry needs a network with a features() trunk; {arch} has none")
            self.aux_head = nn.Linear(self.model.head_vo.in_features, 2)
        self.heads = STAGE_HEADS[stage]
        keep = trainable_names(self.model, stage)
        for n, p in self.model.named_parameters():
            p.requires_grad_(n in keep)
        if channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.bad_images = 0  # corrupt/unreadable images skipped so far (this process)
        self.good_images = 0  # images trained on (a run that read none must not write weights)
        self.bad_indices: set[int] = set()
        self.train_sampler = None  # set by trailnav.learn.train: a ResumableSampler
        self._epoch_start_step = 0
        self._data_epoch = 0
        self._batch_size = 1

    # -- modes ------------------------------------------------------------------------------------------
    def train(self, mode: bool = True):
        super().train(mode)
        if mode and self.hparams.stage == "lo":
            # the frozen trunk keeps eval behaviour (batch-norm statistics of e.g. resnet18 stay fixed)
            self.model.eval()
            self.model.head_lo.train()
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.hparams.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.model(x)

    # -- mid-epoch resume: the sampler skips what this epoch already trained ----------------------------------
    def on_train_epoch_start(self) -> None:
        # Lightning calls this for an epoch begun afresh, not for one it resumes inside (on_load_checkpoint then
        # restores the two counters from the checkpoint's own record)
        self._data_epoch = int(self.current_epoch)  # the epoch whose data is being read (see on_save_checkpoint)
        self._epoch_start_step = int(self.global_step)

    def _batches(self) -> float:
        return getattr(self._trainer, "num_training_batches", math.inf) if self._trainer is not None else math.inf

    def epochs_trained(self) -> float:
        """Epochs of data trained so far, a fraction where --max-steps or --max-minutes cut one short (Lightning's
        current_epoch counts that one as whole)."""
        done, batches = int(self.global_step) - self._epoch_start_step, self._batches()
        return self._data_epoch + (min(1.0, done / batches) if 0 < batches < math.inf else 0.0)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        epoch, done = self._data_epoch, int(self.global_step) - self._epoch_start_step
        batches = self._batches()
        fit_loop = checkpoint.get("loops", {}).get("fit_loop", {})
        progress = fit_loop.get("epoch_progress")
        if progress and done < batches:
            # An epoch cut short by --max-steps or --max-minutes is saved at its end (and again at the end of
            # training) as if finished: Lightning would resume at the next epoch and the rest of this one would
            # never be trained. Marked unfinished, a resume goes on inside it, as from a mid-epoch checkpoint.
            for part in ("current", "total"):
                for key in ("processed", "completed"):
                    progress[part][key] = min(progress[part][key], epoch)
        elif progress and progress["current"]["processed"] > progress["current"]["completed"]:
            # A whole epoch saved at its end is "processed" but not yet "completed", and its batch counters are
            # full. Resumed with --max-steps (which Lightning always treats as a restart), that trained one more
            # batch counted in the old epoch and then cut the next epoch short. Saved as a finished epoch with
            # the counters of a new one, a resume begins the next epoch cleanly.
            for part in ("current", "total"):
                progress[part]["completed"] = max(progress[part]["completed"], progress[part]["processed"])
            _zero_epoch_counters(fit_loop)
        checkpoint["trailnav"] = {"epoch": epoch,
                                  "batches_done": done,
                                  "batch_size": self._batch_size, "bad_images": self.bad_images,
                                  "good_images": self.good_images, "inference": self.inference}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        state = checkpoint.get("trailnav")
        if not state:
            return
        self.bad_images = int(state.get("bad_images", 0))
        self.good_images = int(state.get("good_images", 1))  # older checkpoints: they trained on something
        self.inference = state["inference"] if "inference" in state else \
            init_inference(checkpoint.get("hyper_parameters", {}).get("init"))  # older checkpoints lack the field
        self._data_epoch = int(state["epoch"])
        self._epoch_start_step = int(checkpoint.get("global_step", 0)) - int(state["batches_done"])
        if self.train_sampler is not None:
            self.train_sampler.skip(int(state["epoch"]), int(state["batches_done"]) * int(state["batch_size"]))

    # -- steps ------------------------------------------------------------------------------------------
    def _count_bad(self, batch) -> None:
        bad = batch.get("bad")
        if bad is not None and bad.numel():
            new = set(bad.tolist()) - self.bad_indices
            self.bad_indices |= new
            self.bad_images += bad.numel()

    def training_step(self, batch, batch_idx):
        self._count_bad(batch)
        x, vo, lo = batch["image"], batch["vo"], batch["lo"]
        self.good_images += int(x.shape[0])
        if x.shape[0] == 0:
            return None  # every image of this batch was unreadable; Lightning skips the step
        g = torch.Generator().manual_seed(int(self.hparams.seed) * 1_000_003 + int(self.global_step))
        params = sample_params(x.shape[0], self.aug_cfg, g)
        x, vo, lo = apply_augment(x, vo, lo, params)
        n = x.shape[0]
        logits, geometry = (self(x), None) if self.aux_head is None else self._forward_with_geometry(x)
        out = trailnet_loss(logits, vo, lo, self.loss_cfg, self.heads)
        if geometry is not None:
            target = flip_geometry(batch["geometry"].to(geometry.device), params.flip.to(geometry.device))
            aux = geometry_loss(geometry, target)
            out["loss"] = out["loss"] + float(self.hparams.aux_geometry) * aux
            self.log("train/loss_aux", aux, batch_size=n)
        self.log("train/loss", out["loss"], prog_bar=True, batch_size=n)
        for head in self.heads:
            self.log(f"train/loss_{head}", out[f"loss_{head}"], batch_size=n)
            acc, k = _accuracy(logits, vo if head == "vo" else lo, head)
            if k:
                self.log(f"train/acc_{head}", acc, prog_bar=True, batch_size=k)
        self.log("train/bad_images", float(self.bad_images), batch_size=n)
        return out["loss"]

    def _forward_with_geometry(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits as forward() gives them, the auxiliary head's 2 outputs) from one pass through the trunk."""
        if self.hparams.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        f = self.model.features(x)
        heads = [self.model.head_vo(f)] + ([self.model.head_lo(f)] if self.model.head_lo is not None else [])
        return torch.cat(heads, dim=1), self.aux_head(f)

    def validation_step(self, batch, batch_idx):
        x, vo, lo = batch["image"], batch["vo"], batch["lo"]
        if x.shape[0] == 0:
            return None
        logits = self(x)
        out = trailnet_loss(logits, vo, lo, self.loss_cfg, self.heads)
        self.log("val/loss", out["loss"], prog_bar=True, batch_size=x.shape[0])
        for head in self.heads:
            labels = vo if head == "vo" else lo
            acc, k = _accuracy(logits, labels, head)
            if k:
                probs = nets.probabilities(logits.float())
                sl = HEAD_SLICES[head]
                self.log(f"val/acc_{head}", acc, prog_bar=True, batch_size=k)
                self.log(f"val/mean_max_prob_{head}", probs[labels >= 0, sl].max(1).values.mean(), batch_size=k)

    # -- optimiser --------------------------------------------------------------------------------------
    def configure_optimizers(self):
        hp = self.hparams
        decay, no_decay = [], []
        for n, p in self.named_parameters():  # the network's and the task's own (the auxiliary head)
            if p.requires_grad:
                (no_decay if p.ndim <= 1 else decay).append(p)  # biases: no decay (redtail: decay_mult 0)
        groups = [{"params": decay, "weight_decay": hp.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
        if hp.optimizer == "sgd":
            opt = torch.optim.SGD(groups, lr=hp.lr, momentum=hp.momentum)
        else:
            opt = torch.optim.AdamW(groups, lr=hp.lr)
        total = max(1, int(self.trainer.estimated_stepping_batches))
        warm = min(hp.warmup_steps, max(1, total // 10))

        def schedule(step: int) -> float:  # linear warm-up, then cosine down to min_lr_ratio
            if step < warm:
                return (step + 1) / warm
            t = min(1.0, (step - warm) / max(1, total - warm))
            return hp.min_lr_ratio + (1 - hp.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, schedule)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


def flip_geometry(geometry: torch.Tensor, flip: torch.Tensor) -> torch.Tensor:
    """A mirror image swaps sides: its lateral offset and yaw error change sign (NaN, i.e. unknown, stays)."""
    return torch.where(flip[:, None], -geometry, geometry)


def geometry_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Smooth-L1 between the auxiliary head's outputs and the scaled (offset, yaw error) targets, over the
    frames that have them (0 when none has)."""
    scale = torch.tensor(GEOMETRY_SCALE, device=target.device, dtype=torch.float32)
    t = target.float() / scale
    known = torch.isfinite(t).all(1)
    if not bool(known.any()):
        return pred.float().sum() * 0.0
    return nn.functional.smooth_l1_loss(pred.float()[known], t[known])


def _accuracy(logits: torch.Tensor, labels: torch.Tensor, head: str) -> tuple[torch.Tensor, int]:
    keep = labels >= 0
    k = int(keep.sum())
    if not k:
        return torch.tensor(0.0), 0
    sl = HEAD_SLICES[head]
    pred = logits[keep, sl].argmax(1)
    return (pred == labels[keep]).float().mean(), k
