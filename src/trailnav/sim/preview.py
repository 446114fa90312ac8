"""A one-image preview of a world: camera frames along the trail beside a top-down map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import BadInputError
from ..runs import check_output_file
from .camera import CameraConfig, camera_rotation
from .world import World, WorldConfig, generate_world

MAX_PREVIEW_FRAMES = 48
MAP_COLOURS = {"tree": "#3b2a1a", "undergrowth": "#4f8a3a", "rock": "#888888", "branch": "#8a6a4a",
               "obstacle": "#d0208a", "person": "#e02020", "animal": "#f08a10", "vehicle": "#2060e0"}


def _map_image(world: World, marks: list[tuple[np.ndarray, float]], size_px: int) -> np.ndarray:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
    ax = fig.add_axes([0.08, 0.06, 0.9, 0.9])
    for cls in ("undergrowth", "branch", "rock", "tree", "obstacle", "person", "animal", "vehicle"):
        objs = world.objects_of(cls)
        if not objs:
            continue
        xy = np.array([o.position[:2] for o in objs])
        size = np.array([max(o.radius, 0.1) for o in objs])
        big = cls in ("obstacle", "person", "animal", "vehicle")
        marker = 30.0 if big else (4.0 + 40.0 * size if cls == "tree" else 6.0 * size)
        ax.scatter(xy[:, 0], xy[:, 1], s=marker, c=MAP_COLOURS[cls],
                   alpha=1.0 if big else 0.6, linewidths=0, label=cls if big or cls == "tree" else None, zorder=3 if big else 2)
    p = world.trail.points
    ax.plot(p[:, 0], p[:, 1], color="#c8a070", lw=2.5, zorder=1, label="trail")
    ax.plot(p[:1, 0], p[:1, 1], "o", color="k", ms=4, zorder=4)
    for k, (pos, yaw) in enumerate(marks):
        ax.annotate("", xy=(pos[0] + 4 * math.cos(yaw), pos[1] + 4 * math.sin(yaw)), xytext=(pos[0], pos[1]),
                    arrowprops=dict(arrowstyle="->", color="k", lw=1.2), zorder=5)
        ax.text(pos[0], pos[1], str(k + 1), fontsize=8, zorder=6, color="k",
                bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8))
    ax.set_aspect("equal")
    ax.set_title(f"seed {world.seed}: {world.config.trail_kind} trail, {world.trail.length:.0f} m, "
                 f"{len(world.objects)} objects", fontsize=8)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, loc="best", markerscale=0.8)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img


def preview_image(seed: int, config: WorldConfig | None = None, frames: int = 6, size: tuple[int, int] = (320, 180)) -> np.ndarray:
    """RGB uint8 image: ``frames`` views along the trail (2 columns) and the top-down map."""
    if not 1 <= frames <= MAX_PREVIEW_FRAMES:  # the grid is 2 columns wide: 1000 frames would be 90,000 px tall
        raise BadInputError(f"--frames must be 1-{MAX_PREVIEW_FRAMES}, got {frames}")
    from .render import WorldRenderer

    world = generate_world(seed, config)
    cam = CameraConfig(width=size[0], height=size[1])
    r = WorldRenderer(world, cam)
    marks, shots = [], []
    for k in range(frames):
        s = (k + 0.5) / frames * max(world.trail.length - 10.0, 1.0)
        p, yaw = world.trail.pose_at(s)
        pos = p + np.array([0, 0, 1.5])
        shots.append(r.render(pos, camera_rotation(yaw, math.radians(10)))["rgb"])
        marks.append((pos, yaw))
    r.close()
    cols = 2
    rows = int(math.ceil(frames / cols))
    grid = np.full((rows * size[1], cols * size[0], 3), 255, np.uint8)
    for k, img in enumerate(shots):
        rr, cc = divmod(k, cols)
        grid[rr * size[1]:(rr + 1) * size[1], cc * size[0]:(cc + 1) * size[0]] = img
    import cv2

    for k in range(frames):  # number the frames as on the map
        rr, cc = divmod(k, cols)
        cv2.putText(grid, str(k + 1), (cc * size[0] + 6, rr * size[1] + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (255, 255, 255), 2, cv2.LINE_AA)
    m = _map_image(world, marks, grid.shape[0])
    h = grid.shape[0]
    m = m[:h, :h]
    return np.concatenate([grid, m], axis=1)


def write_preview(seed: int, out: str | Path, config: WorldConfig | None = None, frames: int = 6,
                  size: tuple[int, int] = (320, 180)) -> Path:
    from PIL import Image

    out = check_output_file(out, (".png", ".jpg", ".jpeg"))  # before rendering
    img = preview_image(seed, config, frames, size)
    Image.fromarray(img).save(out, optimize=True)
    return out
