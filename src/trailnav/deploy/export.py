"""Conversions of a network for deployment: ONNX (softmax included) and OpenVINO IR (fp32 or NNCF int8).

The exported graph is redtail's deploy net: input ``data`` (N, 3, 180, 320) BGR 0..255, output ``out`` (N, 6)
(or (N, 3)) of probabilities, one softmax per 3-way head.
"""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .. import nets
from ..errors import BadInputError
from ..images import read_image
from ..perception.trail import preprocess

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp"}


@contextlib.contextmanager
def _quiet():
    """Exporters and NNCF print progress and deprecation chatter; keep the CLI output clean."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loggers = [logging.getLogger(n) for n in ("nncf", "torch.onnx", "onnxscript")]
        levels = [lg.level for lg in loggers]
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                yield
        finally:
            for lg, lv in zip(loggers, levels):
                lg.setLevel(lv)


def export_onnx(model: nn.Module, path: str | Path, *, opset: int = 17) -> Path:
    """A single-file ONNX model (weights inside) with the per-head softmax, dynamic batch."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    wrapped = nets.WithProbabilities(model).eval()
    dummy = torch.full((1, *nets.INPUT_SHAPE), 128.0)
    with _quiet(), torch.no_grad():
        # The legacy TorchScript exporter: 0.5 s and one file (dynamo takes 5 s and needs external_data=False).
        torch.onnx.export(wrapped, (dummy,), str(path), dynamo=False, opset_version=opset,
                          input_names=["data"], output_names=["out"],
                          dynamic_axes={"data": {0: "batch"}, "out": {0: "batch"}})
    return path


def load_calibration_frames(folder: str | Path, limit: int = 300) -> np.ndarray:
    """Images under ``folder`` (recursively, sorted; at most ``limit``, evenly spaced) -> (N, 3, 180, 320)."""
    root = Path(folder)
    if not root.is_dir():
        raise BadInputError(f"{root}: calibration folder does not exist")
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise BadInputError(f"{root}: no images (.jpg/.png/.bmp) to calibrate on")
    if len(files) > limit:
        files = [files[int(i)] for i in np.linspace(0, len(files) - 1, limit)]
    return np.stack([preprocess(read_image(f), "rgb8") for f in files])


def export_openvino(model: nn.Module, xml_path: str | Path, *, int8: bool = False,
                    calib_frames: np.ndarray | None = None, onnx_path: str | Path | None = None) -> Path:
    """OpenVINO IR (``.xml`` + ``.bin``): fp32 weights, or NNCF post-training int8 calibrated on frames."""
    import openvino as ov

    xml_path = Path(xml_path).with_suffix(".xml")
    xml_path.parent.mkdir(parents=True, exist_ok=True)
    with _quiet():
        if onnx_path is None:
            onnx_path = export_onnx(model, xml_path.with_suffix(".tmp.onnx"))
            ov_model = ov.convert_model(str(onnx_path))
            Path(onnx_path).unlink()
        else:
            ov_model = ov.convert_model(str(onnx_path))
        if int8:
            if calib_frames is None or len(calib_frames) == 0:
                raise BadInputError("int8 quantization needs calibration frames (--calib DIR)")
            ov_model = quantize_int8(ov_model, calib_frames)
        ov.save_model(ov_model, str(xml_path), compress_to_fp16=False)
    return xml_path


def quantize_int8(ov_model, frames: np.ndarray):
    """NNCF post-training quantization (per-tensor activations, per-channel weights) on the given frames."""
    import nncf

    from nncf.quantization.advanced_parameters import AdvancedQuantizationParameters, OverflowFix

    items = [np.ascontiguousarray(f[None], dtype=np.float32) for f in frames]
    # 7-bit weights in every layer: CPUs without VNNI (AVX2 only, e.g. many companion computers) multiply u8 x s8
    # pairs into saturating int16 sums, and full 8-bit weights overflow there (a max prob error of 0.99 was seen
    # on an AVX2-only EPYC; NNCF's default fixes only the first layer).
    params = AdvancedQuantizationParameters(overflow_fix=OverflowFix.ENABLE)
    with _quiet():
        return nncf.quantize(ov_model, nncf.Dataset(items), subset_size=len(items), advanced_parameters=params)
