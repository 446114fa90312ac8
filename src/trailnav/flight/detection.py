"""The object detector as a flight module: camera frames in, ``Detections`` out, at its own rate on the run's clock.

Which detector a flight runs (``FlightConfig.detector``, ``fly --detector``):

- ``"auto"`` (the default): the shipped detector (``models/detector.safetensors``, or the file env
  ``TRAILNAV_DETECTOR`` names) when there is one, else none; the summary says which. A ground-truth (oracle)
  flight that renders no camera (no video, no MCAP) runs none: it would render only for the detector;
- ``"none"``: no detector, so the pilot's object stop never fires;
- a path: that detector's weights (a ``trailnav train-detector`` run's ``model.safetensors``).

Like TrailNet, each detection is delivered after its compute time (``flight.compute``; measured, or fixed with
``latency.detector_ms``), stamped with its frame's capture time, so the pilot reacts to what the drone saw when
the detector took the frame, not to the present. The detector runs in a worker thread of its own while the
physics, the render and TrailNet go on.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import BadInputError
from ..messages import CameraFrame, Detections
from ..perception.detect import check_class_thresholds

DETECTOR_OFF = ("none", "off")
# The detector's backend in a flight: openvino-bf16 runs bf16 where the CPU has it natively and f32 elsewhere,
# like TrailNet's default; one inference thread leaves the other core to TrailNet and the renderer.
DEFAULT_DETECTOR_BACKEND = "openvino-bf16"
DEFAULT_DETECTOR_THREADS = 1


def detector_path(spec: str | None) -> Path | None:
    """The weights a flight's ``detector`` setting names, or None for no detector (module docstring)."""
    if spec is None or str(spec).lower() in DETECTOR_OFF:
        return None
    if str(spec).lower() == "auto":
        from ..deploy.weights import SHIPPED_DETECTOR

        env = os.environ.get("TRAILNAV_DETECTOR")
        path = Path(env) if env else SHIPPED_DETECTOR
        if env and not path.is_file():
            raise BadInputError(f"TRAILNAV_DETECTOR={env}: no such detector file")
        return path if path.is_file() else None
    path = Path(spec)
    if not path.is_file():
        raise BadInputError(f"--detector {spec}: no such file (a detector's .safetensors, 'auto' or 'none')")
    return path


def make_detector(spec: str | None, backend_name: str = DEFAULT_DETECTOR_BACKEND,
                  threads: int | None = DEFAULT_DETECTOR_THREADS, calib: str | None = None
                  ) -> tuple[Callable[[CameraFrame], Detections] | None, dict]:
    """(frame -> (Detections, compute seconds), info for the summary), or (None, info) for none: the compute
    callable ``flight.compute.DelayedCompute`` takes. A file that is not an object detector is one line, before
    the flight starts."""
    path = detector_path(spec)
    if path is None:
        why = "switched off" if spec is not None and str(spec).lower() in DETECTOR_OFF else \
            "no shipped detector (models/detector.safetensors)"
        return None, {"detector": f"none ({why})"}
    from ..deploy.backends import create_backend

    backend = create_backend(backend_name, path, task="detect", threads=threads, calib=calib)
    perception = backend.detector()
    info = {"detector": str(path), "detector_backend": backend_name, "detector_threads": threads,
            "detector_arch": backend.arch}

    def detect(frame: CameraFrame) -> tuple[Detections, float]:
        c0 = time.perf_counter()
        det = perception(frame)
        return det, time.perf_counter() - c0

    return detect, info


def stop_threshold(path, given: float | None = None) -> float:
    """The probability a box needs to stop the drone: ``given`` when set, else the detector's own (its weights'
    "stop" metadata: chosen on validation flights for that detector), else redtail's 0.2."""
    from ..control.pilot import REDTAIL_STOP_MIN_PROB
    from ..deploy.weights import read_header

    if given is not None:
        return float(given)
    if path is None:
        return REDTAIL_STOP_MIN_PROB
    _, meta = read_header(path)
    return float((meta.get("stop") or {}).get("min_prob", REDTAIL_STOP_MIN_PROB))


def with_detector_thresholds(pilot_cfg, path):
    """``pilot_cfg`` with the stop thresholds of detector ``path`` where the config leaves them unset (as
    ``fly --connect`` runs it); unchanged without a detector."""
    if path is None:
        return pilot_cfg
    return dataclasses.replace(pilot_cfg, object_stop_min_prob=stop_threshold(path, pilot_cfg.object_stop_min_prob),
                               object_stop_class_min_prob=stop_class_thresholds(
                                   path, pilot_cfg.object_stop_class_min_prob))


def stop_class_thresholds(path, given: dict | None = None) -> dict | None:
    """Per-class stop thresholds (``{VOC name: probability}``): ``given`` when set, else the detector's own (its
    weights' "stop" metadata, "class_min_prob"), else None (one threshold for every class)."""
    from ..deploy.weights import read_header

    if given is not None:
        return check_class_thresholds(given)
    if path is None:
        return None
    _, meta = read_header(path)
    found = (meta.get("stop") or {}).get("class_min_prob")
    try:
        return check_class_thresholds(found) if found else None
    except BadInputError as e:
        raise BadInputError(f"{path}: its stop metadata: {e}") from None


def parse_class_thresholds(items: list[str]) -> dict:
    """``["dog=0.35", "horse=0.4"]`` (``--class-threshold``) -> ``{"dog": 0.35, "horse": 0.4}`` (checked)."""
    from ..config import parse_named_numbers

    return check_class_thresholds(parse_named_numbers(items, "--class-threshold", "dog=0.35"))


def detection_rows(det: Detections | None) -> np.ndarray:
    """A Detections message back as redtail's (N, 6) rows [label, prob, x, y, w, h] (for drawing)."""
    if det is None or not det.boxes:
        return np.zeros((0, 6), np.float32)
    return np.array([[b.label, b.prob, b.x, b.y, b.w, b.h] for b in det.boxes], np.float32)


def box_summary(det: Detections) -> list[dict]:
    """Each box as a small dict (name, prob, box height as a share of the frame) for events and logs."""
    h = max(det.image_height, 1)
    return [{"name": b.name, "prob": round(b.prob, 3), "height_fraction": round(b.h / h, 3)} for b in det.boxes]
