"""Small building blocks shared by the networks: redtail's input normalisation, SReLU, Caffe's init."""

from __future__ import annotations

import math

import torch
from torch import nn


class InputNorm(nn.Module):
    """redtail's ``sub_mean`` layer: x/256 - 0.5 on BGR 0..255 input (frozen constants, not learnable).

    Every network applies it as its first op, so callers always feed the raw 0..255 float frame.
    """

    def __init__(self, scale: float = 1.0 / 256.0, shift: float = -0.5):
        super().__init__()
        self.scale = scale
        self.shift = shift

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.scale + self.shift

    def extra_repr(self) -> str:
        return f"x*{self.scale:g} + {self.shift:g}"


class SReLU(nn.Module):
    """Shifted ReLU of TrailNet: max(x + 1, 0) - 1 = max(x, -1) (redtail's Scale(+1), ReLU, Scale(-1))."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp(x, min=-1.0)


def caffe_xavier_(module: nn.Module) -> None:
    """Caffe's "xavier" filler (FAN_IN): weights ~ U(-a, a), a = sqrt(3 / fan_in); biases 0.

    This is not ``nn.init.xavier_uniform_`` (which averages fan_in and fan_out). Applied to every Conv2d and
    Linear under ``module``.
    """
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            fan_in = m.weight[0].numel()
            a = math.sqrt(3.0 / fan_in)
            nn.init.uniform_(m.weight, -a, a)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def count_params(model: nn.Module) -> int:
    """Learnable parameters (the number Table I and redtail-spec section 1.7 count)."""
    return sum(p.numel() for p in model.parameters())
