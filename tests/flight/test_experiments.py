"""Experiment metrics on scripted trajectories: recovery time and largest deviation per disturbance."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from trailnav.flight.experiments import disturbance_metrics, held_out_seeds
from trailnav.errors import BadInputError
from trailnav.splits import split_of, world_seed
from trailnav.flight.compute import LatencyConfig
from trailnav.flight.simflight import FlightConfig, latency_rule
from trailnav.flight.table1 import Table1Config, aggregate_flights, flight_seeds, markdown

HELD_OUT_SEED_BASE = world_seed("test", 0)  # the held-out zigzags are test worlds #1, #2, ...


def scripted(t_end=30.0, rate=20.0):
    t = np.arange(0, t_end + 1e-9, 1 / rate)
    lat = np.zeros_like(t)
    yerr = np.zeros_like(t)
    # disturbance 1 at 5-7 s: drift out to 1.0 m, back on the centre at 10 s (recovery 3 s after its end)
    m = (t >= 5) & (t < 10)
    lat[m] = np.interp(t[m], [5, 7, 10], [0, 1.0, 0.0])
    yerr[(t >= 5) & (t < 9)] = math.radians(20)
    # disturbance 2 at 15-17 s: out to -1.5 m and never back within the window
    lat[t >= 15] = np.interp(t[t >= 15], [15, 17, 30], [0, -1.5, -0.8])
    return {"t": t, "lateral": lat, "yaw_error": yerr, "s": t * 2.0}


def test_recovery_time_and_deviation_per_disturbance():
    a = scripted()
    d = [{"t0": 5.0, "t1": 7.0, "side": "left", "s": 10.0}, {"t0": 15.0, "t1": 17.0, "side": "right", "s": 30.0}]
    rows = disturbance_metrics(a, d, recover_lateral_m=0.3, recover_yaw_deg=10.0, recover_hold_s=1.0)
    assert rows[0]["max_deviation_m"] == pytest.approx(1.0, abs=0.01)
    # within 0.3 m from t = 10 - 3*0.3 = 9.1 s, but the heading is off until 9 s -> first ok sample at 9.1 s
    assert rows[0]["recovery_s"] == pytest.approx(9.1 - 7.0, abs=0.051)
    assert rows[1]["max_deviation_m"] == pytest.approx(1.5, abs=0.01) and rows[1]["recovery_s"] is None
    assert [r["side"] for r in rows] == ["left", "right"]


def test_recovery_needs_the_hold_time():
    a = scripted()
    d = [{"t0": 5.0, "t1": 7.0, "side": "left", "s": 10.0}]
    rows = disturbance_metrics(a, d, recover_hold_s=100.0)
    assert rows[0]["recovery_s"] is None


def test_held_out_seeds_and_table_markdown():
    assert held_out_seeds(3) == [HELD_OUT_SEED_BASE + 1, HELD_OUT_SEED_BASE + 2, HELD_OUT_SEED_BASE + 3]
    with pytest.raises(Exception):
        held_out_seeds(0)
    cfg = Table1Config(backends=("torch-fp32", "openvino-bf16"))
    rows = {"giusti": {"arch": "giusti", "outputs": 3, "params": 922019, "train_s": 12.0, "budget_steps": 5,
                       "runtime_ms": {"torch-fp32": 3.2, "openvino-bf16": 1.1},
                       "accuracy": {"vo": {"accuracy": 0.81}}, "flight": {"autonomy_pct": 93.5},
                       "paper": {"params": "0.6M", "runtime": "2 ms"}}}
    md = markdown(rows, cfg).splitlines()
    assert len(md) == 3 and md[0].count("|") == md[1].count("|") == md[2].count("|")
    assert "| giusti | 3 | 0.92M |" in md[2] and "93.5 %" in md[2] and "81 %" in md[2]


def _flight(pct, overrides=0, completed=True, collisions=0):
    return {"autonomy_pct": pct, "overrides": overrides, "distance_m": 250.0 if completed else 40.0,
            "mean_abs_lateral_m": 0.1, "collisions": collisions, "completed": completed,
            "passed": completed and collisions == 0, "end_reason": "end" if completed else "collision with a tree",
            "realtime_factor": 1.5}


def test_table1_autonomy_is_the_mean_over_its_flights():
    agg = aggregate_flights({"900001": _flight(100.0), "900002": _flight(94.0, 2), "900003": _flight(97.0, 1)})
    assert agg["autonomy_pct"] == pytest.approx(97.0) and agg["min_autonomy_pct"] == 94.0
    assert agg["overrides"] == 3 and agg["n"] == 3 and agg["seeds"] == [900001, 900002, 900003]
    cfg = Table1Config(backends=("torch-fp32",))
    md = markdown({"giusti": {"arch": "giusti", "outputs": 3, "params": 922019, "flight": agg}}, cfg)
    assert "97.0 % (3 flights, min 94.0 %, 3 overrides)" in md
    with pytest.raises(BadInputError):
        flight_seeds(Table1Config(flights=0))


def test_table1_flies_only_missing_seeds_and_those_flown_under_older_revisions(monkeypatch):
    import trailnav.flight.table1 as T

    flown = []

    def fly(weights, cfg, seed, progress_ctx=None):
        flown.append(seed)
        return {**_flight(90.0 if seed == HELD_OUT_SEED_BASE + 2 else 100.0), **T.REVISIONS}

    monkeypatch.setattr(T, "autonomy_flight", lambda job, progress=None: fly(job.config["model"], None, job.config["seed"]))
    cfg = Table1Config(flights=4)
    saves = []
    # seed 1 was flown before the safety pilot's last change (no revision recorded), seed 2 under today's
    # revisions, seed 3 by today's safety pilot but in a world generated before the generator's last change
    current = {**_flight(90.0), **T.REVISIONS}
    old_world = {**_flight(40.0), **T.REVISIONS, "world_revision": T.REVISIONS["world_revision"] - 1}
    row = {"arch": "giusti", "weights": "w.safetensors",
           "flights": {str(HELD_OUT_SEED_BASE + 1): _flight(50.0), str(HELD_OUT_SEED_BASE + 2): current,
                       str(HELD_OUT_SEED_BASE + 3): old_world}}
    T._fly_all(row, cfg, None, None, lambda: saves.append(dict(row["flights"])))
    assert flown == [HELD_OUT_SEED_BASE + 1, HELD_OUT_SEED_BASE + 3, HELD_OUT_SEED_BASE + 4]
    assert len(saves) == 3  # saved after every flight: a kill loses at most one
    assert row["flight"]["n"] == 4 and row["flight"]["autonomy_pct"] == pytest.approx(97.5)
    T._fly_all(row, cfg, None, None, lambda: None)  # a rerun flies nothing
    assert len(flown) == 3


@pytest.mark.parametrize("bad, message", [
    (dict(budget_steps=0), "--budget must be at least 1"),
    (dict(train_trails=0), "--trails must be at least 1"),
    (dict(flight_distance_m=-5.0), "--distance must be > 0"),
    (dict(archs=("giusti", "vgg16")), "unknown network"),
    (dict(archs=("giusti",), nets={"trailnet": "w.safetensors"}), "not among the networks"),
    (dict(skip=("speed",)), "--skip speed"),
    # these three are checked before the datasets are generated, not after hours of work
    (dict(backends=("torch-fp32", "tensorrt")), "--backend tensorrt: choose from"),
    (dict(archs=("giusti",), lr={"giusti": float("nan")}), "--lr giusti=nan"),
    (dict(train_data=("no/such/folder",)), "--data/--heldout no/such/folder: no such folder"),
])
def test_table1_rejects_bad_settings_before_it_writes_anything(tmp_path, bad, message):
    from trailnav.flight.table1 import run_table1

    with pytest.raises(BadInputError, match=message):
        run_table1(Table1Config(**bad), tmp_path / "t1")
    assert not (tmp_path / "t1").exists()  # no data generated, no run folder started


def test_experiments_reject_a_bad_weights_file_before_flying_or_training(tmp_path):
    from trailnav.flight.experiments import Contender, DisturbanceConfig, run_disturbance
    from trailnav.flight.table1 import run_table1

    bad = tmp_path / "cut.safetensors"
    bad.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{}")  # header length 16 promised, 2 bytes there
    cfg = DisturbanceConfig(contenders=[Contender("oracle", "oracle"), Contender("cut", "torch-fp32", str(bad))])
    with pytest.raises(BadInputError, match="cut.safetensors"):
        run_disturbance(cfg, tmp_path / "d")
    with pytest.raises(BadInputError, match="cut.safetensors"):
        run_table1(Table1Config(archs=("giusti",), nets={"giusti": str(bad)}), tmp_path / "t")
    assert not (tmp_path / "d").exists() and not (tmp_path / "t").exists()


def test_table1_trains_each_network_at_its_learning_rate(monkeypatch, tmp_path):
    import trailnav.learn.train as L
    import trailnav.flight.table1 as T

    seen = {}

    def train(tc, progress=False):  # records the stage's config and leaves what a finished training leaves
        seen[(tc.arch, tc.stage)] = tc.lr
        Path(tc.out).mkdir(parents=True)
        (Path(tc.out) / "model.safetensors").write_bytes(b"weights")
        (Path(tc.out) / "summary.json").write_text(json.dumps({"global_step": tc.max_steps}))

    monkeypatch.setattr(L, "train", train)
    cfg = Table1Config(budget_steps=10, lr={"squeezenet": 1e-4})
    T.train_arch("squeezenet", cfg, ["idsia", "lateral"], tmp_path)
    T.train_arch("giusti", cfg, ["idsia", "lateral"], tmp_path)
    assert seen == {("squeezenet", "vo"): 1e-4, ("squeezenet", "lo"): 1e-4, ("giusti", "vo"): L.TrainConfig.lr}
    assert json.loads((tmp_path / "models" / "squeezenet.json").read_text())["lr"] == 1e-4


def test_table1_resumes_a_killed_training_instead_of_taking_its_half_trained_weights(monkeypatch, tmp_path):
    """Training rewrites model.safetensors at every epoch's end: a kill after the first epoch left a file that
    a rerun took for the finished network (400 steps reported, 56 trained)."""
    import trailnav.learn.train as L
    import trailnav.flight.table1 as T

    calls = []

    def train(tc, progress=False):
        run = Path(tc.out)
        calls.append((tc.stage, tc.resume))
        if not tc.resume:  # the first call is killed after an epoch: weights and a checkpoint, no summary
            (run / "checkpoints").mkdir(parents=True)
            (run / "checkpoints" / "last.ckpt").write_bytes(b"ckpt")
            (run / "model.safetensors").write_bytes(b"half-trained")
            raise KeyboardInterrupt
        (run / "model.safetensors").write_bytes(b"trained")
        (run / "summary.json").write_text(json.dumps({"global_step": tc.max_steps}))

    monkeypatch.setattr(L, "train", train)
    cfg = Table1Config(budget_steps=10)
    with pytest.raises(KeyboardInterrupt):
        T.train_arch("giusti", cfg, ["idsia"], tmp_path)
    assert not (tmp_path / "models" / "giusti.safetensors").exists()
    path, _ = T.train_arch("giusti", cfg, ["idsia"], tmp_path)  # the rerun continues it
    assert calls == [("vo", False), ("vo", True)] and Path(path).read_bytes() == b"trained"
    # a stage stopped by SIGTERM (summary says so) or short of the budget is not done either
    (tmp_path / "train" / "giusti-vo" / "summary.json").write_text(json.dumps({"global_step": 10,
                                                                               "stopped": "SIGTERM"}))
    assert not T._trained(tmp_path / "train" / "giusti-vo", 10)
    (tmp_path / "train" / "giusti-vo" / "summary.json").write_text(json.dumps({"global_step": 7}))
    assert not T._trained(tmp_path / "train" / "giusti-vo", 10)
    assert T._trained(tmp_path / "train" / "giusti-vo", 7)
    # a last.ckpt that links to nothing (a kill while Lightning re-pointed it) is still a run to resume, so
    # train's one line names the intact checkpoint to link, instead of "pass --resume" that table1 cannot
    ckpts = tmp_path / "train" / "giusti-lo" / "checkpoints"
    ckpts.mkdir(parents=True)
    (ckpts / "last.ckpt").symlink_to("step0000009.ckpt")
    assert T._resumable(tmp_path / "train" / "giusti-lo")


def test_heldout_reflies_only_missing_seeds_and_those_flown_under_older_revisions_or_settings(tmp_path,
                                                                                               monkeypatch):
    import trailnav.flight.experiments as E
    import trailnav.flight.fleet as fleet
    from trailnav import config as config_io
    from trailnav.flight.simflight import REVISIONS

    flown = []

    class FakeFlight:
        def __init__(self, cfg, out, progress=None):
            self.cfg, self.out = cfg, Path(out)

        def run(self):
            flown.append(self.cfg.seed)
            s = {**_flight(100.0), "seed": self.cfg.seed, **REVISIONS}
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "summary.json").write_text(json.dumps(s))
            return s

    monkeypatch.setattr(fleet, "SimFlight", FakeFlight)
    seeds = [HELD_OUT_SEED_BASE + i for i in (1, 2, 3)]
    for seed, revisions in ((seeds[0], REVISIONS), (seeds[1], {**REVISIONS, "world_revision": 1})):
        folder = tmp_path / f"seed-{seed}"
        folder.mkdir()
        (folder / "summary.json").write_text(json.dumps({**_flight(90.0), "seed": seed, **revisions}))
        as_flown = FlightConfig(seed=seed, distance_m=250.0, video=False, mcap=False)
        (folder / "flown.json").write_text(json.dumps({"config": config_io.to_dict(as_flown)}))
    table = E.run_heldout(tmp_path, seeds=seeds)
    assert flown == seeds[1:]  # seed 1 is current; seed 2 was flown in an older world; seed 3 is new
    assert [r["autonomy_pct"] for r in table["rows"]] == [90.0, 100.0, 100.0]
    E.run_heldout(tmp_path, seeds=seeds)
    assert flown == seeds[1:]  # a rerun flies nothing
    # the same folder under other settings flies again instead of reporting the old flights
    table = E.run_heldout(tmp_path, seeds=seeds, latency_ms=80.0)
    assert flown == seeds[1:] + seeds and table["latency"] == "fixed 80 ms"
    E.run_heldout(tmp_path, seeds=seeds[:1], latency_ms=80.0, distance_m=100.0)
    E.run_heldout(tmp_path, seeds=seeds[:1], latency_ms=80.0, distance_m=100.0, backend="oracle")
    assert flown == seeds[1:] + seeds + seeds[:1] * 2
    # a folder with a summary but no flown.json (killed between the two) flies again
    (tmp_path / f"seed-{seeds[0]}" / "flown.json").unlink()
    E.run_heldout(tmp_path, seeds=seeds[:1], latency_ms=80.0, distance_m=100.0, backend="oracle")
    assert flown == seeds[1:] + seeds + seeds[:1] * 3


def test_an_oracle_flight_records_no_compute_latency():
    """The ground-truth oracle is delivered at once unless a latency is set for it; its summary said "measured"."""
    assert latency_rule(FlightConfig(backend="oracle")) == "none (ground truth)"
    assert latency_rule(FlightConfig(backend="oracle", latency=LatencyConfig(trailnet_ms=30.0))) == "fixed 30 ms"
    assert latency_rule(FlightConfig()) == "measured"


def test_an_uncompleted_flight_is_not_a_pass_at_100pct_in_table1_whatever_its_autonomy():
    """A flight that stopped short of its distance (a collision ends it) flew 100 % autonomously over the part it
    flew; the table used to count it as a 100 % flight. It is not a pass, and the table says why."""
    from trailnav.flight.experiments import flight_at_100pct, flight_passed

    crashed = _flight(100.0, completed=False, collisions=1)
    # a summary that records no "passed" is judged from completed and collisions (one definition)
    short = {k: v for k, v in _flight(100.0, completed=False).items() if k != "passed"}
    hit = {k: v for k, v in _flight(100.0, collisions=2).items() if k != "passed"}  # reached the end, hit twice
    assert not flight_passed(crashed) and not flight_passed(short) and not flight_passed(hit)
    assert not any(map(flight_at_100pct, (crashed, short, hit))) and flight_at_100pct(_flight(100.0))
    agg = aggregate_flights({"1": _flight(100.0), "2": crashed, "3": _flight(98.0, 1)})
    assert agg["flights_at_100pct"] == 1 and agg["completed"] == 2 and agg["collisions"] == 1
    assert agg["failed_seeds"] == [2, 3]
    cfg = Table1Config(backends=("torch-fp32",))
    md = markdown({"giusti": {"arch": "giusti", "outputs": 3, "params": 922019, "flight": agg}}, cfg).splitlines()
    head, row = [c.strip() for c in md[0].split("|")], [c.strip() for c in md[2].split("|")]
    cell = dict(zip(head, row))
    assert cell["at 100 % (completed, no collision)"] == "1/3" and cell["completed"] == "2/3"
    assert cell["collisions"] == "1"


def test_heldout_counts_only_passes_at_100pct(tmp_path, monkeypatch):
    """run_heldout's flights_at_100pct counted every flight with 100 % autonomy, a crashed one too."""
    import trailnav.flight.experiments as E
    from trailnav.flight.simflight import REVISIONS

    class CrashingFlight:  # the flight's summary as SimFlight writes it; seed 2 ends in a tree at 40 m
        def __init__(self, cfg, out, progress=None):
            self.cfg, self.out = cfg, Path(out)

        def run(self):
            crash = self.cfg.seed == seeds[1]
            s = {**_flight(100.0, completed=not crash, collisions=int(crash)), "seed": self.cfg.seed, **REVISIONS}
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "summary.json").write_text(json.dumps(s))
            return s

    import trailnav.flight.fleet as fleet

    monkeypatch.setattr(fleet, "SimFlight", CrashingFlight)
    seeds = held_out_seeds(3)
    table = E.run_heldout(tmp_path, seeds=seeds)
    assert table["mean_autonomy_pct"] == 100.0  # the measured autonomy, as flown ...
    assert table["flights_at_100pct"] == 2 and table["completed"] == 2 and table["collisions"] == 1  # ... not passes
    assert [r["at_100pct"] for r in table["rows"]] == [True, False, True]
    assert [r["world"] for r in table["rows"]] == ["test #1", "test #2", "test #3"]
    assert E.counts_text(table) == "2/3 at 100 % (completed 2/3, 1 collision)"
    # a cached summary without what the table reads (no "completed") is flown again
    old = json.loads((tmp_path / f"seed-{seeds[0]}" / "summary.json").read_text())
    del old["completed"]
    (tmp_path / f"seed-{seeds[0]}" / "summary.json").write_text(json.dumps(old))
    assert not E.reusable(old)
    E.run_heldout(tmp_path, seeds=seeds)
    assert "completed" in json.loads((tmp_path / f"seed-{seeds[0]}" / "summary.json").read_text())


def test_experiment_default_worlds_are_disjoint_test_worlds():
    from trailnav.flight.experiments import DisturbanceConfig, LONG_K, seed_name

    flights = set(flight_seeds(Table1Config(flights=400)))
    assert {split_of(s) for s in flights | {DisturbanceConfig().seed, world_seed("test", LONG_K)}} == {"test"}
    assert held_out_seeds(10) == [world_seed("test", k) for k in range(1, 11)] == flight_seeds(Table1Config(flights=10))
    assert DisturbanceConfig().seed not in flights and world_seed("test", LONG_K) not in flights
    assert seed_name(DisturbanceConfig().seed) == "test #500" and seed_name(3) == "train #3"
    assert seed_name(-1) == "-1"


@pytest.mark.slow
def test_table1_heldout_datasets_are_rendered_from_test_worlds(tmp_path):
    """The held-out sets came from train-range worlds (another dataset seed, the same namespace as training)."""
    from trailnav.flight.table1 import make_datasets

    cfg = Table1Config(heldout_trails=1, frames_per_trail=1)
    train, held = make_datasets(cfg, tmp_path, train=False)
    assert train == [] and [Path(d).name for d in held] == ["heldout-idsia", "heldout-lateral"]
    for d in held:
        record = json.loads((Path(d) / "dataset.json").read_text())
        assert record["split"] == "test" and {split_of(s) for s in record["world_seeds"].values()} == {"test"}
