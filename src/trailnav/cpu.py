"""What this machine's CPU does fast, for choosing a precision: bf16 is a large win where oneDNN has native
kernels (AVX512-BF16, AMX) and a large loss where torch emulates it (AVX2 only: a TrailNet training step 16x
slower than fp32, inference 7x, measured on an AVX2-only EPYC; docs/training.md, docs/foundation.md)."""

from __future__ import annotations

import os
import platform
import warnings

import torch

# The instruction-set extensions that decide which inference backend and precision is fast, lowest first, as
# /proc/cpuinfo's flags name them: AVX2 (fp32 / emulated bf16), AVX-512, VNNI (int8 dot products), AVX-512
# BF16 and AMX (native bf16 / int8 tiles). A speed is only comparable between machines with the same set.
ISA_FLAGS = (("avx2", "AVX2"), ("avx512f", "AVX-512"), ("avx_vnni", "AVX-VNNI"), ("avx512_vnni", "AVX-512 VNNI"),
             ("avx512_bf16", "AVX-512 BF16"), ("amx_tile", "AMX"), ("amx_bf16", "AMX-BF16"),
             ("amx_int8", "AMX-INT8"))


def _cpuinfo_field(name: str, path: str = "/proc/cpuinfo") -> str | None:
    try:
        with open(path) as f:
            for line in f:
                if line.split(":", 1)[0].strip() == name:
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_model(path: str = "/proc/cpuinfo") -> str:
    """The CPU's model name (e.g. "AMD EPYC 7B13"), or what the platform module knows where there is no cpuinfo."""
    return _cpuinfo_field("model name", path) or platform.processor() or platform.machine() or "unknown CPU"


def cpu_flags(path: str = "/proc/cpuinfo") -> list[str]:
    """The ISA flags of ``ISA_FLAGS`` that this CPU has, in /proc/cpuinfo's spelling (empty where unreadable)."""
    have = set((_cpuinfo_field("flags", path) or "").split())
    return [flag for flag, _ in ISA_FLAGS if flag in have]


def isa_summary(flags: list[str]) -> str:
    """One readable line for ``cpu_flags``: e.g. "AVX2 only" or "AVX2, AVX-512, AVX-512 VNNI, AVX-512 BF16, AMX"."""
    names = [label for flag, label in ISA_FLAGS if flag in flags]
    if not names:
        return "no AVX2 (or flags unknown)"
    return "AVX2 only" if names == ["AVX2"] else ", ".join(names)


def machine(path: str = "/proc/cpuinfo") -> dict:
    """What a benchmark records about the CPU it ran on: model, logical cores, ISA flags and their summary."""
    flags = cpu_flags(path)
    return {"cpu": cpu_model(path), "cores": os.cpu_count(), "isa": isa_summary(flags), "flags": flags,
            "native_bf16": native_bf16(), "gpu": None}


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
