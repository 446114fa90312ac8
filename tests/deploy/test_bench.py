"""`trailnav bench infer`: the JSON schema, the speedup arithmetic and the random-init fallback."""

import pytest

from trailnav.deploy.bench import bench_infer
from trailnav.deploy import weights
from trailnav.errors import TrailnavError


def test_bench_schema_and_speedups(monkeypatch, tmp_path):
    monkeypatch.delenv("TRAILNAV_MODEL", raising=False)
    monkeypatch.setattr(weights, "SHIPPED_MODEL", tmp_path / "absent.safetensors")  # a checkout without the model
    res = bench_infer(["openvino-bf16"], iters=4, rounds=2, warmup=1, cache_dir=tmp_path / "cache")
    assert list(res["backends"]) == ["torch-fp32", "openvino-bf16"]  # the reference is always measured, first
    assert res["weights"] == "random-init" and res["batch"] == 1 and res["threads"] == 2
    assert res["mirror_average"] is True  # the random-init stand-in is timed as the shipped model runs
    bare = bench_infer(["openvino-bf16"], iters=2, rounds=1, warmup=1, cache_dir=tmp_path / "cache", mirror=False)
    assert bare["mirror_average"] is False
    fp32, ov = res["backends"]["torch-fp32"], res["backends"]["openvino-bf16"]
    assert fp32["speedup"] == 1.0 and fp32["n"] == ov["n"] == 4
    assert ov["speedup"] == pytest.approx(fp32["median_ms"] / ov["median_ms"], rel=0.01)
    assert 0 < ov["median_ms"] <= ov["p90_ms"]
    assert len(res["load_avg_before"]) == 3 and res["machine"]["cores"] >= 1


def test_bench_unknown_backend():
    with pytest.raises(TrailnavError, match="unknown backend"):
        bench_infer(["tensorrt-fp16"])


def test_a_trailnav_model_that_names_no_file_is_an_error_not_a_random_network(monkeypatch, tmp_path):
    from trailnav.deploy.photo_demo import run_photo_demo

    monkeypatch.setenv("TRAILNAV_MODEL", str(tmp_path / "typo.safetensors"))
    with pytest.raises(TrailnavError, match="no trained model at TRAILNAV_MODEL="):
        bench_infer(["torch-fp32"], iters=1, rounds=1, warmup=0)
    with pytest.raises(TrailnavError, match="no trained model at TRAILNAV_MODEL="):
        run_photo_demo(None, tmp_path / "out", warn=lambda m: None)
    assert not (tmp_path / "out").exists()
