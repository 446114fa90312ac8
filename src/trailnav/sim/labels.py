"""Ground truth per frame: orientation to the trail, lateral offset, nearest trail point, nearest obstacle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .trail import wrap_angle
from .world import World


@dataclass(frozen=True)
class FrameLabels:
    yaw_error: float  # camera yaw minus trail tangent yaw, (-pi, pi]; > 0 = camera aimed LEFT of the trail (CCW)
    lateral_offset: float  # metres; > 0 = camera LEFT of the centre line (looking along the trail)
    nearest_point: np.ndarray  # (3,) ENU centreline point nearest the camera
    obstacle_distance: float  # metres from the camera to the nearest obstacle surface (inf if none)
    s: float = 0.0  # arc length of the nearest trail point
    trail_width: float = 0.0


class _ObstacleIndex:
    """Nearest-obstacle queries: trees are trunks (horizontal distance to the trunk's axis at the query's height;
    they lean), the rest spheres."""

    def __init__(self, world: World):
        from scipy.spatial import cKDTree

        obs, self.axis, self.drift = world.obstacle_axes()
        self.pos = np.array([o.position for o in obs]).reshape(-1, 3)
        self.radius = np.array([o.radius for o in obs])
        self.is_trunk = np.array([o.cls == "tree" for o in obs], dtype=bool)
        self.tree = cKDTree(self.pos[:, :2]) if len(obs) else None

    def distance(self, p: np.ndarray) -> float:
        if self.tree is None:
            return float("inf")
        # every base point within 2 m of the nearest one: a leaning or thicker trunk a little further off may be nearer
        d0, _ = self.tree.query(p[:2])
        idx = np.asarray(self.tree.query_ball_point(p[:2], d0 + 2.0), dtype=int)
        at = self.axis[idx, :2] + self.drift[idx] * (p[2] - self.axis[idx, 2:3])
        d_h = np.linalg.norm(at - p[:2], axis=1)
        d_3 = np.linalg.norm(self.pos[idx] - p, axis=1)
        d = np.where(self.is_trunk[idx], d_h, d_3) - self.radius[idx]
        return float(max(d.min(), 0.0))


def _index(world: World) -> _ObstacleIndex:
    idx = getattr(world, "_obstacle_index", None)
    if idx is None:
        idx = _ObstacleIndex(world)
        world._obstacle_index = idx
    return idx


def ground_truth(world: World, cam_position, cam_yaw: float) -> FrameLabels:
    p = np.asarray(cam_position, dtype=float).reshape(3)
    tp = world.trail.nearest(p[:2])
    return FrameLabels(
        yaw_error=float(wrap_angle(cam_yaw - tp.tangent_yaw)),
        lateral_offset=tp.lateral_offset,
        nearest_point=tp.point,
        obstacle_distance=_index(world).distance(p),
        s=tp.s,
        trail_width=tp.width,
    )


def object_boxes(seg_object: np.ndarray, seg_class: np.ndarray, min_pixels: int = 20) -> list[dict]:
    """Image boxes of the separately segmented objects (people, animals, vehicles, obstacles) in a rendered
    frame: [{"object": id, "class": name, "x", "y", "w", "h" (pixels, top-left + size), "pixels"}]."""
    from .world import CLASSES

    boxes = []
    for oid in np.unique(seg_object):
        if oid <= 0:
            continue
        mask = seg_object == oid
        n = int(mask.sum())
        if n < min_pixels:
            continue
        ys, xs = np.nonzero(mask)
        cls = int(np.bincount(seg_class[mask]).argmax())
        boxes.append({"object": int(oid), "class": CLASSES[cls], "x": int(xs.min()), "y": int(ys.min()),
                      "w": int(xs.max() - xs.min() + 1), "h": int(ys.max() - ys.min() + 1), "pixels": n})
    return boxes
