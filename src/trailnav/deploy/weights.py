"""Weights files: safetensors tensors plus a JSON description (arch, pooling, input, class order, provenance).

Layout: a standard ``.safetensors`` file whose string metadata holds one key, ``trailnav``, with a JSON object:
``{"format": "trailnav-weights", "version": 1, "arch", "outputs", "pooling", "input": [3, 180, 320],
"input_format", "class_order", "params", "stored_dtype", "provenance": {...}, ...extra}``.
An object detector's file (``nets.DETECTOR_ARCHS``) says ``"task": "detect"`` and, instead of the trail heads'
class order, its ``"classes"`` (names in label order, PASCAL VOC), ``"grid"`` [rows, cols], ``"boxes"`` per cell,
its own ``"input"`` [3, H, W] and ``"decode"`` (``prob_threshold``, ``iou_threshold``, ``nms``: the
``perception.detect.decode`` settings it runs with). ``load_weights`` refuses a file of the other task with one
line, so a detector never runs as a TrailNet or the reverse.
Tensors are the model's ``state_dict`` (learnable weights and batch-norm statistics), stored as float32 or,
to keep shipped models small, float16 / bfloat16; they are always loaded back as float32.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from .. import nets
from ..errors import BadInputError, TrailnavError
from ..runs import fsync_dir

FORMAT = "trailnav-weights"
VERSION = 1
REPO_ROOT = Path(__file__).resolve().parents[3]  # a source checkout's root (where ../shared sits beside it)
# The package's models/ is a symlink to the checkout's models/ (where the file and its card are kept), so an
# editable install reads the repository's file and a wheel (`pip install .`) carries a copy of it.
SHIPPED_MODEL = (Path(__file__).resolve().parents[1] / "models" / "trailnet.safetensors").resolve()
SHIPPED_DETECTOR = (Path(__file__).resolve().parents[1] / "models" / "detector.safetensors").resolve()
_DTYPES = {"float32": torch.float32, "float16": torch.float16, "bfloat16": torch.bfloat16}


def default_model_path() -> Path:
    """The shipped model (``models/trailnet.safetensors``, installed with the package), or env TRAILNAV_MODEL."""
    env = os.environ.get("TRAILNAV_MODEL")
    path = Path(env) if env else SHIPPED_MODEL
    if not path.is_file():
        where = f"TRAILNAV_MODEL={env}" if env else f"{path}"
        raise TrailnavError(f"no trained model at {where}: pass --model PATH (a .safetensors file from training), "
                            "or reinstall trailnav from a checkout that has models/trailnet.safetensors")
    return path


def default_detector_path() -> Path:
    """The shipped detector (``models/detector.safetensors``), or env TRAILNAV_DETECTOR."""
    env = os.environ.get("TRAILNAV_DETECTOR")
    path = Path(env) if env else SHIPPED_DETECTOR
    if not path.is_file():
        where = f"TRAILNAV_DETECTOR={env}" if env else f"{path}"
        raise TrailnavError(f"no detector weights at {where}: pass --model PATH (an object detector's "
                            ".safetensors file)")
    return path


def shipped_model_or_none() -> Path | None:
    """The shipped model if there is one, else None (for commands that fall back to a random-init net). A
    TRAILNAV_MODEL that names no file is an error here too: a typo must not time or show a random network."""
    if os.environ.get("TRAILNAV_MODEL"):
        return default_model_path()
    try:
        return default_model_path()
    except TrailnavError:
        return None


def _pooling(model: nn.Module) -> str:
    recipe = getattr(model, "recipe", None)
    if recipe is not None:
        return "avg 3x3/1" if recipe.pool == "3x3" else "global avg"
    return "global avg" if getattr(model, "arch", "") == "squeezenet" else "flatten (no pooling)"


def save_weights(path: str | Path, model: nn.Module, arch: str, *, provenance: dict,
                 dtype: str = "float32", **extra_meta) -> Path:
    """Write ``model``'s weights and their description. ``dtype`` float16/bfloat16 halves the file size.
    A detector's ``extra_meta`` may set ``decode={"prob_threshold", "iou_threshold", "nms"}`` (default redtail's
    launch-file settings)."""
    if arch not in nets.ALL_ARCHS:
        raise BadInputError(f"unknown network {arch!r}; choose one of {', '.join(nets.ALL_ARCHS)}")
    if dtype not in _DTYPES:
        raise BadInputError(f"dtype must be one of {', '.join(_DTYPES)}, got {dtype!r}")
    outputs = int(getattr(model, "outputs", 6))
    if arch in nets.DETECTOR_ARCHS:
        meta = {"format": FORMAT, "version": VERSION, "arch": arch, **_detector_meta(model, extra_meta),
                "params": nets.count_params(model), "stored_dtype": dtype, "provenance": provenance, **extra_meta}
    else:
        meta = {
            "format": FORMAT, "version": VERSION, "arch": arch, "outputs": outputs, "pooling": _pooling(model),
            "input": list(nets.INPUT_SHAPE), "input_format": "BGR float 0..255 (the net applies x/256-0.5)",
            "class_order": {"vo": ["left", "centre", "right"], **({"lo": ["left", "centre", "right"]}
                                                                    if outputs == 6 else {})},
            "output_order": "vo left, centre, right" + (", lo left, centre, right" if outputs == 6 else ""),
            "params": nets.count_params(model), "stored_dtype": dtype, "provenance": provenance, **extra_meta,
        }
    _check_meta(Path(path), meta)  # a file this trailnav would refuse to load is never written
    tensors = {}
    for k, v in model.state_dict().items():
        v = v.detach().cpu()
        if v.is_floating_point():
            v = v.to(_DTYPES[dtype])
        tensors[k] = v.contiguous()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        save_file(tensors, str(tmp), metadata={"trailnav": json.dumps(meta, default=str)})
        tmp.chmod(0o666 & ~_umask())  # safetensors writes 0600: weights are for sharing (a deploy user, a copy)
        with open(tmp, "rb+") as f:  # on disk before it replaces the old weights (a power cut keeps one or the other)
            os.fsync(f.fileno())
        tmp.replace(path)
        fsync_dir(path.parent)
    except BaseException:
        tmp.unlink(missing_ok=True)  # no 22 MB half-file left beside a path that could not be written
        raise
    return path


def _detector_meta(model: nn.Module, extra_meta: dict) -> dict:
    """A detector's description: what ``perception.detect`` needs to preprocess its input and decode its output."""
    from ..perception import detect

    decode = {"prob_threshold": detect.OBJ_DET_THRESHOLD, "iou_threshold": detect.IOU_THRESHOLD, "nms": "redtail",
              **(extra_meta.pop("decode", None) or {})}
    return {"task": "detect", "outputs": int(model.outputs), "input": list(model.input_shape),
            "input_format": model.input_format, "grid": list(model.grid), "boxes": int(model.boxes),
            "classes": list(detect.VOC_CLASSES[:model.classes]), "decode": decode,
            "output_order": "redtail's YOLO layout: every cell's class probabilities, then every cell's box "
                            "confidences, then every cell's boxes (x, y, sqrt w, sqrt h); cell = row * cols + col"}


def _umask() -> int:
    """The process umask, read without setting it (os.umask would change it for every thread for a moment)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def read_header(path: str | Path) -> tuple[dict, dict]:
    """Check a weights file's structure -> (tensor table, trailnav metadata), without loading tensors.

    Raises BadInputError with the file name and the problem (missing, not safetensors, truncated, no metadata).
    """
    p = Path(path)
    if not p.is_file():
        raise BadInputError(f"{p}: no such weights file" if not p.exists() else f"{p}: not a file")
    if p.suffix == ".ckpt":  # the commonest mix-up: a Lightning checkpoint of `trailnav train` for its weights
        raise BadInputError(f"{p}: a training checkpoint, not a weights file; use the run's model.safetensors "
                            f"(written every epoch), or trailnav.learn.train.export_checkpoint for an older one")
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(8)
        if len(head) < 8:
            raise BadInputError(f"{p}: not a weights file ({size} bytes, too short for a safetensors header)")
        (n,) = struct.unpack("<Q", head)
        if n > 100_000_000:
            raise BadInputError(f"{p}: not a safetensors weights file (bad header length)")
        if n > size - 8:
            raise BadInputError(f"{p}: truncated weights file ({size} bytes, its header alone is {8 + n})")
        raw = f.read(n)
    try:
        header = json.loads(raw)
        if not isinstance(header, dict):
            raise ValueError
    except (ValueError, UnicodeDecodeError):
        raise BadInputError(f"{p}: not a safetensors weights file (header is not JSON)") from None
    table = {k: v for k, v in header.items() if k != "__metadata__"}
    try:
        end = max((int(v["data_offsets"][1]) for v in table.values()), default=0)
    except (TypeError, KeyError, ValueError, IndexError):
        raise BadInputError(f"{p}: not a safetensors weights file (malformed tensor table)") from None
    if 8 + n + end > size:
        raise BadInputError(f"{p}: truncated weights file ({size} bytes, the header promises {8 + n + end})")
    try:
        meta = json.loads((header.get("__metadata__") or {})["trailnav"])
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError
    except (KeyError, TypeError, ValueError, AttributeError):
        raise BadInputError(f"{p}: a safetensors file but not trailnav weights (no trailnav metadata)") from None
    _check_meta(p, meta)
    return table, meta


def _check_meta(p: Path, meta: dict) -> None:
    """The fields the loaders read, of the types they read them as (else one line naming the field)."""
    def whole(name):
        v = meta.get(name)
        return v is None or (isinstance(v, int) and not isinstance(v, bool))

    problems = [f"{n} {meta[n]!r} is not a whole number" for n in ("version", "outputs") if not whole(n)]
    task = meta.get("task", task_of(meta))
    if task not in nets.TASKS:
        problems.append(f"task {task!r} is not {' or '.join(nets.TASKS)}")
    elif task == "detect":
        problems += _detector_problems(meta)
    elif whole("outputs") and meta.get("outputs") not in (None, 3, 6):
        problems.append(f"outputs {meta['outputs']} is not 3 or 6")
    inference = meta.get("inference")
    if inference is not None and not (isinstance(inference, dict)
                                      and isinstance(inference.get("mirror_average", False), bool)):
        problems.append(f"inference {inference!r} is not {{\"mirror_average\": true | false}}")
    if problems:
        raise BadInputError(f"{p}: malformed trailnav metadata ({'; '.join(problems)})")


def _detector_problems(meta: dict) -> list[str]:
    from ..perception.detect import NMS_MODES

    def ints(name, n):
        v = meta.get(name)
        return isinstance(v, list) and len(v) == n and all(isinstance(i, int) and not isinstance(i, bool) and i > 0
                                                           for i in v)

    problems = [f"{name} {meta.get(name)!r} is not {n} positive whole numbers"
                for name, n in (("input", 3), ("grid", 2)) if not ints(name, n)]
    classes, boxes = meta.get("classes"), meta.get("boxes")
    if not (isinstance(classes, list) and classes and all(isinstance(c, str) for c in classes)):
        problems.append(f"classes {classes!r} is not a list of class names")
    if not (isinstance(boxes, int) and not isinstance(boxes, bool) and boxes > 0):
        problems.append(f"boxes {boxes!r} is not a positive whole number")
    if not problems and meta.get("outputs") != meta["grid"][0] * meta["grid"][1] * (len(classes) + 5 * boxes):
        problems.append(f"outputs {meta.get('outputs')!r} does not fit a {meta['grid'][0]}x{meta['grid'][1]} grid "
                        f"of {boxes} boxes and {len(classes)} classes")
    decode = meta.get("decode", {})
    if not isinstance(decode, dict):
        problems.append(f"decode {decode!r} is not an object")
    else:
        for name in ("prob_threshold", "iou_threshold"):
            v = decode.get(name, 0.2)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v <= 1):
                problems.append(f"decode.{name} {v!r} is not in (0, 1]")
        if decode.get("nms", "redtail") not in NMS_MODES:
            problems.append(f"decode.nms {decode.get('nms')!r} is not one of {', '.join(NMS_MODES)}")
    return problems


def task_of(meta: dict) -> str:
    """"trail" or "detect": the kind of network a weights file holds (by its arch; files without one: trail)."""
    return "detect" if meta.get("arch") in nets.DETECTOR_ARCHS else meta.get("task", "trail")


_FOR_TASK = {"trail": "a trail network (TrailNet: `trailnav predict`, `fly`, ...)",
             "detect": "an object detector (`trailnav detect`)"}


def check_file_task(p: str | Path, meta: dict, task: str | None) -> None:
    """One line unless the file's network is of ``task`` ("trail", "detect"; None accepts either)."""
    held = task_of(meta)
    if task is not None and held != task:
        raise BadInputError(f"{p}: holds {meta.get('arch')} weights, {_FOR_TASK[held].split(' (')[0]}; this needs "
                            f"{_FOR_TASK[task]}")


def load_weights(path: str | Path, arch: str | None = None, task: str | None = "trail") -> tuple[nn.Module, dict]:
    """Build the network a weights file describes and load it (float32, eval mode) -> (model, meta).

    ``arch``: if given, a file holding another network is an error. ``task``: the kind of network the caller
    runs ("trail", the default; "detect"; None for either): a detector's file where a trail network is
    expected, or the reverse, is a one-line error. Every problem raises BadInputError naming the file: missing,
    not safetensors, truncated, not trailnav weights, other or unknown arch or task, tensors that do not fit
    the arch.
    """
    p = Path(path)
    _, meta = read_header(p)
    file_arch = meta.get("arch")
    if file_arch not in nets.ALL_ARCHS:
        raise BadInputError(f"{p}: weights of an unknown network {file_arch!r}")
    if meta.get("task", task_of(meta)) != task_of(meta):
        raise BadInputError(f"{p}: malformed trailnav metadata (task {meta['task']!r} but arch {file_arch})")
    check_file_task(p, meta, task)
    if arch is not None and file_arch != arch:
        raise BadInputError(f"{p}: holds {file_arch} weights, expected {arch}")
    if int(meta.get("version") or 0) > VERSION:
        raise BadInputError(f"{p}: weights format version {meta['version']} is newer than this trailnav")
    try:
        state = load_file(str(p))
    except (SafetensorError, OSError, ValueError) as e:
        raise BadInputError(f"{p}: cannot read tensors ({str(e).splitlines()[0]})") from None
    detector = task_of(meta) == "detect"
    outputs = int(meta.get("outputs") or nets.arch_info(file_arch, None)["outputs"])
    kw = {} if detector else {"outputs": outputs}
    with torch.device("meta"):  # shapes only: a random initialisation would be thrown away (seconds under load)
        model = nets.build(file_arch, **kw)
    if detector:
        _check_detector_fits(p, meta, model)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = sorted(k for k in set(expected) & set(state) if expected[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        detail = "; ".join(s for s in (
            f"missing {', '.join(missing[:3])}" + (" ..." if len(missing) > 3 else "") if missing else "",
            f"unexpected {', '.join(unexpected[:3])}" + (" ..." if len(unexpected) > 3 else "") if unexpected else "",
            f"wrong shape {', '.join(wrong[:3])}" if wrong else "") if s)
        raise BadInputError(f"{p}: tensors do not fit a {file_arch} network ({detail})")
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:  # a diverged training run: its predictions would be NaN, every frame
        raise BadInputError(f"{p}: weights contain NaN or inf ({', '.join(bad[:3])}{' ...' if len(bad) > 3 else ''})")
    model.load_state_dict(state, assign=True)
    if any(t.is_meta for t in (*model.parameters(), *model.buffers())):  # a tensor the file does not hold
        model = nets.build(file_arch, **kw)
        model.load_state_dict(state)
    return model.eval(), meta


def _check_detector_fits(p: Path, meta: dict, model: nn.Module) -> None:
    """A detector file's description must be its network's: the decode reads the grid, classes and input size."""
    said = (tuple(meta["input"]), tuple(meta["grid"]), meta["boxes"], len(meta["classes"]))
    has = (tuple(model.input_shape), tuple(model.grid), model.boxes, model.classes)
    if said != has:
        raise BadInputError(f"{p}: its metadata (input {said[0]}, grid {said[1]}, {said[2]} boxes, {said[3]} "
                            f"classes) does not describe a {meta['arch']} network (input {has[0]}, grid {has[1]}, "
                            f"{has[2]} boxes, {has[3]} classes)")


def load_detector(path: str | Path) -> tuple[nn.Module, dict]:
    """``load_weights`` for an object detector: a trail network's file is a one-line error."""
    return load_weights(path, task="detect")


def mirror_average_of(meta: dict, mirror: bool | None = None) -> bool:
    """Whether these weights are run with test-time mirror averaging: ``mirror`` if given, else what the file
    asks for (metadata ``"inference": {"mirror_average": true}``; off for files that do not say)."""
    if task_of(meta) == "detect":  # a flipped frame's boxes are not the frame's: there is nothing to average
        if mirror:
            raise BadInputError(f"{meta.get('arch')} is an object detector: mirror averaging is for trail networks")
        return False
    if mirror is not None:
        return bool(mirror)
    return bool((meta.get("inference") or {}).get("mirror_average", False))


def for_inference(model: nn.Module, meta: dict, mirror: bool | None = None) -> nn.Module:
    """The network as it is meant to run (``nets.MirrorAveraged`` when ``mirror_average_of``); training and
    calibration use the bare network from ``load_weights``."""
    return nets.MirrorAveraged(model).eval() if mirror_average_of(meta, mirror) else model


def load_for_inference(path: str | Path, mirror: bool | None = None, task: str | None = "trail"
                       ) -> tuple[nn.Module, dict]:
    """``load_weights`` (of ``task``) + ``for_inference``."""
    model, meta = load_weights(path, task=task)
    return for_inference(model, meta, mirror), meta


def model_digest(model: nn.Module) -> str:
    """A short hash of the weights (names, dtypes, values): keys caches of converted models."""
    h = hashlib.sha256()
    for k, v in model.state_dict().items():
        t = v.detach().cpu().contiguous()
        h.update(k.encode())
        h.update(str(t.dtype).encode())
        h.update(t.float().numpy().tobytes() if t.dtype == torch.bfloat16 else t.numpy().tobytes())
    return h.hexdigest()[:16]
