"""The paper's experiments as a new user meets them: a table1 rerun under other settings,
--flights 0, sub-second training times, disturbance marks against the length, oracle labels, the long flight's bar."""

import contextlib
import dataclasses
import json
import sys
from pathlib import Path

import pytest

from trailnav.errors import BadInputError
from trailnav.flight.simflight import REVISIONS
from trailnav.splits import world_seed

HELD_OUT_SEED_BASE = world_seed("test", 0)  # table1's flights are test worlds #1, #2, ...


def _flight(pct=100.0):
    return {"autonomy_pct": pct, "overrides": 0, "distance_m": 5.0, "mean_abs_lateral_m": 0.1, "collisions": 0,
            "completed": True, "passed": True, "end_reason": "end", "realtime_factor": 1.0, **REVISIONS}


@pytest.fixture
def fake_table1(monkeypatch):
    """run_table1 with its real caching and train_arch, but no datasets, training, evaluation or flying."""
    import trailnav.flight.table1 as T
    import trailnav.learn.train as L

    calls = {"train": [], "accuracy": 0, "fly": []}

    def train(tc, progress=False):
        calls["train"].append((tc.arch, tc.stage, tc.max_steps))
        Path(tc.out).mkdir(parents=True)
        (Path(tc.out) / "model.safetensors").write_bytes(b"weights")

    def accuracy(weights, held):
        calls["accuracy"] += 1
        return {"vo": {"accuracy": 0.5, "mean_max_prob": 0.6, "n": 3}}

    def fly(weights, cfg, seed, progress_ctx=None):
        calls["fly"].append(seed)
        return _flight()

    monkeypatch.setattr(L, "train", train)
    monkeypatch.setattr(T, "make_datasets",
                        lambda cfg, out, progress=None, **kw: (["d/train-idsia"], ["d/heldout-idsia"]))
    monkeypatch.setattr(T, "accuracy", accuracy)
    monkeypatch.setattr(T, "autonomy_flight", lambda job, progress=None: fly(job.config["model"], None, job.config["seed"]))
    return calls


def _cfg(**kw):
    from trailnav.flight.table1 import Table1Config

    return Table1Config(**{"archs": ("giusti",), "budget_steps": 1, "train_trails": 1, "frames_per_trail": 1,
                           "flights": 1, "flight_distance_m": 5.0, "skip": ("runtime",), **kw})


def test_table1_rerun_under_other_settings_is_refused_before_any_work(tmp_path, fake_table1):
    from trailnav.flight.table1 import run_table1, train_arch

    out = tmp_path / "tf0"
    run_table1(_cfg(), out)
    before = {p: (out / p).read_text() for p in ("table1.json", "run.json")}
    # the audit's case: the second run kept the 1-step weights and the 5 m flight, and recorded 50 / 250
    for kw, message in ((dict(budget_steps=50), "giusti's weights were made with --budget 1, not 50"),
                        (dict(flight_distance_m=250.0), "giusti's flights were flown with --distance 5, not 250"),
                        (dict(frames_per_trail=2), "with --frames 1, not 2"),
                        (dict(heldout_data=(str(tmp_path),)), "held-out accuracy was measured with --heldout unset"),
                        (dict(flight_backend="torch-fp32"), "flight backend openvino-bf16, not torch-fp32"),
                        (dict(lr={"giusti": 1e-4}), "--lr unset, not 0.0001"),
                        # another network in the same folder may not change what giusti's row was made under
                        (dict(archs=("resnet18",), budget_steps=50), "giusti's weights were made with --budget 1")):
        with pytest.raises(BadInputError, match=message) as e:
            run_table1(_cfg(**kw), out)
        assert "use another --out" in str(e.value) and "\n" not in str(e.value)
    assert {p: (out / p).read_text() for p in before} == before  # neither the table nor run.json rewritten
    assert fake_table1["train"] == [("giusti", "vo", 1)] and fake_table1["accuracy"] == 1
    assert fake_table1["fly"] == [HELD_OUT_SEED_BASE + 1]
    # what may change: more flights fly only the new seed; --skip and the timed backends are not settings
    run_table1(_cfg(flights=2), out)
    assert fake_table1["fly"] == [HELD_OUT_SEED_BASE + 1, HELD_OUT_SEED_BASE + 2]
    assert fake_table1["train"] == [("giusti", "vo", 1)] and fake_table1["accuracy"] == 1
    # the training folder is stamped too: its weights are not picked up under another budget
    with pytest.raises(BadInputError, match="--budget 1, not 50"):
        train_arch("giusti", _cfg(budget_steps=50), ["d/train-idsia"], out)
    assert "autonomy (5 m zigzags)" in (out / "table1.md").read_text()  # the distance is in the table


def test_table1_rows_without_recorded_settings_are_checked_against_their_tables_config(tmp_path, fake_table1):
    """A folder written before rows kept their settings: its config (and the row's own budget) stand in."""
    import dataclasses

    from trailnav.flight.table1 import run_table1

    out = tmp_path / "old"
    out.mkdir()
    row = {"arch": "giusti", "outputs": 3, "params": 1, "weights": "w.safetensors", "train_s": 3.0,
           "budget_steps": 1, "flights": {str(HELD_OUT_SEED_BASE + 1): _flight()}}
    (out / "table1.json").write_text(json.dumps({"config": dataclasses.asdict(_cfg()), "rows": {"giusti": row}}))
    with pytest.raises(BadInputError, match="--distance 5, not 250"):
        run_table1(_cfg(flight_distance_m=250.0), out)
    run_table1(_cfg(), out)
    assert fake_table1["train"] == [] and fake_table1["fly"] == []  # same settings: all of it reused


def test_table1_flights_0_is_refused_up_front_and_finished_steps_are_saved(tmp_path, fake_table1, monkeypatch):
    import trailnav.flight.table1 as T

    with pytest.raises(BadInputError, match="--flights must be at least 1, got 0"):
        T.run_table1(_cfg(flights=0), tmp_path / "t")
    assert not (tmp_path / "t").exists()  # before the data, the training and the accuracy
    T.run_table1(_cfg(flights=0, skip=("runtime", "autonomy")), tmp_path / "t")  # nothing to fly: 0 is fine

    def crash(*a, **k):
        raise RuntimeError("the flight died")

    monkeypatch.setattr(T, "autonomy_flight", crash)
    with pytest.raises(RuntimeError):
        T.run_table1(_cfg(), tmp_path / "u")
    row = json.loads((tmp_path / "u" / "table1.json").read_text())["rows"]["giusti"]
    assert row["accuracy"]["vo"]["accuracy"] == 0.5 and row["weights"].endswith("giusti.safetensors")


def test_table1_training_times_under_a_second_and_one_step():
    from trailnav.flight.table1 import Table1Config, markdown

    def train_cell(train_s, steps):
        row = {"arch": "giusti", "outputs": 3, "params": 922019, "train_s": train_s, "budget_steps": steps}
        return markdown({"giusti": row}, Table1Config(backends=("torch-fp32",))).splitlines()[2].split(" | ")[3]

    assert train_cell(0.5, 1) == "0.5 s (1 step)"
    assert train_cell(0.0, 2) == "< 0.1 s (2 steps)"  # not "given"
    assert train_cell(59.4, 200) == "59 s (200 steps)"
    assert train_cell(None, None) == "given"


@pytest.mark.slow
def test_disturbance_marks_follow_the_length_and_the_title_says_where(tmp_path, monkeypatch):
    import trailnav.flight.experiments as E

    with pytest.raises(BadInputError, match="--length must be at least 50 m"):
        E.run_disturbance(E.DisturbanceConfig(length_m=30.0, contenders=[E.Contender("o", "oracle")]), tmp_path / "a")
    assert not (tmp_path / "a").exists()
    titles = []
    monkeypatch.setattr(E, "plot_disturbance", lambda path, panels, **kw: titles.append(kw["title"]))
    table = E.run_disturbance(E.DisturbanceConfig(length_m=50.0, contenders=[E.Contender("o", "oracle")]),
                              tmp_path / "b")
    assert [d["side"] for d in table["results"][0]["disturbances"]] == ["left", "right", "left"]
    assert [s for s, _ in table["config"]["marks"]] == [10.0, 25.0, 40.0]
    assert titles[0].startswith("2 s rotation injected at 10, 25 and 40 m (left, right, left)")
    assert E.default_marks(100.0) == ((20.0, "left"), (50.0, "right"), (80.0, "left"))  # the paper's, unchanged


def main_in_process(monkeypatch, capsys, *args):
    from trailnav.cli import main

    monkeypatch.setattr(sys, "argv", ["trailnav", *args])
    with pytest.raises(SystemExit) as e:
        main()
    return e.value.code, capsys.readouterr().err


def test_disturbance_labels_an_oracle_backend_honestly_and_checks_the_backend_first(tmp_path, monkeypatch, capsys):
    from trailnav.flight.experiments import default_contenders

    labels = [c.label for c in default_contenders(None, "oracle")]
    assert not any("TrailNet" in label for label in labels) and len(labels) == 2  # the two references, once each
    assert [c.label for c in default_contenders(None, "torch-fp32")][0] == "TrailNet 6-class (shipped model)"
    code, err = main_in_process(monkeypatch, capsys, "experiment", "disturbance", "--backend", "nope",
                                "--out", str(tmp_path / "d"))
    assert code == 1 and "--backend nope: choose from" in err and err.strip().count("\n") == 0, err
    assert not (tmp_path / "d").exists()  # no folder holding just run.json
    code, err = main_in_process(monkeypatch, capsys, "experiment", "disturbance", "--backend", "oracle",
                                "--no-oracle", "--out", str(tmp_path / "e"))
    assert code == 1 and "nothing to fly" in err and not (tmp_path / "e").exists()


def test_long_flight_progress_bar_names_its_distance(tmp_path, monkeypatch, capsys):
    import trailnav.flight.progress as P
    import trailnav.flight.simflight as S

    labels = []

    @contextlib.contextmanager
    def bar(label, goal_m, console=None, enabled=True):
        labels.append(label)
        yield None

    class Flight:
        def __init__(self, cfg, out, progress=None):
            pass

        def run(self):
            return {"distance_m": 30.0}

    monkeypatch.setattr(P, "flight_progress", bar)
    monkeypatch.setattr(S, "SimFlight", Flight)
    for distance, label in (("30", "30 m trail"), ("1000", "1 km trail"), ("2500", "2.5 km trail")):
        code, err = main_in_process(monkeypatch, capsys, "experiment", "long", "--backend", "oracle", "--no-video",
                                    "--distance", distance, "--out", str(tmp_path / f"l{distance}"))
        assert code in (0, None), err
        assert labels[-1] == label


@pytest.mark.slow
def test_a_killed_disturbance_experiment_keeps_its_flown_contenders(tmp_path, monkeypatch):
    """Each contender's result is saved as it lands: a rerun after a kill flies only the ones left (it used to
    write everything at the end, so a kill during the last flight lost them all)."""
    import trailnav.flight.experiments as E

    monkeypatch.setattr(E, "plot_disturbance", lambda path, panels, **kw: None)
    monkeypatch.setattr(E, "code_version", lambda: "0+test")  # others commit to this checkout between the runs
    flown, kill = [], [True]
    real_run = E.SimFlight.run

    def run(self):
        flown.append(self.cfg.backend)
        if self.cfg.backend == "oracle-3class" and kill.pop() if kill else False:
            raise KeyboardInterrupt  # killed during the second contender's flight, once
        return real_run(self)

    monkeypatch.setattr(E.SimFlight, "run", run)
    cfg = E.DisturbanceConfig(length_m=50.0, contenders=[E.Contender("six", "oracle"),
                                                         E.Contender("three", "oracle-3class", use_lateral=False)])
    with pytest.raises(KeyboardInterrupt):
        E.run_disturbance(cfg, tmp_path / "d")
    assert (tmp_path / "d" / "contenders" / "six.json").is_file()
    table = E.run_disturbance(cfg, tmp_path / "d")
    assert flown == ["oracle", "oracle-3class", "oracle-3class"]  # the first contender was not flown again
    assert [r["label"] for r in table["results"]] == ["six", "three"]
    first = json.loads((tmp_path / "d" / "contenders" / "six.json").read_text())["result"]
    assert table["results"][0] == first
    # other settings fly everything again
    flown.clear()
    E.run_disturbance(dataclasses.replace(cfg, recover_hold_s=cfg.recover_hold_s + 0.5), tmp_path / "d")
    assert flown == ["oracle", "oracle-3class"]


@pytest.mark.slow
def test_disturbance_contenders_are_separately_trained_3class_networks_labelled_with_their_budget(tmp_path):
    """The paper's Fig. 7 compares TrailNet with a 3-class Giusti et al. network and a 3-class ResNet-18, each
    trained as such; the experiment compared TrailNet with itself, its lateral head switched off. Trained here
    (tiny data, one step), from a table1 folder, or given with --net; the ablation only when asked."""
    import trailnav.flight.experiments as E
    from trailnav.deploy.weights import read_header

    out = tmp_path / "d"
    tiny = {"train_trails": 1, "frames_per_trail": 2, "batch_size": 2}
    cs = E.disturbance_contenders(out, None, "torch-fp32", budget=1, table1=tiny)
    assert [c.label for c in cs] == [
        "TrailNet 6-class (shipped model)",
        "Giusti et al. 3-class (trained here, 1 step, table1 recipe)",
        "ResNet-18 3-class (trained here, 1 step, table1 recipe)",
        "oracle 6-class (ground truth)", "oracle 3-class (ground truth)"]
    assert [c.role for c in cs] == ["network", "network", "network", "reference", "reference"]
    giusti, resnet = cs[1], cs[2]
    assert [read_header(c.model)[1]["arch"] for c in (giusti, resnet)] == ["giusti", "resnet18-3class"]
    assert giusti.classes == resnet.classes == 3 and not giusti.use_lateral and not resnet.use_lateral
    assert cs[0].use_lateral and cs[0].classes == 6 and not any("ablation" in c.label for c in cs)
    assert not (out / "baselines" / "data" / "train-lateral").exists()  # 3-class networks train on one rig
    from trailnav.splits import split_of

    record = json.loads((out / "baselines" / "data" / "train-idsia" / "dataset.json").read_text())
    assert {split_of(s) for s in record["world_seeds"].values()} == {"train"}  # trained on train worlds only
    # a rerun takes the cached weights; the same folder as --baselines says who trained them
    stamp = [Path(c.model).stat().st_mtime_ns for c in (giusti, resnet)]
    again = E.disturbance_contenders(out, None, "torch-fp32", budget=1, table1=tiny)
    assert [Path(c.model).stat().st_mtime_ns for c in again[1:3]] == stamp
    given = E.disturbance_contenders(tmp_path / "e", None, "torch-fp32", baselines=out / "baselines")
    assert given[1].label == f"Giusti et al. 3-class (trained by table1 in {out / 'baselines'}, 1 step)"
    assert not (tmp_path / "e").exists()  # nothing trained
    with pytest.raises(BadInputError, match="with --budget 1, not 2"):
        E.disturbance_contenders(out, None, "torch-fp32", budget=2, table1=tiny)  # cached under budget 1
    # --net: the class count comes from the file; the ablation is labelled as one
    cs = E.disturbance_contenders(tmp_path / "f", None, "torch-fp32", nets=(("mine", resnet.model),),
                                  ablation=True)
    assert [c.label for c in cs][1:3] == [
        "mine 3-class (weights resnet18-3class.safetensors)",
        "ablation: TrailNet 6-class steering with its orientation head only (shipped model)"]
    assert cs[2].role == "ablation" and not cs[2].use_lateral
    # an oracle backend flies no network: nothing is trained
    assert [c.role for c in E.disturbance_contenders(tmp_path / "g", None, "oracle")] == ["reference"] * 2
    assert not (tmp_path / "g").exists()


def test_disturbance_baselines_folder_without_a_3class_resnet_is_one_line(tmp_path):
    import trailnav.flight.experiments as E

    (tmp_path / "t1").mkdir()
    (tmp_path / "t1" / "table1.json").write_text(json.dumps({"rows": {"giusti": {"weights": "x", "train_s": 1.0}}}))
    with pytest.raises(BadInputError, match="no giusti weights"):  # listed, but its file is not there
        E.baselines_from_table1(tmp_path / "t1")
    with pytest.raises(BadInputError, match="--budget must be"):
        E.disturbance_contenders(tmp_path / "d", None, "torch-fp32", budget=0)


@pytest.mark.slow
def test_disturbance_results_say_class_count_training_and_role_and_3class_steers_without_lateral(tmp_path,
                                                                                                monkeypatch):
    import trailnav.flight.experiments as E

    panels, beta2 = [], {}
    monkeypatch.setattr(E, "plot_disturbance", lambda path, runs, **kw: panels.extend(runs))
    real_run = E.SimFlight.run

    def run(self):
        beta2[self.cfg.backend] = self.cfg.beta2_deg
        return real_run(self)

    monkeypatch.setattr(E.SimFlight, "run", run)
    cfg = E.DisturbanceConfig(length_m=50.0, contenders=E.default_contenders(None, "oracle"))
    table = E.run_disturbance(cfg, tmp_path / "d")
    assert beta2 == {"oracle": 10.0, "oracle-3class": 0.0}  # redtail's dnn_class_count 3: no lateral term
    r = table["results"][1]
    assert (r["classes"], r["training"], r["role"]) == (3, "ground truth", "reference")
    assert r["completed"] is True and r["passed"] is True and table["world"] == "test #500"
    assert [p["role"] for p in panels] == ["reference", "reference"]
    assert panels[1]["label"].startswith("oracle 3-class (ground truth): recovery ")
