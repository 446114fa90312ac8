"""The paper's loss (Eq. 1-2; redtail `CrossEntropySoftmaxWithEntropyLossLayer`, spec section 2.4).

Per 3-way head and sample, with s = softmax(z) and smoothed target p (p_l = 1 - eps, the others eps/2):

    L = -sum_i p_i log s_i  -  lambda1 * H(s)  +  lambda2 * phi(s),   H(s) = -sum_i s_i log s_i

phi is the side-swap penalty: s_right when the label is left, s_left when it is right, 0 for centre.
The batch mean is taken over the samples that carry a label for that head (label -1 = absent).

Gradients come from autograd on this expression: redtail's hand-written backward applied the side-swap
gradient of row i to every row of the batch (spec 2.4, BUG), which is deliberately not reproduced.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

IGNORE = -1  # label value of a head a sample has no label for
# Columns of each 3-way head in a network's output (redtail's order: orientation, then lateral offset)
HEAD_SLICES = {"vo": slice(0, 3), "lo": slice(3, 6)}


@dataclass(frozen=True)
class HeadLossConfig:
    """Constants of the loss for one head (redtail's names: label_eps, entScale, pScale)."""

    label_eps: float = 0.01
    entropy_weight: float = 0.01  # lambda1
    side_swap_weight: float = 0.0  # lambda2


@dataclass(frozen=True)
class LossConfig:
    """The loss of both heads. Defaults are the paper's: the same loss on both heads, side swap on lo only."""

    vo: HeadLossConfig = field(default_factory=lambda: HeadLossConfig(0.01, 0.01, 0.0))
    lo: HeadLossConfig = field(default_factory=lambda: HeadLossConfig(0.01, 0.01, 1e-4))


# Paper (section IV-A and its footnote): one loss for both heads, phi = 0 on the orientation head.
# lambda1 = 0.01, lambda2 = 1e-4 and eps = 0.01 appear only in redtail's prototxts (spec 9.3).
# redtail (what ran): pScale 1e-4 on both stages; entScale 0.01 in stage 1 (vo) and 0 in stage 2 (lo).
LOSS_PRESETS: dict[str, LossConfig] = {
    "paper": LossConfig(),
    "redtail": LossConfig(vo=HeadLossConfig(0.01, 0.01, 1e-4), lo=HeadLossConfig(0.01, 0.0, 1e-4)),
}


def loss_preset(name: str) -> LossConfig:
    from ..errors import BadInputError

    try:
        return LOSS_PRESETS[name]
    except KeyError:
        raise BadInputError(f"unknown loss preset {name!r}; choose one of {sorted(LOSS_PRESETS)}") from None


def smoothed_targets(labels: torch.Tensor, eps: float, n_classes: int = 3,
                     dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """One-hot targets with 1 - eps on the label and eps / (n - 1) on every other class."""
    off = eps / (n_classes - 1)
    p = torch.full((labels.shape[0], n_classes), off, dtype=dtype, device=labels.device)
    p.scatter_(1, labels.view(-1, 1), 1.0 - eps)
    return p


def head_loss_terms(logits: torch.Tensor, labels: torch.Tensor, cfg: HeadLossConfig) -> dict[str, torch.Tensor]:
    """Per-sample terms of Eq. 1 for samples with a label: ``ce``, ``entropy``, ``side_swap`` and ``loss``."""
    keep = labels >= 0
    z = logits[keep]
    if z.dtype in (torch.float16, torch.bfloat16):  # the loss is computed in fp32 under mixed precision
        z = z.float()
    y = labels[keep].long()
    log_s = F.log_softmax(z, dim=1)
    s = log_s.exp()
    p = smoothed_targets(y, cfg.label_eps, z.shape[1], z.dtype)
    ce = -(p * log_s).sum(1)
    entropy = -(s * log_s).sum(1)
    # phi: probability of the opposite side (2 - label); zero weight for centre.
    opposite = s.gather(1, (2 - y).view(-1, 1)).squeeze(1)
    side_swap = torch.where(y == 1, torch.zeros_like(opposite), opposite)
    loss = ce - cfg.entropy_weight * entropy + cfg.side_swap_weight * side_swap
    return {"ce": ce, "entropy": entropy, "side_swap": side_swap, "loss": loss}


def head_loss(logits: torch.Tensor, labels: torch.Tensor, cfg: HeadLossConfig) -> torch.Tensor:
    """Batch-mean loss of one head over the labelled samples (0, still differentiable, if none are)."""
    keep = labels >= 0
    if not bool(keep.any()):
        return logits.sum() * 0.0
    return head_loss_terms(logits, labels, cfg)["loss"].mean()


def trailnet_loss(logits: torch.Tensor, vo: torch.Tensor, lo: torch.Tensor, cfg: LossConfig,
                  heads: tuple[str, ...] = ("vo", "lo")) -> dict[str, torch.Tensor]:
    """Loss of a 3- or 6-output network: the sum of the per-head losses named in ``heads``.

    Returns ``{"loss": total, "loss_vo": ..., "loss_lo": ...}`` (a head's key only when it is counted).
    """
    out: dict[str, torch.Tensor] = {}
    total = logits.sum() * 0.0
    if "vo" in heads:
        out["loss_vo"] = head_loss(logits[:, HEAD_SLICES["vo"]], vo, cfg.vo)
        total = total + out["loss_vo"]
    if "lo" in heads:
        if logits.shape[1] < 6:
            raise ValueError("the lateral-offset head needs a 6-output network")
        out["loss_lo"] = head_loss(logits[:, HEAD_SLICES["lo"]], lo, cfg.lo)
        total = total + out["loss_lo"]
    out["loss"] = total
    return out
