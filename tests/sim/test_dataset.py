"""Datasets: layout (IDSIA path patterns), labels, the derived seeds, and resuming a killed run."""

import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from trailnav.sim.dataset import DatasetConfig, trail_world_seed, write_dataset

IDSIA = re.compile(r"^\d{3}/videos/(lc|sc|rc)/[^/]+\.frames/frame\d+\.jpg$")
LATERAL = re.compile(r"^\d{3}/lateral/(left|centre|right)/[^/]+\.frames/frame\d+\.jpg$")
NINE = re.compile(r"^\d{3}/nine/(left|centre|right)_(lc|sc|rc)/[^/]+\.frames/frame\d+\.jpg$")


def _small(rig, trails=1, k=4, **kw):
    return DatasetConfig(rig=rig, trails=trails, frames_per_trail=k, width=64, height=36, seed=3,
                         world_preset="tiny", **kw)


def _images(root: Path):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*.jpg"))


def _rows(root: Path):
    rows = []
    for f in sorted(root.glob("[0-9][0-9][0-9]/labels.csv")):
        with open(f) as fh:
            rows += list(csv.DictReader(fh))
    return rows


@pytest.mark.parametrize("rig,pattern,per_pose", [("idsia", IDSIA, 3), ("lateral", LATERAL, 3), ("nine", NINE, 9)])
def test_layout_and_labels(tmp_path, rig, pattern, per_pose):
    summary = write_dataset(tmp_path, _small(rig, k=3), workers=1, progress=False)
    imgs = _images(tmp_path)
    assert len(imgs) == 3 * per_pose == summary["images"]
    assert all(pattern.match(p) for p in imgs), imgs[:3]
    rows = _rows(tmp_path)
    assert sorted(r["path"] for r in rows) == imgs
    for r in rows:
        yaw_err, lat = float(r["yaw_error_rad"]), float(r["lateral_offset_m"])
        if r["vo"] == "0":
            assert yaw_err > 0.3  # lc: aimed ~30 deg left (plus a few degrees of jitter)
        elif r["vo"] == "2":
            assert yaw_err < -0.3
        if r["lo"] == "0":
            assert lat > 0.15  # left camera: shifted ~0.5 m left of the centre
        elif r["lo"] == "2":
            assert lat < -0.15
    img = cv2.imread(str(tmp_path / imgs[0]))
    assert img.shape == (36, 64, 3)


def test_loader_reads_the_simulated_dataset(tmp_path):
    """The learn engineer's IDSIA/rig path parser reads our files with the same classes as our labels."""
    datasets = pytest.importorskip("trailnav.learn.datasets")
    write_dataset(tmp_path, _small("nine", k=2), workers=1, progress=False)
    for r in _rows(tmp_path):
        trail, rig, vo, lo, video, frame = datasets.parse_rig_path(r["path"])
        assert (rig, vo, lo) == ("nine", int(r["vo"]), int(r["lo"]))


def test_seeds_are_derived_per_trail():
    assert trail_world_seed(3, 1) == trail_world_seed(3, 1)
    assert len({trail_world_seed(3, i) for i in range(1, 50)}) == 49
    assert trail_world_seed(3, 1) != trail_world_seed(4, 1)


def test_existing_folder_with_other_settings_is_refused(tmp_path):
    from trailnav.errors import BadInputError

    write_dataset(tmp_path, _small("idsia", k=1), workers=1, progress=False)
    with pytest.raises(BadInputError):
        write_dataset(tmp_path, _small("lateral", k=1), workers=1, progress=False)


@pytest.mark.slow
def test_killed_run_resumes_without_duplicates(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "trailnav", "sim", "dataset", "--out", str(out), "--rig", "idsia", "--trails", "3",
           "--seed", "3", "--frames-per-trail", "6", "--size", "64x36", "--preset", "tiny", "--workers", "1",
           "--quiet"]
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:  # kill once some images exist but the run is not finished
            n = len(list(out.rglob("*.jpg"))) if out.exists() else 0
            if n >= 4 or proc.poll() is not None:
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    killed_done = len(list(out.glob("*/.done")))
    assert killed_done < 3, "the run finished before it could be killed"
    # Resume.
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    imgs = _images(out)
    assert len(imgs) == 3 * 6 * 3 and len(set(imgs)) == len(imgs)
    assert not list(out.rglob("*.tmp*"))
    rows = _rows(out)
    assert sorted(r["path"] for r in rows) == imgs  # one label row per image, none twice
    for rel in imgs:
        assert cv2.imread(str(out / rel)) is not None  # no torn JPEG
    assert len(list(out.glob("*/.done"))) == 3


@pytest.mark.slow
def test_a_worker_that_dies_is_replaced_and_its_trail_rendered_again(tmp_path, monkeypatch):
    # A native crash (os._exit in the worker, as a GL segfault would) breaks the process pool; the unfinished
    # trail must be rendered again in a fresh pool instead of the parent waiting forever.
    marker = tmp_path / "crashed"
    monkeypatch.setenv("TRAILNAV_TEST_CRASH_ONCE", f"trail-2:{marker}")
    out = tmp_path / "ds"
    summary = write_dataset(out, _small("idsia", trails=3, k=2), workers=2, progress=False)
    assert marker.exists()  # the crash did happen
    assert summary["trails_done"] == 3 and summary["images"] == 3 * 2 * 3
    assert all((out / f"{i:03d}" / ".done").exists() for i in (1, 2, 3))


@pytest.mark.slow
def test_rare_worker_deaths_never_end_a_long_run(tmp_path, monkeypatch):
    # More crashes than the restart budget, each after some progress (as on a long dataset): all trails finish.
    from trailnav.sim import dataset as D

    crashes = [(i, tmp_path / f"crashed{i}") for i in (2, 3, 4, 5)]
    monkeypatch.setenv("TRAILNAV_TEST_CRASH_ONCE", ",".join(f"trail-{i}:{m}" for i, m in crashes))
    monkeypatch.setattr(D, "MAX_POOL_RESTARTS", 1)
    out = tmp_path / "ds"
    summary = write_dataset(out, _small("idsia", trails=6, k=1), workers=2, progress=False)
    assert all(m.exists() for _, m in crashes)
    assert summary["trails_done"] == 6 and summary["images"] == 6 * 3


@pytest.mark.slow
def test_a_trail_that_always_crashes_ends_the_run_with_a_clear_error(tmp_path, monkeypatch):
    # Pools that die without finishing any trail, restarts + 1 in a row: a one-line error, not an endless loop.
    from trailnav.errors import TrailnavError
    from trailnav.sim import dataset as D

    monkeypatch.setenv("TRAILNAV_TEST_CRASH_ONCE", "trail-2:")
    monkeypatch.setattr(D, "MAX_POOL_RESTARTS", 1)
    out = tmp_path / "ds"
    with pytest.raises(TrailnavError, match=r"kept dying \(2 pools in a row finished no trail\).*rerun"):
        write_dataset(out, _small("idsia", trails=2, k=1), workers=2, progress=False)
    assert not (out / "002" / ".done").exists()


def test_resuming_a_dataset_from_an_older_simulator_is_refused(tmp_path):
    """Trails rendered under another world revision are recorded and a resume that would mix them is refused."""
    import json

    from trailnav.errors import BadInputError
    from trailnav.sim.world import WORLD_REVISION

    out = tmp_path / "ds"
    summary = write_dataset(out, _small("idsia", trails=1, k=1), progress=False)
    assert summary["world_revisions"] == [WORLD_REVISION]
    done = out / "001" / ".done"
    meta = json.loads(done.read_text())
    del meta["world_revision"]  # as written before revisions were recorded
    done.write_text(json.dumps(meta))
    with pytest.raises(BadInputError, match="world revision 2"):
        write_dataset(out, _small("idsia", trails=2, k=1), progress=False)


@pytest.mark.parametrize("content", ["[1, 2]", "7", '{"config": [1]}'])
def test_a_dataset_json_of_the_wrong_shape_is_rewritten_on_resume(tmp_path, content):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "dataset.json").write_text(content)  # was a TypeError / AttributeError traceback
    summary = write_dataset(out, _small("lateral", k=1), workers=1, progress=False)
    assert summary["images"] == 3 and '"config"' in (out / "dataset.json").read_text()


def test_dataset_numbers_out_of_range_are_one_line_errors(tmp_path):
    from trailnav.errors import BadInputError

    # 1e9 poses used to be reported as an invalid length_m, a setting the user never gave
    with pytest.raises(BadInputError, match="frames_per_trail must be at most 49970"):
        _small("idsia", k=10**9).validate()
    with pytest.raises(BadInputError, match="workers must be >= 0"):
        write_dataset(tmp_path / "ds", _small("idsia"), workers=-3, progress=False)
    assert not (tmp_path / "ds").exists()


@pytest.mark.slow
def test_smaller_trails_on_a_finished_set_is_refused_and_its_record_kept(tmp_path):
    # --trails 1 on a finished 2-trail set once rewrote dataset.json as config.trails=1, one world seed, while
    # trails_done and per_trail still counted 2 trails.
    import json

    from trailnav.errors import BadInputError

    write_dataset(tmp_path, _small("idsia", trails=2, k=1), workers=1, progress=False)
    before = (tmp_path / "dataset.json").read_text()
    with pytest.raises(BadInputError, match="up to 002; --trails 1 would drop them: use --trails 2 or more"):
        write_dataset(tmp_path, _small("idsia", trails=1, k=1), workers=1, progress=False)
    assert (tmp_path / "dataset.json").read_text() == before
    # An unfinished larger plan (trail 3 killed before its .done) may still shrink to the finished trails.
    write_dataset(tmp_path, _small("idsia", trails=3, k=1), workers=1, progress=False)
    (tmp_path / "003" / ".done").unlink()
    summary = write_dataset(tmp_path, _small("idsia", trails=2, k=1), workers=1, progress=False)
    meta = json.loads((tmp_path / "dataset.json").read_text())
    for rec in (summary, meta):
        assert rec["config"]["trails"] == rec["trails_done"] == 2
        assert set(rec["per_trail"]) == set(rec["world_seeds"]) == {"001", "002"}
