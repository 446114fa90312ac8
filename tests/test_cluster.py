"""Work on a real local Ray cluster of 2 CPUs (trailnav.cluster; one instance for the file: the ``ray_local``
fixture, whose workers die once on a dataset's trail 2 and an experiment's flight 1): the same results as a local
run for a dataset (byte for byte), a sweep's flights (serially, in two local processes and on Ray) and an
evaluation, a killed worker's task run again without duplicates."""

import csv
import json
import os
import sys
from pathlib import Path

import pytest

from trailnav import cluster
from trailnav.deploy.weights import default_model_path, load_for_inference
from trailnav.errors import BadInputError
from trailnav.flight.sweep import SweepConfig, run_sweep
from trailnav.learn.evaluate import evaluate_model
from trailnav.sim.dataset import DatasetConfig, write_dataset

sys.path.insert(0, str(Path(__file__).parent / "learn"))  # the labelled-folder makers of tests/learn
from learn_data import make_idsia, make_lateral  # noqa: E402

pytestmark = pytest.mark.slow


def _cfg(rig="idsia", trails=3):
    return DatasetConfig(rig=rig, trails=trails, frames_per_trail=2, width=64, height=36, seed=5, world_preset="tiny",
                         **({"world_overrides": {"people": 2}} if rig == "detect" else {}))


def _files(root: Path) -> dict:
    """Every file's bytes; dataset.json without its timing (the one thing two runs may differ in)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.name == "dataset.json":
                d = json.loads(data)
                d.pop("last_run_s", None)
                data = json.dumps(d, sort_keys=True).encode()
            out[str(p.relative_to(root))] = data
    return out


def test_a_dataset_made_on_ray_is_the_local_one_byte_for_byte_though_a_worker_died(tmp_path, ray_local):
    """The detection rig (its COCO file is merged from the trails afterwards, as in a local run); trail 2's worker
    dies once (os._exit, as a native crash; the ``ray_local`` fixture): Ray renders it again, and no frame or label
    is there twice."""
    local = write_dataset(tmp_path / "local", _cfg("detect"), workers=1, progress=False)
    on_ray = write_dataset(tmp_path / "ray", _cfg("detect"), progress=False, ray="local")
    assert ray_local["trail-2"].exists()  # the worker did die
    assert on_ray["trails_done"] == local["trails_done"] == 3
    a, b = _files(tmp_path / "local"), _files(tmp_path / "ray")
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a), [k for k in a if a[k] != b.get(k)][:5]
    cluster.shutdown()  # a Ray trailnav did not start is left running
    assert ray_local and __import__("ray").is_initialized()


def test_a_bad_address_is_one_line(tmp_path):
    with pytest.raises(BadInputError, match="--ray needs local, auto or a cluster address"):
        write_dataset(tmp_path / "x", _cfg(trails=1), progress=False, ray=" ")


def _rows(folder: Path) -> list[dict]:
    with open(folder / "sweep.csv") as f:
        return list(csv.DictReader(f))


def _traces(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("trace.csv"))}


def test_a_sweep_is_the_same_flights_serially_in_processes_and_on_ray_though_a_worker_died(tmp_path, ray_local):
    """One world x three latencies on ground truth (30 m): the same table and the same trace bytes serially, in
    two local processes and on a local Ray cluster of 2 CPUs where flight 1's worker dies once (os._exit, as a
    native crash; the ``ray_local`` fixture): Ray flies it again, once. A rerun over a finished folder flies
    nothing."""
    cfg = SweepConfig(worlds=1, distance_m=30.0, backends=("oracle",), vary=("latency.trailnet_ms=0,150,300",))
    serial = run_sweep(cfg, tmp_path / "serial", progress=False)
    assert [s["flights"] for s in serial["settings"]] == [1, 1, 1]
    run_sweep(cfg, tmp_path / "pool", workers=2, progress=False)
    on_ray = run_sweep(cfg, tmp_path / "ray", ray="local", progress=False)
    assert ray_local["flight-1"].exists()  # the worker did die
    assert _rows(tmp_path / "serial") == _rows(tmp_path / "pool") == _rows(tmp_path / "ray")
    assert on_ray["settings"] == serial["settings"]
    traces = _traces(tmp_path / "serial")
    assert len(traces) == 3 and traces == _traces(tmp_path / "pool") == _traces(tmp_path / "ray")
    # latency changes the flight (the table is not copies of one flight)
    assert traces[next(k for k in traces if "=0/" in k)] != traces[next(k for k in traces if "=300/" in k)]
    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "ray").rglob("trace.csv")}
    run_sweep(cfg, tmp_path / "ray", progress=False)
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes  # nothing flown again
    assert os.path.getsize(tmp_path / "ray" / "sweep.png") > 10_000


def test_an_evaluation_on_ray_is_the_local_one(tmp_path, ray_local):
    idsia, lateral = make_idsia(tmp_path / "idsia", n=8), make_lateral(tmp_path / "lateral", n=8)
    broken = next(idsia.rglob("*.jpg"))
    broken.write_bytes(b"not a jpeg")
    weights = str(default_model_path())
    model, _ = load_for_inference(weights, None)
    data = [str(idsia), str(lateral)]
    local = evaluate_model(model, data, batch_size=2, workers=0)
    # batch size 2: 32 frames a task, so the 72 frames are three tasks
    on_ray = evaluate_model(model, data, batch_size=2, ray="local", ray_model={"weights": weights})
    assert local["bad_images"] == on_ray["bad_images"] == 1
    for head in ("vo", "lo"):
        a, b = local[head], on_ray[head]
        assert a["n"] == b["n"] > 20 and a["confusion"] == b["confusion"] and a["accuracy"] == b["accuracy"]
        assert abs(a["mean_max_prob"] - b["mean_max_prob"]) <= 1e-4 and abs(a["ece"] - b["ece"]) <= 1e-3
