"""Inference latency of each backend: batch 1, fixed threads, median and p90 ms, speedup over torch-fp32.

All backends run in one process on the same preprocessed frame, in interleaved rounds (torch-fp32 first in each
round), each block after a few warm-up calls: host noise then spreads over all backends alike, and a runtime's
lingering worker threads only hit the next one's warm-up. Timing does not depend on the weights' values, so
without a trained model a fixed-seed random TrailNet is timed (and the JSON says so).
"""

from __future__ import annotations

import os
import platform
import time

import cv2
import numpy as np

from .. import nets
from ..errors import TrailnavError
from ..perception.trail import preprocess
from .backends import BACKENDS, create_backend
from .weights import shipped_model_or_none, load_weights


def synthetic_frames(n: int, seed: int = 0, hw=(360, 640)) -> list[np.ndarray]:
    """Smooth random colour fields, uint8 RGB, for timing and for latency-only int8 calibration."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(n):
        small = rng.integers(0, 256, (6, 10, 3)).astype(np.float32)
        frames.append(np.clip(cv2.resize(small, hw[::-1], interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8))
    return frames


def latency_only_int8() -> dict:
    """openvino-int8 keywords for timing only: quantized on 16 synthetic frames (speed does not depend on them),
    cached apart so no flight or prediction ever uses that model (``backends.LATENCY_ONLY``)."""
    return {"calib_frames": np.stack([preprocess(f) for f in synthetic_frames(16, seed=1)]), "latency_only": True}


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _flags() -> list[str]:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("flags"):
                have = set(line.split(":", 1)[1].split())
                return sorted(have & {"avx2", "avx512f", "avx512_bf16", "avx512_vnni", "avx_vnni", "amx_bf16",
                                      "amx_int8", "amx_tile"})  # what decides which backend is fast
    except OSError:
        pass
    return []


def bench_infer(backends=BACKENDS, model_path=None, *, iters: int = 60, rounds: int = 5, warmup: int = 3,
                threads: int = 2, calib=None, cache_dir=None, progress=None, mirror: bool | None = None) -> dict:
    """Time each backend; returns {"backends": {NAME: {"median_ms", "p90_ms", "speedup", ...}}, ...}.
    ``mirror``: test-time mirror averaging (two passes per frame); None = as the weights' metadata says."""
    import torch

    backends = list(backends)
    unknown = [b for b in backends if b not in BACKENDS]
    if unknown:
        raise TrailnavError(f"unknown backend(s) {', '.join(unknown)}; choose from {', '.join(BACKENDS)}")
    if "torch-fp32" not in backends:
        backends.insert(0, "torch-fp32")  # the reference of every speedup
    backends.sort(key=lambda b: b != "torch-fp32")

    if model_path is None:
        model_path = shipped_model_or_none()
    if model_path is None:
        # timed as the shipped model runs (mirror-averaged), like the pilot bench's random-init fallback
        model, weights = nets.build("trailnet", seed=0), "random-init"
        meta = {"arch": "trailnet", "inference": {"mirror_average": True}}
    else:
        model, meta = load_weights(model_path)
        weights = str(model_path)

    load_before = os.getloadavg()
    torch.set_num_threads(threads)
    calib_note = None
    made = {}
    for name in backends:
        kw = {}
        if name == "openvino-int8":
            if calib is not None:
                kw["calib"], calib_note = calib, str(calib)
            else:
                kw = latency_only_int8()
                calib_note = "16 synthetic frames (latency only, not accuracy)"
        t0 = time.perf_counter()
        made[name] = create_backend(name, model=model, meta=meta, threads=threads, cache_dir=cache_dir,
                                    mirror=mirror, **kw)
        made[name].setup_s = time.perf_counter() - t0

    frame = synthetic_frames(1, seed=2)[0]
    x = preprocess(frame)[None]
    t0 = time.perf_counter()
    for _ in range(20):
        preprocess(frame)
    preprocess_ms = (time.perf_counter() - t0) / 20 * 1e3

    samples = {name: [] for name in backends}
    per_round = max(1, iters // rounds)
    for r in range(rounds):
        for name in backends:
            be = made[name]
            for _ in range(warmup):
                be.infer(x)
            for _ in range(per_round):
                t0 = time.perf_counter()
                be.infer(x)
                samples[name].append((time.perf_counter() - t0) * 1e3)
            if progress:
                progress(r, name)

    ref = float(np.median(samples["torch-fp32"]))
    out = {}
    for name in backends:
        s = np.asarray(samples[name])
        med = float(np.median(s))
        out[name] = {"median_ms": round(med, 3), "p90_ms": round(float(np.percentile(s, 90)), 3),
                     "speedup": round(ref / med, 2), "min_ms": round(float(s.min()), 3), "n": int(s.size),
                     "setup_s": round(made[name].setup_s, 2)}
    import onnxruntime
    import openvino

    return {
        "backends": out,
        "model": meta.get("arch", "trailnet"),
        "weights": weights,
        "batch": 1, "threads": threads, "input": list(nets.INPUT_SHAPE),
        "mirror_average": any(be.mirror for be in made.values()),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "default (spinning)"),
        "timed": "network only (preprocessed frame in, probabilities out)",
        "preprocess_ms": round(preprocess_ms, 3),
        "int8_calibration": calib_note,
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count(), "flags": _flags(), "gpu": None},
        "load_avg_before": [round(v, 2) for v in load_before],
        "load_avg_after": [round(v, 2) for v in os.getloadavg()],
        "versions": {"torch": torch.__version__, "openvino": openvino.__version__,
                     "onnxruntime": onnxruntime.__version__},
        "paper": {"trailnet_ms": 11.0, "where": "Jetson TX1 GPU, TensorRT FP16 (Table I)"},
    }
