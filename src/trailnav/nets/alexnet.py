"""The paper's "mini AlexNet" (Table I: 7 layers, 28M parameters; footnote: "several layers of AlexNet were
removed" to fit the TX1). The paper gives no layer list; this is our documented variant:

Caffe's AlexNet (Krizhevsky et al. 2012: 96/256/384/384/256 maps, conv2/4/5 in two groups, LRN after conv1
and conv2, ReLU) with fc7 removed and fc6 narrowed from 4096 to 3072 units: 5 convolutions + fc6 + the output
layer (two 3-way heads) = 7 layers. On the 3x180x320 input the last map is 256x4x8, so fc6 is 8192->3072.
27,521,414 parameters (Table I: 28M).
"""

from __future__ import annotations

import torch
from torch import nn

from .layers import InputNorm

FC6 = 3072


class LRN(nn.LocalResponseNorm):
    """Caffe's LRN across channels; computed in float32 for bfloat16 inputs (PyTorch's CPU avg_pool3d, which
    it uses, has no bfloat16 kernel, so the torch-bf16 backend failed on this network)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dtype == torch.bfloat16:
            return super().forward(x.float()).to(x.dtype)
        return super().forward(x)


class MiniAlexNet(nn.Module):
    def __init__(self, outputs: int = 6, input_hw: tuple[int, int] = (180, 320)):
        super().__init__()
        if outputs not in (3, 6):
            raise ValueError(f"outputs must be 3 or 6, got {outputs}")
        self.outputs = outputs
        self.input_norm = InputNorm()
        self.convs = nn.Sequential(
            nn.Conv2d(3, 96, 11, 4), nn.ReLU(inplace=True), LRN(5, 1e-4, 0.75), nn.MaxPool2d(3, 2),
            nn.Conv2d(96, 256, 5, padding=2, groups=2), nn.ReLU(inplace=True), LRN(5, 1e-4, 0.75),
            nn.MaxPool2d(3, 2),
            nn.Conv2d(256, 384, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(384, 384, 3, padding=1, groups=2), nn.ReLU(inplace=True),
            nn.Conv2d(384, 256, 3, padding=1, groups=2), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2),
        )
        h, w = input_hw
        for k, s in ((11, 4), (3, 2), (3, 2), (3, 2)):  # the shape-changing layers
            h, w = (h - k) // s + 1, (w - k) // s + 1
        self.fc6 = nn.Sequential(nn.Flatten(), nn.Linear(256 * h * w, FC6), nn.ReLU(inplace=True), nn.Dropout(0.5))
        self.head_vo = nn.Linear(FC6, 3)
        self.head_lo = nn.Linear(FC6, 3) if outputs == 6 else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.fc6(self.convs(self.input_norm(x)))
        if self.head_lo is None:
            return self.head_vo(f)
        return torch.cat((self.head_vo(f), self.head_lo(f)), dim=1)


def mini_alexnet(outputs: int = 6) -> MiniAlexNet:
    """AlexNet without fc7, fc6 = 3072: 27,521,414 parameters (Table I: 28M), 6 outputs."""
    return MiniAlexNet(outputs)
