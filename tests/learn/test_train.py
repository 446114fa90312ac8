"""Training stages, resume, bad images during an epoch, and a tiny end-to-end run that learns."""

import csv
import json
import os
import sys
import re
import shutil

import lightning.pytorch as pl
import pytest
import torch

from learn_data import make_idsia, make_lateral, write_geometry_labels
from trailnav import nets
from trailnav.deploy.weights import load_weights, save_weights
from trailnav.errors import BadInputError
from trailnav.learn import train as T
from trailnav.learn.evaluate import evaluate_model
from trailnav.learn.module import TrailNetTask, trainable_names

FAST = dict(batch_size=8, workers=0, precision="auto", log_every_steps=1, checkpoint_every_steps=1)


def _states_equal(a, b, keys):
    return all(torch.equal(a[k], b[k]) for k in keys)


@pytest.mark.slow
def test_stage_lo_trains_only_head_lo_and_leaves_the_rest_bit_identical(tmp_path, capsys):
    with pytest.raises(BadInputError):  # (no such data: it stops right after the option checks)
        T.train(T.TrainConfig(stage="lo", data=(str(tmp_path / "none"),), out=str(tmp_path / "x")), progress=False)
    assert "without --init is random" in capsys.readouterr().out  # a head fitted to a random trunk is a mistake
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
    assert "without --init" not in capsys.readouterr().out


@pytest.mark.slow
def test_a_fine_tune_inherits_its_inits_inference_settings_also_after_a_resume(tmp_path, monkeypatch):
    data = make_lateral(tmp_path / "lat", n=8)  # 24 frames, 6 batches of 4 per epoch
    mirrored = save_weights(tmp_path / "m.safetensors", nets.build("trailnet", seed=3), "trailnet",
                            provenance={"test": True}, inference={"mirror_average": True})
    bare = save_weights(tmp_path / "b.safetensors", nets.build("trailnet", seed=3), "trailnet",
                        provenance={"test": True})
    cfg = dict(stage="lo", data=(str(data),), epochs=2, **{**FAST, "batch_size": 4})
    run = T.train(T.TrainConfig(out=str(tmp_path / "b"), init=str(bare), max_steps=1, **cfg), progress=False)
    assert "inference" not in load_weights(run / "model.safetensors")[1]
    # killed mid-epoch 1, after epoch 0 exported once; resumed without --init, the init moved away meanwhile
    real_fit = pl.Trainer.fit

    def fit_then_die(self, *a, **k):
        self.callbacks.append(_Kill(at=8))
        return real_fit(self, *a, **k)
    monkeypatch.setattr(pl.Trainer, "fit", fit_then_die)
    with pytest.raises(RuntimeError, match="simulated kill"):
        T.train(T.TrainConfig(out=str(tmp_path / "m"), init=str(mirrored), **cfg), progress=False)
    monkeypatch.setattr(pl.Trainer, "fit", real_fit)
    mirrored.rename(tmp_path / "moved.safetensors")
    (tmp_path / "m" / "model.safetensors").unlink()  # only the checkpoints say what the init asked for
    run = T.train(T.TrainConfig(out=str(tmp_path / "m"), resume=True, **cfg), progress=False)
    meta = load_weights(run / "model.safetensors")[1]
    assert meta["inference"] == {"mirror_average": True} and meta["provenance"]["global_step"] == 12
    for ckpt in (run / "checkpoints").glob("*.ckpt"):  # written after the resume, exported by hand
        got = load_weights(T.export_checkpoint(ckpt, tmp_path / f"x-{ckpt.stem}.safetensors"))[1]
        assert got["inference"] == {"mirror_average": True}, ckpt.name


@pytest.mark.slow
def test_checkpoints_of_older_versions_still_inherit_through_their_init(tmp_path):
    data = make_lateral(tmp_path / "lat", n=3)
    init = save_weights(tmp_path / "m.safetensors", nets.build("trailnet", seed=3), "trailnet",
                        provenance={"test": True}, inference={"mirror_average": True})
    run = T.train(T.TrainConfig(stage="lo", data=(str(data),), out=str(tmp_path / "r"), init=str(init), epochs=1,
                                max_steps=1, **{**FAST, "batch_size": 4}), progress=False)
    ckpt = next((run / "checkpoints").glob("epoch*.ckpt"))
    state = torch.load(ckpt, weights_only=False)
    del state["trailnav"]["inference"]  # as written before the task kept it
    torch.save(state, tmp_path / "old.ckpt")
    assert load_weights(T.export_checkpoint(tmp_path / "old.ckpt", tmp_path / "o.safetensors"))[1]["inference"] \
        == {"mirror_average": True}
    task = TrailNetTask(arch="trailnet", stage="lo")  # a resume builds the task without its init
    task.on_load_checkpoint(state)
    assert task.inference == {"mirror_average": True}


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
    with pytest.raises(BadInputError, match="one or the other"):  # a virtual yaw breaks the yaw target
        TrailNetTask("trailnet", stage="joint", augment="paper-yaw6", aux_geometry=1.0)
    assert TrailNetTask("trailnet", stage="joint", augment="paper-yaw6").aug_cfg.lateral_yaw_deg == 6.0


def test_wrong_data_for_the_stage_is_an_error_before_training(tmp_path):
    data = make_idsia(tmp_path / "d", trails=("001",), n=2)
    # stage lo reads only lateral / nine rigs; the error says what the folder holds instead
    with pytest.raises(BadInputError, match="holds 6 orientation .* but this stage needs lateral-offset"):
        T.train(T.TrainConfig(stage="lo", data=(str(data),), out=str(tmp_path / "r"), **FAST), progress=False)
    assert not (tmp_path / "r").exists()
    with pytest.raises(BadInputError, match="no training data"):
        T.train(T.TrainConfig(stage="vo", data=(), out=str(tmp_path / "r")), progress=False)
    lateral = make_lateral(tmp_path / "lat", n=2)  # with the idsia set: valid joint data, geometry labels too
    write_geometry_labels(lateral)
    joint = (str(data), str(lateral))
    for bad, match in ((dict(augment="bogus"), "unknown augmentation preset"), (dict(loss="bogus"), "loss"),
                       (dict(augment="paper-yaw6", aux_geometry=1.0), "one or the other")):
        with pytest.raises(BadInputError, match=match):  # a wrong option, found before a run folder is written
            T.train(T.TrainConfig(stage="joint", data=joint, out=str(tmp_path / "r"), **FAST, **bad), progress=False)
        assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_precision_auto_is_bf16_only_where_the_cpu_has_it(tmp_path, monkeypatch):
    from trailnav import cpu

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for native, expect in ((True, "bf16-mixed"), (False, "32-true")):
        monkeypatch.setattr(cpu, "native_bf16", lambda native=native: native)
        assert cpu.training_precision("auto", "cpu") == expect
        assert cpu.training_precision("16-mixed", "cpu") == "16-mixed"  # an explicit choice is kept
    monkeypatch.setattr(cpu, "native_bf16", lambda: False)  # the training runs below: a CPU without bf16
    data = make_idsia(tmp_path / "d", trails=("001",), n=2)
    base = dict(stage="vo", data=(str(data),), arch="giusti", epochs=1, max_steps=1, **{**FAST, "precision": "auto"})
    run = T.train(T.TrainConfig(out=str(tmp_path / "auto"), **base), progress=False)
    assert json.loads((run / "run.json").read_text())["config"]["precision"] == "32-true"  # what ran, recorded
    assert load_weights(run / "model.safetensors")[1]["provenance"]["recipe"]["precision"] == "32-true"
    with pytest.raises(BadInputError, match="--precision 'bf17'"):
        T.train(T.TrainConfig(out=str(tmp_path / "bad"), **{**base, "precision": "bf17"}), progress=False)
    assert not (tmp_path / "bad").exists()
    with pytest.warns(RuntimeWarning, match="no native bf16"):  # asked for explicitly: it runs, slowly, with a word
        T.train(T.TrainConfig(out=str(tmp_path / "bf16"), **{**base, "precision": "bf16-mixed"}), progress=False)


class _Kill(pl.Callback):
    def __init__(self, at):
        self.at = at

    def on_train_batch_start(self, trainer, *args):
        if trainer.global_step == self.at:
            raise RuntimeError("simulated kill")


@pytest.mark.slow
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
    assert steps == list(range(12))  # both attempts' rows, merged
    with pytest.raises(BadInputError, match="nothing to resume"):
        T.train(T.TrainConfig(out=str(tmp_path / "fresh"), resume=True, **cfg), progress=False)


@pytest.mark.slow
def test_a_run_stopped_by_max_steps_mid_epoch_resumes_inside_that_epoch(tmp_path, monkeypatch):
    # Lightning saves an epoch cut short by max_steps (or max_minutes) as finished; resumed as such, the rest of
    # the epoch was never trained and the epoch limit came early.
    data = make_idsia(tmp_path / "d", n=8)  # 48 frames, 6 batches per epoch
    seen = []
    real_iter = T.D.ResumableSampler.__iter__

    def logged(self):
        idx = list(real_iter(self))
        seen.append((self.epoch, idx))
        return iter(idx)
    monkeypatch.setattr(T.D.ResumableSampler, "__iter__", logged)
    cfg = dict(stage="vo", data=(str(data),), arch="giusti", epochs=2, **FAST)
    T.train(T.TrainConfig(out=str(tmp_path / "r"), max_steps=4, **cfg), progress=False)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert (summary["epoch"], summary["epochs_trained"]) == (0, round(4 / 6, 4))  # not "epoch 1" after 4 of 6
    first = [i for _, idx in seen for i in idx[:4 * 8]]
    seen.clear()
    T.train(T.TrainConfig(out=str(tmp_path / "r"), resume=True, **cfg), progress=False)
    assert seen[0][0] == 0  # back inside epoch 0 ...
    assert sorted(first + seen[0][1]) == list(range(48))  # ... for exactly the frames it had not trained on
    assert [e for e, _ in seen] == [0, 1]
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert (summary["global_step"], summary["epoch"], summary["epochs_trained"]) == (12, 2, 2.0)  # 2 whole epochs


@pytest.mark.slow
@pytest.mark.parametrize("attempts,total", [
    ("4,9,-1", -1),  # two --max-steps stops, the second inside epoch 1
    ("-1@6,-1@9,-1", -1),  # kills: the second attempt resumed from a whole epoch's checkpoint
    ("15@7,15", 15),  # --max-steps (Lightning then always "restarts"), killed after a whole epoch's checkpoint
    ("6,15", 15),  # stopped exactly at an epoch's end, resumed with more steps
])
def test_any_chain_of_stops_and_resumes_trains_the_frames_of_one_uninterrupted_run(tmp_path, monkeypatch, attempts,
                                                                                    total):
    # The epoch counters must stay right from the second attempt on, and a resume
    # with --max-steps from an epoch's end must not train a batch twice over or cut the next epoch short.
    data = make_idsia(tmp_path / "d", n=8)  # 48 frames, 6 batches per epoch
    trained = []  # (global step, frames) of every step run
    real_step = TrailNetTask.training_step

    def logged(self, batch, i):
        trained.append((int(self.global_step), tuple(sorted(batch["index"].tolist()))))
        return real_step(self, batch, i)
    monkeypatch.setattr(TrailNetTask, "training_step", logged)
    cfg = dict(stage="vo", data=(str(data),), arch="giusti", epochs=3, **{**FAST, "checkpoint_every_steps": 100})
    T.train(T.TrainConfig(out=str(tmp_path / "straight"), max_steps=total, **cfg), progress=False)
    want, trained[:] = list(trained), []
    real_fit = pl.Trainer.fit
    for attempt in attempts.split(","):
        steps, _, kill = attempt.partition("@")

        def fit(self, *a, **k):
            if kill:
                self.callbacks.append(_Kill(at=int(kill)))
            return real_fit(self, *a, **k)
        monkeypatch.setattr(pl.Trainer, "fit", fit)
        resume = (tmp_path / "r" / "checkpoints" / "last.ckpt").exists()
        try:
            T.train(T.TrainConfig(out=str(tmp_path / "r"), max_steps=int(steps), resume=resume, **cfg),
                    progress=False)
        except RuntimeError as e:
            assert "simulated kill" in str(e)
    got = dict(trained)  # a step run again after a kill counts once, as its last run
    assert sorted(got.items()) == want  # every step on the same frames as the run never stopped
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert (summary["global_step"], summary["epochs_trained"]) == (len(want), round(len(want) / 6, 4))


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_of_its_own_and_resume_finishes_the_run(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    data = make_idsia(tmp_path / "d", n=8)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "trailnav", "train", "--stage", "vo", "--arch", "giusti", "--data", str(data),
           "--out", str(out), "--batch-size", "4", "--max-steps", "60", "--epochs", "1000", "--workers", "0",
           "--augment", "none", "--no-progress", "--threads", "1", "--checkpoint-every", "5"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    last = out / "checkpoints" / "last.ckpt"
    deadline = time.time() + 120
    while not any(out.glob("checkpoints/step*.ckpt")) and time.time() < deadline and p.poll() is None:
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)  # a few steps after the first periodic checkpoint
    log = p.communicate(timeout=120)[0]
    assert "SIGTERM: saved" in log, log[-2000:]
    assert p.returncode == 143  # a script can tell a stopped run from a finished one ...
    assert json.loads((out / "summary.json").read_text())["stopped"].startswith("SIGTERM")  # ... and so can a reader
    assert last.is_file() and not last.is_symlink()  # the stop's own state, not written into an older checkpoint
    stopped = torch.load(last, weights_only=False)["global_step"]
    assert 0 < stopped < 60
    for step_file in out.glob("checkpoints/step*.ckpt"):
        assert torch.load(step_file, weights_only=False)["global_step"] == int(step_file.stem[4:])
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["global_step"] == 60 and "stopped" not in summary
    assert last.is_symlink()  # after the resumed run's next checkpoint, a link again


@pytest.mark.slow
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
    assert (run / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the curves, to look at
    # last.ckpt links to the newest checkpoint instead of being a third copy of the network and optimiser
    last = run / "checkpoints/last.ckpt"
    assert last.is_symlink() and (run / "checkpoints" / os.readlink(last)).is_file()
    assert len([f for f in (run / "checkpoints").iterdir() if not f.is_symlink()]) <= 2
    assert json.loads((run / "run.json").read_text())["config"]["stage"] == "vo"
    shutil.rmtree(run / "checkpoints")


def test_data_whose_images_all_fail_to_decode_is_an_error_and_writes_no_weights(tmp_path):
    data = make_idsia(tmp_path / "d", n=4)
    frames = sorted(data.rglob("*.jpg"))
    for f in frames:
        f.write_bytes(b"not an image")
    with pytest.raises(BadInputError, match=f"none of the {len(frames)} images tried could be read"):
        T.train(T.TrainConfig(stage="vo", data=(str(data),), arch="giusti", out=str(tmp_path / "r"), epochs=1,
                              **FAST), progress=False)
    assert not (tmp_path / "r").exists()  # found before the run folder


@pytest.mark.slow
def test_an_epoch_that_decoded_nothing_stops_without_weights(tmp_path, monkeypatch):
    # The up-front probe samples 64 images; should every image fail later (the disk goes away mid-run), the
    # epoch end stops the run instead of exporting weights trained on nothing.
    data = make_idsia(tmp_path / "d", n=4)
    monkeypatch.setattr(T, "check_readable", lambda *a, **k: None)
    monkeypatch.setattr(T.D, "load_network_input", lambda path: None)
    with pytest.raises(BadInputError, match="none of the 24 images read so far could be decoded.*no weights"):
        T.train(T.TrainConfig(stage="vo", data=(str(data),), arch="giusti", out=str(tmp_path / "r"), epochs=1,
                              **FAST), progress=False)
    assert not (tmp_path / "r/model.safetensors").exists()
    assert len((tmp_path / "r/bad_images.txt").read_text().split()) == 24
    assert not list((tmp_path / "r/checkpoints").glob("*.ckpt"))  # no checkpoint of nothing to --resume from
    assert list((tmp_path / "r/logs").glob("attempt*"))  # the failed attempt's log is there to be cleared
    monkeypatch.undo()  # the images read again: the same --out starts afresh, no --resume needed
    run = T.train(T.TrainConfig(stage="vo", data=(str(data),), arch="giusti", out=str(tmp_path / "r"), epochs=1,
                                **FAST), progress=False)
    assert (run / "model.safetensors").is_file()
    # nothing of the failed run is mixed into the fresh one: one attempt of logs, no stale bad-image list
    assert [p.name for p in (run / "logs").glob("attempt*")] == ["attempt0"]
    assert not (run / "bad_images.txt").exists()
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    steps = [int(r["step"]) for r in rows if r.get("train/loss")]
    assert steps and len(steps) == len(set(steps))  # each step once (a stale attempt would repeat step 0)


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


@pytest.mark.slow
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


@pytest.mark.slow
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
    assert meta["provenance"]["recipe"]["augment"] == "paper" and meta["provenance"]["recipe"]["max_steps"] == 100000


def test_flip_negates_geometry_and_the_geometry_loss_skips_unknown_frames():
    from trailnav.learn.module import GEOMETRY_SCALE, flip_geometry, geometry_loss

    g = torch.tensor([[0.5, 0.1], [-0.25, -0.2], [float("nan"), float("nan")]])
    flipped = flip_geometry(g, torch.tensor([True, False, True]))
    assert torch.allclose(flipped[:2], torch.tensor([[-0.5, -0.1], [-0.25, -0.2]]))
    assert torch.isnan(flipped[2]).all()
    pred = torch.tensor([[0.0, 0.0], [0.0, 0.0], [5.0, 5.0]], requires_grad=True)
    loss = geometry_loss(pred, flipped)
    # targets scaled to (-1, -0.2) and (-0.5, -0.4); smooth L1 (beta 1) = 0.5 d^2 below 1, |d| - 0.5 above
    t = [-0.5 / GEOMETRY_SCALE[0], -0.1 / GEOMETRY_SCALE[1], -0.25 / GEOMETRY_SCALE[0], -0.2 / GEOMETRY_SCALE[1]]
    expect = sum(abs(v) - 0.5 if abs(v) >= 1 else 0.5 * v * v for v in t) / 4
    assert loss.item() == pytest.approx(expect)
    loss.backward()
    assert torch.equal(pred.grad[2], torch.zeros(2))  # the unknown frame contributes nothing
    assert geometry_loss(pred, torch.full((3, 2), float("nan"))).item() == 0.0


@pytest.mark.slow
def test_aux_geometry_trains_the_trunk_and_never_reaches_the_exported_weights(tmp_path):
    from learn_data import write_geometry_labels

    data = make_lateral(tmp_path / "lat", trails=("001", "002"), n=4)
    write_geometry_labels(data)
    views = make_idsia(tmp_path / "idsia", trails=("001",), n=2)  # no labels.csv: frames without geometry
    init = save_weights(tmp_path / "init.safetensors", nets.build("trailnet", seed=3), "trailnet",
                        provenance={"test": True})
    cfg = T.TrainConfig(stage="joint", data=(str(data), str(views)), out=str(tmp_path / "run"), init=str(init), epochs=2,
                        max_steps=6, lr=3e-4, warmup_steps=1, augment="paper", balance="none", aux_geometry=1.0,
                        **FAST)
    run = T.train(cfg, progress=False)
    before, _ = load_weights(init)
    after, _ = load_weights(run / "model.safetensors")
    assert set(after.state_dict()) == set(before.state_dict())  # the auxiliary head is not part of the network
    assert not torch.equal(before.state_dict()["conv1.weight"], after.state_dict()["conv1.weight"])
    ckpt = torch.load(run / "checkpoints/last.ckpt", weights_only=False)
    assert {"aux_head.weight", "aux_head.bias"} <= set(ckpt["state_dict"])
    # the auxiliary head itself is optimised, not only the trunk through a fixed random read-out
    pl.seed_everything(cfg.seed, verbose=False)
    fresh = TrailNetTask(arch="trailnet", stage="joint", init=str(init), aux_geometry=1.0)
    assert not torch.equal(fresh.aux_head.weight.detach(), ckpt["state_dict"]["aux_head.weight"].float())
    assert json.loads((run / "data.json").read_text())["with_geometry"] == 24
    rows = (run / "metrics.csv").read_text().splitlines()
    head = rows[0].split(",")
    aux = [float(r.split(",")[head.index("train/loss_aux")]) for r in rows[1:]
           if r.split(",")[head.index("train/loss_aux")]]
    assert len(aux) >= 4 and all(a > 0 for a in aux)  # logged every step (5 batches per epoch)


def test_aux_geometry_errors_before_training(tmp_path):
    data = make_lateral(tmp_path / "lat", n=2)  # no labels.csv: real footage has no geometry
    views = make_idsia(tmp_path / "idsia", trails=("001",), n=2)
    base = dict(data=(str(data), str(views)), epochs=1, max_steps=1, balance="none", **FAST)
    with pytest.raises(BadInputError, match="labels.csv"):
        T.train(T.TrainConfig(stage="joint", out=str(tmp_path / "a"), aux_geometry=1.0, **base), progress=False)
    with pytest.raises(BadInputError, match="trains the trunk"):
        T.train(T.TrainConfig(stage="lo", out=str(tmp_path / "b"), aux_geometry=1.0, **base), progress=False)
    for bad in (-1.0, float("inf"), float("nan")):
        with pytest.raises(BadInputError, match="finite weight > 0"):
            T.train(T.TrainConfig(stage="joint", out=str(tmp_path / "c"), aux_geometry=bad, **base), progress=False)
    assert not (tmp_path / "a/checkpoints").exists()


@pytest.mark.parametrize("change,msg", [
    (dict(epochs=0), "--epochs must be >= 1"),
    (dict(epochs=-1), "--epochs must be >= 1 \\(or -1 with --max-steps\\)"),  # Lightning: -1 trains for ever
    (dict(lr=float("nan")), "--lr must be > 0"),
    (dict(lr=-1.0), "--lr must be > 0"),
    (dict(weight_decay=-1.0), "--weight-decay must be >= 0"),
    (dict(warmup_steps=-5), "--warmup-steps must be >= 0"),
    (dict(batch_size=0), "--batch-size"),
    (dict(limit_train_batches=0.0), "--limit-train-batches must be a fraction"),
    (dict(devices="0"), "--devices must be auto"),
    (dict(devices="abc"), "--devices must be auto"),
    (dict(accelerator="bogus"), "--accelerator must be"),
    (dict(strategy="bogus"), "--strategy must be auto or one of Lightning's .*ddp"),  # was Lightning's traceback
    # the network's options, before the data scan and the run folder
    (dict(arch="foo"), "unknown network 'foo'; choose one of trailnet"),
    (dict(optimizer="foo"), "unknown optimizer 'foo'"),
    (dict(init="nope.safetensors"), "nope.safetensors: no such weights file"),
    (dict(stage="lo", arch="giusti"), "stage lo needs a 6-output network; giusti has only"),
])
def test_numeric_options_fail_before_any_data_or_weights(tmp_path, change, msg):
    # --epochs 0 used to "train", write untrained weights and exit 0; the others were tracebacks minutes in.
    cfg = T.TrainConfig(**{"stage": "vo", "data": (str(tmp_path / "no-such-data"),), "out": str(tmp_path / "run"),
                           **change})
    with pytest.raises(BadInputError, match=msg):
        T.train(cfg, progress=False)
    assert not (tmp_path / "run").exists()


def test_epochs_minus_one_with_max_steps_is_allowed():
    T.check_numbers(T.TrainConfig(epochs=-1, max_steps=10))


@pytest.mark.parametrize("damage", ["truncated", "junk"])
def test_resume_from_a_broken_last_checkpoint_names_an_intact_one(tmp_path, damage):
    ckpts = tmp_path / "checkpoints"
    ckpts.mkdir()
    torch.save({"state_dict": {"w": torch.zeros(1000)}, "global_step": 3}, ckpts / "epoch000.ckpt")
    T.check_checkpoint(ckpts / "epoch000.ckpt")  # an intact one passes
    raw = (ckpts / "epoch000.ckpt").read_bytes()
    (ckpts / "step0000007.ckpt").write_bytes(raw[: len(raw) // 2] if damage == "truncated" else b"\x80junk" * 100)
    os.symlink("step0000007.ckpt", ckpts / "last.ckpt")
    with pytest.raises(BadInputError, match=r"last\.ckpt: cannot resume, the checkpoint does not load .*"
                                            r"ln -sfn epoch000\.ckpt"):
        T.check_checkpoint(ckpts / "last.ckpt")


@pytest.mark.slow
def test_resume_with_another_network_stage_or_optimiser_is_one_line_and_leaves_the_run_as_it_was(tmp_path):
    data = make_idsia(tmp_path / "d", n=2)
    cfg = dict(stage="vo", data=(str(data),), arch="giusti", out=str(tmp_path / "r"), max_steps=1,
               **{**FAST, "checkpoint_every_steps": 100})
    T.train(T.TrainConfig(**cfg), progress=False)
    # shorter than --checkpoint-every: last.ckpt still links to the one checkpoint instead of copying it
    ckpts = tmp_path / "r" / "checkpoints"
    assert (ckpts / "last.ckpt").is_symlink() and [p.name for p in ckpts.iterdir() if not p.is_symlink()] == \
        ["epoch000.ckpt"]
    before = (tmp_path / "r" / "run.json").read_text()
    for change, msg in [({"arch": "trailnet"}, "started with --arch giusti (not trailnet)"),
                        ({"stage": "lo"}, "started with --stage vo (not lo)"),
                        ({"optimizer": "sgd"}, "--optimizer adamw (not sgd)"),
                        ({"aux_geometry": 0.5}, "--aux-geometry off (not on)")]:
        with pytest.raises(BadInputError, match=re.escape(msg) + ".*resume it with the same"):
            T.train(T.TrainConfig(**{**cfg, **change, "resume": True, "max_steps": 2}), progress=False)
    assert (tmp_path / "r" / "run.json").read_text() == before  # found before anything was rewritten
    assert not list((tmp_path / "r").glob("run.resume-*.json"))
    T.train(T.TrainConfig(**{**cfg, "resume": True, "max_steps": 2, "lr": 1e-4}), progress=False)  # others may change
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["global_step"] == 2


def test_a_dangling_last_checkpoint_or_a_live_training_is_never_taken_for_an_empty_folder(tmp_path):
    """Lightning re-points last.ckpt by delete-then-link: a kill between leaves it pointing at nothing. A plain
    `train` then started over in that folder and `--resume` said "nothing to resume"; and a second training
    started beside a live one in the same folder."""
    import subprocess

    from trailnav.runs import process_identity

    run = tmp_path / "r"
    ckpts = run / "checkpoints"
    ckpts.mkdir(parents=True)
    torch.save({"state_dict": {"w": torch.zeros(10)}, "global_step": 3}, ckpts / "epoch000.ckpt")
    os.symlink("step0000009.ckpt", ckpts / "last.ckpt")  # its target deleted
    cfg = dict(stage="vo", data=(str(tmp_path / "no-data"),), arch="giusti", out=str(run), max_steps=1)
    with pytest.raises(BadInputError, match="already holds a run; pass --resume"):
        T.train(T.TrainConfig(**cfg), progress=False)
    with pytest.raises(BadInputError, match=r"does not load .*ln -sfn epoch000\.ckpt"):
        T.train(T.TrainConfig(**cfg, resume=True), progress=False)
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (run / "run.json").write_text(json.dumps({"process": {**process_identity(), "pid": live.pid,
                                                              "pid_start": None}}))
        with pytest.raises(BadInputError, match=f"a training is running there now \\(process {live.pid}\\)"):
            T.train(T.TrainConfig(**cfg, resume=True), progress=False)
    finally:
        live.kill()
        live.wait()
