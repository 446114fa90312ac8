"""The trail DNN of Giusti et al. (IEEE RA-L 2016), the first row of the paper's Table I.

Giusti's layer list: four 4x4 convolutions with 32 maps, each followed by 2x2 max pooling, a 200-unit fully
connected layer and a 3-way output (view orientation only). As the paper's footnote says, tanh is replaced by
ReLU. Giusti fed 101x101 crops; here the input is the common 3x180x320 frame, so the last map is 32x8x17 and
the fully connected layer grows: 922,019 parameters (Table I: "0.6M"; at Giusti's 101x101 input the same
layer list has 109,219).
"""

from __future__ import annotations


import torch
from torch import nn

from .layers import InputNorm

CONVS = 4  # 4x4 convolution + 2x2 max pool, each with 32 maps
MAPS = 32
HIDDEN = 200


class GiustiNet(nn.Module):
    def __init__(self, outputs: int = 3, input_hw: tuple[int, int] = (180, 320)):
        super().__init__()
        if outputs not in (3, 6):
            raise ValueError(f"outputs must be 3 or 6, got {outputs}")
        self.outputs = outputs
        self.input_norm = InputNorm()
        layers, c_in, (h, w) = [], 3, input_hw
        for _ in range(CONVS):
            layers += [nn.Conv2d(c_in, MAPS, 4), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            c_in, h, w = MAPS, (h - 3) // 2, (w - 3) // 2
        self.convs = nn.Sequential(*layers)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(MAPS * h * w, HIDDEN), nn.ReLU(inplace=True))
        self.head_vo = nn.Linear(HIDDEN, 3)
        self.head_lo = nn.Linear(HIDDEN, 3) if outputs == 6 else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.fc(self.convs(self.input_norm(x)))
        if self.head_lo is None:
            return self.head_vo(f)
        return torch.cat((self.head_vo(f), self.head_lo(f)), dim=1)


def giusti(outputs: int = 3) -> GiustiNet:
    """Giusti et al. with ReLU: 922,019 parameters at 3x180x320 (Table I: 0.6M), 3 outputs."""
    return GiustiNet(outputs)


