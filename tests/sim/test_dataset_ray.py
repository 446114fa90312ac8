"""`sim dataset --ray`: a task per trail on a real local Ray cluster (2 CPUs), the same bytes as a local run, a
killed worker's trail rendered again without duplicates (trailnav.cluster)."""

import json
from pathlib import Path

import pytest

from trailnav import cluster
from trailnav.sim.dataset import DatasetConfig, write_dataset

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
    from trailnav.errors import BadInputError

    with pytest.raises(BadInputError, match="--ray needs local, auto or a cluster address"):
        write_dataset(tmp_path / "x", _cfg(trails=1), progress=False, ray=" ")
