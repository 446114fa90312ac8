"""What TrailNet, and the turn the pilot would command from it, make of a video (your own trail footage).

OUT/predictions.csv: one row per frame used (frame number, time, both heads' probabilities, the raw turn angle of
redtail's steering formula, latency); written as it goes, so a long run that is stopped keeps its rows.
OUT/overlay.mp4: the frames with the probabilities as bars and the turn as an arrow (the flights' overlay).
OUT/timeline.png: the probabilities and the turn over time. OUT/summary.json: counts and means.
A frame whose prediction is unusable (NaN, a backend error) gets an empty turn, no arrow and a count: the pilot
would hover on it, and the run goes on. Times are the decoded frames' timestamps (variable-rate phone footage
included); a rerun into the same OUT first removes the four outputs of the run before.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np

from ..control.steering import SteeringConfig, turn_angle
from ..errors import BadInputError, TrailnavError
from ..images import SampledFrames, frame_time_s, open_video, video_info
from ..runs import write_json

COLUMNS = ("frame", "time_s", "vo_left", "vo_centre", "vo_right", "lo_left", "lo_centre", "lo_right", "turn_deg",
           "latency_ms")
OVERLAY_WIDTH = 640  # frames are drawn and encoded at this width (a 4K video would otherwise be slow to encode)


def _overlay_frame(rgb: np.ndarray) -> np.ndarray:
    import cv2

    h, w = rgb.shape[:2]
    if w <= OVERLAY_WIDTH:
        return rgb
    return cv2.resize(rgb, (OVERLAY_WIDTH, max(2, round(h * OVERLAY_WIDTH / w))), interpolation=cv2.INTER_AREA)


OUTPUTS = ("predictions.csv", "overlay.mp4", "timeline.png", "summary.json")
KIND = "predict-video"  # summary.json says who wrote it, so that a rerun knows what it may replace


def check_video_options(video, out, every: int = 1, max_frames: int | None = None) -> None:
    """Every one-line error ``predict_video`` could give about its arguments, before a network is loaded."""
    if every < 1:
        raise BadInputError(f"--every must be >= 1, got {every}")
    if max_frames is not None and max_frames < 1:
        raise BadInputError(f"--max-frames must be >= 1, got {max_frames}")
    if Path(out).exists() and not Path(out).is_dir():
        raise BadInputError(f"{out}: is a file; --out names a folder")
    _check_outputs_are_ours(Path(out))
    open_video(video).release()


def _check_outputs_are_ours(out: Path) -> None:
    """A rerun replaces an earlier predict-video's files; another command's (a training run's summary.json) never."""
    summary, csv_file = out / "summary.json", out / "predictions.csv"
    if summary.is_file():
        try:
            ours = json.loads(summary.read_text()).get("kind") == KIND
        except (OSError, ValueError, AttributeError):
            ours = False
        if not ours:
            raise BadInputError(f"{out}: holds a summary.json of another command; choose another --out")
    if csv_file.is_file():
        with open(csv_file, newline="") as fh:
            if next(csv.reader(fh), None) != list(COLUMNS):
                raise BadInputError(f"{out}: holds a predictions.csv of something else; choose another --out")


def _remove_outputs(out: Path) -> None:
    for name in OUTPUTS:
        (out / name).unlink(missing_ok=True)


def predict_video(backend, video, out, *, every: int = 1, max_frames: int | None = None,
                  steering: SteeringConfig = SteeringConfig(), overlay: bool = True, progress: bool = True) -> dict:
    """Run ``backend`` on every ``every``-th frame of ``video``; write OUT/ as the module says; return the summary
    (``files``: what this run wrote; an earlier run's outputs in OUT are removed first, never left to mislead)."""
    import cv2
    from tqdm.auto import tqdm

    from ..flight.video import OnboardVideo, draw_overlay

    check_video_options(video, out, every, max_frames)
    video, out = Path(video), Path(out)
    cap = open_video(video)
    fps, total = video_info(cap)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    _remove_outputs(out)
    frames = SampledFrames(cap, every, max_frames)
    writer = OnboardVideo(out / "overlay.mp4", fps=(fps or 30.0) / every) if overlay else None
    rows, unusable, latencies = [], 0, []
    t0 = time.perf_counter()
    bar = tqdm(total=frames.expected(total), desc=f"{video.name}", unit="frame", disable=not progress)
    try:
        with open(out / "predictions.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for index, bgr in frames:
                t = frame_time_s(cap, index, fps)
                rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                est, turn = None, float("nan")
                try:
                    est = backend.predict(rgb, "rgb8", t)
                    turn = turn_angle(est, steering)
                    latencies.append(est.latency_s * 1000.0)
                except (ValueError, TrailnavError):  # NaN probabilities or a backend error: the pilot hovers
                    unusable += 1
                usable = math.isfinite(turn)
                probs = est.raw if est is not None else (float("nan"),) * 6
                w.writerow([index, round(t, 4), *(round(float(p), 6) for p in probs),
                            round(math.degrees(turn), 3) if usable else "",
                            round(est.latency_s * 1000.0, 2) if est is not None else ""])
                fh.flush()
                rows.append((t, probs, turn))
                if writer is not None:
                    label = f"{t:7.2f} s  turn {math.degrees(turn):+5.1f} deg" if usable \
                        else f"{t:7.2f} s  no usable prediction: hover"
                    writer.add(draw_overlay(_overlay_frame(rgb), est if usable else None,
                                            turn_rad=turn if usable else None, text=label))
                bar.update(1)
    finally:
        bar.close()
        cap.release()
        if writer is not None:
            writer.close()
    if not rows:  # nothing to show: leave no empty outputs (and no folder this run made) behind
        _remove_outputs(out)
        if made and not any(out.iterdir()):
            out.rmdir()
        raise BadInputError(f"{video}: no frame could be decoded")
    lateral = getattr(backend, "outputs", 6) == 6
    summary = _summary(video, backend, rows, unusable, latencies, fps, every, total, frames.decoded,
                       time.perf_counter() - t0, lateral)
    short = frames.short_read(total)
    if short:
        summary["warning"] = short
    mirrored = ", mirror-averaged" if getattr(backend, "mirror", False) else ""
    _timeline(rows, out / "timeline.png", title=f"{video.name}: {backend.name}{mirrored}", lateral=lateral)
    summary["files"] = ["predictions.csv"] + (["overlay.mp4"] if overlay else []) + ["timeline.png", "summary.json"]
    write_json(out / "summary.json", summary)
    return summary


def _summary(video, backend, rows, unusable, latencies, fps, every, total, read, seconds, lateral) -> dict:
    good = [(p, turn) for _, p, turn in rows if math.isfinite(turn)]
    share = {"lo": None}  # a 3-output network has no lateral head: its (0, 1, 0) filler is not an answer
    for head, sl in (("vo", slice(0, 3)), ("lo", slice(3, 6)))[:2 if lateral else 1]:
        wins = [int(np.argmax(p[sl])) for p, _ in good]
        share[head] = {c: round(wins.count(i) / len(wins), 4) if wins else None
                       for i, c in enumerate(("left", "centre", "right"))}
    turns = np.degrees([turn for _, turn in good]) if good else np.array([])
    return {
        "kind": KIND, "video": str(video), "backend": backend.name,
        "mirror_average": bool(getattr(backend, "mirror", False)), "fps": round(fps, 3) if fps else None,
        "every": every,
        "frames_predicted": len(rows), "frames_unusable": unusable, "video_frames_read": read,
        "video_frames_said": total, "duration_s": round(rows[-1][0] - rows[0][0], 3),
        "winning_class_share": share,
        "turn_deg": {"mean": round(float(turns.mean()), 3) if turns.size else None,
                     "mean_abs": round(float(np.abs(turns).mean()), 3) if turns.size else None},
        "latency_ms_p50": round(float(np.median(latencies)), 2) if latencies else None,
        "seconds": round(seconds, 2),
    }


def _timeline(rows, path: Path, title: str, lateral: bool = True) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r[0] for r in rows])
    p = np.array([r[1] for r in rows], dtype=float)
    turn = np.degrees(np.array([r[2] for r in rows], dtype=float))
    fig, axes = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
    colours = ("tab:blue", "0.5", "tab:orange")
    if not lateral:
        axes[1].set_title("lateral offset (lo): this network has no lateral head")
    for ax, head, off in ((axes[0], "orientation (vo)", 0), (axes[1], "lateral offset (lo)", 3))[:2 if lateral else 1]:
        for i, (c, name) in enumerate(zip(colours, ("left", "centre", "right"))):
            ax.plot(t, p[:, off + i], color=c, lw=1.0, label=name, marker="o" if len(t) == 1 else None)
        ax.set(ylabel="probability", ylim=(-0.02, 1.02), title=head)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right", ncol=3)
    axes[2].plot(t, turn, color="k", lw=1.0, marker="o" if len(t) == 1 else None)  # one frame: a point
    axes[2].axhline(0, color="0.6", lw=0.8)
    axes[2].set(xlabel="time (s)", ylabel="deg, + = left", title="raw turn angle (redtail's steering formula)")
    axes[2].grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def read_predictions(path) -> list[dict]:
    """OUT/predictions.csv back as dicts of floats (empty fields: NaN)."""
    with open(path, newline="") as fh:
        return [{k: float(v) if v != "" else float("nan") for k, v in r.items()} for r in csv.DictReader(fh)]

