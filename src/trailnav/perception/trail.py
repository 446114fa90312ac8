"""TrailNet's perception step: a camera frame in, a TrailEstimate out, with redtail's exact preprocessing.

redtail's caffe_ros node (``tensor_net.cpp`` ``preprocessImage``, redtail-spec section 4.2) does, in order:
accept rgb8 / bgr8 / bgra8 only; convert to BGR; convert to float32 (values stay 0..255); ``cv::resize`` the
whole frame to 320x180 with INTER_CUBIC (a = -0.75, replicated border, no antialias, may overshoot 0..255);
HWC -> CHW. The network then applies x/256 - 0.5 itself.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..messages import CameraFrame, TrailEstimate
from .frames import network_input

NET_W, NET_H = 320, 180


def preprocess(image: np.ndarray, encoding: str = "rgb8") -> np.ndarray:
    """A uint8 HxWx3 (HxWx4 for bgra8) frame of any size -> float32 (3, 180, 320), BGR, 0..255 (plus overshoot)."""
    return network_input(image, encoding, (NET_W, NET_H), "bgr")


def preprocess_batch(images, encoding: str = "rgb8") -> np.ndarray:
    """Several frames -> float32 (N, 3, 180, 320)."""
    return np.stack([preprocess(im, encoding) for im in images])


def estimate_from_probabilities(probs, t: float = 0.0, *, frame_t: float | None = None,
                                latency_s: float = 0.0) -> TrailEstimate:
    """redtail's 3- or 6-vector of probabilities -> the typed TrailEstimate."""
    return TrailEstimate.from_raw(t, probs, frame_t=frame_t, latency_s=latency_s)


class TrailPerception:
    """The trail module: camera frames in, TrailEstimate messages out. It owns the preprocessing; the backend
    (``trailnav.deploy.backends``) only runs the network: ``infer`` takes preprocessed (N, 3, 180, 320) float32
    frames and returns (N, 3 or 6) probabilities."""

    def __init__(self, backend):
        self.backend = backend

    def estimate(self, image: np.ndarray, encoding: str = "rgb8", t: float = 0.0) -> TrailEstimate:
        """One raw frame -> its TrailEstimate stamped ``t``; ``latency_s`` covers preprocessing and inference."""
        start = time.perf_counter()
        probs = self.backend.infer(preprocess(image, encoding)[None])[0]
        return estimate_from_probabilities(probs, t, latency_s=time.perf_counter() - start)

    def __call__(self, frame: CameraFrame, t: float | None = None) -> TrailEstimate:
        est = self.estimate(frame.image, frame.encoding, frame.t if t is None else t)
        return dataclasses.replace(est, frame_t=frame.t)
