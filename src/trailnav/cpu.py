"""What this machine's CPU does fast, for choosing a precision: bf16 is a large win where oneDNN has native
kernels (AVX512-BF16, AMX) and a large loss where torch emulates it (AVX2 only: a TrailNet training step 16x
slower than fp32, inference 7x, measured on an AVX2-only EPYC; docs/training.md, docs/foundation.md)."""

from __future__ import annotations

import warnings

import torch


def native_bf16() -> bool:
    """Whether oneDNN has bf16 kernels on this CPU; elsewhere torch emulates bf16."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a private op: if it goes away, assume the fast path, as before
        return True


def warn_if_bf16_emulated(what: str, advice: str) -> None:
    """One RuntimeWarning where ``what`` would run bf16 without native kernels (the caller's frame is blamed)."""
    if not native_bf16():
        warnings.warn(f"{what}: this CPU has no native bf16 (no AVX512-BF16 / AMX), so torch emulates it "
                      f"(16x slower per training step, 7x per inference than fp32 on an AVX2-only EPYC); {advice}",
                      RuntimeWarning, stacklevel=3)


def training_precision(requested: str, accelerator: str = "auto") -> str:
    """Lightning precision for `trailnav train --precision`: 'auto' is bf16-mixed on a CUDA GPU with bf16 or a
    CPU with native bf16, 16-mixed on an older GPU, else 32-true; anything else is returned as given."""
    if requested != "auto":
        return requested
    if accelerator in ("auto", "gpu", "cuda") and torch.cuda.is_available():
        return "bf16-mixed" if torch.cuda.is_bf16_supported() else "16-mixed"
    return "bf16-mixed" if native_bf16() else "32-true"
