"""The object detector's pre- and post-processing: a camera frame in, redtail's rows and ``Detections`` out.

redtail's YOLO path (redtail-spec sections 3.1 and 3.3-3.6; ``caffe_ros/yolo_prediction.h``):

- Preprocessing: RGB, float32 0..255, ``cv::resize`` of the whole frame to the network's size with INTER_CUBIC
  (anisotropic, no letterbox); the networks apply x/256 themselves.
- ``get_yolo_predictions``: per cell in row-major order, the first maximum class probability and the first
  maximum box confidence (the box is picked by confidence before the class is combined), the cell skipped if
  their product is below the threshold, so at most one box per cell; the box's centre offset and squared
  sqrt-size are scaled to the ORIGINAL image, made a top-left corner, clamped, and truncated to int. All in
  float32 in the C++'s order of operations.
- ``filter_by_iou``: class-agnostic and greedy in cell order, no sort by score, so an earlier cell wins over a
  later one with a higher score. Its overlap ``min(x1 + w1 - x2, x2 + w2 - x1)`` overestimates the overlap of
  a box that contains another; that is reproduced as written (``nms="redtail"``).
- ``nms="standard"``: score-sorted, per-class non-maximum suppression with the true IoU, the usual
  post-processing of a YOLO-style detector.

Rows are float32 ``[label, prob, x, y, w, h]``, x and y the top-left pixel of the original image, as redtail's
``32FC1`` message (N x 6). Both detectors of ``trailnav.nets`` decode through ``decode``, parametrised by
their ``GridLayout`` (``layout_of(model)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import BadInputError
from ..messages import CameraFrame, Detection, Detections
from .frames import network_input

# PASCAL VOC's 20 classes in Darknet's (alphabetical) order: redtail's label indices (redtail-spec 3.5).
VOC_CLASSES = ("aeroplane", "bicycle", "bird", "boat", "bottle", "bus", "car", "cat", "chair", "cow",
               "diningtable", "dog", "horse", "motorbike", "person", "pottedplant", "sheep", "sofa", "train",
               "tvmonitor")
PERSON = VOC_CLASSES.index("person")  # 14
CLASS_OBJ_STOP = PERSON  # redtail px4_controller.h: the one class its object stop reacts to
# The classes a trail drone stops for: people and the animals met on trails (the pilot's default object stop
# classes, by name). redtail stops for CLASS_OBJ_STOP only.
STOP_CLASSES = ("person", "dog", "cat", "horse", "cow", "sheep", "bird")
STOP_CLASS_IDS = tuple(VOC_CLASSES.index(name) for name in STOP_CLASSES)
# redtail's launch files (everything.launch, tests_basic.launch); the caffe_ros node's own defaults are 0.15 / 0.2.
OBJ_DET_THRESHOLD = 0.2
IOU_THRESHOLD = 0.2
NMS_MODES = ("redtail", "standard", "none")
_F = np.float32


@dataclass(frozen=True)
class GridLayout:
    """A YOLOv1 output: ``rows`` x ``cols`` cells, ``boxes`` boxes per cell, ``classes`` classes, flat as
    [cells x classes | cells x boxes confidences | cells x boxes x (x, y, sqrt w, sqrt h)], cell = row*cols+col."""

    rows: int = 7
    cols: int = 7
    boxes: int = 2
    classes: int = 20

    @property
    def cells(self) -> int:
        return self.rows * self.cols

    @property
    def size(self) -> int:
        return self.cells * (self.classes + 5 * self.boxes)

    def describe(self) -> str:
        return f"a {self.rows}x{self.cols} grid of {self.boxes} boxes and {self.classes} classes"


REDTAIL_LAYOUT = GridLayout()  # 7x7, 2 boxes, 20 classes: 1470 values


def layout_of(model) -> GridLayout:
    """The output layout of a ``trailnav.nets`` detector (its ``grid``, ``boxes`` and ``classes``)."""
    rows, cols = model.grid
    return GridLayout(int(rows), int(cols), int(model.boxes), int(model.classes))


def _check_threshold(name: str, value: float) -> None:
    if not 0 < value <= 1:  # redtail asserts the same range; NaN fails it too
        raise BadInputError(f"{name} must be in (0, 1], got {value}")


def _check_output(output, layout: GridLayout) -> np.ndarray:
    if hasattr(output, "detach"):  # a torch tensor
        output = output.detach().float().cpu().numpy()
    values = np.asarray(output, dtype=_F).ravel()
    if values.size != layout.size:
        raise BadInputError(f"detector output has {values.size} values; {layout.describe()} needs "
                            f"{layout.size} (one frame)")
    if not np.isfinite(values).all():
        raise BadInputError("detector output holds NaN or inf: the network or its weights are broken")
    return values


def get_yolo_predictions(output, image_width: int, image_height: int, prob_threshold: float = OBJ_DET_THRESHOLD,
                         layout: GridLayout = REDTAIL_LAYOUT) -> np.ndarray:
    """redtail's ``getYoloPredictions``: one frame's flat output -> (N, 6) float32 rows in cell order."""
    values = _check_output(output, layout)
    _check_threshold("the detection threshold", prob_threshold)
    if not (isinstance(image_width, (int, np.integer)) and isinstance(image_height, (int, np.integer))
            and image_width > 0 and image_height > 0):
        raise BadInputError(f"image size must be positive integers, got {image_width}x{image_height}")
    n_cls, n_box, cells = layout.classes, layout.boxes, layout.cells
    probs = values[:cells * n_cls].reshape(cells, n_cls)
    confs = values[cells * n_cls:cells * (n_cls + n_box)].reshape(cells, n_box)
    coords = values[cells * (n_cls + n_box):].reshape(cells, n_box, 4)
    label = probs.argmax(1)  # the first maximum, as std::max_element
    box = confs.argmax(1)
    idx = np.arange(cells)
    score = confs[idx, box] * probs[idx, label]  # float32 product, as the C++
    keep = np.flatnonzero(~(score < _F(prob_threshold)))  # strict <: a score equal to the threshold stays
    xywh = coords[keep, box[keep]]
    row, col = (keep // layout.cols).astype(_F), (keep % layout.cols).astype(_F)
    w_in, h_in = _F(image_width), _F(image_height)
    x = (xywh[:, 0] + col) / _F(layout.cols) * w_in
    y = (xywh[:, 1] + row) / _F(layout.rows) * h_in
    w = np.maximum(xywh[:, 2], _F(0))
    h = np.maximum(xywh[:, 3], _F(0))
    w = w * (w * w_in)  # C++ `w *= w * w_in`: the same rounding order
    h = h * (h * h_in)
    x = x - w / _F(2)
    y = y - h / _F(2)
    x = np.minimum(np.maximum(x, _F(0)), w_in - _F(1))
    y = np.minimum(np.maximum(y, _F(0)), h_in - _F(1))
    w = np.minimum(w, w_in - x)
    h = np.minimum(h, h_in - y)
    rows = np.empty((keep.size, 6), dtype=_F)
    rows[:, 0], rows[:, 1] = label[keep], score[keep]
    rows[:, 2:] = np.trunc(np.stack([x, y, w, h], 1))  # C++ (int) cast: toward zero
    return rows


def filter_by_iou(rows: np.ndarray, iou_threshold: float = IOU_THRESHOLD) -> np.ndarray:
    """redtail's ``filterByIOU``: for each kept box in order, erase every LATER box whose IoU with it exceeds
    the threshold; class-agnostic, no sort, integer boxes, its containment overestimate and float32 IoU."""
    _check_threshold("the IoU threshold", iou_threshold)
    thr = _F(iou_threshold)
    boxes = [tuple(int(v) for v in r[2:]) for r in rows]
    kept = list(range(len(boxes)))
    i1 = 0
    with np.errstate(divide="ignore", invalid="ignore"):  # a zero-area pair: C++ float semantics (inf or NaN)
        while i1 < len(kept):
            x1, y1, w1, h1 = boxes[kept[i1]]
            i2 = i1 + 1
            while i2 < len(kept):
                x2, y2, w2, h2 = boxes[kept[i2]]
                union = _F(w1 * h1 + w2 * h2)
                wi = _F(max(min(x1 + w1 - x2, x2 + w2 - x1), 0))
                hi = _F(max(min(y1 + h1 - y2, y2 + h2 - y1), 0))
                inter = wi * hi
                if inter / (union - inter) > thr:
                    del kept[i2]
                else:
                    i2 += 1
            i1 += 1
    return rows[kept]


def check_class_thresholds(value) -> dict:
    """``{VOC class name: probability in [0, 1]}`` or a one-line error."""
    if not isinstance(value, dict):
        raise BadInputError(f"per-class stop thresholds must be {{class: probability}}, got {value!r}")
    out = {}
    for name, p in value.items():
        if name not in VOC_CLASSES:
            raise BadInputError(f"per-class stop threshold for {name!r}: not a VOC class ({', '.join(VOC_CLASSES)})")
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not (math.isfinite(p) and 0.0 <= p <= 1.0):
            raise BadInputError(f"per-class stop threshold for {name!r} must be in [0, 1], got {p!r}")
        out[str(name)] = float(p)
    return out


def iou(a, b) -> float:
    """The true intersection over union of two (x, y, w, h) boxes."""
    iw = max(min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]), 0.0)
    ih = max(min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]), 0.0)
    inter = iw * ih
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


def nms_per_class(rows: np.ndarray, iou_threshold: float = IOU_THRESHOLD) -> np.ndarray:
    """Standard non-maximum suppression: highest score first (ties in cell order), within each class, a box
    dropped if its true IoU with a kept box of its class exceeds the threshold. Rows come out by score."""
    _check_threshold("the IoU threshold", iou_threshold)
    order = np.argsort(-rows[:, 1].astype(np.float64), kind="stable")
    kept: list[int] = []
    for i in order:
        r = rows[i]
        if all(rows[k, 0] != r[0] or iou(rows[k, 2:], r[2:]) <= iou_threshold for k in kept):
            kept.append(int(i))
    return rows[kept]


def decode(output, image_width: int, image_height: int, *, layout: GridLayout = REDTAIL_LAYOUT,
           prob_threshold: float = OBJ_DET_THRESHOLD, iou_threshold: float = IOU_THRESHOLD,
           nms: str = "redtail") -> np.ndarray:
    """One frame's detector output -> (N, 6) float32 rows [label, prob, x, y, w, h] in pixels of the original
    ``image_width`` x ``image_height`` frame. ``nms``: "redtail" (``filter_by_iou``, rows in cell order, exactly
    redtail's message), "standard" (``nms_per_class``, rows by score) or "none" (every cell's box)."""
    if nms not in NMS_MODES:
        raise BadInputError(f"unknown box filter {nms!r}; choose one of {', '.join(NMS_MODES)}")
    rows = get_yolo_predictions(output, image_width, image_height, prob_threshold, layout)
    if nms == "redtail":
        return filter_by_iou(rows, iou_threshold)
    if nms == "standard":
        return nms_per_class(rows, iou_threshold)
    return rows


def to_detections(rows: np.ndarray, t: float, image_width: int, image_height: int, *,
                  frame_t: float | None = None) -> Detections:
    """redtail's rows -> the typed Detections message (class names from ``VOC_CLASSES``)."""
    def name(label: int) -> str:
        return VOC_CLASSES[label] if 0 <= label < len(VOC_CLASSES) else str(label)

    boxes = tuple(Detection(int(r[0]), name(int(r[0])), *(float(v) for v in r[1:])) for r in rows)
    return Detections(t, boxes, int(image_width), int(image_height), frame_t)


def preprocess(image: np.ndarray, size: tuple[int, int], encoding: str = "rgb8") -> np.ndarray:
    """A uint8 HxWx3 (HxWx4 for bgra8) frame of any size -> float32 (3, H, W) RGB 0..255 (plus the bicubic
    overshoot), ``size`` = (W, H) of the network: redtail's preprocessing with ``inp_fmt=RGB``."""
    return network_input(image, encoding, size, "rgb")


class DetectorPerception:
    """The object module: camera frames in, Detections out. It owns the pre- and post-processing; ``infer``
    is any callable taking preprocessed (1, 3, H, W) float32 frames and returning (1, outputs) values (a
    ``trailnav.nets`` detector in eval mode, or a backend's ``infer``)."""

    def __init__(self, infer, layout: GridLayout, input_size: tuple[int, int], *,
                 prob_threshold: float = OBJ_DET_THRESHOLD, iou_threshold: float = IOU_THRESHOLD,
                 nms: str = "redtail"):
        if nms not in NMS_MODES:
            raise BadInputError(f"unknown box filter {nms!r}; choose one of {', '.join(NMS_MODES)}")
        _check_threshold("the detection threshold", prob_threshold)
        _check_threshold("the IoU threshold", iou_threshold)
        self.infer, self.layout, self.input_size = infer, layout, tuple(input_size)
        self.options = {"prob_threshold": prob_threshold, "iou_threshold": iou_threshold, "nms": nms}

    @classmethod
    def for_model(cls, model, **options) -> "DetectorPerception":
        """Around a ``trailnav.nets`` detector, run with torch (no gradients)."""
        import torch

        def infer(x: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                return model(torch.from_numpy(x)).float().numpy()

        _, h, w = model.input_shape
        return cls(infer, layout_of(model), (w, h), **options)

    def rows(self, image: np.ndarray, encoding: str = "rgb8") -> np.ndarray:
        """One raw frame -> redtail's rows."""
        out = self.infer(preprocess(image, self.input_size, encoding)[None])
        return decode(out, image.shape[1], image.shape[0], layout=self.layout, **self.options)

    def __call__(self, frame: CameraFrame, t: float | None = None) -> Detections:
        """One camera frame -> its Detections stamped ``t`` (default the frame's time)."""
        rows = self.rows(frame.image, frame.encoding)
        return to_detections(rows, frame.t if t is None else t, frame.image.shape[1], frame.image.shape[0],
                             frame_t=frame.t)
