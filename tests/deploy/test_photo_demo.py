"""The photo demo writes a grid image and JSON, and labels an untrained model as such; redtail's photos ship in
the package (and in its wheel), so the demo needs no checkout and no ../shared."""

import hashlib
import json
import shutil
import subprocess
import sys
import zipfile
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import pytest

from trailnav.deploy.photo_demo import REDTAIL_EXPECTED, default_photos_dir, packaged_photos_dir, run_photo_demo
from trailnav.deploy import weights
from trailnav.images import read_image
from trailnav.errors import BadInputError


def test_photo_demo_on_a_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("TRAILNAV_MODEL", raising=False)
    monkeypatch.setattr(weights, "SHIPPED_MODEL", tmp_path / "absent.safetensors")  # a checkout without the model
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for name in ("a.jpg", "b.png"):
        cv2.imwrite(str(photos / name), rng.integers(0, 255, (60, 90, 3), np.uint8))
    (photos / "broken.jpg").write_bytes(b"\xff\xd8 nope")
    warnings = []
    res = run_photo_demo(photos, tmp_path / "out", warn=warnings.append)
    assert any("RANDOM-INIT" in w for w in warnings) and any("broken.jpg" in w for w in warnings)
    data = json.loads(Path(res["json"]).read_text())
    assert data["trained"] is False and "random-init" in data["model"]
    assert [Path(r["image"]).name for r in data["predictions"]] == ["a.jpg", "b.png"]
    assert all(abs(sum(r["vo"]) - 1) < 1e-5 for r in data["predictions"])
    img = cv2.imread(res["image"])
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 300
    assert (tmp_path / "out" / "run.json").is_file()


def test_photo_demo_empty_folder_is_a_clear_error(tmp_path):
    with pytest.raises(BadInputError, match="no photos"):
        run_photo_demo(tmp_path, tmp_path / "out", warn=lambda m: None)


def test_a_folder_of_unreadable_photos_is_one_error_and_leaves_no_run_folder(tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    for name in ("a.jpg", "b.png"):
        (photos / name).write_bytes(b"\xff\xd8 not a picture")
    with pytest.raises(BadInputError, match="none of the 2 photos could be read"):
        run_photo_demo(photos, tmp_path / "out", warn=lambda m: None)
    assert not (tmp_path / "out").exists()


PHOTOS = sorted(REDTAIL_EXPECTED)  # rot_c, rot_l, rot_r, tran_l, tran_r


def test_the_package_ships_redtails_photos_with_their_licence(monkeypatch):
    monkeypatch.delenv("TRAILNAV_REALDATA", raising=False)
    assert default_photos_dir() == packaged_photos_dir()
    shipped = resources.files("trailnav") / "assets" / "redtail_photos"
    assert sorted(p.name for p in shipped.iterdir() if p.name.endswith(".jpg")) == PHOTOS
    for name in PHOTOS:
        assert read_image(packaged_photos_dir() / name).shape == (504, 640, 3)
    licence = (shipped / "LICENSE").read_text()
    assert "NVIDIA CORPORATION" in licence and "Redistribution and use in source and binary forms" in licence
    assert sum(len((shipped / n).read_bytes()) for n in PHOTOS) < 1_000_000  # a handful of photos, not a data set


@pytest.mark.slow
def test_the_demo_runs_on_the_shipped_photos_by_default(tmp_path, monkeypatch):
    monkeypatch.delenv("TRAILNAV_MODEL", raising=False)
    monkeypatch.delenv("TRAILNAV_REALDATA", raising=False)
    monkeypatch.setattr(weights, "SHIPPED_MODEL", tmp_path / "absent.safetensors")  # random-init: quick
    res = run_photo_demo(None, tmp_path / "out", warn=lambda m: None)
    rows = json.loads(Path(res["json"]).read_text())["predictions"]
    assert [Path(r["image"]).name for r in rows] == PHOTOS
    assert all(r["redtail_reference"] == REDTAIL_EXPECTED[Path(r["image"]).name] for r in rows)
    # TRAILNAV_REALDATA still points the demo at a full copy of the real data
    other = tmp_path / "real" / "redtail_tests"
    other.mkdir(parents=True)
    shutil.copy(packaged_photos_dir() / "rot_l.jpg", other / "mine.jpg")
    monkeypatch.setenv("TRAILNAV_REALDATA", str(tmp_path / "real"))
    res = run_photo_demo(None, tmp_path / "out2", warn=lambda m: None)
    assert [Path(r["image"]).name for r in json.loads(Path(res["json"]).read_text())["predictions"]] == ["mine.jpg"]


@pytest.mark.slow
def test_an_installed_wheel_carries_the_photos_and_finds_them(tmp_path):
    import setuptools  # noqa: F401  (the [test] extra installs it: --no-build-isolation builds offline)

    # A wheel built from a copy of the sources (no model: the photos are what is checked here).
    root = tmp_path / "checkout"
    shutil.copytree(weights.REPO_ROOT / "src", root / "src",
                    ignore=shutil.ignore_patterns("*.egg-info", "__pycache__", "models"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(weights.REPO_ROOT / name, root / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(root), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path / "wheels")], check=True, capture_output=True, timeout=300)
    (whl,) = (tmp_path / "wheels").glob("trailnav-*.whl")
    digest = {n: hashlib.sha256((packaged_photos_dir() / n).read_bytes()).hexdigest() for n in PHOTOS}
    with zipfile.ZipFile(whl) as z:
        assert {n: hashlib.sha256(z.read(f"trailnav/assets/redtail_photos/{n}")).hexdigest() for n in PHOTOS} == digest
        assert b"NVIDIA CORPORATION" in z.read("trailnav/assets/redtail_photos/LICENSE")
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(whl)],
                   check=True, capture_output=True, timeout=300)
    code = ("import json; from importlib import resources; from trailnav.deploy.photo_demo import default_photos_dir; "
            "d = resources.files('trailnav') / 'assets' / 'redtail_photos'; "
            "print(default_photos_dir()); print(json.dumps(sorted(p.name for p in d.iterdir())))")
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(site)}  # ahead of this venv's editable install
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, check=True, capture_output=True,
                         text=True, timeout=300).stdout.splitlines()
    assert out[0].startswith(str(site))
    assert [n for n in json.loads(out[1]) if n.endswith(".jpg")] == PHOTOS
