"""`sim dataset --split`: which worlds a dataset's trails draw, and what it records about them."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from trailnav import splits
from trailnav.cli import app
from trailnav.errors import BadInputError
from trailnav.sim.dataset import DatasetConfig, recorded_world_seed, trail_world_seed, write_dataset


def _small(split, seed=3):
    return DatasetConfig(rig="lateral", trails=1, frames_per_trail=2, width=64, height=36, seed=seed,
                         world_preset="tiny", split=split)


def test_the_train_rule_keeps_the_worlds_datasets_had_before_splits():
    # seed 0's first trail was world 3964924996 before splits existed (SeedSequence([0, 1]), a uint32):
    # training data made then is the same worlds now, and is read back as train worlds
    assert trail_world_seed(0, 1) == trail_world_seed(0, 1, "train") == 3964924996
    assert DatasetConfig(seed=0).world_seed(1) == 3964924996
    for s, i in ((0, 1), (7, 3), (900777, 12)):
        legacy = int(np.random.SeedSequence([s, i]).generate_state(1)[0])
        assert trail_world_seed(s, i) == legacy and splits.split_of(legacy) == "train"


def test_val_and_test_trails_draw_their_own_worlds_for_any_seed():
    for s in (0, 3, 900001):
        for i in (1, 2, 999):
            tr, va, te = (trail_world_seed(s, i, x) for x in ("train", "val", "test"))
            assert (splits.split_of(tr), splits.split_of(va), splits.split_of(te)) == ("train", "val", "test")
            assert va - tr == splits.SPAN and te - tr == 2 * splits.SPAN  # the same offset in each range
    assert DatasetConfig(split="test", seed=5).world_seed(2) == trail_world_seed(5, 2, "test")
    with pytest.raises(BadInputError, match="split must be one of train, val, test"):
        DatasetConfig(split="heldout").validate()
    # a test world's number given as the dataset seed of a default (train) dataset would draw train worlds
    with pytest.raises(BadInputError, match="does not pick its worlds: the split does"):
        DatasetConfig(seed=splits.world_seed("test", 777)).validate()
    big = DatasetConfig(seed=splits.world_seed("test", 777), split="test").validate()  # any seed, with the split
    assert splits.split_of(big.world_seed(1)) == "test"


def test_a_dataset_records_its_split_in_dataset_json_and_each_trails_done_record(tmp_path):
    out = tmp_path / "val"
    summary = write_dataset(out, _small("val"), workers=1, progress=False)
    meta = json.loads((out / "dataset.json").read_text())
    done = json.loads((out / "001" / ".done").read_text())
    seed = trail_world_seed(3, 1, "val")
    assert summary["split"] == meta["split"] == meta["config"]["split"] == done["split"] == "val"
    assert meta["world_seeds"] == {"001": seed} and done["world_seed"] == seed
    assert recorded_world_seed(out / "001") == seed
    # another split in the same folder would mix two splits' worlds in one dataset: refused, as other settings
    with pytest.raises(BadInputError, match=r"other settings \(split\)"):
        write_dataset(out, _small("test"), workers=1, progress=False)
    # a dataset from before splits (no split recorded anywhere) reads as its seeds say
    for f in (out / "dataset.json", out / "001" / ".done"):
        rec = json.loads(f.read_text())
        rec.pop("split")
        rec.get("config", {}).pop("split", None)
        f.write_text(json.dumps(rec))
    assert recorded_world_seed(out / "001") == seed and splits.split_of(seed) == "val"
    # a trail still rendering (no .done yet): the dataset.json plan says its world
    (out / "001" / ".done").unlink()
    assert recorded_world_seed(out / "001") == seed


def test_hand_edited_records_are_one_line_errors(tmp_path):
    t = tmp_path / "ds" / "001"
    t.mkdir(parents=True)
    for record, msg in (({"world_seed": 5, "split": "test"}, "records split 'test', but world seed 5 .* train"),
                        ({"world_seed": "x"}, "not an integer"),
                        ({"world_seed": 3 * splits.SPAN}, "belongs to no split")):
        (t / ".done").write_text(json.dumps(record))
        with pytest.raises(BadInputError, match=msg) as e:
            recorded_world_seed(t)
        assert "\n" not in str(e.value)
    (t / ".done").unlink()
    assert recorded_world_seed(t) is None  # real footage: no world


def test_cli_split_option_picks_the_worlds_and_says_so(tmp_path):
    out = tmp_path / "test"
    r = CliRunner().invoke(app, ["sim", "dataset", "--out", str(out), "--rig", "lateral", "--split", "test",
                                 "--frames-per-trail", "1", "--size", "64x36", "--preset", "tiny", "--workers", "1",
                                 "--quiet"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output.strip().splitlines()[-1])["split"] == "test"
    assert splits.split_of(json.loads((out / "001" / ".done").read_text())["world_seed"]) == "test"
    r = CliRunner().invoke(app, ["sim", "dataset", "--out", str(tmp_path / "x"), "--split", "holdout"])
    assert isinstance(r.exception, BadInputError) and "split must be one of" in str(r.exception)
