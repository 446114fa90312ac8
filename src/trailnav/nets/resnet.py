"""ResNet-18 and TrailNet (redtail's s-ResNet-18): one block type, one table of stages, two recipes.

Read it like torchvision's ``resnet.py``. TrailNet is ResNet-18 with the paper's two changes:

1. no batch normalisation (so every convolution carries a bias), and
2. SReLU = max(x, -1) instead of ReLU,

plus the details of redtail's deploy net (``models/pretrained/TrailNet_SResNet-18.prototxt``, see
redtail-spec section 1): a 7x7/2 first convolution without padding, Caffe's ceil-mode 3x3/2 max pool without
padding, the stride on the *second* 3x3 convolution of a downsampling block, and a 3x3/1 average pool that
leaves 512x4x8, so each head is a 16384->3 fully connected layer. The two recipes below differ in exactly
those fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
from torch import nn

from .layers import InputNorm, SReLU, caffe_xavier_

# ResNet-18: four stages of two basic blocks, (channels, blocks). Identical in TrailNet.
STAGES = ((64, 2), (128, 2), (256, 2), (512, 2))


@dataclass(frozen=True)
class Recipe:
    norm: bool  # batch norm after every convolution (then convolutions have no bias)
    act: type[nn.Module]  # the non-linearity
    stride_on: str  # which 3x3 convolution of a downsampling block has stride 2: "first" | "second"
    stem_padding: int  # padding of the 7x7/2 first convolution
    maxpool_padding: int  # padding of the 3x3/2 max pool after it
    maxpool_ceil: bool  # Caffe pools with ceil, PyTorch with floor
    pool: str  # before the heads: "global" average pool (512 features) or "3x3" (3x3/1 average pool, 512xhxw)
    init: str  # "torchvision" (Kaiming, BN 1/0) | "caffe-xavier" (U(+-sqrt(3/fan_in)), biases 0)


RESNET18 = Recipe(norm=True, act=nn.ReLU, stride_on="first", stem_padding=3, maxpool_padding=1,
                  maxpool_ceil=False, pool="global", init="torchvision")

TRAILNET = replace(RESNET18,
                   norm=False, act=SReLU,  # the paper's two changes
                   stride_on="second", stem_padding=0, maxpool_padding=0, maxpool_ceil=True,  # redtail's layers
                   pool="3x3", init="caffe-xavier")  # redtail's deploy pooling and Caffe's init

TRAILNET_GAP = replace(TRAILNET, pool="global")  # redtail's training template: global pool, 512->3 heads


def _norm(recipe: Recipe, channels: int) -> nn.Module:
    return nn.BatchNorm2d(channels) if recipe.norm else nn.Identity()


class BasicBlock(nn.Module):
    """Two 3x3 convolutions and a shortcut (a 1x1 projection when the shape changes), as in torchvision."""

    def __init__(self, c_in: int, c_out: int, stride: int, recipe: Recipe):
        super().__init__()
        bias = not recipe.norm
        s1, s2 = (stride, 1) if recipe.stride_on == "first" else (1, stride)
        self.conv1 = nn.Conv2d(c_in, c_out, 3, s1, 1, bias=bias)
        self.bn1 = _norm(recipe, c_out)
        self.act1 = recipe.act()
        self.conv2 = nn.Conv2d(c_out, c_out, 3, s2, 1, bias=bias)
        self.bn2 = _norm(recipe, c_out)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, 0, bias=bias), _norm(recipe, c_out))
        self.act2 = recipe.act()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        out = self.act1(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.act2(shortcut + out)


class ResNet(nn.Module):
    """ResNet-18 layout on a (N, 3, 180, 320) BGR 0..255 input, with 3-logit heads ``head_vo`` / ``head_lo``."""

    def __init__(self, recipe: Recipe, outputs: int = 6, input_hw: tuple[int, int] = (180, 320)):
        super().__init__()
        if outputs not in (3, 6):
            raise ValueError(f"outputs must be 3 or 6, got {outputs}")
        self.recipe = recipe
        self.outputs = outputs
        self.input_norm = InputNorm()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, recipe.stem_padding, bias=not recipe.norm)
        self.bn1 = _norm(recipe, 64)
        self.act1 = recipe.act()
        self.maxpool = nn.MaxPool2d(3, 2, recipe.maxpool_padding, ceil_mode=recipe.maxpool_ceil)
        c_in, stages = 64, []
        for i, (channels, blocks) in enumerate(STAGES):
            stride = 1 if i == 0 else 2
            stage = [BasicBlock(c_in, channels, stride, recipe)]
            stage += [BasicBlock(channels, channels, 1, recipe) for _ in range(blocks - 1)]
            stages.append(nn.Sequential(*stage))
            c_in = channels
        self.layer1, self.layer2, self.layer3, self.layer4 = stages
        if recipe.pool == "global":
            self.avgpool = nn.AdaptiveAvgPool2d(1)
            features = c_in
        else:
            self.avgpool = nn.AvgPool2d(3, 1)
            h, w = self.feature_hw(input_hw)
            features = c_in * (h - 2) * (w - 2)
        self.head_vo = nn.Linear(features, 3)  # redtail fc3 -> softmax (view orientation)
        self.head_lo = nn.Linear(features, 3) if outputs == 6 else None  # redtail fc3_t -> softmax_t (lateral)
        self._init_weights()

    def feature_hw(self, input_hw: tuple[int, int]) -> tuple[int, int]:
        """Height and width of the last stage's map for an input size (Caffe/PyTorch shape rules)."""
        r = self.recipe

        def pool(n: int) -> int:
            span = n + 2 * r.maxpool_padding - 3
            return (math.ceil(span / 2) if r.maxpool_ceil else span // 2) + 1

        dims = []
        for n in input_hw:
            n = pool((n + 2 * r.stem_padding - 7) // 2 + 1)
            for _ in STAGES[1:]:
                n = (n - 1) // 2 + 1  # 3x3, stride 2, padding 1
            dims.append(n)
        return dims[0], dims[1]

    def _init_weights(self) -> None:
        if self.recipe.init == "caffe-xavier":
            caffe_xavier_(self)
            return
        for m in self.modules():  # torchvision's ResNet init
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def feature_maps(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """The intermediate maps under redtail's layer names (conv1, pool1, res1..res4, pool_avg)."""
        maps = {}
        x = self.act1(self.bn1(self.conv1(self.input_norm(x))))
        maps["conv1"] = x
        x = maps["pool1"] = self.maxpool(x)
        for i, stage in enumerate((self.layer1, self.layer2, self.layer3, self.layer4), 1):
            x = maps[f"res{i}"] = stage(x)
        maps["pool_avg"] = self.avgpool(x)
        return maps

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The flattened vector the heads read (Caffe's flatten order c*h*w = torch.flatten on NCHW)."""
        x = self.maxpool(self.act1(self.bn1(self.conv1(self.input_norm(x)))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.features(x)
        if self.head_lo is None:
            return self.head_vo(f)
        return torch.cat((self.head_vo(f), self.head_lo(f)), dim=1)


def trailnet(outputs: int = 6) -> ResNet:
    """redtail's deployed TrailNet s-ResNet-18: 11,270,022 parameters (paper, Table I: "10M").

    3x3/1 average pool to 512x4x8 and two 16384->3 heads; with ``outputs=3`` (orientation only) 11,220,867.
    """
    return ResNet(TRAILNET, outputs)


def trailnet_gap(outputs: int = 6) -> ResNet:
    """redtail's TrailNet training template: global average pool and 512->3 heads, 11,174,790 parameters
    (11,173,251 with ``outputs=3``, the stage-1 ``srelu-resnet-18``)."""
    return ResNet(TRAILNET_GAP, outputs)


def resnet18(outputs: int = 6) -> ResNet:
    """Standard ResNet-18 (He et al. 2016; torchvision layout, batch norm + ReLU) with two 512->3 heads:
    11,179,590 parameters (paper, Table I: "10M")."""
    return ResNet(RESNET18, outputs)


def resnet18_3class(outputs: int = 3) -> ResNet:
    """The paper's Fig. 7 baseline: a 3-class view-orientation-only standard ResNet-18, one 512->3 head
    (11,178,051 parameters), trained on the orientation stage alone."""
    return ResNet(RESNET18, outputs)
