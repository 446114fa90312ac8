"""What the visual odometry makes of a video (your own trail footage): ``trailnav odometry-video``.

A video has no vehicle poses, so there is no metric scale: the trajectory is in the odometry's own units and the
depth is drawn relative to each frame's median depth (green at the median, red nearer, blue at twice it and
beyond). On the drone the scale comes from the vehicle's odometry (``perception.scale``).

OUT/trajectory.csv: one row per frame used (frame, time, status, camera position x y z in odometry units,
epoch, tracked points, compute ms); a new epoch starts at each re-initialisation (its frame differs).
OUT/depth.mp4: the frames with the tracked points coloured by relative depth. OUT/trajectory.png: the trajectory
seen from above (x right, z forward of the first keyframe), one colour per epoch. OUT/summary.json: counts.
The camera's intrinsics come from its horizontal field of view (``hfov_deg``; a phone's main camera is about 65
deg, a GoPro's linear mode about 85 deg); lens distortion is not removed.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import numpy as np

from ..errors import BadInputError
from ..images import SampledFrames, frame_time_s, open_video, video_info
from ..runs import write_json

COLUMNS = ("frame", "time_s", "status", "x", "y", "z", "epoch", "points", "ms")


def odometry_video(video, out, *, hfov_deg: float = 65.0, every: int = 1, max_frames: int | None = None,
                   overlay: bool = True, progress: bool = True) -> dict:
    import cv2
    from tqdm.auto import tqdm

    from ..flight.video import OnboardVideo, draw_depth, draw_overlay
    from ..perception.odometry import VisualOdometry, pinhole_K

    if every < 1 or (max_frames is not None and max_frames < 1):
        raise BadInputError("--every and --max-frames must be >= 1")
    pinhole_K(2, 2, hfov_deg)  # a bad field of view is refused before the video is opened
    video, out = Path(video), Path(out)
    cap = open_video(video)
    fps, total = video_info(cap)
    out.mkdir(parents=True, exist_ok=True)
    frames = SampledFrames(cap, every, max_frames)
    writer = OnboardVideo(out / "depth.mp4", fps=(fps or 30.0) / every) if overlay else None
    vo = VisualOdometry()
    rows, ms, K = [], [], None
    t0 = time.perf_counter()
    bar = tqdm(total=frames.expected(total), desc=video.name, unit="frame", disable=not progress)
    try:
        with open(out / "trajectory.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for index, bgr in frames:
                if K is None:
                    K = pinhole_K(bgr.shape[1], bgr.shape[0], hfov_deg)
                t = frame_time_s(cap, index, fps)
                c0 = time.perf_counter()
                r = vo.process(t, bgr, K, "bgr8")
                ms.append((time.perf_counter() - c0) * 1e3)
                pos = r.position if r.ok else (math.nan,) * 3
                w.writerow([index, round(t, 4), r.status, *(round(float(v), 5) for v in pos), r.epoch,
                            len(r.points_cam), round(ms[-1], 2)])
                rows.append((t, r.status, np.asarray(pos, float), r.epoch))
                if writer is not None:
                    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                    if r.ok and len(r.points_cam):
                        z = r.points_cam[:, 2]
                        rgb = draw_depth(rgb, r.pixels, 6.0 * z / np.median(z))  # the median at mid-scale
                    writer.add(draw_overlay(rgb, None, text=f"{t:7.2f} s  {r.status}"))
                bar.update(1)
    finally:
        bar.close()
        cap.release()
        if writer is not None:
            writer.close()
    if not rows:
        raise BadInputError(f"{video}: no frame could be decoded")
    tracked = sum(s == "tracking" for _, s, _, _ in rows)
    summary = {"video": str(video), "frames": len(rows), "tracking_pct": round(100.0 * tracked / len(rows), 1),
               "reinits": max(vo.reinits, 0), "keyframes": vo.keyframes, "hfov_deg": hfov_deg,
               "ms_p50": round(float(np.median(ms)), 2), "seconds": round(time.perf_counter() - t0, 2),
               "scale": "none (a video has no vehicle poses: odometry units)",
               "files": ["trajectory.csv"] + (["depth.mp4"] if overlay else []) + ["trajectory.png", "summary.json"]}
    _plot(rows, out / "trajectory.png", f"{video.name}: visual odometry, {summary['tracking_pct']} % tracked")
    write_json(out / "summary.json", summary)
    return summary


def _plot(rows, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    for epoch in sorted({e for *_, e in rows}):
        p = np.array([pos for _, s, pos, e in rows if e == epoch and s == "tracking"])
        if len(p):
            ax.plot(p[:, 0], p[:, 2], lw=1.2, label=f"epoch {epoch}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (right, odometry units)")
    ax.set_ylabel("z (forward, odometry units)")
    ax.set_title(title, fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
