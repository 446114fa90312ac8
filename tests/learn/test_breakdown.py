"""`trailnav eval --breakdown`: error rates binned by the frames' continuous labels (simulator datasets)."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from learn_data import make_lateral
from trailnav import nets
from trailnav.cli import app
from trailnav.deploy.weights import save_weights
from trailnav.errors import BadInputError
from trailnav.learn.breakdown import head_breakdown, read_frame_labels
from trailnav.learn.evaluate import evaluate_model
from trailnav.sim.dataset import DatasetConfig, write_dataset


def _row(yaw_deg=0.0, lat=0.0, pitch_deg=12.0, trail="d/001"):
    return {"yaw_error_rad": np.radians(yaw_deg), "lateral_offset_m": lat, "pitch": np.radians(pitch_deg),
            "_trail": trail}


def test_lateral_errors_are_binned_by_distance_from_the_class_offset():
    # left/centre/right frames near their nominal offsets (+0.5 / 0 / -0.5 m) are right; three 0.22 m off are wrong
    labels = np.array([0, 1, 2, 0, 1, 2])
    rows = [_row(lat=0.52), _row(lat=-0.02), _row(lat=-0.49), _row(lat=0.28, yaw_deg=7),
            _row(lat=0.22, yaw_deg=-7, trail="d/002"), _row(lat=-0.72, yaw_deg=7, trail="d/002")]
    pred = np.array([0, 1, 2, 1, 0, 1])
    b = head_breakdown("lo", pred, labels, rows)
    off = {(x["from"], x["to"]): (x["n"], x["error"]) for x in b["off_nominal_m"]}
    assert off[(None, 0.05)] == (3, 0.0) and off[(0.2, 0.25)] == (3, 1.0)
    yaw = {(x["from"], x["to"]): (x["n"], x["error"]) for x in b["abs_yaw_error_deg"]}
    assert yaw[(None, 2.0)] == (3, 0.0) and yaw[(6.0, 10.0)] == (3, 1.0)
    # rows not read from a dataset carry no world split: counted as real footage
    assert b["trail"] == {"d/001": {"n": 4, "error": 0.25, "split": "real"},
                          "d/002": {"n": 2, "error": 1.0, "split": "real"}}
    assert b["split"] == {"real": {"n": 6, "error": 0.5}}


def test_roll_is_binned_by_its_size_when_every_row_has_it():
    rows = [dict(_row(), roll=np.radians(r)) for r in (0.5, -0.5, -2.5, 5.0)]
    b = head_breakdown("lo", np.array([1, 1, 0, 0]), np.array([1, 1, 1, 1]), rows)
    roll = {(x["from"], x["to"]): (x["n"], x["error"]) for x in b["abs_roll_deg"]}
    assert roll == {(None, 1.0): (2, 0.0), (2.0, 3.0): (1, 1.0), (4.0, None): (1, 1.0)}
    assert "abs_roll_deg" not in head_breakdown("lo", np.array([1]), np.array([1]), [_row()])


def test_orientation_is_measured_from_each_camera_aim():
    # an lc frame at +31 deg is 1 deg off its +30 deg aim, an rc frame at -36 deg is 6 deg off -30
    b = head_breakdown("vo", np.array([0, 2]), np.array([0, 2]), [_row(yaw_deg=31, lat=0.05), _row(yaw_deg=-36)])
    off = {(x["from"], x["to"]): x["n"] for x in b["off_nominal_deg"]}
    assert off == {(1.0, 2.0): 1, (6.0, 10.0): 1}
    assert [x["n"] for x in b["abs_lateral_m"]] == [2]


@pytest.mark.slow
def test_breakdown_joins_predictions_with_a_rendered_dataset(tmp_path):
    data = tmp_path / "sim"
    write_dataset(data, DatasetConfig(rig="lateral", trails=1, frames_per_trail=3, width=64, height=36, seed=3,
                                      world_preset="tiny"), workers=1, progress=False)
    model = nets.build("trailnet", seed=0)
    res = evaluate_model(model, [data], workers=0, breakdown=True)
    b = res["breakdown"]
    assert b["no_labels"] == 0 and "vo" not in b
    assert sum(x["n"] for x in b["lo"]["off_nominal_m"]) == res["lo"]["n"] == 9
    # the binned errors agree with the head's accuracy
    wrong = sum(x["n"] * x["error"] for x in b["lo"]["pitch_down_deg"])
    assert abs(wrong - (1 - res["lo"]["accuracy"]) * 9) < 1e-3
    # the bins count what labels.csv says: each camera's distance from its nominal offset
    with open(data / "001" / "labels.csv") as f:
        dev = [abs(float(r["lateral_offset_m"]) - {0: 0.5, 1: 0.0, 2: -0.5}[int(r["lo"])]) for r in csv.DictReader(f)]
    counts = np.histogram(dev, bins=[0, 0.05, 0.10, 0.15, 0.20, 0.25, 9])[0]
    assert [x["n"] for x in b["lo"]["off_nominal_m"]] == [int(c) for c in counts if c]
    assert list(b["lo"]["trail"]) == ["sim/001"]
    # the trail's turn ahead of each frame, from its regenerated centre line
    turns = {(x["from"], x["to"]): x["n"] for x in b["lo"]["turn_ahead_deg"]}
    assert sum(turns.values()) == 9
    for name in ("height_m", "near_ground_m"):
        assert sum(x["n"] for x in b["lo"][name]) == 9
    for name in ("trail_kind", "hills", "surface"):  # one world: one group each
        assert [v["n"] for v in b["lo"][name].values()] == [9]
    assert b["lo"]["noise_model"] is None  # 9 frames are too few to fit


def _zigzag_set(tmp_path, trails, seed):
    """A tiny rendered lateral-rig set on zigzag worlds: (its config, folder, labels.csv rows)."""
    data = tmp_path / "sim"
    cfg = DatasetConfig(rig="lateral", trails=trails, frames_per_trail=4, width=64, height=36, seed=seed,
                        world_preset="tiny", world_overrides={"trail_kind": "zigzag"})
    write_dataset(data, cfg, workers=1, progress=False)
    return cfg, data, list(read_frame_labels([data]).values())


@pytest.mark.slow
def test_camera_geometry_and_world_kinds_come_from_the_worlds_rendered(tmp_path):
    import math

    from trailnav.learn.breakdown import camera_geometry, world_kinds
    from trailnav.sim.camera import CameraConfig
    from trailnav.sim.dataset import trail_world_config
    from trailnav.sim.world import generate_world

    cfg, data, rows = _zigzag_set(tmp_path, trails=2, seed=8)
    height, near = camera_geometry(rows)
    assert np.all((height > 1.0 - 1e-6) & (height < 2.0 + 1e-6))  # the rig carries its cameras 1-2 m up
    # the three cameras of a pose share the bar's height
    poses = {}
    for r, h in zip(rows, height):
        poses.setdefault((r["_trail"], Path(r["path"]).name), []).append(h)
    assert sorted(map(len, poses.values())) == [3] * 8 and all(max(v) - min(v) < 0.05 for v in poses.values())
    half = math.radians(CameraConfig(width=64, height=36, hfov_deg=cfg.hfov_deg).vfov_deg) / 2
    assert near == pytest.approx([h / math.tan(r["pitch"] + half) for r, h in zip(rows, height)])
    kinds = world_kinds(rows)
    assert set(kinds["trail_kind"]) == {"zigzag"}
    meta = json.loads((data / "dataset.json").read_text())
    for r, surface in zip(rows, kinds["surface"]):  # the full world's look, not a look-alike
        ws = int(meta["world_seeds"][r["_trail_id"]])
        assert surface == generate_world(ws, trail_world_config(cfg, ws)).look.surface
    (data / "dataset.json").unlink()
    assert camera_geometry(list(read_frame_labels([data]).values())) is None
    assert world_kinds(list(read_frame_labels([data]).values())) is None


def _observer(sigma, n=6000, jitter=0.12, border=0.25, seed=0):
    """Rig frames (camera class, true offset) and a head that reads offset + N(0, sigma^2) with borders."""
    rng = np.random.default_rng(seed)
    cam = rng.integers(0, 3, n)
    offset = np.array([0.5, 0.0, -0.5])[cam] + np.clip(rng.normal(0, jitter, n), -0.3, 0.3)
    seen = offset + rng.normal(0, sigma, n)
    return offset, cam, np.where(seen > border, 0, np.where(seen < -border, 2, 1))


def test_the_noise_model_recovers_how_well_a_head_reads_the_offset():
    from trailnav.learn.breakdown import lateral_noise_model

    offset, cam, pred = _observer(0.14, border=0.22)
    m = lateral_noise_model(offset, cam, pred)
    assert m["sigma_m"] == pytest.approx(0.14, abs=0.01) and m["border_m"] == pytest.approx(0.22, abs=0.01)
    assert m["model_accuracy"] == pytest.approx(m["accuracy"], abs=0.01)
    # the ceiling is the share of frames whose offset lies in their own class (the label jitter alone)
    own = np.where(offset > m["border_m"], 0, np.where(offset < -m["border_m"], 2, 1)) == cam
    assert m["ceiling"] == pytest.approx(own.mean(), abs=0.003)
    # a head that reads the offset with the sigma it names reaches the target
    offset2, cam2, pred2 = _observer(m["sigma_m_for_target"], n=40000, border=m["border_m"], seed=1)
    assert (pred2 == cam2).mean() == pytest.approx(0.90, abs=0.006)
    # a sharper head fits a smaller sigma; with the bar walking 0.3 m, no reader reaches 0.90
    assert lateral_noise_model(*_observer(0.05))["sigma_m"] < 0.07
    worst = lateral_noise_model(*_observer(0.05, jitter=0.4))
    assert worst["ceiling"] < 0.90 and worst["sigma_m_for_target"] is None
    assert lateral_noise_model(offset[:10], cam[:10], pred[:10]) is None


def test_the_text_breakdown_names_groups_and_the_noise_model():
    from trailnav.learn.breakdown import format_breakdown, lateral_noise_model

    text = format_breakdown({"lo": {"surface": {"dirt": {"n": 4, "error": 0.25}, "grass": {"n": 2, "error": 0.5}},
                                    "noise_model": lateral_noise_model(*_observer(0.14))}})
    assert "lo by surface: dirt 0.250 (4)  grass 0.500 (2)" in text
    assert "noise sigma 0.14" in text and "0.90 needs sigma <= 0.1" in text


def test_turn_ahead_comes_from_the_trail_the_frames_were_rendered_on(tmp_path):
    import math

    from trailnav.learn.breakdown import turn_ahead_deg
    from trailnav.sim.dataset import trail_world_config
    from trailnav.sim.world import generate_world

    cfg, data, rows = _zigzag_set(tmp_path, trails=1, seed=5)
    turn = turn_ahead_deg(rows, ahead_m=6.0)
    ws = int(json.loads((data / "dataset.json").read_text())["world_seeds"]["001"])
    trail = generate_world(ws, trail_world_config(cfg, ws)).trail
    for r, t in zip(rows, turn):  # the labels' own s_m on the full world's trail
        s = float(r["s_m"])
        assert t == pytest.approx(abs(math.degrees(math.remainder(trail.pose_at(s + 6)[1] - trail.pose_at(s)[1],
                                                                   2 * math.pi))), abs=1e-9)
    # without dataset.json (or a column) the quantity is absent, not guessed
    (data / "dataset.json").unlink()
    assert turn_ahead_deg(list(read_frame_labels([data]).values())) is None


def test_eval_cli_breakdown_without_labels_csv_counts_the_frames(tmp_path):
    data = make_lateral(tmp_path / "d", trails=("001",), n=2)
    with open(data / "001" / "labels.csv", "w", newline="") as f:  # one of the six frames has a row
        w = csv.writer(f)
        w.writerow(["path", "yaw_error_rad", "lateral_offset_m", "pitch"])
        first = sorted((data / "001" / "lateral" / "left").rglob("*.jpg"))[0]
        w.writerow([str(first.relative_to(data)), "0.0", "0.5", "0.2"])
    model = save_weights(tmp_path / "m.safetensors", nets.build("trailnet", seed=0), "trailnet", provenance={})
    r = CliRunner().invoke(app, ["eval", "--model", str(model), "--data", str(data), "--json", "--breakdown",
                                 "--plot", str(tmp_path / "c.png"), "--workers", "0"])
    assert r.exit_code == 0, r.output
    b = json.loads(r.output.strip().splitlines()[-1])["breakdown"]
    assert b["no_labels"] == 5 and b["lo"]["off_nominal_m"][0]["n"] == 1


def test_a_malformed_labels_csv_is_a_one_line_error(tmp_path):
    (tmp_path / "001").mkdir()
    (tmp_path / "001" / "labels.csv").write_text("path,lateral_offset_m\na.jpg,0.1\n")
    with pytest.raises(BadInputError, match="yaw_error_rad"):
        read_frame_labels([tmp_path])
    (tmp_path / "001" / "labels.csv").write_text("path,yaw_error_rad,lateral_offset_m,pitch\na.jpg,0.1,x,0.2\n")
    with pytest.raises(BadInputError, match=r"labels.csv:2: unreadable number in 'lateral_offset_m'"):
        read_frame_labels([tmp_path])


def test_a_frame_with_nan_geometry_is_in_no_bin():
    # np.digitize puts NaN past the last edge: it used to count in the top bin as a frame far off its class
    rows = [_row(lat=0.5), _row(lat=float("nan")), _row(lat=0.0)]
    b = head_breakdown("lo", np.array([0, 1, 1]), np.array([0, 0, 1]), rows)
    assert sum(x["n"] for x in b["off_nominal_m"]) == 2
    assert all(x["error"] == 0.0 for x in b["off_nominal_m"])
    assert sum(x["n"] for x in b["abs_yaw_error_deg"]) == 3  # its yaw is known, so it is binned there


def test_a_malformed_labels_csv_stops_eval_before_inference(tmp_path, monkeypatch):
    data = make_lateral(tmp_path / "lat", n=2)
    (data / "001" / "labels.csv").write_text("path,lateral_offset_m\na.jpg,0.1\n")
    import trailnav.learn.evaluate as E

    def no_inference(*a, **k):
        raise AssertionError("inference ran before the labels were checked")

    monkeypatch.setattr(E, "predict", no_inference)
    with pytest.raises(BadInputError, match="yaw_error_rad"):
        evaluate_model(nets.build("giusti", outputs=6, seed=0), [data], workers=0, breakdown=True)
