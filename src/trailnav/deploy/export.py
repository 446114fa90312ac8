"""Conversions of a network for deployment: ONNX (softmax included) and OpenVINO IR (fp32 or NNCF int8).

The exported graph is redtail's deploy net: input ``data`` (N, 3, 180, 320) BGR 0..255, output ``out`` (N, 6)
(or (N, 3)) of probabilities, one softmax per 3-way head. An object detector (``nets.DETECTOR_ARCHS``) exports
as it is: input ``data`` (N, 3, H, W) RGB 0..255 of its own ``input_shape``, output ``out`` its flat YOLO vector
(what ``perception.detect.decode`` reads).
"""

from __future__ import annotations

import contextlib
import io
import logging
import sys
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .. import nets
from ..errors import BadInputError
from ..images import PHOTO_SUFFIXES, read_image
from ..perception.frames import network_input
from ..perception.trail import preprocess


def is_detector(model: nn.Module) -> bool:
    return getattr(model, "task", "trail") == "detect"


def input_shape(model: nn.Module) -> tuple[int, int, int]:
    """(3, H, W) the network takes: a detector's own, TrailNet's (3, 180, 320) otherwise."""
    return tuple(getattr(model, "input_shape", nets.INPUT_SHAPE)) if is_detector(model) else nets.INPUT_SHAPE


def frame_preprocessor(model: nn.Module | None = None):
    """The network input of an RGB uint8 photo for ``model``: TrailNet's BGR 320x180, or a detector's RGB at its
    own size (redtail's preprocessing either way, ``perception.frames.network_input``)."""
    if model is None or not is_detector(model):
        return lambda rgb: preprocess(rgb, "rgb8")
    _, h, w = input_shape(model)
    return lambda rgb: network_input(rgb, "rgb8", (w, h), "rgb")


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
    """A single-file ONNX model (weights inside) with the per-head softmax (a detector: its output as it is),
    dynamic batch."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    wrapped = model.eval() if is_detector(model) else nets.WithProbabilities(model).eval()
    dummy = torch.full((1, *input_shape(model)), 128.0)
    with _quiet(), torch.no_grad():
        # The legacy TorchScript exporter: 0.5 s and one file (dynamo takes 5 s and needs external_data=False).
        torch.onnx.export(wrapped, (dummy,), str(path), dynamo=False, opset_version=opset,
                          input_names=["data"], output_names=["out"],
                          dynamic_axes={"data": {0: "batch"}, "out": {0: "batch"}})
    return path


def load_calibration_frames(folder: str | Path, limit: int = 300, model: nn.Module | None = None) -> np.ndarray:
    """Images under ``folder`` (recursively, sorted; at most ``limit``, evenly spaced) -> (N, 3, 180, 320), or
    the input of ``model`` if it is a detector (``frame_preprocessor``)."""
    root = Path(folder)
    if not root.is_dir():
        raise BadInputError(f"{root}: calibration folder does not exist")
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in PHOTO_SUFFIXES and p.is_file())
    if not files:
        raise BadInputError(f"{root}: no images ({', '.join(PHOTO_SUFFIXES)}) to calibrate on")
    if len(files) > limit:
        files = [files[int(i)] for i in np.linspace(0, len(files) - 1, limit)]
    frames, skipped = [], []
    prep = frame_preprocessor(model)
    for f in files:  # one corrupt frame in a folder of hundreds must not stop an export
        try:
            frames.append(prep(read_image(f)))
        except BadInputError:
            skipped.append(f)
    if not frames:
        raise BadInputError(f"{root}: none of the {len(files)} calibration images could be read (first: {files[0]})")
    if skipped:
        print(f"warning: skipped {len(skipped)} unreadable calibration image(s) of {len(files)}, e.g. {skipped[0]}",
              file=sys.stderr)
    return np.stack(frames)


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
            if not is_detector(model):  # a detector has no 3-way heads to restore (its decode thresholds scores)
                temperatures = int8_temperatures(ov_model, model, calib_frames)
                ov_model = with_softmax_temperatures(ov_model, temperatures)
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


# rt_info key of the temperatures an int8 IR carries (read back by the openvino-int8 backend and its reports)
TEMPERATURE_KEY = "trailnav_int8_temperature"
HEADS = ("vo", "lo")


def int8_temperatures(ov_int8, model: nn.Module, frames: np.ndarray, limit: int = 100) -> dict[str, float]:
    """One temperature per head that brings the int8 model's probabilities back to the float network's.

    Quantization noise in the trunk softens the output (on simulator frames the mean winning probability fell
    from 0.79 to 0.74 on the lateral head), which would soften every turn of a model calibrated and flown in
    float. The fit needs no labels: it minimises the KL divergence from the float network's probabilities on
    (at most ``limit``, evenly spaced) calibration frames, so the user's choice of softness survives int8."""
    import openvino as ov

    from ..learn.calibrate import fit_temperature

    if len(frames) > limit:
        frames = frames[np.linspace(0, len(frames) - 1, limit).astype(int)]
    x = np.ascontiguousarray(frames, np.float32)
    with torch.inference_mode():
        ref = np.concatenate([nets.probabilities(model.float().eval()(torch.from_numpy(x[i:i + 8]))).numpy()
                              for i in range(0, len(x), 8)])
    compiled = ov.Core().compile_model(ov_int8, "CPU", {"INFERENCE_PRECISION_HINT": "f32"})
    got = np.concatenate([compiled(x[i:i + 1])[0] for i in range(len(x))])
    return {head: round(fit_temperature(got[:, 3 * h:3 * h + 3], ref[:, 3 * h:3 * h + 3]), 4)
            for h, head in enumerate(HEADS[:ref.shape[1] // 3])}


def with_softmax_temperatures(ov_model, temperatures: dict[str, float]):
    """Divide each head's logits by its temperature just before the per-head softmax (a Multiply inserted in
    the IR, so an exported file carries it too) and record the temperatures in the model's rt_info."""
    import openvino as ov
    from openvino import opset13 as ops

    softmax = [op for op in ov_model.get_ops() if op.get_type_name() == "Softmax"]
    if len(softmax) != 1:
        raise RuntimeError(f"expected one per-head softmax in the exported graph, found {len(softmax)}")
    scale = np.array([1.0 / temperatures[h] for h in HEADS[:len(temperatures)]], np.float32).reshape(1, -1, 1)
    src = softmax[0].input_value(0)
    softmax[0].input(0).replace_source_output(ops.multiply(src, ops.constant(scale)).output(0))
    ov_model.set_rt_info(",".join(f"{h}={t}" for h, t in temperatures.items()), TEMPERATURE_KEY)
    ov_model.validate_nodes_and_infer_types()
    return ov_model


def read_temperatures(ov_model) -> dict[str, float] | None:
    """The temperatures recorded by ``with_softmax_temperatures`` (None for an IR without them)."""
    if not ov_model.has_rt_info(TEMPERATURE_KEY):
        return None
    raw = ov_model.get_rt_info(TEMPERATURE_KEY).astype(str)
    return {k: float(v) for k, v in (kv.split("=") for kv in raw.split(","))}
