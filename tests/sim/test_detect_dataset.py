"""sim dataset --rig detect: COCO boxes that hold the placed people, VOC ids, the split, resume, the COCO reader."""

import json

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.learn.coco import load_coco
from trailnav.perception.detect import VOC_CLASSES
from trailnav.sim.camera import CameraConfig, camera_rotation, project
from trailnav.sim.dataset import DatasetConfig, trail_world_config, write_dataset
from trailnav.sim.world import generate_world

FRAMES = 8


def _cfg(**kw):
    return DatasetConfig(rig="detect", trails=1, frames_per_trail=FRAMES, width=160, height=90, seed=3,
                         world_preset="tiny", **kw)


@pytest.fixture(scope="module")
def detect_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("detect")
    summary = write_dataset(out, _cfg(split="val"), workers=1, progress=False)
    return out, summary


def test_layout_categories_and_split(detect_set):
    out, summary = detect_set
    coco = json.loads((out / "annotations.json").read_text())
    assert summary["images"] == FRAMES == len(coco["images"]) and summary["coco"]["images"] == FRAMES
    assert [(c["id"], c["name"]) for c in coco["categories"]] == list(enumerate(VOC_CLASSES))
    assert all((out / "images" / im["file_name"]).is_file() for im in coco["images"])
    assert {im["split"] for im in coco["images"]} == {"val"} and summary["split"] == "val"
    assert json.loads((out / "001" / ".done").read_text())["split"] == "val"
    assert coco["annotations"], "no boxes at all"
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        assert 0 <= x and 0 <= y and w > 0 and h > 0 and x + w <= 160 and y + h <= 90
        assert a["iscrowd"] == 0 and a["area"] <= w * h and 0 <= a["occlusion"] <= 1 - 0.25 + 1e-9
        assert VOC_CLASSES[a["category_id"]] in ("person", "dog", "horse", "car")


def test_every_person_box_holds_the_person(detect_set):
    """A person's torso, projected with the frame's recorded camera, lies inside the box of that person."""
    out, _ = detect_set
    coco = json.loads((out / "annotations.json").read_text())
    seed = coco["images"][0]["world_seed"]
    world = generate_world(seed, trail_world_config(_cfg(split="val"), seed))
    people = {o.id: o for o in world.objects_of("person")}
    frames = {im["id"]: im for im in coco["images"]}
    cam = CameraConfig(160, 90, 60.0)
    checked = 0
    for a in coco["annotations"]:
        if a["sim_class"] != "person":
            continue
        assert a["category_id"] == VOC_CLASSES.index("person") and a["object"] in people
        c = frames[a["image_id"]]["camera"]
        R = camera_rotation(c["yaw"], c["pitch"], c["roll"])
        (u, v), = project(cam.K, R, np.array(c["position"]), people[a["object"]].position + [0, 0, 1.0])[0]
        x, y, w, h = a["bbox"]
        if a["truncated"] and not (0 <= v < 90):
            continue  # the torso is above or below the frame; only the legs or head are in view
        assert x - 1 <= u <= x + w + 1 and y - 1 <= v <= y + h + 1, (a, u, v)
        checked += 1
    assert checked >= 2


def test_rerun_resumes_and_rerenders_identically(detect_set, tmp_path):
    out, _ = detect_set
    before = (out / "annotations.json").read_bytes()
    again = write_dataset(out, _cfg(split="val"), workers=1, progress=False)  # finished: nothing rendered
    assert again["images"] == FRAMES and (out / "annotations.json").read_bytes() == before
    (out / "001" / ".done").unlink()  # an unfinished trail is redone from scratch, strays removed
    stray = out / "images" / "001" / ".frame3.jpg.tmp123"
    stray.write_bytes(b"x")
    write_dataset(out, _cfg(split="val"), workers=1, progress=False)
    assert not stray.exists() and (out / "annotations.json").read_bytes() == before
    with pytest.raises(BadInputError, match="other settings"):
        write_dataset(out, _cfg(split="val", detect_min_visible=0.5), workers=1, progress=False)


def test_the_coco_reader_reads_it_back(detect_set):
    out, _ = detect_set
    coco = json.loads((out / "annotations.json").read_text())
    d = load_coco(out)
    assert len(d) == FRAMES and d.summary()["split"] == "val"
    for im in d.images:
        want = [a for a in coco["annotations"] if a["image_id"] == im.image_id]
        np.testing.assert_array_equal(im.boxes, np.array([a["bbox"] for a in want], np.float32).reshape(-1, 4))
        assert im.labels.tolist() == [a["category_id"] for a in want]
    img, boxes, labels = d[0]
    assert img.shape == (90, 160, 3)


def test_a_standard_coco_tool_reads_it(detect_set):
    out, _ = detect_set
    coco_mod = None
    for name in ("faster_coco_eval", "pycocotools.coco"):
        try:
            coco_mod = __import__(name, fromlist=["COCO"])
            break
        except ImportError:
            continue
    if coco_mod is None:
        pytest.skip("neither pycocotools nor faster-coco-eval is installed")
    c = coco_mod.COCO(str(out / "annotations.json"))
    assert len(c.getImgIds()) == FRAMES and len(c.getAnnIds()) == load_coco(out).summary()["boxes"]


def test_bad_detect_settings_are_one_line():
    with pytest.raises(BadInputError, match="detect_min_visible must be in"):
        _cfg(detect_min_visible=0).validate()
    with pytest.raises(BadInputError, match="detect_empty_fraction must be in"):
        _cfg(detect_empty_fraction=1.5).validate()
    with pytest.raises(BadInputError, match="idsia, lateral, nine, detect"):
        DatasetConfig(rig="yolo").validate()
