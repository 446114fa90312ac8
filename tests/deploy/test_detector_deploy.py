"""The object detector deployed: its weights files (metadata, the other task refused in one line), every backend
against torch-fp32, `trailnav detect` (JSON rows, overlays, bad inputs) and `bench infer` on a detector.

There is no trained detector: a fixed-seed yolo-small stands in, its batch-norm statistics set on smooth frames
(a random init's activations vanish, so every frame would give the same output) and its head scaled so that
some cells pass redtail's 0.2 threshold."""

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from trailnav import nets
from trailnav.deploy.backends import BACKENDS, create_backend
from trailnav.deploy.export import frame_preprocessor
from trailnav.deploy.weights import load_detector, load_weights, save_weights
from trailnav.errors import BadInputError
from trailnav.perception.detect import VOC_CLASSES

# Max |y - y_fp32| over the detector's 7200 outputs (class probabilities, sigmoid confidences and boxes, all in
# 0..1). bf16 and int8 as for TrailNet (tests/deploy/test_backends.py), a little wider: the values are not
# softmax-normalised heads but 7200 independent ones, and the max is over all of them.
TOLERANCE = {"torch-bf16": 0.1, "onnxruntime-fp32": 1e-5, "openvino-bf16": 0.1, "openvino-int8": 0.25}


def smooth_frames(seed, n, hw=(360, 640)):
    rng = np.random.default_rng(seed)
    return [np.clip(cv2.resize(rng.integers(0, 256, (6, 10, 3)).astype(np.float32), hw[::-1],
                               interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8) for _ in range(n)]


def stand_in_detector():
    model = nets.build("yolo-small", seed=0)
    prep = frame_preprocessor(model)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.momentum = None  # the plain mean over the batch below
    model.train()
    with torch.no_grad():
        model(torch.from_numpy(np.stack([prep(f) for f in smooth_frames(5, 16)])))
        model.head.weight *= 3
    return model.eval()


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("detector")
    model = stand_in_detector()
    path = save_weights(root / "det.safetensors", model, "yolo-small", provenance={"source": "test stand-in"})
    trail = save_weights(root / "giusti.safetensors", nets.build("giusti", seed=0), "giusti", provenance={})
    calib = root / "calib"
    calib.mkdir()
    for i, f in enumerate(smooth_frames(1, 4)):
        cv2.imwrite(str(calib / f"{i}.png"), f[..., ::-1])
    return {"root": root, "model": model, "path": path, "trail": trail, "calib": calib, "cache": root / "cache",
            "frames": smooth_frames(2, 3)}


def test_weights_file_describes_the_detector(setup):
    model, meta = load_detector(setup["path"])
    assert meta["task"] == "detect" and meta["arch"] == "yolo-small"
    assert meta["classes"] == list(VOC_CLASSES) and meta["classes"][14] == "person"
    assert meta["grid"] == [12, 20] and meta["boxes"] == 2 and meta["input"] == [3, 192, 320]
    assert meta["outputs"] == 7200 and meta["decode"] == {"prob_threshold": 0.2, "iou_threshold": 0.2,
                                                          "nms": "redtail"}
    x = torch.rand(1, 3, 192, 320) * 255
    with torch.no_grad():
        assert torch.equal(model(x), setup["model"](x))


def test_a_file_of_the_other_task_is_one_line(setup, tmp_path):
    with pytest.raises(BadInputError, match=r"holds yolo-small weights, an object detector; this needs a trail"):
        load_weights(setup["path"])  # where every trail-network command loads its model
    with pytest.raises(BadInputError, match=r"holds giusti weights, a trail network; this needs an object detector"):
        load_detector(setup["trail"])
    with pytest.raises(BadInputError, match="this needs an object detector"):
        create_backend("torch-fp32", setup["trail"], task="detect")
    with pytest.raises(BadInputError, match="this needs a trail network"):
        create_backend("torch-fp32", setup["path"])
    with pytest.raises(BadInputError, match="mirror averaging is for trail networks"):
        create_backend("torch-fp32", setup["path"], task="detect", mirror=True)
    # a description that does not fit the network is never written
    with pytest.raises(BadInputError, match="does not fit a 7x7 grid"):
        save_weights(tmp_path / "bad.safetensors", setup["model"], "yolo-small", provenance={}, grid=[7, 7])
    assert not (tmp_path / "bad.safetensors").exists()
    custom = save_weights(tmp_path / "c.safetensors", setup["model"], "yolo-small", provenance={},
                          decode={"prob_threshold": 0.5, "nms": "standard"})
    be = create_backend("torch-fp32", custom, task="detect")
    assert be.decode == {"prob_threshold": 0.5, "iou_threshold": 0.2, "nms": "standard"}
    assert all(r[1] >= 0.5 for f in setup["frames"] for r in be.rows(f))


@pytest.mark.slow
@pytest.mark.parametrize("name", BACKENDS[1:])
def test_backend_agrees_with_torch_fp32(setup, name):
    ref = create_backend("torch-fp32", setup["path"], task="detect")
    be = create_backend(name, setup["path"], task="detect", threads=2, cache_dir=setup["cache"],
                        calib=setup["calib"])
    assert be.task == "detect" and be.input_shape == (3, 192, 320) and not be.mirror
    prep = frame_preprocessor(setup["model"])
    x = np.stack([prep(f) for f in setup["frames"]])
    want, got = ref.infer(x), be.infer(x)
    assert got.shape == want.shape == (len(x), 7200)
    err = np.abs(got - want).max()
    assert err <= TOLERANCE[name], f"{name}: max output error {err:.4f}"
    assert np.ptp(want, axis=0).max() > 0.3  # the stand-in's output depends on the frame
    rows = [ref.rows(f) for f in setup["frames"]]
    assert all(len(r) for r in rows)  # boxes above the threshold, so the decode is exercised
    if name == "onnxruntime-fp32":  # the same fp32 graph: the same boxes, probabilities to float32 rounding
        for f, r in zip(setup["frames"], rows):
            got_rows = be.rows(f)
            np.testing.assert_array_equal(got_rows[:, [0, 2, 3, 4, 5]], r[:, [0, 2, 3, 4, 5]])
            np.testing.assert_allclose(got_rows[:, 1], r[:, 1], atol=1e-5)
    d = be.predict(setup["frames"][0], "rgb8", t=1.5)
    assert d.t == 1.5 and (d.image_width, d.image_height) == (640, 360)


def _trailnav(*args, cwd):
    env = dict(os.environ, OMP_NUM_THREADS="1", TRAILNAV_CACHE=str(cwd / "cache"))
    return subprocess.run([sys.executable, "-m", "trailnav", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def _video(path, frames, fps=10):
    import imageio_ffmpeg

    h, w = frames[0].shape[:2]
    g = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264", macro_block_size=1,
                                    ffmpeg_log_level="error")
    g.send(None)
    for f in frames:
        g.send(np.ascontiguousarray(f))
    g.close()


@pytest.mark.slow
def test_detect_cli_json_overlays_and_a_corrupt_image(setup, tmp_path):
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for i, f in enumerate(setup["frames"][:2]):
        cv2.imwrite(str(imgs / f"f{i}.png"), f[..., ::-1])
    (imgs / "broken.jpg").write_bytes(b"\xff\xd8 not a jpeg")
    _video(tmp_path / "clip.mp4", [cv2.resize(f, (320, 180)) for f in smooth_frames(3, 4)])
    (tmp_path / "bad.mp4").write_bytes(b"no video here")
    r = _trailnav("detect", imgs, "clip.mp4", "bad.mp4", "--model", setup["path"], "--json", "--out", "over",
                  cwd=tmp_path)
    assert r.returncode == 1, r.stderr[-2000:]  # two inputs failed; every other one was done
    lines = [json.loads(s) for s in r.stdout.splitlines()]
    errors = [s for s in r.stderr.splitlines() if s.startswith("error:")]
    assert len(errors) == 2 and "broken.jpg" in errors[0] and "bad.mp4: cannot open as a video" in errors[1]
    assert "2 of 8 inputs or frames failed" in r.stderr  # 3 images, 4 frames, 1 video that did not open
    images = [s for s in lines if "image" in s]
    assert [os.path.basename(s["image"]) for s in images] == ["broken.jpg", "f0.png", "f1.png"]
    assert "error" in images[0] and set(images[0]) == {"image", "error"}
    for s in images[1:] + [s for s in lines if "frame" in s]:
        assert {"width", "height", "rows", "names"} <= set(s)
        assert len(s["rows"]) == len(s["names"]) > 0
        for row, name in zip(s["rows"], s["names"]):
            assert len(row) == 6 and isinstance(row[0], int) and all(isinstance(v, int) for v in row[2:])
            assert name == VOC_CLASSES[row[0]] and 0.2 <= row[1] <= 1
            assert 0 <= row[2] < s["width"] and 0 <= row[3] < s["height"]
    # the CLI's rows are the backend's
    be = create_backend("torch-fp32", setup["path"], task="detect")
    want = be.rows(cv2.imread(str(imgs / "f0.png"))[..., ::-1].copy())
    assert images[1]["rows"] == [[int(v[0]), round(float(v[1]), 4), *map(int, v[2:])] for v in want]
    frames = [s for s in lines if "frame" in s]
    assert [s["frame"] for s in frames] == [0, 1, 2, 3] and frames[0]["width"] == 320
    summary = next(s for s in lines if "frames" in s)
    assert summary["frames"] == 4 and summary["frames_failed"] == 0
    for name in ("f0.png", "f1.png"):
        img = cv2.imread(str(tmp_path / "over" / name))
        assert img is not None and img.shape == (360, 640, 3)
    cap = cv2.VideoCapture(str(tmp_path / "over" / "clip.mp4"))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    assert sorted(p.name for p in (tmp_path / "over").iterdir()) == ["clip.mp4", "f0.png", "f1.png"]  # no .part


@pytest.mark.slow
@pytest.mark.parametrize("args,msg", [
    (["--model", "missing.safetensors"], "missing.safetensors: no such weights file"),
    (["--model", "{trail}"], "holds giusti weights, a trail network; this needs an object detector"),
    (["--model", "{det}", "--threshold", "0"], "--threshold must be in (0, 1]"),
    (["--model", "{det}", "--nms", "soft"], "--nms must be one of redtail, standard, none"),
    (["--model", "{det}", "--out", "one.png", "a.png", "b.png"], "--out one.png: a .png file holds the overlay"),
    (["--model", "{det}", "--out", "a.png"], "would overwrite the input a.png"),
])
def test_detect_cli_bad_command_lines(setup, tmp_path, args, msg):
    for name in ("a.png", "b.png"):
        cv2.imwrite(str(tmp_path / name), setup["frames"][0])
    args = [a.format(trail=setup["trail"], det=setup["path"]) for a in args]
    r = _trailnav("detect", *(args if "b.png" in args else [*args, "a.png"]), cwd=tmp_path)
    err = [s for s in r.stderr.splitlines() if s.strip()]
    assert r.returncode == 1 and err == [f"error: {err[0][7:]}"] and msg in err[0], r.stderr[-2000:]


@pytest.mark.slow
def test_bench_infer_times_a_detector(tmp_path, setup):
    from trailnav.deploy.bench import bench_infer

    res = bench_infer(["onnxruntime-fp32"], detector="yolo-small", iters=2, rounds=1, warmup=1,
                      cache_dir=tmp_path / "cache")
    assert res["model"] == "yolo-small" and res["task"] == "detect" and res["weights"] == "random-init"
    assert res["input"] == [3, 192, 320] and res["mirror_average"] is False
    assert list(res["backends"]) == ["torch-fp32", "onnxruntime-fp32"]
    assert all(b["passes_per_frame"] == 1 and b["median_ms"] > 0 for b in res["backends"].values())
    assert res["decode_ms"] > 0 and res["decode_rows"] >= 0
    from_file = bench_infer(["torch-fp32"], setup["path"], iters=1, rounds=1, warmup=0)
    assert from_file["task"] == "detect" and from_file["weights"] == str(setup["path"])
    with pytest.raises(BadInputError, match="not both"):
        bench_infer(["torch-fp32"], setup["path"], detector="yolo-small")
    with pytest.raises(BadInputError, match="mirror averaging"):
        bench_infer(["torch-fp32"], detector="yolo-small", mirror=True)
    with pytest.raises(BadInputError, match="is a trail network"):
        bench_infer(["torch-fp32"], detector="giusti")


def test_a_damaged_frame_mid_video_is_reported_and_skipped():
    """OpenCV's read fails on a damaged frame and then goes on; only a run of failures is the video's end."""
    from trailnav.deploy.detect_files import MAX_BAD_RUN, SkippingFrames

    class Cap:  # frames 0-2 good, 3 damaged, 4-5 good, then the end (read fails for ever)
        def __init__(self):
            self.script = [True, True, True, False, True, True]

        def read(self):
            ok = self.script.pop(0) if self.script else False
            return ok, (np.zeros((2, 2, 3), np.uint8) if ok else None)

    for declared in (6, None):  # the container's frame count, or none (the end found after a run of failures)
        frames = SkippingFrames(Cap(), declared=declared)
        got = [(i, f is not None) for i, f in frames]
        assert got == [(0, True), (1, True), (2, True), (3, False), (4, True), (5, True)], declared
        assert frames.decoded == 6 and frames.short_read(6) is None
    assert MAX_BAD_RUN >= 2
    sampled = SkippingFrames(Cap(), every=2, limit=2, declared=6)
    assert [(i, f is not None) for i, f in sampled] == [(0, True), (2, True)]


@pytest.mark.slow
def test_export_cli_writes_a_detector_that_its_runtimes_run_as_torch_does(setup, tmp_path):
    import onnxruntime as ort
    import openvino as ov

    onnx_path, xml_path = tmp_path / "det.onnx", tmp_path / "det.xml"
    for to, path in (("onnx", onnx_path), ("openvino", xml_path)):
        r = _trailnav("export", "--model", setup["path"], "--to", to, "--out", path, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert "yolo-small" in r.stdout
    x = np.stack([frame_preprocessor(setup["model"])(f) for f in setup["frames"][:1]]).astype(np.float32)
    want = create_backend("torch-fp32", setup["path"], task="detect").infer(x)  # the same file through torch
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {sess.get_inputs()[0].name: x})[0]
    assert got.shape == want.shape == (1, 7200) and np.abs(got - want).max() < 1e-4
    # f32 asked for: on a CPU with native bf16 (AMX, Zen 5's AVX512-BF16) OpenVINO computes in bf16 by default
    compiled = ov.Core().compile_model(str(xml_path), "CPU", {"INFERENCE_PRECISION_HINT": "f32"})
    assert np.abs(compiled(x)[0] - want).max() < 1e-4
    r = _trailnav("export", "--model", setup["path"], "--to", "onnx", "--out", tmp_path / "m.onnx", "--mirror",
                  cwd=tmp_path)
    assert r.returncode != 0 and "no mirror averaging" in r.stderr and len(r.stderr.strip().splitlines()) == 1
