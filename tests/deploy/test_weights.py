"""Weights files: round trip, reduced-precision storage, and one clear error per kind of bad file."""

import json
import struct

import pytest
import torch

from trailnav import nets
from trailnav.deploy import weights
from trailnav.deploy.weights import default_model_path, load_weights, read_header, save_weights
from trailnav.errors import BadInputError, TrailnavError


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    d = tmp_path_factory.mktemp("w")
    model = nets.build("trailnet", seed=0)
    path = save_weights(d / "tn.safetensors", model, "trailnet", provenance={"source": "test", "seed": 0},
                        note="hello")
    return model, path


def test_round_trip_is_exact_and_described(saved):
    model, path = saved
    loaded, meta = load_weights(path)
    for (k, a), (k2, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(a, b)
    assert meta["arch"] == "trailnet" and meta["outputs"] == 6 and meta["input"] == [3, 180, 320]
    assert meta["pooling"] == "avg 3x3/1" and meta["class_order"]["lo"] == ["left", "centre", "right"]
    assert meta["provenance"] == {"source": "test", "seed": 0} and meta["note"] == "hello"
    assert meta["params"] == 11_270_022
    assert not loaded.training


def test_saved_weights_follow_the_umask_not_safetensors_0600(saved):
    import os
    import stat

    mask = os.umask(0o022)
    os.umask(mask)
    mode = stat.S_IMODE(os.stat(saved[1]).st_mode)
    assert mode == 0o666 & ~mask  # 0600 kept a deploy user (or a copy to the drone) from reading them


@pytest.mark.parametrize("arch", ["giusti", "resnet18", "squeezenet"])
def test_round_trip_other_archs_keeps_outputs_and_bn_stats(arch, tmp_path):
    model = nets.build(arch, seed=2)
    for m in model.modules():  # non-trivial batch-norm statistics must survive too
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-1, 1)
    loaded, meta = load_weights(save_weights(tmp_path / "m.safetensors", model, arch, provenance={}))
    a, b = model.state_dict(), loaded.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert meta["outputs"] == model.outputs == loaded.outputs


@pytest.mark.parametrize("dtype,tol", [("float16", 1e-3), ("bfloat16", 1e-2)])
def test_half_precision_storage_loads_as_fp32_and_halves_the_file(saved, tmp_path, dtype, tol):
    model, full = saved
    path = save_weights(tmp_path / "h.safetensors", model, "trailnet", provenance={}, dtype=dtype)
    assert path.stat().st_size < 0.51 * full.stat().st_size
    loaded, meta = load_weights(path)
    assert meta["stored_dtype"] == dtype
    w = loaded.layer4[1].conv2.weight
    assert w.dtype == torch.float32
    assert (w - model.layer4[1].conv2.weight).abs().max() < tol * model.layer4[1].conv2.weight.abs().max()


def test_truncated_file(saved, tmp_path):
    _, path = saved
    bad = tmp_path / "cut.safetensors"
    bad.write_bytes(path.read_bytes()[:1_000_000])
    with pytest.raises(BadInputError, match=r"cut\.safetensors: truncated weights file"):
        load_weights(bad)


def test_file_of_another_arch(saved, tmp_path):
    path = save_weights(tmp_path / "g.safetensors", nets.build("giusti"), "giusti", provenance={})
    with pytest.raises(BadInputError, match=r"g\.safetensors: holds giusti weights, expected trailnet"):
        load_weights(path, arch="trailnet")


def test_metadata_lies_about_the_arch(saved, tmp_path):
    # Giusti tensors described as trailnet: the tensors must not fit.
    path = tmp_path / "liar.safetensors"
    save_weights(path, nets.build("giusti"), "giusti", provenance={})
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    meta = json.loads(header["__metadata__"]["trailnav"])
    meta["arch"], meta["outputs"] = "trailnet", 6
    header["__metadata__"]["trailnav"] = json.dumps(meta)
    new = json.dumps(header).encode()
    new += b" " * (-len(new) % 8)
    path.write_bytes(struct.pack("<Q", len(new)) + new + raw[8 + n:])
    with pytest.raises(BadInputError, match=r"liar\.safetensors: tensors do not fit a trailnet network"):
        load_weights(path)


def _rewrite_meta(src, dst, edit):
    """``src`` with its trailnav metadata replaced by ``edit(meta)`` (any JSON value), written to ``dst``."""
    raw = src.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    header["__metadata__"]["trailnav"] = json.dumps(edit(json.loads(header["__metadata__"]["trailnav"])))
    new = json.dumps(header).encode()
    new += b" " * (-len(new) % 8)
    dst.write_bytes(struct.pack("<Q", len(new)) + new + raw[8 + n:])
    return dst


@pytest.mark.parametrize("edit,msg", [
    (lambda m: [1, 2], "not trailnav weights"),
    (lambda m: {**m, "version": "abc"}, r"malformed trailnav metadata \(version 'abc' is not a whole number"),
    (lambda m: {**m, "outputs": None}, None),  # absent outputs: the arch's own count
    (lambda m: {**m, "outputs": "abc"}, r"malformed trailnav metadata \(outputs 'abc'"),
    (lambda m: {**m, "outputs": 7}, r"outputs 7 is not 3 or 6"),
    (lambda m: {**m, "inference": "yes"}, r"inference 'yes' is not"),
    (lambda m: {**m, "inference": {"mirror_average": "no"}}, r"inference .* is not"),  # "no" would read as true
])
def test_malformed_metadata_is_one_line_naming_the_field(saved, tmp_path, edit, msg):
    path = _rewrite_meta(saved[1], tmp_path / "m.safetensors", edit)
    if msg is None:
        assert load_weights(path)[0].outputs == 6
        return
    with pytest.raises(BadInputError, match=rf"m\.safetensors: .*{msg}"):
        load_weights(path)


def test_nan_weights_are_refused_at_load(saved, tmp_path):
    model = nets.build("trailnet", seed=0)
    with torch.no_grad():
        model.head_lo.weight[0, 0] = float("nan")
    path = save_weights(tmp_path / "diverged.safetensors", model, "trailnet", provenance={})
    with pytest.raises(BadInputError, match=r"diverged\.safetensors: weights contain NaN or inf \(head_lo.weight\)"):
        load_weights(path)


def test_a_file_cut_inside_its_header_is_called_truncated(saved, tmp_path):
    bad = tmp_path / "cut.safetensors"
    bad.write_bytes(saved[1].read_bytes()[:1000])  # the header alone is longer
    with pytest.raises(BadInputError, match=r"cut\.safetensors: truncated weights file"):
        load_weights(bad)


@pytest.mark.parametrize("content,msg", [
    (b"", "too short"),
    (b"\x89PNG\r\n\x1a\n" + b"\x00" * 100, "not a safetensors weights file"),
    (struct.pack("<Q", 10) + b"not json!!", "header is not JSON"),
])
def test_not_weights(tmp_path, content, msg):
    path = tmp_path / "x.safetensors"
    path.write_bytes(content)
    with pytest.raises(BadInputError, match=rf"x\.safetensors: .*{msg}"):
        load_weights(path)


def test_plain_safetensors_without_description(tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "plain.safetensors"
    save_file({"w": torch.zeros(3)}, str(path))
    with pytest.raises(BadInputError, match="plain.safetensors: a safetensors file but not trailnav weights"):
        read_header(path)


def test_missing_file(tmp_path):
    with pytest.raises(BadInputError, match=r"nope\.safetensors: no such weights file"):
        load_weights(tmp_path / "nope.safetensors")


def test_default_model_path(monkeypatch, tmp_path, saved):
    monkeypatch.setenv("TRAILNAV_MODEL", str(tmp_path / "absent.safetensors"))
    with pytest.raises(TrailnavError, match="no trained model"):
        default_model_path()
    monkeypatch.setenv("TRAILNAV_MODEL", str(saved[1]))
    assert default_model_path() == saved[1]
    monkeypatch.delenv("TRAILNAV_MODEL")
    assert weights.SHIPPED_MODEL.parts[-2:] == ("models", "trailnet.safetensors")
    assert (weights.REPO_ROOT / "pyproject.toml").is_file()


def test_inference_mirror_averaging_follows_the_metadata_unless_overridden(tmp_path):
    model = nets.build("giusti", seed=0)
    plain = save_weights(tmp_path / "plain.safetensors", model, "giusti", provenance={})
    mirrored = save_weights(tmp_path / "mirrored.safetensors", model, "giusti", provenance={},
                            inference={"mirror_average": True})
    assert not isinstance(weights.load_for_inference(plain)[0], nets.MirrorAveraged)
    assert isinstance(weights.load_for_inference(plain, mirror=True)[0], nets.MirrorAveraged)
    assert isinstance(weights.load_for_inference(mirrored)[0], nets.MirrorAveraged)
    assert not isinstance(weights.load_for_inference(mirrored, mirror=False)[0], nets.MirrorAveraged)
    bare, meta = load_weights(mirrored)  # what training and calibration get: the network itself
    assert not isinstance(bare, nets.MirrorAveraged) and meta["inference"] == {"mirror_average": True}


def test_a_training_checkpoint_given_for_weights_says_which_file_to_use(tmp_path):
    ckpt = tmp_path / "last.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(3)}}, ckpt)
    with pytest.raises(BadInputError, match=r"last\.ckpt: a training checkpoint, not a weights file; use the run's "
                                            r"model\.safetensors"):
        load_weights(ckpt)
