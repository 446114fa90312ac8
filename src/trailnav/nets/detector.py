"""``yolo-small``: trailnav's own object detector, with redtail's output contract on a finer grid.

(N, 3, 192, 320) RGB float 0..255 in (the net applies x/256 itself, as ``yolo-redtail``), (N, 7200) out: a
12-row x 20-column grid, each cell with 20 PASCAL VOC class probabilities, 2 box confidences and 2 boxes of
(x, y, sqrt w, sqrt h), in redtail's flat layout (all class blocks, then all confidences, then all boxes), so
``trailnav.perception.detect.decode`` reads it exactly as it reads ``yolo-redtail``'s 7x7 output.

Why this shape. The constraint is the machine: >= 10 Hz at batch 1 on a 2-core AVX2 CPU that also runs
TrailNet (2.6 GMAC per pass, two passes per frame when mirror-averaged), so the detector must cost a small
fraction of a TrailNet pass. It is 1,110,446 parameters and 0.33 GMAC per frame (about 1/8 of one TrailNet
pass; ``yolo-redtail`` is 20 GMAC).

- Input 320x192: the 640x360 camera frame halved (width exact, height stretched by 6.7% to a multiple of 16).
  redtail's 448x448 squashes the 16:9 frame and has 3.3x the pixels. On the simulator's 60 degree camera a
  1.75 m person is about 17 input pixels tall at 30 m and the object stop's 1/4-frame-height box (48 input
  pixels) is reached at about 11 m, so a stride-16 grid resolves every distance that matters.
- Grid 12x20 (rows x cols) at stride 16 (240 cells; redtail's 7x7 has 49 cells of 64 input pixels). redtail's decode keeps
  at most one box per cell, so two people a metre apart at 10 m (about 55 camera pixels) can share a 7x7 cell
  (91 camera pixels wide) but never a stride-16 one (32).
- No anchors, 2 boxes per cell, sqrt w/h of the whole image, box centre as an offset in its cell: YOLOv1's
  parameterisation, so one decode and one YOLO loss (coord 5, noobj 0.5, sqrt w/h) serve both detectors. The
  two boxes per cell specialise during training (tall people, wide vehicles) without anchor priors to tune.
- Receptive field 271 input pixels (more than the 192-pixel height) from dilations 2 and 4 in the last two
  3x3 convs: the cell holding a near person's centre sees the whole person, the context YOLOv1 gets from its fc.
- Plain 3x3/1x1 convolutions + batch norm + ReLU, the op set of the trail networks' backends (batch norm folds
  into the convolution on export); no depthwise convolutions, no upsampling.
- The head's outputs are activated in the network (class softmax; sigmoid confidences, x, y and sqrt w, h), so
  its values mean what ``yolo-redtail``'s raw outputs mean once trained and the decode needs no detector-
  specific code; ``raw`` gives the pre-activation grid for a training loss.

Measured forward time (torch fp32, batch 1): ``OMP_NUM_THREADS=2 python -c "from trailnav.nets import detector;
print(detector.measure())"``. On a 2-vCPU AMD EPYC (AVX2 only), torch 2.13.0, with other jobs keeping the load
average at 4.1 and 4.4 in two runs: fastest of 100 calls 16.5 and 20.5 ms (medians 32 and 432 ms: those
measure the other jobs); ``yolo-redtail`` fastest of 5, 894 and 2451 ms. The shape was chosen on cost and
geometry before any training; the trained network's accuracy and its speed on every backend are in
``models/detector.md``.
"""

from __future__ import annotations

import torch
from torch import nn

from .layers import InputNorm
from .yolo import BOXES, CLASSES, Detector, conv_bn_relu

ROWS, COLS = 12, 20
INPUT_SHAPE = (3, 16 * ROWS, 16 * COLS)  # (3, 192, 320)

# (kernel, out channels, stride, dilation): four stride-2 convs to stride 16, then context at stride 16.
_LAYERS = ((3, 16, 2, 1), (3, 32, 2, 1), (3, 64, 2, 1), (3, 64, 1, 1), (3, 128, 2, 1),
           (1, 64, 1, 1), (3, 128, 1, 1), (3, 256, 1, 2), (3, 256, 1, 4))


class YoloSmall(Detector):
    """(N, 3, 192, 320) RGB 0..255 -> (N, 7200) activated outputs in redtail's flat layout (module docstring)."""

    input_shape = INPUT_SHAPE
    grid = (ROWS, COLS)

    def __init__(self):
        super().__init__()
        layers: list[nn.Module] = [InputNorm(scale=1.0 / 256.0, shift=0.0)]
        cin = 3
        for k, cout, stride, dilation in _LAYERS:
            layers += conv_bn_relu(cin, cout, k, stride, dilation)
            cin = cout
        self.features = nn.Sequential(*layers)
        self.head = nn.Conv2d(cin, CLASSES + BOXES * 5, 1)  # per cell: classes, confidences, box coordinates

    def raw(self, x: torch.Tensor) -> torch.Tensor:
        """Pre-activation head output (N, 30, 12, 20): channels [0, 20) class logits, [20, 22) confidence
        logits, [22, 30) box b's (x, y, sqrt w, sqrt h) logits at 22 + 4b."""
        return self.head(self.features(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return to_redtail_layout(activate(self.raw(x), self.classes, self.boxes), self.classes, self.boxes)


def activate(raw: torch.Tensor, classes: int, boxes: int) -> torch.Tensor:
    """Class softmax and sigmoid for the rest, on a (N, classes + 5 boxes, rows, cols) grid."""
    return torch.cat([torch.softmax(raw[:, :classes], 1), torch.sigmoid(raw[:, classes:])], 1)


def to_redtail_layout(grid: torch.Tensor, classes: int, boxes: int) -> torch.Tensor:
    """(N, classes + 5 boxes, rows, cols) -> (N, cells * (classes + 5 boxes)) in redtail's order: every cell's
    classes (cell = row * cols + col), then every cell's box confidences, then every cell's boxes (x, y, w, h)."""
    n = grid.shape[0]
    cells = grid.flatten(2).transpose(1, 2)  # (N, cells, channels), cells row-major
    return torch.cat([cells[..., :classes].reshape(n, -1),
                      cells[..., classes:classes + boxes].reshape(n, -1),
                      cells[..., classes + boxes:].reshape(n, -1)], 1)


def yolo_small() -> YoloSmall:
    return YoloSmall()


def _time_forward(model: nn.Module, calls: int) -> tuple[list[float], int]:
    """Sorted forward times in seconds, and the multiply-accumulates of one frame (convolutions and fc)."""
    import time

    x = torch.rand(1, *model.input_shape, generator=torch.Generator().manual_seed(0)) * 255
    macs = []
    hooks = [m.register_forward_hook(lambda mod, inp, out: macs.append(out.numel() * mod.weight[0].numel()))
             for m in model.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    times = []
    with torch.inference_mode():
        model(x)  # warm-up (allocations, oneDNN primitive creation), and the MAC count
        for h in hooks:
            h.remove()
        for _ in range(calls):
            start = time.perf_counter()
            model(x)
            times.append(time.perf_counter() - start)
    return sorted(times), sum(macs)


def measure() -> dict:
    """The forward-time measurement the module docstring quotes: both detectors, batch 1, torch fp32, the
    threads of OMP_NUM_THREADS; fastest and median ms, and the load average (other jobs on the machine)."""
    import os

    from .yolo import yolo_redtail

    out = {"threads": torch.get_num_threads(), "torch": torch.__version__,
           "load_average": round(os.getloadavg()[0], 2)}
    for name, build, calls in (("yolo-small", yolo_small, 100), ("yolo-redtail", yolo_redtail, 5)):
        t, macs = _time_forward(build().eval(), calls)
        out[name] = {"gmac": round(macs / 1e9, 3), "calls": calls, "min_ms": round(t[0] * 1e3, 1),
                     "median_ms": round(t[len(t) // 2] * 1e3, 1)}
    return out
