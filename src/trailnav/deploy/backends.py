"""Inference backends behind one interface: a frame in, redtail's TrailEstimate (a trail network) or
Detections (an object detector, ``nets.DETECTOR_ARCHS``) out.

| name | what |
|---|---|
| torch-fp32 | PyTorch eager, float32 (the reference) |
| torch-bf16 | PyTorch eager, weights and activations bfloat16, channels_last |
| onnxruntime-fp32 | ONNX Runtime CPU on the single-file ONNX export |
| openvino-bf16 | OpenVINO CPU, bf16 inference precision (native on AVX512-BF16 / AMX CPUs; f32 elsewhere) |
| openvino-int8 | OpenVINO CPU on an NNCF post-training int8 model, calibrated on a folder of frames |

Every backend runs both kinds of network: a detector's input is its own (3, H, W) RGB frame and its output the
flat YOLO vector, decoded by ``perception.detect`` with the thresholds its weights file names.

Converted models are cached by a hash of the weights (``trailnav.deploy.cache``), so only the first use of a
model pays for the export (and calibration).
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .. import nets
from ..cpu import warn_if_bf16_emulated
from ..errors import BadInputError, TrailnavError
from ..messages import CameraFrame, Detections, TrailEstimate
from ..perception.trail import TrailPerception
from . import cache, export
from .weights import default_detector_path, default_model_path, for_inference, load_weights, model_digest

BACKENDS = ("torch-fp32", "torch-bf16", "onnxruntime-fp32", "openvino-bf16", "openvino-int8")


class Backend:
    """Runs one network. ``infer`` takes preprocessed (N, *input_shape) float32 frames and returns (N, outputs):
    a trail network's probabilities ((N, 3, 180, 320) BGR in), or a detector's flat YOLO output (its own RGB
    input). ``predict`` does a whole raw frame through the perception module, which owns the pre- and
    post-processing: ``perception.trail.TrailPerception`` (-> TrailEstimate) or, for a detector,
    ``perception.detect.DetectorPerception`` (-> Detections; ``rows`` gives redtail's N x 6 rows)."""

    name = "?"
    mirror = False  # set by create_backend: runs nets.MirrorAveraged
    temperatures = None  # openvino-int8: the per-head temperatures its IR carries (export.int8_temperatures)

    def __init__(self, model: nn.Module, meta: dict, threads: int | None):
        self.meta = meta
        self.arch = meta.get("arch", getattr(model, "arch", "?"))
        self.outputs = int(getattr(model, "outputs", meta.get("outputs", 6)))
        self.threads = threads
        self.task = "detect" if export.is_detector(model) else "trail"
        self.input_shape = export.input_shape(model)
        self._detector = None
        if self.task == "detect":
            from ..perception.detect import DetectorPerception, layout_of

            self.layout = layout_of(model)
            self.decode = dict(meta.get("decode") or {})  # the file's thresholds (else perception's defaults)
            self._detector = DetectorPerception(self.infer, self.layout, self.input_shape[:0:-1], **self.decode)

    def infer(self, batch: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _result(self, y: torch.Tensor) -> np.ndarray:
        """The network's output as the backend returns it: per-head probabilities, or a detector's raw vector."""
        return y.float().numpy() if self.task == "detect" else nets.probabilities(y).numpy()

    def predict(self, image: np.ndarray, encoding: str = "rgb8", t: float = 0.0) -> TrailEstimate | Detections:
        if self._detector is not None:
            return self._detector(CameraFrame(t, image, encoding))
        return TrailPerception(self).estimate(image, encoding, t)

    def detector(self, **options):
        """This backend's ``DetectorPerception``; ``options`` (prob_threshold, iou_threshold, nms) override the
        weights file's."""
        if self._detector is None:
            raise BadInputError(f"{self.arch} is a trail network, not an object detector")
        if not options:
            return self._detector
        from ..perception.detect import DetectorPerception

        return DetectorPerception(self.infer, self.layout, self.input_shape[:0:-1], **{**self.decode, **options})

    def rows(self, image: np.ndarray, encoding: str = "rgb8") -> np.ndarray:
        """A detector on one raw frame -> redtail's (N, 6) float32 rows [label, prob, x, y, w, h]."""
        return self.detector().rows(image, encoding)

    def __repr__(self) -> str:
        return f"<{self.name} backend, {self.arch}{', mirror-averaged' if self.mirror else ''}>"


class TorchFP32(Backend):
    name = "torch-fp32"

    def __init__(self, model, meta, threads=None, **_):
        super().__init__(model, meta, threads)
        if threads:
            torch.set_num_threads(threads)
        self.model = model.float().eval()

    def infer(self, batch):
        with torch.inference_mode():
            return self._result(self.model(torch.from_numpy(np.asarray(batch, np.float32))))


class TorchBF16(Backend):
    """bf16 weights and activations in channels_last, for oneDNN's native bf16 kernels (AVX512-BF16, AMX); torch
    emulates bf16 elsewhere, much slower than fp32 (it warns). ``compile=True`` adds torch.compile (faster still,
    but seconds to warm up)."""

    name = "torch-bf16"

    def __init__(self, model, meta, threads=None, compile: bool = False, **_):
        super().__init__(model, meta, threads)
        warn_if_bf16_emulated("torch-bf16", "use openvino-int8, openvino-bf16 (runs f32 here) or torch-fp32")
        if threads:
            torch.set_num_threads(threads)
        import copy

        m = copy.deepcopy(model).eval().to(memory_format=torch.channels_last).to(torch.bfloat16)
        if compile:
            import torch._inductor.config as inductor_config

            inductor_config.freezing = True
            m = torch.compile(m)
        self.model = m

    def infer(self, batch):
        x = torch.from_numpy(np.asarray(batch, np.float32)).to(torch.bfloat16)
        x = x.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            return self._result(self.model(x))


def _onnx_file(model: nn.Module, digest: str, cache_dir) -> Path:
    return cache.cached(digest, "onnx", "model.onnx", lambda d: export.export_onnx(model, d / "model.onnx"),
                        root=cache_dir)


class OnnxRuntimeFP32(Backend):
    name = "onnxruntime-fp32"

    def __init__(self, model, meta, threads=None, digest=None, cache_dir=None, spin: bool = False, **_):
        super().__init__(model, meta, threads)
        import onnxruntime as ort

        self.path = _onnx_file(model, digest, cache_dir)
        opts = ort.SessionOptions()
        # Spinning worker threads steal the CPU from the other modules sharing it (the renderer, the pilot), so
        # they sleep between calls unless asked to spin.
        opts.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
        if threads:
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        self.runtime = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])

    def infer(self, batch):
        return self.runtime.run(None, {"data": np.ascontiguousarray(batch, np.float32)})[0]


class _OpenVINO(Backend):
    precision = "bf16"

    def _compile(self, xml_or_onnx: Path, threads):
        import openvino as ov

        core = ov.Core()
        m = core.read_model(str(xml_or_onnx))
        self.temperatures = export.read_temperatures(m)  # int8: the confidence-restoring temperatures
        m.reshape([1, *self.input_shape])  # static batch 1: the latency case
        config = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_PRECISION_HINT": self.precision}
        if threads:
            config["INFERENCE_NUM_THREADS"] = int(threads)
        try:
            self.compiled = core.compile_model(m, "CPU", config)
        except RuntimeError:  # a CPU without bf16 support: OpenVINO's f32 path rather than no backend at all
            config["INFERENCE_PRECISION_HINT"] = "f32"
            self.compiled = core.compile_model(m, "CPU", config)
        self.precision_used = str(self.compiled.get_property("INFERENCE_PRECISION_HINT"))
        self.request = self.compiled.create_infer_request()

    def infer(self, batch):
        batch = np.ascontiguousarray(batch, np.float32)
        out = [self.request.infer({0: batch[i:i + 1]})[0].copy() for i in range(len(batch))]
        return np.concatenate(out).astype(np.float32)


class OpenVINOBF16(_OpenVINO):
    name = "openvino-bf16"

    def __init__(self, model, meta, threads=None, digest=None, cache_dir=None, **_):
        super().__init__(model, meta, threads)
        self.path = _onnx_file(model, digest, cache_dir)
        self._compile(self.path, threads)


# Cache folder prefix; a new quantization recipe gets a new one so models quantized the old way are not reused
# ("ovf": NNCF's overflow fix in every layer, see export.quantize_int8; "t": the float network's confidence
# restored by a temperature per head, export.int8_temperatures).
INT8_RECIPE = "openvino-int8-ovf-t"
LATENCY_ONLY = "latency-only"  # entries calibrated on synthetic frames (benchmarks): never reused for flying


def shipped_calibration() -> Path:
    """The 128 training-world simulator frames shipped for int8 calibration (``trailnav/assets/calibration``)."""
    from importlib import resources

    return Path(str(resources.files("trailnav") / "assets" / "calibration"))


class OpenVINOInt8(_OpenVINO):
    """NNCF int8. Calibration frames come from ``calib`` (a folder of images) or ``calib_frames`` (an
    (N, *input_shape) array of network inputs); without either, the newest cached int8 model of these weights is
    used, and when there is none, the frames shipped with trailnav (``shipped_calibration``).
    ``latency_only``: the frames are not the deployment's (a benchmark's synthetic ones), so the model is cached
    apart and never picked up later as "the" int8 model of these weights."""

    name = "openvino-int8"

    def __init__(self, model, meta, threads=None, digest=None, cache_dir=None, calib=None, calib_frames=None,
                 calib_limit: int = 300, latency_only: bool = False, **_):
        super().__init__(model, meta, threads)
        root = Path(cache_dir or cache.cache_root())
        if calib is not None and calib_frames is None:
            calib_frames = export.load_calibration_frames(calib, calib_limit, model=model)
        if calib_frames is None:
            previous = sorted((p for p in (root / digest).glob(f"{INT8_RECIPE}-*/model.xml")
                               if LATENCY_ONLY not in p.parent.name), key=lambda p: p.stat().st_mtime)
            if previous:
                self.path = previous[-1]
                cache.note_used(self.path.parent)
            else:  # the frames shipped with trailnav: int8 works out of the box
                calib_frames = export.load_calibration_frames(shipped_calibration(), calib_limit, model=model)
        if calib_frames is not None:
            frames = np.ascontiguousarray(calib_frames, np.float32)
            calib_digest = __import__("hashlib").sha256(frames.tobytes()).hexdigest()[:12]
            kind = f"{INT8_RECIPE}-{LATENCY_ONLY + '-' if latency_only else ''}{calib_digest}"
            onnx_path = _onnx_file(model, digest, cache_dir)
            self.path = cache.cached(
                digest, kind, "model.xml",
                lambda d: export.export_openvino(model, d / "model.xml", int8=True, calib_frames=frames,
                                                 onnx_path=onnx_path), root=cache_dir)
        self._compile(self.path, threads)

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", temperatures {self.temperatures}>"


_CLASSES = {c.name: c for c in (TorchFP32, TorchBF16, OnnxRuntimeFP32, OpenVINOBF16, OpenVINOInt8)}


def create_backend(name: str, model_path=None, *, model: nn.Module | None = None, meta: dict | None = None,
                   threads: int | None = None, cache_dir=None, mirror: bool | None = None,
                   task: str | None = None, **kw) -> Backend:
    """A backend ``name`` for the weights at ``model_path`` (default: the shipped model of ``task``), or for an
    in-memory ``model``. ``task``: the kind of network expected, "trail" or "detect"; a file (or model) of the
    other kind is a one-line error; None: a trail network for a file, either for an in-memory model.
    ``threads``: intra-op threads (None = the runtime's default). ``mirror``: test-time mirror averaging on or
    off (None = as the weights' metadata says; ``weights.for_inference``; detectors: never). Extra keywords go
    to the backend (``calib=DIR`` / ``calib_frames`` for openvino-int8, ``compile=True`` for torch-bf16)."""
    if name not in _CLASSES:
        raise BadInputError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if model is None:
        task = task or "trail"
        if model_path is None:
            model_path = default_detector_path() if task == "detect" else default_model_path()
        model, meta = load_weights(model_path, task=task)
    elif task is not None and export.is_detector(model) != (task == "detect"):
        kind = "an object detector" if export.is_detector(model) else "a trail network"
        raise BadInputError(f"{getattr(model, 'arch', 'the model')} is {kind}; this needs "
                            f"{'an object detector' if task == 'detect' else 'a trail network'}")
    meta = dict(meta or {"arch": getattr(model, "arch", "?"), "provenance": {"source": "in-memory model"}})
    if isinstance(model, nets.MirrorAveraged):
        if mirror is False:  # an explicit "off" wins over a model handed in already wrapped
            model = model.model
    else:
        model = for_inference(model, meta, mirror)
    digest = model_digest(model)  # the wrapper's keys differ, so its converted models are cached apart
    try:
        with cache.tracking() as used:
            backend = _CLASSES[name](model, meta, threads=threads, digest=digest, cache_dir=cache_dir, **kw)
    except TrailnavError:
        raise
    except Exception as e:
        used = [u for u in used if u.is_dir()]
        if not used:
            raise
        # A converted model in the cache that its runtime cannot read (a disk error, a killed writer, an edit):
        # every later run would fail the same way, so the entries this backend used are rebuilt once (the
        # other conversions of these weights, e.g. int8 models calibrated on other frames, stay).
        warnings.warn(f"{name}: the cached conversion of these weights in {', '.join(map(str, used))} cannot be "
                      f"used ({str(e).splitlines()[0][:120]}); rebuilding it", RuntimeWarning, stacklevel=2)
        for entry in used:
            shutil.rmtree(entry, ignore_errors=True)
        backend = _CLASSES[name](model, meta, threads=threads, digest=digest, cache_dir=cache_dir, **kw)
    backend.mirror = isinstance(model, nets.MirrorAveraged)
    return backend
