"""Inference latency of each backend: batch 1, fixed threads, median and p90 ms, speedup over torch-fp32.

Each backend row gives the cost per frame of the configuration that ships (``median_ms``, ``p90_ms``): the
shipped model is mirror-averaged, two passes per frame in one batch of 2 (``weights.mirror_average_of``), so
that is what a flight pays. Beside it, ``single_pass_ms`` times one pass of the bare network, the figure to
set against other networks or runs without mirror averaging. All backends run in one process on the same
preprocessed frame, in interleaved rounds (torch-fp32 first in each round), each block after a few warm-up
calls: host noise then spreads over all backends alike, and a runtime's lingering worker threads only hit the
next one's warm-up. Timing does not depend on the weights' values, so without a trained model a fixed-seed
random TrailNet is timed (and the JSON says so). An object detector is timed the same way (``model_path`` of a
detector's weights, or ``detector=ARCH`` for a fixed-seed random one): one pass per frame (detectors are never
mirror-averaged) on its own input, plus ``decode_ms``, redtail's decode of torch-fp32's output. Speeds depend on the CPU's instruction set (AVX2 against
AVX-512 / AMX changes bf16 and int8 by several times), so the JSON names it; compare only runs on one CPU.
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np

from .. import nets
from ..cpu import machine
from ..errors import BadInputError, TrailnavError
from .backends import BACKENDS, create_backend
from .export import frame_preprocessor, input_shape, is_detector
from .weights import shipped_model_or_none, load_weights


def synthetic_frames(n: int, seed: int = 0, hw=(360, 640)) -> list[np.ndarray]:
    """Smooth random colour fields, uint8 RGB, for timing and for latency-only int8 calibration."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(n):
        small = rng.integers(0, 256, (6, 10, 3)).astype(np.float32)
        frames.append(np.clip(cv2.resize(small, hw[::-1], interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8))
    return frames


def latency_only_int8(model=None) -> dict:
    """openvino-int8 keywords for timing only: quantized on 16 synthetic frames (speed does not depend on them),
    cached apart so no flight or prediction ever uses that model (``backends.LATENCY_ONLY``). ``model``: the
    network whose input they are made for (default TrailNet's)."""
    prep = frame_preprocessor(model)
    return {"calib_frames": np.stack([prep(f) for f in synthetic_frames(16, seed=1)]), "latency_only": True}


def bench_infer(backends=BACKENDS, model_path=None, *, iters: int = 60, rounds: int = 5, warmup: int = 3,
                threads: int = 2, calib=None, cache_dir=None, progress=None, mirror: bool | None = None,
                detector: str | None = None) -> dict:
    """Time each backend; returns {"backends": {NAME: {"median_ms", "p90_ms", "speedup", "single_pass_ms",
    "passes_per_frame", ...}}, "machine": {"cpu", "isa", ...}, ...}. ``mirror``: test-time mirror averaging
    (two passes per frame); None = as the weights' metadata says (the shipped configuration). ``model_path``
    may be a trail network's or a detector's weights; ``detector``: time a fixed-seed random-init detector of
    that arch instead (``nets.DETECTOR_ARCHS``)."""
    import torch

    backends = list(backends)
    unknown = [b for b in backends if b not in BACKENDS]
    if unknown:
        raise TrailnavError(f"unknown backend(s) {', '.join(unknown)}; choose from {', '.join(BACKENDS)}")
    if "torch-fp32" not in backends:
        backends.insert(0, "torch-fp32")  # the reference of every speedup
    backends.sort(key=lambda b: b != "torch-fp32")

    if detector is not None:
        if model_path is not None:
            raise BadInputError("give a detector's weights (--model) or a random-init detector (--detector), "
                                "not both")
        nets.check_task(detector, "detect")
        model, weights = nets.build(detector, seed=0), "random-init"
        meta = {"arch": detector, "task": "detect"}
    elif model_path is None and (model_path := shipped_model_or_none()) is None:
        # timed as the shipped model runs (mirror-averaged), like the pilot bench's random-init fallback
        model, weights = nets.build("trailnet", seed=0), "random-init"
        meta = {"arch": "trailnet", "inference": {"mirror_average": True}}
    else:
        model, meta = load_weights(model_path, task=None)
        weights = str(model_path)
    detect = is_detector(model)
    if detect and mirror:
        raise BadInputError(f"{meta['arch']} is an object detector: mirror averaging (--mirror) is for trail "
                            "networks")
    preprocess = frame_preprocessor(model)

    load_before = os.getloadavg()
    torch.set_num_threads(threads)
    calib_note = None
    made, bare = {}, {}
    for name in backends:
        kw = {}
        if name == "openvino-int8":
            if calib is not None:
                kw["calib"], calib_note = calib, str(calib)
            else:
                kw = latency_only_int8(model)
                calib_note = "16 synthetic frames (latency only, not accuracy)"
        t0 = time.perf_counter()
        made[name] = create_backend(name, model=model, meta=meta, threads=threads, cache_dir=cache_dir,
                                    mirror=mirror, **kw)
        made[name].setup_s = time.perf_counter() - t0
        # the bare network beside the shipped one: one pass per frame (the same object when nothing is mirrored)
        bare[name] = (create_backend(name, model=model, meta=meta, threads=threads, cache_dir=cache_dir,
                                     mirror=False, **kw) if made[name].mirror else made[name])

    frame = synthetic_frames(1, seed=2)[0]
    x = preprocess(frame)[None]
    t0 = time.perf_counter()
    for _ in range(20):
        preprocess(frame)
    preprocess_ms = (time.perf_counter() - t0) / 20 * 1e3
    decode = None
    if detect:
        from ..perception.detect import decode as decode_rows

        y = made["torch-fp32"].infer(x)[0]
        layout, options = made["torch-fp32"].layout, made["torch-fp32"].decode
        t0 = time.perf_counter()
        for _ in range(20):
            rows = decode_rows(y, frame.shape[1], frame.shape[0], layout=layout, **options)
        decode = {"decode_ms": round((time.perf_counter() - t0) / 20 * 1e3, 3), "decode_rows": int(len(rows))}

    def timed(be, into):
        for _ in range(warmup):
            be.infer(x)
        for _ in range(per_round):
            t0 = time.perf_counter()
            be.infer(x)
            into.append((time.perf_counter() - t0) * 1e3)

    samples = {name: [] for name in backends}
    single = {name: samples[name] if bare[name] is made[name] else [] for name in backends}
    per_round = max(1, iters // rounds)
    for r in range(rounds):
        for name in backends:
            timed(made[name], samples[name])
            if bare[name] is not made[name]:
                timed(bare[name], single[name])
            if progress:
                progress(r, name)

    ref = float(np.median(samples["torch-fp32"]))
    out = {}
    for name in backends:
        s, one = np.asarray(samples[name]), np.asarray(single[name])
        med = float(np.median(s))
        out[name] = {"median_ms": round(med, 3), "p90_ms": round(float(np.percentile(s, 90)), 3),
                     "speedup": round(ref / med, 2), "min_ms": round(float(s.min()), 3), "n": int(s.size),
                     "passes_per_frame": 2 if made[name].mirror else 1,
                     "single_pass_ms": round(float(np.median(one)), 3),
                     "single_pass_p90_ms": round(float(np.percentile(one, 90)), 3),
                     "setup_s": round(made[name].setup_s, 2)}
    import onnxruntime
    import openvino

    return {
        "backends": out,
        "model": meta.get("arch", "trailnet"),
        "task": "detect" if detect else "trail",
        "weights": weights,
        "batch": 1, "threads": threads, "input": list(input_shape(model)),
        "mirror_average": any(be.mirror for be in made.values()),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "default (spinning)"),
        "timed": ("network only (preprocessed frame in, the flat YOLO output out)" if detect
                  else "network only (preprocessed frame in, probabilities out)"),
        "per_frame": "median_ms / p90_ms: one frame as configured (mirror-averaged: 2 passes in a batch of 2); "
                     "single_pass_ms: one pass of the bare network",
        "preprocess_ms": round(preprocess_ms, 3),
        **({"decode_ms": decode["decode_ms"], "decode_rows": decode["decode_rows"],
            "decode": "perception.detect.decode of torch-fp32's output for the timed frame, with the weights' "
                      "thresholds (its cost grows with decode_rows, the boxes above the threshold)"}
           if decode else {}),
        "int8_calibration": calib_note,
        "machine": machine(),
        "load_avg_before": [round(v, 2) for v in load_before],
        "load_avg_after": [round(v, 2) for v in os.getloadavg()],
        "versions": {"torch": torch.__version__, "openvino": openvino.__version__,
                     "onnxruntime": onnxruntime.__version__},
    }
