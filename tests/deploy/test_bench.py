"""`trailnav bench infer`: the JSON schema, the speedup arithmetic and the random-init fallback."""

import pytest

from trailnav.deploy.bench import bench_infer
from trailnav.deploy import weights
from trailnav.errors import TrailnavError


@pytest.mark.slow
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
    # the shipped configuration's per-frame cost (2 passes) beside one pass of the bare network
    for row in res["backends"].values():
        assert row["passes_per_frame"] == 2 and 0 < row["single_pass_ms"] <= row["single_pass_p90_ms"]
    assert fp32["single_pass_ms"] < fp32["median_ms"]  # torch runs the batch of 2 at about twice one pass's cost
    one = bare["backends"]["torch-fp32"]
    assert one["passes_per_frame"] == 1 and one["single_pass_ms"] == one["median_ms"]
    # the CPU and its instruction set, since the speeds hold for that ISA only
    from trailnav import cpu

    m = res["machine"]
    assert m["cpu"] == cpu.cpu_model() and m["flags"] == cpu.cpu_flags() and m["isa"] == cpu.isa_summary(m["flags"])
    assert "paper" not in res  # no other chip's number beside this one's


@pytest.mark.slow
def test_bench_cli_prints_the_cpu_its_isa_and_both_figures(tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "bench.json"
    r = subprocess.run([sys.executable, "-m", "trailnav", "bench", "infer", "--backends", "torch-fp32", "--iters", "2",
                        "--rounds", "1", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.read_text())
    m, row = res["machine"], res["backends"]["torch-fp32"]
    header = r.stdout.splitlines()[1]
    assert m["cpu"] in header and f"ISA {m['isa']}" in header
    line = next(s for s in r.stdout.splitlines() if s.strip().startswith("torch-fp32"))
    assert f"{row['median_ms']:.2f}" in line and f"{row['single_pass_ms']:.2f}" in line
    assert "TX1" not in r.stdout and "paper" not in r.stdout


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
