"""Post-hoc temperature scaling per head (Guo et al. 2017), folded into the head's weights.

The paper tames over-confidence in the loss (label smoothing + entropy reward). When a trained model is still
more (or less) confident than it is accurate on data it never trained on, one temperature per head, fitted
on a separate calibration set (never the evaluation set), rescales its logits. Dividing the head's weight and
bias by T changes no prediction (argmax is unchanged), only the probabilities, and adds no layer.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .loss import HEAD_SLICES, IGNORE


def fit_temperature(probs: np.ndarray, labels: np.ndarray) -> float:
    """The T minimising the NLL of softmax(log(probs) / T) (probs: (N, 3) of one head). ``labels``: class
    indices (rows labelled IGNORE are skipped), or an (N, 3) array of another model's probabilities to match
    (cross-entropy to soft targets, i.e. the KL divergence up to a constant)."""
    labels = np.asarray(labels)
    soft = labels.ndim == 2
    keep = np.ones(len(labels), bool) if soft else labels != IGNORE
    z = torch.log(torch.as_tensor(probs[keep], dtype=torch.float64).clamp_min(1e-12))
    y = torch.as_tensor(labels[keep], dtype=torch.float64 if soft else torch.long)
    if len(y) == 0:
        raise ValueError("no labelled rows to fit a temperature on")
    log_t = torch.zeros((), dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([log_t], lr=0.5, max_iter=100)

    def closure():
        opt.zero_grad()
        loss = nn.functional.cross_entropy(z / log_t.exp(), y)
        loss.backward()
        return loss
    opt.step(closure)
    return float(log_t.detach().exp().clamp(0.05, 20.0))


@torch.no_grad()
def apply_temperature(model: nn.Module, temperatures: dict[str, float]) -> nn.Module:
    """Divide ``head_vo`` / ``head_lo`` weight and bias by their temperature (in place); returns the model."""
    for head, t in temperatures.items():
        layer = getattr(model, f"head_{head}")
        for p in layer.parameters():
            p.div_(float(t))
    return model


def mean_confidence(probs: np.ndarray, t: float = 1.0) -> float:
    """Mean winning-class probability of softmax(log(probs) / t)."""
    z = np.log(np.clip(np.asarray(probs, dtype=np.float64), 1e-12, None))
    e = np.exp((z - z.max(1, keepdims=True)) / t)
    return float((e.max(1) / e.sum(1)).mean())


def temperature_for_mean_confidence(probs: np.ndarray, target: float) -> float:
    """The T at which softmax(log(probs) / T) has mean winning-class probability ``target`` (bisection).

    The paper wants a deliberately soft network (winning probability well below 0.9-0.99, so turns start
    early); this picks the softening on a calibration set instead of retraining with a larger entropy reward.
    """
    k = np.asarray(probs).shape[1]
    if not 1.0 / k < target < 1.0:
        raise ValueError(f"target mean confidence must be in (1/{k}, 1)")

    lo, hi = 0.05, 50.0
    for _ in range(80):
        mid = (lo * hi) ** 0.5
        if mean_confidence(probs, mid) > target:
            lo = mid
        else:
            hi = mid
    return float((lo * hi) ** 0.5)


def calibrate_weights(weights, data, out, *, target_confidence: float | None = None, dtype: str = "float16",
                      workers: int = 2, progress: bool = False, mirror_average: bool | None = None) -> dict:
    """Fit one temperature per head present in ``data`` (a calibration set, never the evaluation set), fold
    it into a copy of ``weights`` and write it to ``out``; returns {"temperatures", "before", "after"} where
    before/after are each head's mean winning-class probability on the calibration set.

    Without ``target_confidence`` the temperature minimises the NLL (honest probabilities); with it, the
    temperature gives that mean winning probability (the paper's deliberately soft network, e.g. 0.8).
    The temperatures are fitted on the bare network; ``mirror_average`` sets the written file's test-time mirror
    averaging flag (None keeps what ``weights`` says)."""
    from ..deploy.weights import load_weights, save_weights
    from . import datasets as D
    from .evaluate import predict

    model, meta = load_weights(weights)
    samples = D.scan_many([str(d) for d in data])
    probs, vo, lo, _ = predict(model, samples, workers=workers, progress=progress)
    temps, before, after = {}, {}, {}
    for head, labels in (("vo", vo), ("lo", lo)):
        if not (labels != IGNORE).any() or (head == "lo" and getattr(model, "outputs", 6) < 6):
            continue
        p = probs[:, HEAD_SLICES[head]][labels != IGNORE]
        t = (temperature_for_mean_confidence(p, target_confidence) if target_confidence
             else fit_temperature(p, labels[labels != IGNORE]))
        temps[head] = round(t, 4)
        before[head] = round(mean_confidence(p), 4)
        after[head] = round(mean_confidence(p, t), 4)
    if not temps:
        raise ValueError(f"{', '.join(map(str, data))}: no labels for this model's heads")
    apply_temperature(model, temps)
    prov = dict(meta.get("provenance") or {})
    prov["temperature"] = {"values": temps, "calibration_data": [str(d) for d in data],
                           "fit": f"mean winning probability {target_confidence}" if target_confidence else "NLL",
                           "mean_max_prob_before": before, "mean_max_prob_after": after}
    inference = dict(meta.get("inference") or {})
    if mirror_average is not None:
        inference["mirror_average"] = bool(mirror_average)
    extra = {"inference": inference} if inference else {}
    save_weights(out, model, meta["arch"], provenance=prov, dtype=dtype, **extra)
    return {"temperatures": temps, "before": before, "after": after, "out": str(out)}
