"""RUN_DIR/curves.png: a run's training curves from its metrics.csv, to look at rather than read.

Left: the training losses (per logged step, faint, and a running mean) and the validation loss (per epoch).
Right: training and validation accuracy per head. Rewritten at every epoch end, like metrics.csv.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

SMOOTH = 25  # logged steps in the running mean of the training curves
HEAD_COLOURS = {"vo": "C0", "lo": "C1"}


def _read(metrics: Path) -> dict[str, list[tuple[int, float]]]:
    series: dict[str, list[tuple[int, float]]] = {}
    with open(metrics, newline="") as fh:
        for row in csv.DictReader(fh):
            try:
                step = int(float(row.get("step") or "nan"))
            except ValueError:
                continue
            for key, text in row.items():
                if key in ("epoch", "step") or not text:
                    continue
                try:
                    v = float(text)
                except ValueError:
                    continue
                if math.isfinite(v):
                    series.setdefault(key, []).append((step, v))
    return series


def _running_mean(v: np.ndarray, n: int) -> np.ndarray:
    if len(v) < 2:
        return v
    n = max(1, min(n, len(v)))
    c = np.cumsum(np.insert(v, 0, 0.0))
    out = (c[n:] - c[:-n]) / n
    return np.concatenate([np.cumsum(v[:n - 1]) / np.arange(1, n), out])


def plot_curves(metrics: str | Path, out: str | Path, title: str = "") -> Path | None:
    """Plot ``metrics`` (a run's metrics.csv) to ``out``; None when it holds nothing to plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = _read(Path(metrics))
    losses = [k for k in ("train/loss", "train/loss_vo", "train/loss_lo", "train/loss_aux") if k in series]
    accs = [k for k in sorted(series) if "/acc_" in k]
    if not losses and not accs and "val/loss" not in series:
        return None
    fig, (ax_l, ax_a) = plt.subplots(1, 2, figsize=(11, 4))
    for i, key in enumerate(losses):
        s, v = map(np.asarray, zip(*series[key]))
        colour = f"C{i}"
        ax_l.plot(s, v, color=colour, alpha=0.2, lw=0.7)
        ax_l.plot(s, _running_mean(v, SMOOTH), color=colour, lw=1.5, label=key)
    if "val/loss" in series:
        s, v = map(np.asarray, zip(*series["val/loss"]))
        ax_l.plot(s, v, "o-", color="k", lw=1.5, label="val/loss")
    ax_l.set(xlabel="step", ylabel="loss", title="losses")
    for key in accs:  # one colour per head: training a line, validation dots
        s, v = map(np.asarray, zip(*series[key]))
        colour = HEAD_COLOURS.get(key.rsplit("_", 1)[-1], "C7")
        if key.startswith("val/"):
            ax_a.plot(s, v, "o-", color=colour, lw=1.5, label=key)
        else:
            ax_a.plot(s, _running_mean(v, SMOOTH), color=colour, lw=1.0, alpha=0.6,
                      label=f"{key} (mean of {SMOOTH})")
    ax_a.set(xlabel="step", ylabel="accuracy", title="accuracy per head", ylim=(0, 1.02))
    for ax in (ax_l, ax_a):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(out)
    tmp = out.with_name(f".{out.stem}.tmp.png")
    try:
        fig.savefig(tmp, dpi=110)
        tmp.replace(out)  # a kill mid-write leaves the previous epoch's plot, not half a file
    finally:
        plt.close(fig)  # redrawn every epoch: a failing save must not pile up figures
        tmp.unlink(missing_ok=True)
    return out
