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

The object detectors (``DETECTOR_ARCHS``, ``arch_info(arch)["task"] == "detect"``) take RGB 0..255 frames of
their own ``input_shape``, apply x/256 themselves, and return one flat vector per frame in redtail's YOLO layout
(``trailnav.perception.detect`` decodes it into rows [label, prob, x, y, w, h], PASCAL VOC class order):

| arch | what | params | input | grid |
|---|---|---|---|---|
| yolo-redtail | redtail's ``yolo-relu``: 24 conv + BN + ReLU, fc 1024->1470 | 61,675,902 | 448x448 | 7x7 |
| yolo-small | trailnav's detector for a 2-core CPU (``nets/detector.py``: why) | 1,110,446 | 320x192 | 12x20 |

(yolo-redtail's conv + fc parameters, without the batch norms: 61,649,534, redtail-spec A4.)

``ARCHS`` lists the trail networks only: everything that trains, loads or flies a trail network checks its
name against it, so a detector's name there is an error. ``ALL_ARCHS`` is both kinds.
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from .alexnet import mini_alexnet
from .detector import yolo_small
from .giusti import giusti
from .layers import SReLU, count_params
from .resnet import resnet18, resnet18_3class, trailnet, trailnet_gap
from .squeezenet import squeezenet
from .yolo import yolo_redtail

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
ARCHS: tuple[str, ...] = tuple(_BUILDERS)  # the trail networks
_DETECTORS: dict[str, Callable[..., nn.Module]] = {
    "yolo-redtail": yolo_redtail,
    "yolo-small": yolo_small,
}
DETECTOR_ARCHS: tuple[str, ...] = tuple(_DETECTORS)
ALL_ARCHS: tuple[str, ...] = ARCHS + DETECTOR_ARCHS
TASKS = {"trail": ARCHS, "detect": DETECTOR_ARCHS}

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
    "yolo-redtail": "redtail's YOLO detector yolo-relu: 24 conv + BN + ReLU, 7x7 avg pool, fc 1024->1470",
    "yolo-small": "trailnav's detector: 9 conv + BN + ReLU to a 12x20 grid, redtail's output layout",
}


_NOT_IN_TABLE_I = {"params": "-", "outputs": "-", "layers": "-", "runtime": "-"}
_TASK_NAMES = {"trail": "a trail network", "detect": "an object detector"}


def check_task(arch: str, task: str | None = "trail") -> None:
    """A one-line error unless ``arch`` is a known network of ``task`` ("trail", "detect", or None for any)."""
    from ..errors import BadInputError

    if arch not in ALL_ARCHS:
        known = ALL_ARCHS if task is None else TASKS[task]
        raise BadInputError(f"unknown network {arch!r}; choose one of {', '.join(known)}")
    if task is not None and arch not in TASKS[task]:
        other = "detect" if task == "trail" else "trail"
        raise BadInputError(f"{arch} is {_TASK_NAMES[other]}, and this needs {_TASK_NAMES[task]}: "
                            f"one of {', '.join(TASKS[task])}")


def _builder(arch: str) -> Callable[..., nn.Module]:
    return _BUILDERS.get(arch) or _DETECTORS[arch]


def build(arch: str, *, seed: int | None = None, **kw) -> nn.Module:
    """A freshly initialised network of either kind (in eval mode). ``seed`` makes the initialisation
    reproducible; other keywords go to the builder (e.g. ``outputs=3``)."""
    check_task(arch, None)
    if seed is None:
        model = _builder(arch)(**kw)
    else:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = _builder(arch)(**kw)
    model.arch = arch
    return model.eval()


def arch_info(arch: str, task: str | None = "trail") -> dict:
    """{"arch", "task", "params", "outputs", "input": [3, H, W]} plus a description and the paper's Table I row
    ("-" for a network not in Table I); a detector also gives its "grid" [rows, cols], "boxes" and "classes".

    ``task`` is the kind of network the caller can use: "trail" (the default, what every trail-network code
    path asks for), "detect", or None for any; a network of the other kind is a one-line error."""
    check_task(arch, task)
    with torch.device("meta"):  # shapes only, no memory or init cost
        model = _builder(arch)()
    kind = getattr(model, "task", "trail")
    info = {"arch": arch, "task": kind, "params": count_params(model), "outputs": model.outputs,
            "input": list(getattr(model, "input_shape", INPUT_SHAPE)), "description": _DESCRIPTIONS[arch],
            "paper": PAPER_TABLE_I.get(arch, _NOT_IN_TABLE_I)}
    if kind == "detect":
        info.update({"input_format": model.input_format, "grid": list(model.grid), "boxes": model.boxes,
                     "classes": model.classes})
    return info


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


__all__ = ["ALL_ARCHS", "ARCHS", "DETECTOR_ARCHS", "INPUT_SHAPE", "PAPER_TABLE_I", "SReLU", "WithProbabilities",
           "arch_info", "build", "check_task", "count_params", "probabilities"]
