"""SqueezeNet 1.0 (Iandola et al. 2016), Table I's fourth row (19 layers, 1.2M parameters).

The feature extractor is SqueezeNet 1.0 exactly (conv1 96 7x7/2, eight Fire modules, ceil-mode max pools).
SqueezeNet's classifier is a 1x1 convolution to the classes, then a global average pool; here each head is that
1x1 convolution for 3 classes (written as the equivalent Linear after the pool, without the final ReLU, so
the heads give proper logits). The paper's 1.2M is SqueezeNet 1.0's ImageNet size (1,248,424, of which the
1000-class conv10 is 513,000); with two 3-way heads it has 738,502 parameters.
"""

from __future__ import annotations

import torch
from torch import nn

from .layers import InputNorm


class Fire(nn.Module):
    def __init__(self, c_in: int, squeeze: int, expand1x1: int, expand3x3: int):
        super().__init__()
        self.squeeze = nn.Sequential(nn.Conv2d(c_in, squeeze, 1), nn.ReLU(inplace=True))
        self.expand1x1 = nn.Sequential(nn.Conv2d(squeeze, expand1x1, 1), nn.ReLU(inplace=True))
        self.expand3x3 = nn.Sequential(nn.Conv2d(squeeze, expand3x3, 3, padding=1), nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.squeeze(x)
        return torch.cat((self.expand1x1(x), self.expand3x3(x)), dim=1)


class SqueezeNet(nn.Module):
    def __init__(self, outputs: int = 6):
        super().__init__()
        if outputs not in (3, 6):
            raise ValueError(f"outputs must be 3 or 6, got {outputs}")
        self.outputs = outputs
        self.input_norm = InputNorm()
        pool = lambda: nn.MaxPool2d(3, 2, ceil_mode=True)  # noqa: E731
        self.features = nn.Sequential(
            nn.Conv2d(3, 96, 7, 2), nn.ReLU(inplace=True), pool(),
            Fire(96, 16, 64, 64), Fire(128, 16, 64, 64), Fire(128, 32, 128, 128), pool(),
            Fire(256, 32, 128, 128), Fire(256, 48, 192, 192), Fire(384, 48, 192, 192), Fire(384, 64, 256, 256),
            pool(),
            Fire(512, 64, 256, 256),
        )
        self.pool = nn.Sequential(nn.Dropout(0.5), nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.head_vo = nn.Linear(512, 3)
        self.head_lo = nn.Linear(512, 3) if outputs == 6 else None
        # He init, as torchvision's SqueezeNet: without batch norm, PyTorch's default (variance 1/(3 fan_in)) shrinks
        # the image-dependent signal ~5x per Fire module, so at init every image gives the same logits and a
        # short training run (the Table I experiment's budget) leaves the network at chance.
        for m in self.features.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_uniform_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.pool(self.features(self.input_norm(x)))
        if self.head_lo is None:
            return self.head_vo(f)
        return torch.cat((self.head_vo(f), self.head_lo(f)), dim=1)


def squeezenet(outputs: int = 6) -> SqueezeNet:
    """SqueezeNet 1.0 with two 3-way heads: 738,502 parameters (Table I: 1.2M = the ImageNet model), 6 outputs."""
    return SqueezeNet(outputs)
