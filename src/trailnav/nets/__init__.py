"""The networks of the paper's Table I, as pure nn.Modules (no file or camera I/O).

Every network takes a float tensor (N, 3, 180, 320) in redtail's form (BGR, values 0..255), normalises it
itself as its first op (x/256 - 0.5, like redtail's ``sub_mean``), and returns LOGITS (N, outputs):
outputs = 6 (view orientation left/centre/right, then lateral offset left/centre/right) or 3 (orientation
only). ``model.head_vo`` makes the 3 orientation logits, ``model.head_lo`` (6-output nets) the 3 lateral ones.
``probabilities`` turns logits into redtail's output: one softmax per 3-way head.

| arch | what | params | Table I |
|---|---|---|---|
| trailnet | redtail's deployed s-ResNet-18 (3x3/1 avg pool, 16384->3 heads) | 11,270,022 | 10M |
| trailnet-gap | redtail's training template (global pool, 512->3 heads) | 11,174,790 | 10M |
| giusti | Giusti et al. 2016, ReLU instead of tanh, 3 outputs | 922,019 | 0.6M |
| resnet18 | standard ResNet-18 with batch norm and ReLU | 11,179,590 | 10M |
| resnet18-3class | the same, orientation head only (the paper's Fig. 7 baseline) | 11,178,051 | (Fig. 7) |
| mini-alexnet | AlexNet without fc7, fc6 = 3072 | 27,521,414 | 28M |
| squeezenet | SqueezeNet 1.0 | 738,502 | 1.2M |
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from .alexnet import mini_alexnet
from .giusti import giusti
from .layers import SReLU, count_params
from .resnet import resnet18, resnet18_3class, trailnet, trailnet_gap
from .squeezenet import squeezenet

INPUT_SHAPE = (3, 180, 320)

_BUILDERS: dict[str, Callable[..., nn.Module]] = {
    "trailnet": trailnet,
    "trailnet-gap": trailnet_gap,
    "giusti": giusti,
    "resnet18": resnet18,
    "resnet18-3class": resnet18_3class,
    "mini-alexnet": mini_alexnet,
    "squeezenet": squeezenet,
}
ARCHS: tuple[str, ...] = tuple(_BUILDERS)

# Table I of the paper: (parameters as printed, outputs, layers, runtime on the TX1). The 3-class ResNet-18 is
# not in Table I: it is one of the three networks of the disturbance experiment (Fig. 7), with no printed numbers.
PAPER_TABLE_I = {
    "giusti": {"params": "0.6M", "outputs": 3, "layers": 6, "runtime": "2 ms"},
    "resnet18": {"params": "10M", "outputs": 6, "layers": 18, "runtime": "19 ms (FP32)"},
    "resnet18-3class": {"params": "-", "outputs": 3, "layers": 18, "runtime": "-"},
    "mini-alexnet": {"params": "28M", "outputs": 6, "layers": 7, "runtime": "8 ms"},
    "squeezenet": {"params": "1.2M", "outputs": 6, "layers": 19, "runtime": "3 ms"},
    "trailnet": {"params": "10M", "outputs": 6, "layers": 18, "runtime": "11 ms (FP16)"},
    "trailnet-gap": {"params": "10M", "outputs": 6, "layers": 18, "runtime": "11 ms (FP16)"},
}

_DESCRIPTIONS = {
    "trailnet": "redtail's deployed TrailNet s-ResNet-18: no BN, SReLU, 3x3/1 avg pool, two 16384->3 heads",
    "trailnet-gap": "TrailNet training template: global avg pool, two 512->3 heads",
    "giusti": "Giusti et al. 2016 (4 conv 4x4x32 + FC 200), ReLU instead of tanh, orientation only",
    "resnet18": "standard ResNet-18 (batch norm, ReLU), two 512->3 heads",
    "resnet18-3class": "standard ResNet-18 (batch norm, ReLU), one 512->3 orientation head (Fig. 7's 3-class)",
    "mini-alexnet": "AlexNet (grouped, LRN) without fc7, fc6 8192->3072, two 3-way heads",
    "squeezenet": "SqueezeNet 1.0, two 3-way heads after global pooling",
}


def _check(arch: str) -> None:
    if arch not in _BUILDERS:
        from ..errors import BadInputError

        raise BadInputError(f"unknown network {arch!r}; choose one of {', '.join(ARCHS)}")


def build(arch: str, *, seed: int | None = None, **kw) -> nn.Module:
    """A freshly initialised network (in eval mode). ``seed`` makes the initialisation reproducible;
    other keywords go to the builder (e.g. ``outputs=3``)."""
    _check(arch)
    if seed is None:
        model = _BUILDERS[arch](**kw)
    else:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = _BUILDERS[arch](**kw)
    model.arch = arch
    return model.eval()


def arch_info(arch: str) -> dict:
    """{"arch", "params", "outputs", "input": [3, 180, 320]} plus a description and the paper's Table I row."""
    _check(arch)
    with torch.device("meta"):  # shapes only, no memory or init cost
        model = _BUILDERS[arch]()
    return {"arch": arch, "params": count_params(model), "outputs": model.outputs, "input": list(INPUT_SHAPE),
            "description": _DESCRIPTIONS[arch], "paper": PAPER_TABLE_I[arch]}


def probabilities(logits: torch.Tensor) -> torch.Tensor:
    """redtail's output: a softmax over each 3-way head (N, 3 or 6); each head sums to 1, computed in float32
    (a bf16 network's logits are widened first). The one home of the per-head softmax: ``WithProbabilities``,
    and so the ONNX export, use it too."""
    n, k = logits.shape
    if k % 3:
        raise ValueError(f"logits must have 3 or 6 columns, got {k}")
    if logits.dtype != torch.float32:  # a Python branch, so a float32 export traces no no-op Cast
        logits = logits.float()
    return torch.softmax(logits.reshape(n, k // 3, 3), dim=-1).reshape(n, k)


def mirror_permutation(outputs: int) -> list[int]:
    """Output columns of a mirrored frame in the original's order: left <-> right within each 3-way head."""
    if outputs % 3:
        raise ValueError(f"outputs must be 3 or 6, got {outputs}")
    return [h * 3 + c for h in range(outputs // 3) for c in (2, 1, 0)]


class MirrorAveraged(nn.Module):
    """Test-time mirror averaging: the mean of the frame's logits and of its left-right mirror's (left and right
    swapped on both heads), in one batch of 2N. Every network here is trained with random flips, so the mirror
    is an equally valid view, and averaging the two gives a frame and its mirror mirrored answers (no left /
    right bias), at the cost of a second pass per frame (models/trailnet.md, "Beyond the paper's recipe")."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.arch = getattr(model, "arch", "?")
        self.outputs = int(getattr(model, "outputs", 6))
        self.register_buffer("perm", torch.tensor(mirror_permutation(self.outputs)), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[0]
        y = self.model(torch.cat([x, x.flip(-1)]))
        return (y[:n] + y[n:].index_select(1, self.perm)) / 2


class WithProbabilities(nn.Module):
    """A network followed by the per-head softmax (``probabilities``), like redtail's deploy net (its ONNX
    export form)."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return probabilities(self.model(x))


__all__ = ["ARCHS", "INPUT_SHAPE", "PAPER_TABLE_I", "SReLU", "WithProbabilities", "arch_info", "build",
           "count_params", "probabilities"]
