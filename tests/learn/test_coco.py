"""COCO detection folders: round trip into (image, boxes, VOC ids), clipping, and one line per bad input."""

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from trailnav.cli import app
from trailnav.errors import BadInputError
from trailnav.learn.coco import load_coco, parse_class_map
from trailnav.perception.detect import VOC_CLASSES

runner = CliRunner()


def _folder(root, annotations=None, categories=None, images=None, size=(40, 30), write_images=True):
    (root / "images").mkdir(parents=True, exist_ok=True)
    images = images if images is not None else [{"id": 1, "file_name": "a.png", "width": size[0], "height": size[1]},
                                                 {"id": 2, "file_name": "b.png", "width": size[0], "height": size[1]}]
    if write_images:
        for im in images:
            cv2.imwrite(str(root / "images" / im["file_name"]), np.full((im["height"], im["width"], 3), 90, np.uint8))
    coco = {"images": images,
            "categories": categories if categories is not None else [{"id": 1, "name": "person"},
                                                                     {"id": 7, "name": "motorcycle"},
                                                                     {"id": 9, "name": "dog"}],
            "annotations": annotations if annotations is not None else [
                {"id": 1, "image_id": 1, "category_id": 1, "bbox": [2, 3, 10, 20], "iscrowd": 0, "area": 200},
                {"id": 2, "image_id": 1, "category_id": 7, "bbox": [20, 5, 8, 6]},
                {"id": 3, "image_id": 2, "category_id": 9, "bbox": [0, 0, 5, 5], "iscrowd": 1}]}
    (root / "annotations.json").write_text(json.dumps(coco))
    return root


def test_round_trip_boxes_and_voc_ids_by_name(tmp_path):
    d = load_coco(_folder(tmp_path))
    assert len(d) == 2
    img, boxes, labels = d[0]
    assert img.shape == (30, 40, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(boxes, [[2, 3, 10, 20], [20, 5, 8, 6]])
    assert labels.tolist() == [VOC_CLASSES.index("person"), VOC_CLASSES.index("motorbike")]  # COCO's spelling
    assert len(d[1][1]) == 0 and d.images[1].ignore.tolist() == [[0, 0, 5, 5]]  # iscrowd: an ignore region
    s = d.summary()
    assert s["boxes_per_class"] == {"motorbike": 1, "person": 1} and s["images_without_boxes"] == 1
    assert s["clipped"] == 0 and s["ignore_regions"] == 1


def test_a_box_past_the_border_is_clipped_and_counted(tmp_path):
    d = load_coco(_folder(tmp_path, annotations=[
        {"id": 1, "image_id": 1, "category_id": 1, "bbox": [35, 25, 10, 10]}]))
    np.testing.assert_array_equal(d.images[0].boxes, [[35, 25, 5, 5]])
    assert d.clipped == 1


def test_boxes_farther_than_max_distance_become_ignore_regions(tmp_path):
    """eval-detector --max-distance: the simulator's distance_m decides; a box without one is kept."""
    d = load_coco(_folder(tmp_path, annotations=[
        {"id": 1, "image_id": 1, "category_id": 1, "bbox": [2, 3, 10, 20], "distance_m": 8.0},
        {"id": 2, "image_id": 1, "category_id": 1, "bbox": [20, 5, 4, 8], "distance_m": 25.0},
        {"id": 3, "image_id": 2, "category_id": 9, "bbox": [0, 0, 5, 5]}]), max_distance_m=15.0)
    assert d.images[0].boxes.tolist() == [[2, 3, 10, 20]] and d.images[0].ignore.tolist() == [[20, 5, 4, 8]]
    assert d.images[1].boxes.tolist() == [[0, 0, 5, 5]]


def test_people_in_another_pose_become_ignore_regions(tmp_path):
    """eval-detector --pose crouching: standing people are neither found nor missed; boxes without a pose stay."""
    d = load_coco(_folder(tmp_path, annotations=[
        {"id": 1, "image_id": 1, "category_id": 1, "bbox": [2, 3, 10, 20], "pose": "crouching"},
        {"id": 2, "image_id": 1, "category_id": 1, "bbox": [20, 5, 4, 8], "pose": "standing"},
        {"id": 3, "image_id": 2, "category_id": 9, "bbox": [0, 0, 5, 5]}]), person_pose="crouching")
    assert d.images[0].boxes.tolist() == [[2, 3, 10, 20]] and d.images[0].ignore.tolist() == [[20, 5, 4, 8]]
    assert d.images[1].boxes.tolist() == [[0, 0, 5, 5]]


def test_a_class_map_renames_or_drops(tmp_path):
    cats = [{"id": 1, "name": "person"}, {"id": 2, "name": "deer"}, {"id": 3, "name": "truck"}]
    anns = [{"id": k, "image_id": 1, "category_id": c, "bbox": [1, 1, 4, 4]} for k, c in enumerate((1, 2, 3))]
    d = load_coco(_folder(tmp_path, annotations=anns, categories=cats), parse_class_map(["deer=horse", "truck=-"]))
    assert d.images[0].labels.tolist() == [VOC_CLASSES.index("person"), VOC_CLASSES.index("horse")]
    assert d.dropped == 1


@pytest.mark.parametrize("edit,msg", [
    (lambda c: "{not json", "not valid JSON"),
    (lambda c: [], "a COCO file is a JSON object"),
    (lambda c: {k: v for k, v in c.items() if k != "categories"}, "'categories' is missing"),
    (lambda c: {**c, "images": []}, "holds no images: an empty dataset"),
    (lambda c: {**c, "images": [{"id": 1, "file_name": "a.png"}]}, "images[0] needs"),
    (lambda c: {**c, "annotations": [{"image_id": 1, "category_id": 1, "bbox": [1, 2, 3]}]}, "'bbox' must be"),
    (lambda c: {**c, "annotations": [{"image_id": 5, "category_id": 1, "bbox": [1, 2, 3, 4]}]},
     "names image id 5"),
    (lambda c: {**c, "annotations": [{"image_id": 1, "category_id": 4, "bbox": [1, 2, 3, 4]}]},
     "names category id 4"),
    (lambda c: {**c, "categories": [{"id": 1, "name": "deer"}],
                "annotations": [{"image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4]}]},
     "category 'deer' is no PASCAL VOC class"),
    (lambda c: {**c, "annotations": [{"id": 8, "image_id": 1, "category_id": 1, "bbox": [50, 40, 3, 4]}]},
     "annotation 8: box [50, 40, 3, 4] lies wholly outside its 40x30 image"),
    (lambda c: {**c, "annotations": [{"id": 8, "image_id": 1, "category_id": 1, "bbox": [5, 5, 0, 4]}]},
     "has no area"),
])
def test_bad_coco_files_are_one_line(tmp_path, edit, msg):
    root = _folder(tmp_path)
    coco = json.loads((root / "annotations.json").read_text())
    new = edit(coco)
    (root / "annotations.json").write_text(new if isinstance(new, str) else json.dumps(new))
    with pytest.raises(BadInputError, match=None) as e:
        load_coco(root)
    assert msg in str(e.value) and "\n" not in str(e.value)
    r = runner.invoke(app, ["data", "inspect", str(root)])
    assert r.exit_code != 0 and msg in str(r.exception)


def test_missing_image_files_and_wrong_sizes(tmp_path):
    root = _folder(tmp_path, write_images=False)
    with pytest.raises(BadInputError, match="2 of 2 image files are missing"):
        load_coco(root)
    root = _folder(tmp_path / "b")
    cv2.imwrite(str(root / "images" / "a.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(BadInputError, match="is 10x10, but its COCO entry"):
        load_coco(root)[0]


def test_annotations_folder_layout_and_inspect(tmp_path):
    root = _folder(tmp_path)
    (root / "annotations").mkdir()
    (root / "annotations.json").rename(root / "annotations" / "instances_val.json")
    assert len(load_coco(root)) == 2
    assert len(load_coco(root / "annotations" / "instances_val.json")) == 2  # images/ beside annotations/
    r = runner.invoke(app, ["data", "inspect", str(root)])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["boxes_per_class"] == {"motorbike": 1, "person": 1}
