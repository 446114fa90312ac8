"""Training stages, resume, bad images during an epoch, and a tiny end-to-end run that learns."""

import json
import shutil

import lightning.pytorch as pl
import pytest
import torch

from learn_data import make_idsia, make_lateral
from trailnav import nets
from trailnav.deploy.weights import load_weights, save_weights
from trailnav.errors import BadInputError
from trailnav.learn import train as T
from trailnav.learn.evaluate import evaluate_model
from trailnav.learn.module import TrailNetTask, trainable_names

FAST = dict(batch_size=8, workers=0, precision="bf16-mixed", log_every_steps=1, checkpoint_every_steps=1)


def _states_equal(a, b, keys):
    return all(torch.equal(a[k], b[k]) for k in keys)


def test_stage_lo_trains_only_head_lo_and_leaves_the_rest_bit_identical(tmp_path):
    data = make_lateral(tmp_path / "lat", n=3)
    init = save_weights(tmp_path / "init.safetensors", nets.build("trailnet", seed=3), "trailnet",
                        provenance={"test": True})
    before, _ = load_weights(init)
    before = {k: v.clone() for k, v in before.state_dict().items()}
    run = T.train(T.TrainConfig(stage="lo", data=(str(data),), out=str(tmp_path / "run"), init=str(init),
                                epochs=1, max_steps=2, lr=1e-2, **{**FAST, "batch_size": 4}), progress=False)
    after, meta = load_weights(run / "model.safetensors")
    after = after.state_dict()
    frozen = [k for k in before if not k.startswith("head_lo.")]
    assert len(frozen) > 40 and _states_equal(before, after, frozen)
    assert not torch.equal(before["head_lo.weight"], after["head_lo.weight"])
    assert meta["provenance"]["stage"] == "lo"


def test_stage_parameter_sets():
    m = nets.build("trailnet")
    names = {n for n, _ in m.named_parameters()}
    assert trainable_names(m, "lo") == {"head_lo.weight", "head_lo.bias"}
    assert trainable_names(m, "vo") == names - {"head_lo.weight", "head_lo.bias"}
    assert trainable_names(m, "joint") == names
    task = TrailNetTask("resnet18", stage="lo")
    task.train()
    assert task.model.head_lo.training and not task.model.head_vo.training  # frozen BN stays in eval mode
    with pytest.raises(BadInputError, match="6-output"):
        TrailNetTask("giusti", stage="lo")


def test_wrong_data_for_the_stage_is_an_error_before_training(tmp_path):
    data = make_idsia(tmp_path / "d", trails=("001",), n=2)
    with pytest.raises(BadInputError, match="no labelled images"):  # stage lo reads only lateral / nine rigs
        T.train(T.TrainConfig(stage="lo", data=(str(data),), out=str(tmp_path / "r"), **FAST), progress=False)
    assert not (tmp_path / "r").exists()
    with pytest.raises(BadInputError, match="no training data"):
        T.train(T.TrainConfig(stage="vo", data=(), out=str(tmp_path / "r")), progress=False)


class _Kill(pl.Callback):
    def __init__(self, at):
        self.at = at

    def on_train_batch_start(self, trainer, *args):
        if trainer.global_step == self.at:
            raise RuntimeError("simulated kill")


def test_resume_after_a_kill_continues_from_the_last_checkpoint_exactly(tmp_path, monkeypatch):
    data = make_idsia(tmp_path / "d", n=8)  # 48 frames, 6 batches per epoch
    cfg = dict(stage="vo", data=(str(data),), arch="giusti", epochs=2, **FAST)
    T.train(T.TrainConfig(out=str(tmp_path / "straight"), **cfg), progress=False)

    real_fit = pl.Trainer.fit

    def fit_then_die(self, *a, **k):
        self.callbacks.append(_Kill(at=4))  # mid-epoch 0
        return real_fit(self, *a, **k)
    monkeypatch.setattr(pl.Trainer, "fit", fit_then_die)
    with pytest.raises(RuntimeError, match="simulated kill"):
        T.train(T.TrainConfig(out=str(tmp_path / "killed"), **cfg), progress=False)
    monkeypatch.setattr(pl.Trainer, "fit", real_fit)
    with pytest.raises(BadInputError, match="--resume"):
        T.train(T.TrainConfig(out=str(tmp_path / "killed"), **cfg), progress=False)
    T.train(T.TrainConfig(out=str(tmp_path / "killed"), resume=True, **cfg), progress=False)

    a, _ = load_weights(tmp_path / "straight" / "model.safetensors")
    b, _ = load_weights(tmp_path / "killed" / "model.safetensors")
    assert _states_equal(a.state_dict(), b.state_dict(), a.state_dict())  # nothing lost, nothing repeated
    assert json.loads((tmp_path / "killed" / "summary.json").read_text())["global_step"] == 12
    steps = [int(line.split(",")[1]) for line in (tmp_path / "killed" / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == list(range(12))  # both sessions' rows, merged
    with pytest.raises(BadInputError, match="nothing to resume"):
        T.train(T.TrainConfig(out=str(tmp_path / "fresh"), resume=True, **cfg), progress=False)


def test_tiny_end_to_end_train_lowers_the_loss_and_skips_corrupt_images(tmp_path):
    data = make_idsia(tmp_path / "d", n=8)
    bad = data / "001/videos/sc/26804210.frames/frame3.jpg"
    bad.write_bytes(bad.read_bytes()[:200])  # truncated JPEG
    (data / "002/videos/rc/26804211.frames/frame4.jpg").write_bytes(b"garbage")
    model = nets.build("giusti", seed=0)
    before = evaluate_model(model, [data], workers=0)
    run = T.train(T.TrainConfig(stage="vo", data=(str(data),), arch="giusti", out=str(tmp_path / "run"), epochs=6,
                                lr=3e-3, warmup_steps=3, augment="none", **FAST), progress=False)
    trained, _ = load_weights(run / "model.safetensors")
    after = evaluate_model(trained, [data], workers=0)
    assert before["bad_images"] == after["bad_images"] == 2
    assert after["vo"]["accuracy"] > max(0.9, before["vo"]["accuracy"] + 0.2)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["bad_images"] == 2 * 6  # counted every epoch, training never stopped
    assert sorted((run / "bad_images.txt").read_text().split()) == sorted(
        [str(bad), str(data / "002/videos/rc/26804211.frames/frame4.jpg")])
    rows = (run / "metrics.csv").read_text().splitlines()
    head = rows[0].split(",")
    losses = [float(r.split(",")[head.index("train/loss")]) for r in rows[1:] if r.split(",")[head.index("train/loss")]]
    assert sum(losses[-5:]) / 5 < 0.7 * sum(losses[:5]) / 5
    for f in ("run.json", "data.json", "checkpoints/last.ckpt", "tb"):
        assert (run / f).exists()
    assert json.loads((run / "run.json").read_text())["config"]["stage"] == "vo"
    shutil.rmtree(run / "checkpoints")


def test_resumable_sampler_shards_disjointly_under_ddp_and_skips_per_rank():
    from trailnav.learn.datasets import ResumableSampler

    s = ResumableSampler(11, seed=5)
    shards = [s.shard(3, r, 2) for r in (0, 1)]
    assert [len(x) for x in shards] == [6, 6]  # padded to a multiple of the world size
    assert set(shards[0]) | set(shards[1]) == set(range(11))
    assert len(set(shards[0]) & set(shards[1])) == 1  # only the one wrap-around pad item repeats
    assert s.shard(3, 0, 1) == s.order(3) != s.order(4)
    s.set_epoch(3)
    s.skip(3, 4)  # 4 samples of this rank's shard already trained (single process here)
    assert list(iter(s)) == s.order(3)[4:]
    assert list(iter(s)) == s.order(3)  # the skip applies once


def test_ddp_on_two_cpu_processes_shards_the_data(tmp_path):
    # The same code path as several GPUs / nodes: Lightning's DDP launcher, gloo backend, 2 processes.
    import subprocess
    import sys

    data = make_idsia(tmp_path / "d", n=8)  # 48 frames
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "trailnav", "train", "--stage", "vo", "--arch", "giusti", "--data", str(data),
           "--out", str(out), "--accelerator", "cpu", "--devices", "2", "--strategy", "ddp", "--batch-size", "4",
           "--epochs", "2", "--workers", "0", "--augment", "none", "--no-progress", "--threads", "1"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.count("run folder:") == 1  # rank 0 reports
    summary = json.loads((out / "summary.json").read_text())
    assert summary["global_step"] == 2 * 6  # 48 frames / 2 ranks / batch 4 = 6 steps per epoch (12 on one process)
    assert "x2 processes" in summary["device"]
    model, meta = load_weights(out / "model.safetensors")
    assert meta["arch"] == "giusti"


def test_max_minutes_stops_on_time_and_still_writes_the_weights(tmp_path):
    data = make_lateral(tmp_path / "lat", n=3)
    with pytest.raises(BadInputError, match="--max-minutes"):
        T.train(T.TrainConfig(stage="lo", data=(str(data),), out=str(tmp_path / "bad"), max_minutes=0, **FAST),
                progress=False)
    assert not (tmp_path / "bad").exists()
    run = T.train(T.TrainConfig(stage="lo", data=(str(data),), out=str(tmp_path / "run"), epochs=100000,
                                max_steps=100000, max_minutes=0.05, **FAST), progress=False)
    summary = json.loads((run / "summary.json").read_text())
    _, meta = load_weights(run / "model.safetensors")
    assert 0 < summary["global_step"] < 100000  # three seconds, not 100,000 steps
    assert meta["provenance"]["global_step"] == summary["global_step"]
