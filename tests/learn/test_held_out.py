"""The held-out protocol in training and evaluation: test worlds never train, every result names its worlds."""

import ast
import json
import shutil
from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest
from typer.testing import CliRunner

from learn_data import make_idsia, make_lateral
from trailnav import nets
from trailnav.cli import app
from trailnav.deploy.weights import load_weights, save_weights
from trailnav.errors import BadInputError
from trailnav.learn import origins as O
from trailnav.learn import train as T
from trailnav.learn.evaluate import evaluate_model
from trailnav.learn.video_import import ImportSettings, import_videos
from trailnav.sim.dataset import DatasetConfig, write_dataset

FAST = dict(batch_size=8, workers=0, precision="auto", log_every_steps=1, checkpoint_every_steps=1)
runner = CliRunner()


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    """One rendered lateral-rig trail of each split (3 poses, 9 images), and real-style photos."""
    root = tmp_path_factory.mktemp("worlds")
    out = {}
    for split in ("train", "val", "test"):
        out[split] = root / split
        write_dataset(out[split], DatasetConfig(rig="lateral", trails=1, frames_per_trail=3, width=64, height=36,
                                                seed=4, world_preset="tiny", split=split), workers=1, progress=False)
    out["real"] = make_lateral(root / "real", n=3)
    return {k: str(v) for k, v in out.items()}


def _cfg(tmp_path, data, val=(), **kw):
    return T.TrainConfig(stage="lo", data=tuple(data), val_data=tuple(val), out=str(tmp_path / "run"), epochs=1,
                         max_steps=1, **{**FAST, **kw})


@pytest.mark.slow
def test_training_refuses_test_worlds_in_one_line_before_any_work(worlds, tmp_path):
    for data, val in (((worlds["test"],), ()), ((worlds["real"], worlds["test"]), ()),
                      ((worlds["train"],), (worlds["test"],))):
        with pytest.raises(BadInputError, match="holds test worlds") as e:
            T.train(_cfg(tmp_path, data, val), progress=False)
        assert "\n" not in str(e.value) and worlds["test"] in str(e.value)
        assert not (tmp_path / "run").exists()  # nothing written, not even the run folder
    r = runner.invoke(app, ["train", "--stage", "lo", "--data", worlds["test"], "--out", str(tmp_path / "cli")])
    assert isinstance(r.exception, BadInputError) and "sim dataset --split train" in str(r.exception)
    # a test-world dataset made before splits were recorded is refused all the same: its seeds say what it is
    old = tmp_path / "old"
    shutil.copytree(worlds["test"], old)
    for f in (old / "dataset.json", old / "001" / ".done"):
        rec = json.loads(f.read_text())
        rec.pop("split")
        f.write_text(json.dumps(rec))
    with pytest.raises(BadInputError, match="holds test worlds"):
        T.check_data_splits(_cfg(tmp_path, [old]))


@pytest.mark.slow
def test_val_worlds_in_training_or_train_worlds_in_validation_warn_and_shared_worlds_are_refused(worlds, tmp_path,
                                                                                                   capsys):
    with pytest.raises(BadInputError, match="1 world.* in both the training and the validation data"):
        T.check_data_splits(_cfg(tmp_path, [worlds["train"]], [worlds["train"]]))
    rec = T.check_data_splits(_cfg(tmp_path, [worlds["val"]], [worlds["train"]]))
    printed = capsys.readouterr().out
    assert "training data " + worlds["val"] + " holds 1 val-split world" in printed
    assert "validation data " + worlds["train"] + " holds 1 train-split world" in printed
    assert len(rec["warnings"]) == 2
    rec = T.check_data_splits(_cfg(tmp_path, [worlds["train"], worlds["real"]], [worlds["val"]]))
    assert rec == {"data": {worlds["train"]: {"train": 1}, worlds["real"]: {"real": 1}},
                   "val_data": {worlds["val"]: {"val": 1}}, "warnings": []}
    assert "warning" not in capsys.readouterr().out


@pytest.mark.slow
def test_a_run_records_the_origin_of_its_data_also_in_its_weights(worlds, tmp_path):
    run = T.train(_cfg(tmp_path, [worlds["train"], worlds["real"]], [worlds["val"]]), progress=False)
    want = {"data": {worlds["train"]: {"train": 1}, worlds["real"]: {"real": 1}}, "val_data": {worlds["val"]: {"val": 1}}}
    assert json.loads((run / "data.json").read_text())["splits"] == {**want, "warnings": []}
    assert load_weights(run / "model.safetensors")[1]["provenance"]["data_splits"] == want


@pytest.mark.slow
def test_eval_names_the_split_of_every_folder_in_its_json_header_and_breakdown(worlds, tmp_path):
    model = save_weights(tmp_path / "m.safetensors", nets.build("trailnet", seed=0), "trailnet", provenance={})
    base = ["eval", "--model", str(model), "--data", f"{worlds['test']},{worlds['real']}", "--workers", "0",
            "--plot", str(tmp_path / "cal.png")]
    r = runner.invoke(app, base + ["--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output.strip().splitlines()[-1])["splits"] == {worlds["test"]: {"test": 1},
                                                                        worlds["real"]: {"real": 1}}
    r = runner.invoke(app, base)
    assert r.exit_code == 0, r.output
    assert f"data: {worlds['test']}: test (1 trail); {worlds['real']}: real (1 trail)" in r.output
    res = evaluate_model(nets.build("trailnet", seed=0), [worlds["test"], worlds["val"]], workers=0,
                         breakdown=True)
    lo = res["breakdown"]["lo"]
    assert {t: v["split"] for t, v in lo["trail"].items()} == {"test/001": "test", "val/001": "val"}
    assert {k: v["n"] for k, v in lo["split"].items()} == {"test": 9, "val": 9}


@pytest.mark.slow
def test_inspect_tells_simulated_worlds_from_real_photos_and_imported_video(worlds, tmp_path):
    def inspect(path):
        r = runner.invoke(app, ["data", "inspect", str(path)])
        assert r.exit_code == 0, r.output
        report = json.loads(r.output[r.output.index("{"):])
        return report["splits"], report["trail_splits"]

    assert inspect(worlds["test"]) == ({"test": 1}, {"001": "test"})
    assert inspect(make_idsia(tmp_path / "idsia")) == ({"real": 2}, {"001": "real", "002": "real"})
    for k, label in enumerate(("left", "centre", "right")):  # one camera, one video
        video = tmp_path / f"{label}.mp4"
        w = iio.get_writer(str(video), fps=10, macro_block_size=1)
        for i in range(4):
            w.append_data(np.full((36, 64, 3), 40 * i + k, np.uint8))
        w.close()
        import_videos([video], tmp_path / "footage", ImportSettings(trail=2, label=label), progress=False)
    assert inspect(tmp_path / "footage") == ({"video": 1}, {"002": "video"})
    assert O.trail_origins(tmp_path / "footage" / "002") == {"002": {"split": "video", "world_seed": None}}


def test_the_learn_modules_import_each_other_without_a_cycle():
    """Counting imports inside functions too: a function-level import is still a cycle, only deferred."""
    learn = Path(__file__).resolve().parents[2] / "src" / "trailnav" / "learn"
    graph = {}
    for f in learn.glob("*.py"):
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                deps |= {node.module.split(".")[0]} if node.module else {a.name for a in node.names}
        graph[f.stem] = deps & {p.stem for p in learn.glob("*.py")}

    def cycle_from(start, node, path):
        for nxt in sorted(graph.get(node, ())):
            if nxt == start:
                return path + [nxt]
            if nxt not in path:
                found = cycle_from(start, nxt, path + [nxt])
                if found:
                    return found
        return None

    cycles = [c for m in sorted(graph) if (c := cycle_from(m, m, [m]))]
    assert not cycles, cycles[0]
