"""Detector training and evaluation on a tiny synthetic COCO folder (coloured rectangles drawn with numpy):
the YOLO loss, a 2-step run that resumes and writes weights load_detector reads, pycocotools' AP on perfect
and shifted boxes, and one line per bad input."""

import json

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from trailnav.cli import app
from trailnav.deploy.weights import load_detector
from trailnav.errors import BadInputError
from trailnav.learn.coco import load_coco
from trailnav.learn.detector_eval import coco_metrics, pr_plot
from trailnav.learn.detector_loss import build_targets, yolo_loss
from trailnav.learn.detector_train import (DetectorTrainConfig, augment_batch, flip_boxes, train_detector, zoom_boxes,
                                          zoom_images)
from trailnav.perception.detect import GridLayout, VOC_CLASSES
from trailnav.splits import world_seed

runner = CliRunner()
PERSON, DOG = VOC_CLASSES.index("person"), VOC_CLASSES.index("dog")


def make_coco(root, n=4, split="train", size=(64, 48), seed=0, world=None):
    """n images of a person (a red upright rectangle) and a dog (a blue flat one) on a grey ground."""
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True, exist_ok=True)
    W, H = size
    images, anns = [], []
    for i in range(n):
        img = np.full((H, W, 3), 110, np.uint8)
        px, py = int(rng.integers(2, W // 2 - 12)), int(rng.integers(2, H - 30))
        dx, dy = int(rng.integers(W // 2, W - 20)), int(rng.integers(2, H - 12))
        img[py:py + 26, px:px + 10] = (0, 0, 220)  # BGR: red person 10x26
        img[dy:dy + 10, dx:dx + 18] = (220, 60, 0)  # blue dog 18x10
        cv2.imwrite(str(root / "images" / f"f{i}.png"), img)
        seed_i = world if world is not None else world_seed(split, i % 2)
        images.append({"id": i + 1, "file_name": f"f{i}.png", "width": W, "height": H, "world_seed": seed_i,
                       "split": split})
        anns += [{"id": 2 * i + 1, "image_id": i + 1, "category_id": PERSON, "bbox": [px, py, 10, 26]},
                 {"id": 2 * i + 2, "image_id": i + 1, "category_id": DOG, "bbox": [dx, dy, 18, 10]}]
    cats = [{"id": k, "name": n} for k, n in enumerate(VOC_CLASSES)]
    (root / "annotations.json").write_text(json.dumps({"images": images, "annotations": anns, "categories": cats}))
    return root


def _cfg(tmp_path, data, **kw):
    base = dict(data=(str(data),), out=str(tmp_path / "run"), max_steps=2, epochs=-1, batch_size=2, workers=0,
                checkpoint_every_steps=1, log_every_steps=1, accelerator="cpu", precision="32-true", threads=1)
    return DetectorTrainConfig(**{**base, **kw})


# --- the loss ---------------------------------------------------------------------------------------------------

def test_loss_is_zero_for_a_perfect_prediction_and_weights_coordinates_by_five():
    layout = GridLayout(2, 2, 2, 20)
    boxes = [torch.tensor([[0.1, 0.1, 0.25, 0.36]])]  # centre (0.225, 0.28): cell (0, 0)
    labels = [torch.tensor([PERSON])]
    obj, tbox, tcls, _ = build_targets(layout, boxes, labels)
    assert obj[0].tolist() == [True, False, False, False] and tcls[0, 0] == PERSON
    cells = layout.cells
    probs = torch.zeros(1, cells, 20)
    probs[0, 0, PERSON] = 1
    confs = torch.zeros(1, cells, 2)
    confs[0, 0, 0] = 1.0
    coords = torch.zeros(1, cells, 2, 4)
    coords[0, 0, 0] = torch.tensor([0.225 * 2, 0.28 * 2, 0.5, 0.6])
    flat = torch.cat([probs.reshape(1, -1), confs.reshape(1, -1), coords.reshape(1, -1)], 1)
    out = yolo_loss(flat, layout, boxes, labels)
    assert out["loss"].item() == pytest.approx(0.0, abs=1e-5) and out["objects"] == 1
    moved = coords.clone()
    moved[0, 0, 0, 0] += 0.1  # x off by 0.1 of a cell: coord term 0.01 (x5), and the IoU falls below 1
    flat2 = torch.cat([probs.reshape(1, -1), confs.reshape(1, -1), moved.reshape(1, -1)], 1)
    out2 = yolo_loss(flat2, layout, boxes, labels)
    assert out2["coord"].item() == pytest.approx(0.01, rel=1e-4)
    assert out2["loss"].item() > 5 * 0.01
    confs[0, 3, 1] = 1.0  # a confident box where there is nothing: noobj 0.5 x 1
    flat3 = torch.cat([probs.reshape(1, -1), confs.reshape(1, -1), coords.reshape(1, -1)], 1)
    assert yolo_loss(flat3, layout, boxes, labels)["loss"].item() == pytest.approx(0.5, abs=1e-5)
    ignore = [torch.tensor([[0.5, 0.5, 0.5, 0.5]])]  # covers cell (1, 1)'s centre: no penalty there
    assert yolo_loss(flat3, layout, boxes, labels, ignore)["loss"].item() == pytest.approx(0.0, abs=1e-5)


def test_a_flip_mirrors_the_boxes_with_the_image():
    b = torch.tensor([[0.1, 0.2, 0.3, 0.4]])
    assert flip_boxes(b)[0].tolist() == pytest.approx([0.6, 0.2, 0.3, 0.4])
    x = torch.zeros(2, 3, 4, 8)
    x[:, :, :, 0] = 200
    batch = {"image": x, "boxes": [b, b], "labels": [torch.tensor([1])] * 2, "ignore": [torch.zeros(0, 4)] * 2}
    g = torch.Generator().manual_seed(3)
    out = augment_batch(batch, g, hflip=True, jitter=0.0)
    for k, f in enumerate(out["flip"].tolist()):
        assert (out["image"][k, :, :, -1 if f else 0] == 200).all()
        assert out["boxes"][k][0].tolist() == pytest.approx((flip_boxes(b) if f else b)[0].tolist())


def test_a_zoom_moves_boxes_with_the_pixels_and_ignores_boxes_cut_off():
    x = torch.full((1, 3, 40, 80), 128.0)
    x[0, :, 10:20, 20:30] = 250.0  # a white square: box [0.25, 0.25, 0.125, 0.25]
    box = torch.tensor([[0.25, 0.25, 0.125, 0.25]])
    scale, shift = 1.5, (0.2, -0.1)
    out = zoom_images(x, torch.tensor([scale]), torch.tensor([shift]))[0, 0]
    (b,), keep = zoom_boxes(box, scale, shift)
    assert keep.tolist() == [True]
    ys, xs = torch.nonzero(out > 190, as_tuple=True)  # the square's pixels where the zoom put them
    assert b[0] * 80 == pytest.approx(xs.min().item(), abs=1.0) and b[1] * 40 == pytest.approx(ys.min().item(), abs=1.0)
    assert (b[0] + b[2]) * 80 == pytest.approx(xs.max().item() + 1, abs=1.0)
    assert (b[1] + b[3]) * 40 == pytest.approx(ys.max().item() + 1, abs=1.0)
    assert out[0, 0].item() == pytest.approx(128.0)  # grey, not black, where the frame runs out
    edge = torch.tensor([[0.8, 0.4, 0.15, 0.2]])  # mostly pushed out of the frame by a magnification
    (e,), keep = zoom_boxes(edge, 1.5, (0.0, 0.0))
    assert keep.tolist() == [False] and 0 < e[2] < 0.1
    batch = {"image": x, "boxes": [torch.cat([box, edge])], "labels": [torch.tensor([14, 11])],
             "ignore": [torch.zeros(0, 4)]}
    for seed in range(20):  # labels follow their boxes; a cut box is ignored or gone
        a = augment_batch(batch, torch.Generator().manual_seed(seed), hflip=True, jitter=0.0, zoom=0.5)
        assert len(a["boxes"][0]) == len(a["labels"][0]) and len(a["boxes"][0]) + len(a["ignore"][0]) <= 2
        assert (a["boxes"][0] >= 0).all() and (a["boxes"][0][:, :2] + a["boxes"][0][:, 2:] <= 1 + 1e-6).all()


# --- training ---------------------------------------------------------------------------------------------------

def test_two_steps_train_resume_and_write_weights_load_detector_reads(tmp_path):
    data = make_coco(tmp_path / "train")
    val = make_coco(tmp_path / "val", n=2, split="val", seed=1)
    run = train_detector(_cfg(tmp_path, data, val_data=(str(val),)), progress=False)
    model, meta = load_detector(run / "model.safetensors")
    assert meta["arch"] == "yolo-small" and meta["task"] == "detect"
    assert meta["provenance"]["trained_by"] == "trailnav train-detector" and meta["provenance"]["global_step"] == 2
    assert json.loads((run / "run.json").read_text())["kind"] == "train-detector"
    assert json.loads((run / "summary.json").read_text())["global_step"] == 2
    data_json = json.loads((run / "data.json").read_text())
    assert data_json["splits"]["data"][str(data)]["images"] == {"train": 4}
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"train/loss", "val/loss", "val/map50", "val/person_ap50"} <= set(header)  # pycocotools every epoch
    with pytest.raises(BadInputError, match="already holds a run"):
        train_detector(_cfg(tmp_path, data), progress=False)
    run = train_detector(_cfg(tmp_path, data, max_steps=3, resume=True), progress=False)
    assert json.loads((run / "summary.json").read_text())["global_step"] == 3
    _, meta = load_detector(run / "model.safetensors")
    assert meta["provenance"]["global_step"] == 3


def test_the_cli_trains_with_json(tmp_path):
    data = make_coco(tmp_path / "train", n=2)
    r = runner.invoke(app, ["train-detector", "--data", str(data), "--out", str(tmp_path / "r"), "--max-steps", "1",
                            "--epochs", "-1", "--batch-size", "2", "--workers", "0", "--accelerator", "cpu",
                            "--precision", "32-true", "--threads", "1", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output.strip().splitlines()[-1])
    assert out["global_step"] == 1 and out["weights"].endswith("model.safetensors")


def test_test_worlds_and_shared_worlds_are_refused_before_a_run_folder(tmp_path):
    test = make_coco(tmp_path / "test", n=2, split="test")
    with pytest.raises(BadInputError, match="test worlds") as e:
        train_detector(_cfg(tmp_path, test), progress=False)
    assert "\n" not in str(e.value) and not (tmp_path / "run").exists()
    a = make_coco(tmp_path / "a", n=2, world=world_seed("train", 5))
    b = make_coco(tmp_path / "b", n=2, world=world_seed("train", 5))
    with pytest.raises(BadInputError, match="in both the training and the validation data"):
        train_detector(_cfg(tmp_path, a, val_data=(str(b),)), progress=False)


def _edit(root, fn):
    coco = json.loads((root / "annotations.json").read_text())
    new = fn(coco)
    (root / "annotations.json").write_text(new if isinstance(new, str) else json.dumps(new))
    return root


@pytest.mark.parametrize("edit, msg", [
    (lambda c: {**c, "images": [], "annotations": []}, "holds no images: an empty dataset"),
    (lambda c: {**c, "annotations": []}, "no boxes: nothing to learn from"),
    (lambda c: "{not json", "not valid JSON"),
    (lambda c: {**c, "annotations": [{**c["annotations"][0], "bbox": [1, 2]}]}, "'bbox' must be [x, y, w, h]"),
])
def test_bad_inputs_are_one_line_for_train_and_eval(tmp_path, edit, msg):
    data = _edit(make_coco(tmp_path / "d", n=2), edit)
    r = runner.invoke(app, ["train-detector", "--data", str(data), "--out", str(tmp_path / "r"), "--workers", "0"])
    assert r.exit_code != 0 and isinstance(r.exception, BadInputError), r.output
    assert msg in str(r.exception) and "\n" not in str(r.exception)
    assert not (tmp_path / "r").exists()
    r = runner.invoke(app, ["eval-detector", "--data", str(data), "--model", str(tmp_path / "none.safetensors"),
                            "--plot", str(tmp_path / "pr.png")])  # the data is read before the network
    assert r.exit_code != 0 and isinstance(r.exception, BadInputError), r.output
    assert (msg if "learn from" not in msg else "nothing to measure AP on") in str(r.exception)
    assert "\n" not in str(r.exception)


# --- evaluation -------------------------------------------------------------------------------------------------

def _truth_rows(images, shift=0.0):
    return {im.image_id: np.array([[c, 0.9, b[0] + shift * b[2], b[1], b[2], b[3]]
                                   for b, c in zip(im.boxes.tolist(), im.labels.tolist())], np.float32)
            for im in images}


def test_pycocotools_scores_perfect_boxes_one_and_shifted_boxes_less(tmp_path):
    images = load_coco(make_coco(tmp_path / "d", n=3)).images
    perfect = coco_metrics(images, _truth_rows(images))
    assert perfect["map"] == 1.0 and perfect["map50"] == 1.0 and perfect["person_ap50"] == 1.0
    assert perfect["per_class"]["dog"]["ap50"] == 1.0 and perfect["stop_classes_ap50"] == 1.0
    assert perfect["per_class"]["person"]["recall_at_threshold"] == 1.0
    # a quarter-width shift: IoU 0.6, a hit at 0.5 but a miss at 0.75 and above, which only COCO's IoU sweep sees
    shifted = coco_metrics(images, _truth_rows(images, 0.25))
    assert shifted["map50"] == 1.0 and 0 < shifted["map"] < 0.5 and shifted["per_class"]["person"]["ap75"] == 0.0
    half = coco_metrics(images, _truth_rows(images, 0.5))  # IoU 1/3: every box a false positive and a miss
    assert half["map50"] == 0.0
    png = pr_plot(perfect, tmp_path / "pr.png", title="t")
    assert cv2.imread(str(png)) is not None


def test_eval_detector_cli_reports_the_split_and_writes_the_plot(tmp_path):
    from trailnav import nets
    from trailnav.deploy.weights import save_weights

    data = make_coco(tmp_path / "test", n=2, split="test")
    model = save_weights(tmp_path / "det.safetensors", nets.build("yolo-small", seed=0), "yolo-small",
                         provenance={})
    plot = tmp_path / "pr.png"
    r = runner.invoke(app, ["eval-detector", "--data", str(data), "--model", str(model), "--json", "--plot",
                            str(plot)])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output.strip().splitlines()[-1])
    assert out["splits"][str(data)] == {"images": {"test": 2}, "worlds": {"test": 2}}
    assert set(out["per_class"]) == {"person", "dog"} and 0 <= out["map50"] <= 1
    assert cv2.imread(str(plot)) is not None
