"""The thin CLI commands: train, eval --json, data augment-preview / inspect."""

import json

import cv2
import pytest
import torch
from typer.testing import CliRunner

from learn_data import make_idsia, make_lateral
from trailnav import nets
from trailnav.cli import app
from trailnav.deploy.weights import save_weights

runner = CliRunner()


@pytest.mark.slow
def test_eval_json_reports_each_head_the_folder_has(tmp_path):
    data = make_idsia(tmp_path / "d", trails=("001",), n=3)
    make_lateral(tmp_path / "d", trails=("002",), n=2)
    model = save_weights(tmp_path / "m.safetensors", nets.build("trailnet", seed=0), "trailnet", provenance={})
    plot = tmp_path / "cal.png"
    r = runner.invoke(app, ["eval", "--model", str(model), "--data", str(data), "--json", "--plot", str(plot),
                            "--workers", "0"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output.strip().splitlines()[-1])
    assert out["vo"]["n"] == 9 and out["lo"]["n"] == 6
    assert sum(map(sum, out["vo"]["confusion"])) == 9
    assert 1 / 3 <= out["vo"]["mean_max_prob"] <= 1 and 0 <= out["lo"]["accuracy"] <= 1
    assert cv2.imread(str(plot)) is not None
    assert out["mirror_average"] is False  # the file does not ask for it


def test_eval_runs_mirror_averaged_when_the_weights_ask_unless_told_not_to(tmp_path):
    data = make_idsia(tmp_path / "d", trails=("001",), n=2)
    model = save_weights(tmp_path / "m.safetensors", nets.build("giusti", seed=0), "giusti", provenance={},
                         inference={"mirror_average": True})
    args = ["eval", "--model", str(model), "--data", str(data), "--json", "--plot", str(tmp_path / "c.png"),
            "--workers", "0"]
    on = runner.invoke(app, args)
    off = runner.invoke(app, args + ["--no-mirror"])
    assert on.exit_code == 0 and off.exit_code == 0, on.output + off.output
    on, off = (json.loads(r.output.strip().splitlines()[-1]) for r in (on, off))
    assert on["mirror_average"] is True and off["mirror_average"] is False
    assert on["vo"]["n"] == off["vo"]["n"] == 6


@pytest.mark.slow
def test_eval_a_deployment_backend_scores_the_same_frames(tmp_path, monkeypatch):
    monkeypatch.setenv("TRAILNAV_CACHE", str(tmp_path / "cache"))
    data = make_idsia(tmp_path / "d", trails=("001",), n=3)
    net = nets.build("giusti", seed=0)
    with torch.no_grad():
        net.head_vo.weight *= 300  # decisive outputs, so agreement means something
    model = save_weights(tmp_path / "m.safetensors", net, "giusti", provenance={})
    base = ["eval", "--model", str(model), "--data", str(data), "--json", "--workers", "0"]

    def run(*extra):
        r = runner.invoke(app, base + ["--plot", str(tmp_path / f"c{len(extra)}.png"), *extra])
        assert r.exit_code == 0, r.output
        return json.loads(r.output.strip().splitlines()[-1])

    ref, ort = run(), run("--backend", "onnxruntime-fp32")
    assert ort["backend"] == "onnxruntime-fp32" and ref["backend"] == "torch (32)"
    assert ort["vo"]["confusion"] == ref["vo"]["confusion"] and ort["vo"]["n"] == 9
    assert abs(ort["vo"]["mean_max_prob"] - ref["vo"]["mean_max_prob"]) < 1e-4
    assert 0.4 < ref["vo"]["mean_max_prob"]  # not near-uniform
    calib = tmp_path / "calib"
    calib.mkdir()
    for i, f in enumerate(sorted(data.rglob("*.jpg"))[:4]):
        (calib / f"f{i}.jpg").write_bytes(f.read_bytes())
    q = run("--backend", "openvino-int8", "--calib", str(calib))
    assert q["vo"]["n"] == 9 and abs(q["vo"]["mean_max_prob"] - ref["vo"]["mean_max_prob"]) < 0.1
    assert set(q["int8_temperatures"]) == {"vo"} and "int8_temperatures" not in ort
    r = runner.invoke(app, base + ["--calib", str(calib)])
    assert r.exit_code != 0 and "--backend openvino-int8" in str(r.exception or r.output)


def test_train_cli_writes_a_run_folder(tmp_path):
    data = make_idsia(tmp_path / "d", trails=("001",), n=2)
    r = runner.invoke(app, ["train", "--stage", "vo", "--arch", "giusti", "--data", str(data), "--out",
                            str(tmp_path / "run"), "--max-steps", "1", "--batch-size", "6", "--workers", "0",
                            "--no-progress"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "run" / "model.safetensors").is_file()
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["global_step"] == 1
    # --resume takes the network, stage and optimiser from the run: none of them needs repeating
    r = runner.invoke(app, ["train", "--data", str(data), "--out", str(tmp_path / "run"), "--resume", "--max-steps", "2",
                            "--batch-size", "6", "--workers", "0", "--no-progress"])
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["global_step"] == 2
    assert json.loads((tmp_path / "run" / "run.json").read_text())["config"]["arch"] == "giusti"


def test_augment_preview_and_inspect(tmp_path):
    data = make_idsia(tmp_path / "d", trails=("001",), n=2)
    out = tmp_path / "p.png"
    r = runner.invoke(app, ["data", "augment-preview", str(data), "--out", str(out), "--n", "2", "--per-image", "3"])
    assert r.exit_code == 0, r.output
    img = cv2.imread(str(out))
    assert img.shape[0] == 2 * (180 + 18) and img.shape[1] == 4 * (320 + 2)
    r = runner.invoke(app, ["data", "inspect", str(data)])
    assert json.loads(r.output)["vo"] == {"0": 2, "1": 2, "2": 2}


def test_augment_preview_skips_an_unreadable_frame_and_checks_its_counts(tmp_path):
    from trailnav.errors import BadInputError
    from trailnav.learn.preview import augment_preview

    data = make_idsia(tmp_path / "d", trails=("001",), n=2)
    frames = sorted(data.rglob("*.jpg"))
    frames[0].write_bytes(b"junk")
    out = augment_preview(data, tmp_path / "p.png", n=6, per_image=1)  # 5 readable of 6: a grid of 5 rows
    assert cv2.imread(str(out)).shape[0] == 5 * (180 + 18)
    with pytest.raises(BadInputError, match="--n must be 1-64"):  # was a ValueError from numpy
        augment_preview(data, tmp_path / "q.png", n=0)
    for f in frames:
        f.write_bytes(b"junk")
    with pytest.raises(BadInputError, match="none of the 6 images could be read"):
        augment_preview(data, tmp_path / "q.png", n=2)


def test_eval_names_the_plot_by_run_and_a_folder_of_unreadable_frames_in_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default plot goes under ./runs/eval
    data = make_idsia(tmp_path / "d", trails=("001",), n=2)
    for run in ("a", "b"):
        (tmp_path / run).mkdir()
        save_weights(tmp_path / run / "model.safetensors", nets.build("giusti", seed=0), "giusti", provenance={})
        r = runner.invoke(app, ["eval", "--model", str(tmp_path / run / "model.safetensors"), "--data", str(data),
                                "--json", "--workers", "0"])
        assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "runs/eval").iterdir()) == ["calibration-a-model.png",
                                                                         "calibration-b-model.png"]
    for f in data.rglob("*.jpg"):
        f.write_bytes(b"not a jpeg")
    r = runner.invoke(app, ["eval", "--model", str(tmp_path / "a/model.safetensors"), "--data", str(data), "--json",
                            "--workers", "0"])
    assert "none of the 6 images to evaluate could be read (first: " in str(r.exception), r.output
