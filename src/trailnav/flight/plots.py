"""Top-down plots of flights over the trail map (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def trail_edges(points_xy: np.ndarray, width) -> tuple[np.ndarray, np.ndarray]:
    """Left and right trail edges: the centre line offset by half the width along its normals."""
    p = np.asarray(points_xy, dtype=np.float64)[:, :2]
    d = np.gradient(p, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1)  # left of the direction of travel
    half = np.broadcast_to(np.asarray(width, dtype=np.float64) / 2.0, (len(p),))[:, None]
    return p + half * normal, p - half * normal


def _draw_trail(ax, points_xy, width, trees=None) -> None:
    p = np.asarray(points_xy)[:, :2]
    left, right = trail_edges(p, width)
    ax.fill(np.concatenate([left[:, 0], right[::-1, 0]]), np.concatenate([left[:, 1], right[::-1, 1]]),
            color="#d9c39a", alpha=0.8, lw=0, label="trail")
    ax.plot(p[:, 0], p[:, 1], "--", color="#8a6d3b", lw=0.6, label="centre line")
    if trees is not None and len(trees):
        t = np.asarray(trees, dtype=np.float64)
        ax.scatter(t[:, 0], t[:, 1], s=np.clip(t[:, 2] if t.shape[1] > 2 else 0.2, 0.05, 1.0) * 30,
                   color="#2f6b2f", alpha=0.6, lw=0, label="trees")


def plot_top_down(path, points_xy, width, arrays: dict, *, title: str = "", trees=None,
                  overrides: list | None = None) -> Path:
    """The flown path over the trail map, autonomous parts in blue and overridden parts in red."""
    path = Path(path)
    p = np.asarray(points_xy)[:, :2]
    span = np.ptp(p, axis=0)
    aspect = float(np.clip((span[1] + 4) / (span[0] + 4), 0.3, 3.0))
    fig, ax = plt.subplots(figsize=(10, max(3.0, min(10 * aspect, 14))))
    _draw_trail(ax, p, width, trees)
    x, y, ov = arrays["x"], arrays["y"], arrays["overriding"] > 0.5
    ax.plot(x, y, color="#1f5fbf", lw=1.4, label="flown (autonomous)")
    if ov.any():
        ax.plot(np.where(ov, x, np.nan), np.where(ov, y, np.nan), color="#d62728", lw=2.2,
                label="flown (safety pilot)")
    if len(x):
        ax.plot(x[0], y[0], "o", color="green", label="start")
        ax.plot(x[-1], y[-1], "s", color="black", label="end")
    ax.set_aspect("equal")
    pad = 3.0
    ax.set_xlim(min(p[:, 0].min(), x.min() if len(x) else 0) - pad, max(p[:, 0].max(), x.max() if len(x) else 0) + pad)
    ax.set_ylim(min(p[:, 1].min(), y.min() if len(y) else 0) - pad, max(p[:, 1].max(), y.max() if len(y) else 0) + pad)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_disturbance(path, runs: list[dict], *, trail_width: float, marks: list[tuple[float, str]],
                     title: str = "") -> Path:
    """The paper's Fig. 7: top-down trajectories (along-trail distance vs lateral offset), one panel per net.

    ``runs``: [{"label", "s": array, "lateral": array, "role"}]; ``marks``: (s, "left"|"right") of each
    disturbance. ``role`` (default "network"): "reference" (ground truth) panels are drawn grey and "ablation"
    ones orange, so that only the networks compared stand out in blue.
    """
    path = Path(path)
    fig, axes = plt.subplots(len(runs), 1, figsize=(11, 1.9 * len(runs) + 0.6), sharex=True, squeeze=False)
    for ax, run in zip(axes[:, 0], runs):
        ax.axhspan(-trail_width / 2, trail_width / 2, color="#d9c39a", alpha=0.7, lw=0)
        ax.axhline(0, color="#8a6d3b", ls="--", lw=0.6)
        colour = {"reference": "#7f7f7f", "ablation": "#e07b00"}.get(run.get("role", "network"), "#1f5fbf")
        ax.plot(run["s"], run["lateral"], color=colour, lw=1.5)
        for s, side in marks:
            ax.annotate("", xy=(s, 1.0 if side == "left" else -1.0), xytext=(s, 0.0),
                        arrowprops={"arrowstyle": "->", "color": "#d62728"})
        ax.set_ylabel("lateral (m)")
        ax.set_title(run["label"], fontsize=9, loc="left")
        lim = max(2.0, float(np.nanmax(np.abs(run["lateral"]))) + 0.3 if len(run["lateral"]) else 2.0)
        ax.set_ylim(-lim, lim)
    axes[-1, 0].set_xlabel("distance along the trail (m); arrows: 2 s rotation injected (direction of turn)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
