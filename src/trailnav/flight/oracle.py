"""A ground-truth stand-in for TrailNet: soft head probabilities computed from the true yaw error and lateral
offset, as an ideal network would output them.

Used as the upper bound in experiments ("perfect perception") and to test the closed loop without rendering
or a trained model. Each head is a soft assignment to three class centres (Gaussian weights): view orientation
centres at +-``yaw_class_deg`` (the IDSIA rig's 30 degrees), lateral centres at +-``lateral_class_m`` (the
lateral rig's 0.5 m bar spacing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..messages import TrailEstimate


@dataclass(frozen=True)
class OracleConfig:
    yaw_class_deg: float = 30.0
    yaw_sigma_deg: float = 15.0
    lateral_class_m: float = 0.5
    lateral_sigma_m: float = 0.3
    lateral: bool = True  # False: an orientation-only (3-class) oracle


def _soft3(x: float, centre: float, sigma: float) -> tuple[float, float, float]:
    """Weights of (left, centre, right) class centres (+centre, 0, -centre) for value x; they sum to 1."""
    c = np.array([centre, 0.0, -centre])
    w = np.exp(-0.5 * ((x - c) / sigma) ** 2) + 1e-9
    w /= w.sum()
    return tuple(float(v) for v in w)


def oracle_estimate(t: float, yaw_error: float, lateral_offset: float,
                    cfg: OracleConfig = OracleConfig()) -> TrailEstimate:
    """yaw_error > 0 (aimed left of the trail) -> vo 'left' (turn right); lateral > 0 (left of centre) -> lo 'left'."""
    vo = _soft3(math.degrees(yaw_error), cfg.yaw_class_deg, cfg.yaw_sigma_deg)
    if not cfg.lateral:
        return TrailEstimate(t=t, vo=vo, has_lateral=False, frame_t=t)
    lo = _soft3(lateral_offset, cfg.lateral_class_m, cfg.lateral_sigma_m)
    return TrailEstimate(t=t, vo=vo, lo=lo, has_lateral=True, frame_t=t)
