"""The photo demo writes a grid image and JSON, and labels an untrained model as such."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from trailnav.deploy.photo_demo import run_photo_demo
from trailnav.deploy import weights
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
