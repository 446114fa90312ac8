"""The YOLOv1 loss of the object detectors (redtail-spec section 3.2: Darknet's ``[detection]`` layer of
``yolo-relu.cfg``: coord_scale 5, noobject_scale 0.5, object_scale 1, class_scale 1, sqrt 1, rescore 1).

It reads the network's flat output in redtail's layout (``perception.detect.GridLayout``), the values the
decode reads, so one loss serves every grid (``yolo-redtail``'s raw 7x7, ``yolo-small``'s activated 12x20).
Per image, boxes are normalised [x, y, w, h] (fractions of the image's width and height; the networks' input is
the whole frame resized, so fractions carry over unchanged). A box belongs to the cell holding its centre;
where two centres share a cell the larger box is kept (Darknet keeps the last written, an accident of order;
the larger is the nearer object, the one the stop is for). In a cell with an object the box of the higher IoU
with it is "responsible" (the lower coordinate error when neither overlaps, as Darknet):

  coord 5 x [(x - tx)^2 + (y - ty)^2 + (sqrt w - sqrt tw)^2 + (sqrt h - sqrt th)^2]   (responsible box)
  object 1 x (C - IoU)^2                                                               (responsible box, rescore)
  noobj 0.5 x C^2                                         (every other box, except in cells of an ignore region)
  class 1 x sum_c (P_c - [c = t])^2                                                    (cells with an object)

summed over the batch and divided by its size. Ignore regions (COCO ``iscrowd``, the simulator's boxes too
occluded to label) carry no confidence penalty: a detector that finds a half-hidden person is not punished.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..perception.detect import GridLayout


@dataclass(frozen=True)
class YoloLossConfig:
    coord: float = 5.0
    noobj: float = 0.5
    obj: float = 1.0
    cls: float = 1.0


def split_output(output: torch.Tensor, layout: GridLayout):
    """(N, size) flat -> probs (N, cells, classes), confidences (N, cells, boxes), boxes (N, cells, boxes, 4)."""
    n, c, b, cells = output.shape[0], layout.classes, layout.boxes, layout.cells
    probs = output[:, :cells * c].reshape(n, cells, c)
    confs = output[:, cells * c:cells * (c + b)].reshape(n, cells, b)
    coords = output[:, cells * (c + b):].reshape(n, cells, b, 4)
    return probs, confs, coords


def build_targets(layout: GridLayout, boxes: list[torch.Tensor], labels: list[torch.Tensor],
                  ignore: list[torch.Tensor] | None = None):
    """Per-cell targets of a batch: obj (N, cells) bool, box (N, cells, 4) normalised [cx, cy, w, h],
    cls (N, cells) long, ignored (N, cells) bool (cell centre inside an ignore region, no object)."""
    n, cells = len(boxes), layout.cells
    obj = torch.zeros(n, cells, dtype=torch.bool)
    box = torch.zeros(n, cells, 4)
    cls = torch.zeros(n, cells, dtype=torch.long)
    area = torch.zeros(n, cells)
    for i, (bx, lb) in enumerate(zip(boxes, labels)):
        for (x, y, w, h), c in zip(bx.tolist(), lb.tolist()):
            cx, cy = x + w / 2, y + h / 2
            col = min(max(int(cx * layout.cols), 0), layout.cols - 1)
            row = min(max(int(cy * layout.rows), 0), layout.rows - 1)
            k = row * layout.cols + col
            if obj[i, k] and area[i, k] >= w * h:
                continue
            obj[i, k], area[i, k], cls[i, k] = True, w * h, int(c)
            box[i, k] = torch.tensor([cx, cy, w, h])
    ignored = torch.zeros(n, cells, dtype=torch.bool)
    if ignore is not None:
        rows = (torch.arange(layout.rows, dtype=torch.float32) + 0.5) / layout.rows
        cols = (torch.arange(layout.cols, dtype=torch.float32) + 0.5) / layout.cols
        cy, cx = torch.meshgrid(rows, cols, indexing="ij")
        cx, cy = cx.reshape(-1), cy.reshape(-1)
        for i, regions in enumerate(ignore):
            for x, y, w, h in regions.tolist():
                ignored[i] |= (cx >= x) & (cx <= x + w) & (cy >= y) & (cy <= y + h)
        ignored &= ~obj
    return obj, box, cls, ignored


def _iou_cxcywh(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of [..., 4] centre-size boxes (broadcast)."""
    ax0, ay0, ax1, ay1 = a[..., 0] - a[..., 2] / 2, a[..., 1] - a[..., 3] / 2, a[..., 0] + a[..., 2] / 2, \
        a[..., 1] + a[..., 3] / 2
    bx0, by0, bx1, by1 = b[..., 0] - b[..., 2] / 2, b[..., 1] - b[..., 3] / 2, b[..., 0] + b[..., 2] / 2, \
        b[..., 1] + b[..., 3] / 2
    iw = (torch.minimum(ax1, bx1) - torch.maximum(ax0, bx0)).clamp(min=0)
    ih = (torch.minimum(ay1, by1) - torch.maximum(ay0, by0)).clamp(min=0)
    inter = iw * ih
    union = a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter
    return torch.where(union > 0, inter / union.clamp(min=1e-12), torch.zeros_like(inter))


def yolo_loss(output: torch.Tensor, layout: GridLayout, boxes: list[torch.Tensor], labels: list[torch.Tensor],
              ignore: list[torch.Tensor] | None = None, cfg: YoloLossConfig = YoloLossConfig()) -> dict:
    """The loss of one batch (module docstring): {"loss", "coord", "obj", "noobj", "cls", "objects"}."""
    out = output.float()
    n = out.shape[0]
    probs, confs, coords = split_output(out, layout)
    obj, tbox, tcls, ignored = (t.to(out.device) for t in build_targets(layout, boxes, labels, ignore))
    k = torch.arange(layout.cells, device=out.device)
    col = (k % layout.cols).float()[None, :, None]
    row = (k // layout.cols).float()[None, :, None]
    # predicted boxes in image fractions (the decode's reading: centre offset in the cell, squared sqrt-size)
    pred = torch.stack([(coords[..., 0] + col) / layout.cols, (coords[..., 1] + row) / layout.rows,
                        coords[..., 2].clamp(min=0) ** 2, coords[..., 3].clamp(min=0) ** 2], -1)
    with torch.no_grad():
        iou = _iou_cxcywh(pred, tbox[:, :, None, :])  # (N, cells, boxes)
        target_coords = torch.stack([tbox[..., 0] * layout.cols - col[..., 0], tbox[..., 1] * layout.rows - row[..., 0],
                                     tbox[..., 2].sqrt(), tbox[..., 3].sqrt()], -1)  # (N, cells, 4)
        rmse = ((coords - target_coords[:, :, None, :]) ** 2).sum(-1)
        best_iou, by_iou = iou.max(-1)
        responsible = torch.where(best_iou > 0, by_iou, rmse.argmin(-1))
        resp = torch.nn.functional.one_hot(responsible, layout.boxes).bool() & obj[..., None]  # (N, cells, boxes)
    coord = ((coords - target_coords[:, :, None, :]) ** 2).sum(-1)[resp].sum()
    obj_term = ((confs - iou) ** 2)[resp].sum()
    noobj = (confs ** 2)[~resp & ~ignored[..., None]].sum()
    onehot = torch.nn.functional.one_hot(tcls, layout.classes).float()
    cls = ((probs - onehot) ** 2).sum(-1)[obj].sum()
    total = (cfg.coord * coord + cfg.obj * obj_term + cfg.noobj * noobj + cfg.cls * cls) / max(n, 1)
    return {"loss": total, "coord": coord / max(n, 1), "obj": obj_term / max(n, 1), "noobj": noobj / max(n, 1),
            "cls": cls / max(n, 1), "objects": int(obj.sum())}
