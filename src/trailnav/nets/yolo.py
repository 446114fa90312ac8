"""redtail's object detector ``yolo-relu`` (``models/pretrained/yolo-relu.prototxt``, redtail-spec section 3).

A YOLOv1-style net of 24 convolutions, each without bias and followed by batch norm (Caffe ``BatchNorm`` +
``Scale``, eps 1e-5) and ReLU (not leaky), then a 7x7 average pool and one linear fc25 1024->1470. It takes
RGB float 0..255 frames of 448x448 (the whole camera frame resized anisotropically, INTER_CUBIC, no letterbox)
and applies redtail's ``inp_scale`` x/256 itself as its first op, as the trail networks apply theirs, so
callers always feed the raw 0..255 frame. The 1470 outputs are raw linear values in redtail's layout
(``trailnav.perception.detect`` decodes them): 7x7 cells x (20 class probabilities, 2 box confidences,
2 boxes of x, y, sqrt w, sqrt h).

It exists so that redtail's weights (or the same net trained on a GPU) run unchanged: 61,649,534 conv + fc
parameters (spec A4), 61,675,902 learnable with the batch-norm gammas and betas, about 20 GMAC per frame.
"""

from __future__ import annotations

from collections import OrderedDict

import torch
from torch import nn

from .layers import InputNorm

GRID = 7
BOXES = 2
CLASSES = 20
INPUT_SHAPE = (3, 448, 448)
OUTPUTS = GRID * GRID * (CLASSES + BOXES * 5)  # 1470

# (kernel, out channels, stride) of conv1..conv24; "M" is a 2x2/2 max pool (redtail-spec section 3.2).
_LAYERS = (
    (7, 64, 2), "M",
    (3, 192, 1), "M",
    (1, 128, 1), (3, 256, 1), (1, 256, 1), (3, 512, 1), "M",
    *((1, 256, 1), (3, 512, 1)) * 4, (1, 512, 1), (3, 1024, 1), "M",
    (1, 512, 1), (3, 1024, 1), (1, 512, 1), (3, 1024, 1),
    (3, 1024, 1), (3, 1024, 2), (3, 1024, 1), (3, 1024, 1),
)


def conv_bn_relu(cin: int, cout: int, k: int, stride: int = 1, dilation: int = 1) -> list[nn.Module]:
    """A bias-free k x k conv ("same" padding), batch norm (Caffe's eps) and ReLU: the unit of both detectors."""
    return [nn.Conv2d(cin, cout, k, stride, padding=dilation * (k // 2), dilation=dilation, bias=False),
            nn.BatchNorm2d(cout, eps=1e-5), nn.ReLU(inplace=True)]


class Detector(nn.Module):
    """What the code around a detector reads: its input (C, H, W), output grid (rows, cols), boxes per cell and
    classes; ``outputs`` follows from them (redtail's flat YOLOv1 layout)."""

    task = "detect"
    input_format = "RGB float 0..255 (the net applies x/256)"
    input_shape: tuple[int, int, int]
    grid: tuple[int, int]
    boxes = BOXES
    classes = CLASSES

    @property
    def outputs(self) -> int:
        return self.grid[0] * self.grid[1] * (self.classes + 5 * self.boxes)


class YoloRedtail(Detector):
    """redtail's ``yolo-relu``: (N, 3, 448, 448) RGB 0..255 -> (N, 1470) raw outputs in redtail's layout.

    The layers are named as the prototxt's (``conv1``..``conv24``, ``pool1`` ... ``pool24``, ``fc25``), with
    ``bn{i}`` holding each conv's BatchNorm + Scale pair, so a converted caffemodel maps name for name.
    """

    input_shape = INPUT_SHAPE
    grid = (GRID, GRID)  # (rows, cols)

    def __init__(self):
        super().__init__()
        layers: list[tuple[str, nn.Module]] = [("input_norm", InputNorm(scale=1.0 / 256.0, shift=0.0))]
        cin, i = 3, 0
        for spec in _LAYERS:
            if spec == "M":
                layers.append((f"pool{i}", nn.MaxPool2d(2, 2)))
                continue
            k, cout, stride = spec
            i += 1
            conv, bn, relu = conv_bn_relu(cin, cout, k, stride)
            layers += [(f"conv{i}", conv), (f"bn{i}", bn), (f"relu{i}", relu)]
            cin = cout
        layers.append((f"pool{i}", nn.AvgPool2d(GRID, stride=1)))
        self.features = nn.Sequential(OrderedDict(layers))
        self.fc25 = nn.Linear(cin, OUTPUTS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc25(torch.flatten(self.features(x), 1))


def yolo_redtail() -> YoloRedtail:
    return YoloRedtail()


def conv_fc_params(model: nn.Module) -> int:
    """Weights and biases of the convolutions and linear layers only (the count of redtail-spec A4)."""
    return sum(p.numel() for m in model.modules() if isinstance(m, (nn.Conv2d, nn.Linear))
               for p in m.parameters(recurse=False))
