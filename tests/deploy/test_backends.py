"""Every backend agrees with torch-fp32 on the same frames (same winning class, probabilities within a stated
tolerance), the export CLI writes loadable models, and converted models are cached."""

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
import torch

from trailnav import nets
from trailnav.deploy.backends import BACKENDS, create_backend
from trailnav.deploy.weights import save_weights
from trailnav.errors import BadInputError

from shared_data import shared_path

# Max |p - p_fp32| per backend over all 6 probabilities. bf16 keeps 8 mantissa bits (relative error ~4e-3 per
# op, ~20 layers deep); int8 has ~1% steps per tensor, amplified here by the 8x heads (redtail's own int8 test
# allows 0.1 and its int8 outputs differ from fp32 by up to 0.25). ONNX Runtime computes the same fp32 graph.
TOLERANCE = {"torch-fp32": 0.0, "torch-bf16": 0.06, "onnxruntime-fp32": 1e-5, "openvino-bf16": 0.06,
             "openvino-int8": 0.15}


def smooth_frames(seed, n, hw=(180, 320)):
    """Low-frequency random colour fields (camera-like statistics, unlike white noise), uint8 RGB."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        small = rng.integers(0, 256, (5 + rng.integers(4), 8 + rng.integers(6), 3)).astype(np.float32)
        out.append(np.clip(cv2.resize(small, hw[::-1], interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8))
    return out


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """A fixed-seed TrailNet with its heads scaled 8x, so outputs are decisive (not near-uniform) but not saturated."""
    root = tmp_path_factory.mktemp("backends")
    model = nets.build("trailnet", seed=0)
    with torch.no_grad():
        model.head_vo.weight *= 8
        model.head_lo.weight *= 8
    path = save_weights(root / "tn.safetensors", model, "trailnet", provenance={"source": "test, scaled heads"})
    calib = root / "calib"
    calib.mkdir()
    for i, f in enumerate(smooth_frames(1, 8)):
        cv2.imwrite(str(calib / f"frame{i}.png"), f[..., ::-1])
    frames = smooth_frames(2, 5, (360, 640))
    real = shared_path("realdata/redtail_tests", optional=True)  # real photos widen the frames (CI: required)
    frames += [cv2.imread(str(p))[..., ::-1].copy() for p in sorted(real.glob("*.jpg"))] if real else []
    small = save_weights(root / "giusti.safetensors", nets.build("giusti", seed=0), "giusti", provenance={})
    return {"path": path, "small": small, "calib": calib, "frames": frames, "cache": root / "cache"}


@pytest.fixture(scope="module")
def reference(setup):
    be = create_backend("torch-fp32", setup["path"])
    return np.array([be.predict(f).raw for f in setup["frames"]])


@pytest.mark.slow
@pytest.mark.parametrize("name", BACKENDS[1:])
def test_backend_agrees_with_torch_fp32(setup, reference, name):
    be = create_backend(name, setup["path"], threads=2, cache_dir=setup["cache"], calib=setup["calib"])
    got = np.array([be.predict(f).raw for f in setup["frames"]])
    err = np.abs(got - reference).max()
    assert err <= TOLERANCE[name], f"{name}: max prob error {err:.4f}"
    for head in (slice(0, 3), slice(3, 6)):
        ref, out = reference[:, head], got[:, head]
        top2 = np.sort(ref, axis=1)[:, -2:]
        decisive = top2[:, 1] - top2[:, 0] > 2 * TOLERANCE[name]  # a near-tie may flip within tolerance
        assert decisive.sum() >= len(ref) // 3  # the test net is not near-uniform
        assert (ref.argmax(1) == out.argmax(1))[decisive].all(), name
    assert np.allclose(got.reshape(len(got), 2, 3).sum(-1), 1, atol=1e-3)


def test_backend_batch_and_single_agree(setup):
    be = create_backend("openvino-bf16", setup["path"], cache_dir=setup["cache"])
    from trailnav.perception.trail import preprocess_batch

    x = preprocess_batch(setup["frames"][:3])
    assert np.allclose(be.infer(x), np.concatenate([be.infer(x[i:i + 1]) for i in range(3)]), atol=1e-6)


@pytest.mark.slow
def test_converted_models_are_cached_by_weights_hash(setup):
    # (a cache hit when the agreement tests ran first)
    create_backend("openvino-int8", setup["path"], cache_dir=setup["cache"], calib=setup["calib"])
    entries = sorted(p.name for p in next(setup["cache"].iterdir()).iterdir())
    assert "onnx" in entries and any(e.startswith("openvino-int8-") for e in entries)
    onnx_file = next(setup["cache"].glob("*/onnx/model.onnx"))
    mtime = onnx_file.stat().st_mtime_ns
    create_backend("onnxruntime-fp32", setup["path"], cache_dir=setup["cache"])
    assert onnx_file.stat().st_mtime_ns == mtime  # reused, not re-exported
    # int8 without --calib reuses the cached calibration of these weights, and it really is quantized
    be = create_backend("openvino-int8", setup["path"], cache_dir=setup["cache"])
    import openvino as ov

    ops = ov.Core().read_model(str(be.path)).get_ops()
    assert "FakeQuantize" in {op.get_type_name() for op in ops}
    # 7-bit weights in every layer (NNCF's overflow fix): full-range int8 weights overflow the int16 sums of
    # CPUs without VNNI (a max prob error of 0.99 on an AVX2-only EPYC), whichever CPU quantized the model.
    weights = [op.get_data() for op in ops if op.get_type_name() == "Constant" and op.get_element_type() == ov.Type.i8]
    assert len(weights) >= 15 and max(int(np.abs(w.astype(np.int16)).max()) for w in weights) <= 64


def _kl(ref, got):
    return float((ref * (np.log(np.clip(ref, 1e-12, None)) - np.log(np.clip(got, 1e-12, None)))).sum(1).mean())


@pytest.mark.slow
def test_int8_restores_the_float_networks_confidence_with_a_temperature_per_head(setup):
    from trailnav.deploy.export import load_calibration_frames

    be = create_backend("openvino-int8", setup["path"], cache_dir=setup["cache"], calib=setup["calib"])
    temps = be.temperatures
    assert set(temps) == {"vo", "lo"} and all(0.05 <= t <= 20 for t in temps.values())
    x = load_calibration_frames(setup["calib"])
    ref = create_backend("torch-fp32", setup["path"]).infer(x)
    got = be.infer(x)
    for h, head in enumerate(("vo", "lo")):
        cols = slice(3 * h, 3 * h + 3)
        # undo the IR's temperature: softmax(log p * T) is what int8 gave before it
        z = np.log(np.clip(got[:, cols], 1e-12, None)) * temps[head]
        raw = np.exp(z - z.max(1, keepdims=True))
        raw /= raw.sum(1, keepdims=True)
        assert _kl(ref[:, cols], got[:, cols]) <= _kl(ref[:, cols], raw) + 1e-6, head  # the fit's optimum


@pytest.mark.slow
def test_softmax_temperature_in_an_ir_divides_each_heads_logits():
    import openvino as ov

    from trailnav.deploy import export

    model = nets.build("squeezenet", seed=0).eval()
    x = (torch.rand(3, *nets.INPUT_SHAPE, generator=torch.Generator().manual_seed(0)) * 255)
    with torch.no_grad():
        logits = model(x)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        ov_model = ov.convert_model(str(export.export_onnx(model, Path(d) / "m.onnx")))
    ov_model = export.with_softmax_temperatures(ov_model, {"vo": 2.0, "lo": 0.5})
    assert export.read_temperatures(ov_model) == {"vo": 2.0, "lo": 0.5}
    got = ov.Core().compile_model(ov_model, "CPU", {"INFERENCE_PRECISION_HINT": "f32"})(x.numpy())[0]
    want = torch.cat([torch.softmax(logits[:, :3] / 2.0, 1), torch.softmax(logits[:, 3:] / 0.5, 1)], 1)
    assert np.allclose(got, want.numpy(), atol=1e-4)


@pytest.mark.slow
def test_a_benchmarks_latency_only_int8_model_is_never_reused_for_flying(tmp_path):
    from trailnav.deploy.bench import synthetic_frames
    from trailnav.perception.trail import preprocess

    model = nets.build("giusti", seed=0)
    frames = np.stack([preprocess(f) for f in synthetic_frames(4, seed=1)])
    bench = create_backend("openvino-int8", model=model, cache_dir=tmp_path, calib_frames=frames, latency_only=True)
    # without frames of its own and nothing cached but the benchmark's: the frames shipped with trailnav
    shipped = create_backend("openvino-int8", model=model, cache_dir=tmp_path)
    assert "latency-only" in bench.path.parent.name and "latency-only" not in shipped.path.parent.name
    given = create_backend("openvino-int8", model=model, cache_dir=tmp_path, calib_frames=frames)
    assert given.path != shipped.path  # another calibration, another model
    reused = create_backend("openvino-int8", model=model, cache_dir=tmp_path)
    assert reused.path == given.path and reused.temperatures["vo"] > 0  # the newest int8 model of these weights


def test_torch_bf16_warns_where_the_cpu_would_emulate_it(monkeypatch):
    from trailnav import cpu

    monkeypatch.setattr(cpu, "native_bf16", lambda: False)
    with pytest.warns(RuntimeWarning, match="no native bf16"):
        create_backend("torch-bf16", model=nets.build("giusti", seed=0))


def test_the_shipped_int8_calibration_is_training_world_frames_the_network_reads(tmp_path):
    from trailnav.deploy.backends import shipped_calibration
    from trailnav.deploy.export import load_calibration_frames

    frames = load_calibration_frames(shipped_calibration())
    assert frames.shape == (128, 3, 180, 320) and frames.std() > 10  # real pictures, not blank ones
    assert (shipped_calibration() / "README.md").read_text().count("--split train") == 2
    with pytest.raises(BadInputError, match="unknown backend"):
        create_backend("tensorrt", model=nets.build("giusti", seed=0))


@pytest.mark.slow
def test_export_cli_onnx_has_softmax_and_one_file(setup, tmp_path):
    out = tmp_path / "tn.onnx"
    r = subprocess.run([sys.executable, "-m", "trailnav", "export", "--model", str(setup["small"]), "--to", "onnx",
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tn.onnx"]  # weights inside, no .data file
    g = onnx.load(str(out))
    assert [i.name for i in g.graph.input] == ["data"] and [o.name for o in g.graph.output] == ["out"]
    assert "Softmax" in {n.op_type for n in g.graph.node}
    import onnxruntime as ort

    x = np.random.default_rng(0).uniform(0, 255, (2, 3, 180, 320)).astype(np.float32)
    probs = ort.InferenceSession(str(out)).run(None, {"data": x})[0]
    from trailnav.deploy.weights import load_weights

    with torch.no_grad():
        ref = nets.probabilities(load_weights(setup["small"])[0](torch.from_numpy(x))).numpy()
    assert probs.shape == (2, 3) and np.abs(probs - ref).max() < 1e-5


@pytest.mark.slow
def test_export_cli_openvino(setup, tmp_path):
    out = tmp_path / "g.xml"
    r = subprocess.run([sys.executable, "-m", "trailnav", "export", "--model", str(setup["small"]), "--to",
                        "openvino", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and out.with_suffix(".bin").is_file()
    import openvino as ov

    x = np.random.default_rng(0).uniform(0, 255, (1, 3, 180, 320)).astype(np.float32)
    got = ov.Core().compile_model(str(out), "CPU", {"INFERENCE_PRECISION_HINT": "f32"})({0: x})[0]
    from trailnav.deploy.weights import load_weights

    with torch.no_grad():
        ref = nets.probabilities(load_weights(setup["small"])[0](torch.from_numpy(x))).numpy()
    assert np.abs(got - ref).max() < 1e-4
    q = subprocess.run([sys.executable, "-m", "trailnav", "export", "--model", str(setup["small"]), "--to",
                        "openvino", "--int8", "--calib", str(setup["calib"]), "--out", str(tmp_path / "q.xml")],
                       capture_output=True, text=True, timeout=300)
    assert q.returncode == 0, q.stderr
    assert "temperatures vo " in q.stdout  # an exported int8 file carries them (one head here)
    from trailnav.deploy.export import read_temperatures

    assert set(read_temperatures(ov.Core().read_model(str(tmp_path / "q.xml")))) == {"vo"}
    bad = subprocess.run([sys.executable, "-m", "trailnav", "export", "--model", str(setup["small"]), "--to",
                          "onnx", "--int8", "--out", str(tmp_path / "x.onnx")], capture_output=True, text=True)
    assert bad.returncode == 1 and "--int8 needs --to openvino" in bad.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", ["torch-fp32", "onnxruntime-fp32", "openvino-bf16"])
def test_mirror_averaged_backend_treats_a_mirrored_frame_as_the_mirror_image(setup, tmp_path, name):
    """With the weights' inference.mirror_average flag every backend (exported graphs included) predicts for the
    mirrored frame exactly the left/right swap of its prediction for the frame; without it, it does not."""
    model = nets.build("trailnet", seed=0)
    with torch.no_grad():
        model.head_vo.weight *= 8
        model.head_lo.weight *= 8
    path = save_weights(tmp_path / "m.safetensors", model, "trailnet", provenance={},
                        inference={"mirror_average": True})
    frame = setup["frames"][-1]
    tol = 1e-4 if name != "openvino-bf16" else 0.03
    be = create_backend(name, path, cache_dir=setup["cache"])
    assert be.mirror and "mirror-averaged" in repr(be)
    p, q = (np.array(be.predict(f).raw) for f in (frame, frame[:, ::-1].copy()))
    assert np.abs(q - p[nets.mirror_permutation(6)]).max() < tol
    bare = create_backend(name, path, cache_dir=setup["cache"], mirror=False)
    p, q = (np.array(bare.predict(f).raw) for f in (frame, frame[:, ::-1].copy()))
    assert not bare.mirror and np.abs(q - p[nets.mirror_permutation(6)]).max() > 0.05


def test_an_explicit_mirror_off_unwraps_a_model_handed_in_wrapped(setup):
    model = nets.build("trailnet", seed=0).eval()
    wrapped = nets.MirrorAveraged(model).eval()
    assert create_backend("torch-fp32", model=wrapped).mirror  # None: as handed in
    bare = create_backend("torch-fp32", model=wrapped, mirror=False)
    frame = setup["frames"][-1]
    ref = create_backend("torch-fp32", model=model, mirror=False)
    assert not bare.mirror and np.array_equal(np.array(bare.predict(frame).raw), np.array(ref.predict(frame).raw))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["onnxruntime-fp32", "openvino-bf16"])
def test_a_corrupt_cached_conversion_is_rebuilt_once_not_a_failure_for_ever(setup, tmp_path, name):
    cache_dir = tmp_path / "cache"
    first = create_backend(name, setup["small"], cache_dir=cache_dir)
    frame = setup["frames"][0]
    expected = first.predict(frame).raw
    del first  # a runtime may still map the file it read; replace it (a new inode), never rewrite it in place
    (onnx_file,) = cache_dir.glob("*/onnx/model.onnx")
    garbage = onnx_file.with_name("garbage")
    garbage.write_bytes(b"\x00garbage, as a killed writer or a bad disk leaves it")
    os.replace(garbage, onnx_file)
    # another conversion of the same weights (an int8 model calibrated on some frames) is not this one's
    # problem: only the entry that failed is rebuilt, so that model needs no new --calib afterwards
    sibling = onnx_file.parent.parent / "openvino-int8-ovf-t-0123456789ab" / "model.xml"
    sibling.parent.mkdir()
    sibling.write_text("<net/>")
    with pytest.warns(RuntimeWarning, match="cannot be used .* rebuilding it"):
        again = create_backend(name, setup["small"], cache_dir=cache_dir)
    np.testing.assert_allclose(again.predict(frame).raw, expected, atol=1e-5)
    assert onnx.load(str(onnx_file)).graph.node  # the rebuilt file is a real model again
    assert sibling.read_text() == "<net/>"
