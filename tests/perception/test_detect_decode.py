"""The detector's decode: redtail's getYoloPredictions + filterByIOU to the row (redtail-spec 3.3-3.5 and its
decode unit test in section 10), standard NMS, other grids, VOC classes, preprocessing and bad input."""

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.messages import CameraFrame
from trailnav.perception import detect
from trailnav.perception.detect import (CLASS_OBJ_STOP, REDTAIL_LAYOUT, VOC_CLASSES, DetectorPerception, GridLayout,
                                        decode, filter_by_iou, get_yolo_predictions, nms_per_class)

W_IN, H_IN = 665, 374  # yolo_2_obj.png


class Output:
    """A hand-made flat output of ``layout``: set a cell's class probability, one box's confidence and coords."""

    def __init__(self, layout=REDTAIL_LAYOUT):
        self.layout, self.v = layout, np.zeros(layout.size, np.float32)

    def cell(self, row, col, label, p, box, conf, xywh):
        lay = self.layout
        icell = row * lay.cols + col
        self.v[icell * lay.classes + label] = p
        self.v[lay.cells * lay.classes + icell * lay.boxes + box] = conf
        start = lay.cells * (lay.classes + lay.boxes) + (icell * lay.boxes + box) * 4
        self.v[start:start + 4] = xywh
        return self


def _spec_output():
    """redtail-spec section 10, "YOLO decode unit test"."""
    return (Output()
            .cell(3, 1, 14, 0.9, 0, 0.4, (0.5, 0.5, 0.3, 0.6))
            .cell(3, 2, 14, 0.8, 0, 0.3, (0.0, 0.5, 0.4, 0.6))
            .cell(1, 5, 6, 0.5, 1, 0.3, (0.2, 0.7, 0.25, 0.3))  # 0.15 < 0.2: dropped
            .cell(5, 6, 11, 0.7, 0, 0.5, (0.9, 0.9, 0.5, 0.5))).v  # clipped right and bottom


def _check_rows(rows, expected):
    assert rows.dtype == np.float32 and rows.shape == (len(expected), 6)
    for got, want in zip(rows.tolist(), expected):
        assert got[0] == want[0] and got[2:] == want[2:]  # label and pixels exactly
        assert got[1] == pytest.approx(want[1], abs=1e-6)


def test_the_specs_decode_unit_test():
    out = _spec_output()
    _check_rows(get_yolo_predictions(out, W_IN, H_IN, 0.2),
                [[14, 0.36, 112, 119, 59, 134], [14, 0.24, 136, 119, 106, 134], [11, 0.35, 572, 268, 92, 93]])
    # The second person overlaps 35*134 = 4690, IoU 4690/(22110-4690) = 0.269 > 0.2: removed.
    _check_rows(decode(out, W_IN, H_IN), [[14, 0.36, 112, 119, 59, 134], [11, 0.35, 572, 268, 92, 93]])
    assert decode(out, W_IN, H_IN, prob_threshold=0.1, nms="none").shape == (4, 6)  # the car's 0.15 is kept


def test_probs_are_redtails_float32_products_and_the_threshold_is_strict():
    out = _spec_output()
    rows = get_yolo_predictions(out, W_IN, H_IN, 0.2)
    assert rows[0, 1] == np.float32(0.4) * np.float32(0.9)
    # a score equal to the threshold stays (C++ `score < threshold` skips)
    at = get_yolo_predictions(out, W_IN, H_IN, float(np.float32(0.3) * np.float32(0.5)))
    assert 6 in at[:, 0]


def test_first_maximum_wins_class_and_box_ties_and_the_box_is_chosen_before_the_class():
    o = Output().cell(0, 0, 3, 0.6, 1, 0.5, (0.5, 0.5, 0.2, 0.2))
    o.v[0 * 20 + 9] = 0.6  # a tie with class 9: the first (3) wins
    o.v[980 + 0] = 0.5  # box 0 ties box 1 (its coords are zero): box 0 wins
    rows = get_yolo_predictions(o.v, 100, 100, 0.1)
    assert rows[:, 0].tolist() == [3] and rows[0, 4:].tolist() == [0, 0]  # box 0: w = h = 0


def test_filter_keeps_the_earlier_cell_even_with_a_lower_score():
    """Cell order, no sort: redtail keeps the weaker, earlier box; standard NMS keeps the stronger one."""
    o = (Output().cell(2, 2, 14, 0.5, 0, 0.5, (0.5, 0.5, 0.6, 0.5))
         .cell(2, 3, 14, 0.9, 0, 0.9, (0.1, 0.5, 0.6, 0.5)))
    red = decode(o.v, W_IN, H_IN)
    std = decode(o.v, W_IN, H_IN, nms="standard")
    assert red.shape == std.shape == (1, 6)
    assert red[0, 1] == pytest.approx(0.25) and std[0, 1] == pytest.approx(0.81)


def test_filter_is_class_agnostic_and_nms_is_per_class():
    o = (Output().cell(2, 2, 14, 0.9, 0, 0.9, (0.5, 0.5, 0.6, 0.5))
         .cell(2, 3, 11, 0.8, 0, 0.8, (0.1, 0.5, 0.6, 0.5)))
    assert decode(o.v, W_IN, H_IN)[:, 0].tolist() == [14]
    assert sorted(decode(o.v, W_IN, H_IN, nms="standard")[:, 0].tolist()) == [11, 14]


def test_filter_overestimates_the_overlap_of_a_contained_box():
    """Box 2 (10x10) inside box 1 (100x100): redtail's overlap is min(100-40, 50-0) = 50 per side, IoU
    2500/(10100-2500) = 0.33 > 0.2, so it goes; the true IoU is 100/10000 = 0.01 and standard NMS keeps it."""
    rows = np.array([[14, 0.5, 0, 0, 100, 100], [14, 0.4, 40, 40, 10, 10]], np.float32)
    assert filter_by_iou(rows, 0.2).tolist() == rows[:1].tolist()
    assert nms_per_class(rows, 0.2).tolist() == rows.tolist()
    assert detect.iou(rows[0, 2:], rows[1, 2:]) == pytest.approx(0.01)


def test_filter_greedy_erase_and_redtail_float_semantics():
    """An erased box erases nothing; a cross-shaped pair has overlap > union (negative IoU): kept, as in a
    release build; zero-area boxes give NaN: kept."""
    rows = np.array([[1, .9, 0, 0, 10, 10], [1, .8, 6, 0, 10, 10], [1, .7, 12, 0, 10, 10]], np.float32)
    # 1 overlaps 0 (IoU 0.25), 2 overlaps 1 (0.25) but not 0: 1 is erased by 0, so 2 stays
    assert filter_by_iou(rows, 0.2)[:, 2].tolist() == [0, 12]
    cross = np.array([[1, .9, 0, 45, 100, 10], [1, .8, 45, 0, 10, 100]], np.float32)
    assert len(filter_by_iou(cross, 0.2)) == 2
    zero = np.array([[1, .9, 5, 5, 0, 0], [1, .8, 5, 5, 0, 0]], np.float32)
    assert len(filter_by_iou(zero, 0.2)) == 2
    assert filter_by_iou(np.zeros((0, 6), np.float32)).shape == (0, 6)


def test_standard_nms_sorts_by_score():
    rows = np.array([[6, .3, 0, 0, 10, 10], [14, .9, 50, 0, 10, 10], [6, .6, 2, 0, 10, 10]], np.float32)
    out = nms_per_class(rows, 0.5)
    assert out[:, 1].tolist() == pytest.approx([0.9, 0.6])  # the 0.3 car overlaps the 0.6 one: IoU 0.67


def test_clamping_and_truncation_at_the_image_edges():
    o = Output().cell(0, 0, 14, 1.0, 0, 1.0, (0.0, 0.0, 0.5, 0.5))  # centred on the corner, 1/4 of the image
    rows = decode(o.v, W_IN, H_IN)
    # x = 0 - 166.25/2 -> clamped to 0; w stays 166.25 -> 166; y likewise, h 93.5 -> 93
    assert rows.tolist() == [[14, 1, 0, 0, 166, 93]]
    neg = Output().cell(3, 3, 14, 1.0, 0, 1.0, (0.5, 0.5, -0.4, 0.2))  # negative sqrt w: width 0
    assert decode(neg.v, W_IN, H_IN)[0, 4] == 0


def test_other_grids_decode_through_the_same_function():
    """yolo-small's 12x20 grid: column offsets use the 20 columns, row offsets the 12 rows."""
    lay = GridLayout(rows=12, cols=20, boxes=2, classes=20)
    o = Output(lay).cell(11, 19, 11, 0.8, 1, 0.9, (0.5, 0.5, 0.2, 0.4))
    rows = decode(o.v, 640, 360, layout=lay)
    # x = 19.5/20*640 - 0.04*640/2 = 611.2, w = 25.6; y = 11.5/12*360 - 0.16*360/2 = 316.2,
    # h = min(57.6, 360 - 316.2) = 43.8 (clipped at the bottom)
    assert rows.tolist() == [[11, pytest.approx(0.72), 611, 316, 25, 43]]
    with pytest.raises(BadInputError, match="a 12x20 grid of 2 boxes and 20 classes needs 7200"):
        decode(np.zeros(1470, np.float32), 640, 360, layout=lay)


def test_a_yolo_small_output_decodes():
    import torch

    from trailnav import nets

    m = nets.build("yolo-small", seed=0)
    with torch.no_grad():
        out = m(torch.rand(1, 3, 192, 320, generator=torch.Generator().manual_seed(0)) * 255)
    rows = decode(out, 640, 360, layout=detect.layout_of(m), prob_threshold=0.01, nms="standard")
    assert rows.shape[1] == 6 and (rows[:, 2] + rows[:, 4] <= 640).all() and (rows[:, 3] + rows[:, 5] <= 360).all()


def test_voc_class_order_and_stop_classes():
    assert len(VOC_CLASSES) == 20 and list(VOC_CLASSES) == sorted(VOC_CLASSES)
    assert {c: VOC_CLASSES.index(c) for c in ("person", "dog", "horse", "cow", "sheep", "car")} == \
        {"person": 14, "dog": 11, "horse": 12, "cow": 9, "sheep": 16, "car": 6}
    assert CLASS_OBJ_STOP == 14 and 14 in detect.STOP_CLASS_IDS
    from trailnav.control.pilot import DEFAULT_STOP_CLASSES

    assert detect.STOP_CLASSES == DEFAULT_STOP_CLASSES  # the pilot stops for the names the decoder gives


def test_rows_become_a_detections_message():
    d = detect.to_detections(decode(_spec_output(), W_IN, H_IN), 2.5, W_IN, H_IN, frame_t=2.4)
    assert (d.t, d.frame_t, d.image_width, d.image_height) == (2.5, 2.4, W_IN, H_IN)
    assert [(b.label, b.name, b.x, b.h) for b in d.boxes] == [(14, "person", 112.0, 134.0), (11, "dog", 572.0, 93.0)]
    assert d.boxes[0].prob == pytest.approx(0.36)


@pytest.mark.parametrize("bad,match", [
    (np.zeros(1000, np.float32), "detector output has 1000 values; a 7x7 grid of 2 boxes and 20 classes needs 1470"),
    (np.zeros((2, 1470), np.float32), "has 2940 values.*one frame"),
    (np.full(1470, np.nan, np.float32), "NaN or inf"),
])
def test_bad_output_is_one_line(bad, match):
    with pytest.raises(BadInputError, match=match) as e:
        decode(bad, W_IN, H_IN)
    assert "\n" not in str(e.value)


def test_bad_options_are_one_line():
    out = _spec_output()
    for kw, match in (({"prob_threshold": 0}, "detection threshold must be in"),
                      ({"iou_threshold": 1.5}, "IoU threshold must be in"),
                      ({"nms": "soft"}, "unknown box filter 'soft'")):
        with pytest.raises(BadInputError, match=match):
            decode(out, W_IN, H_IN, **kw)
    with pytest.raises(BadInputError, match="image size must be positive"):
        decode(out, 0, H_IN)
    assert decode(out.reshape(1, -1), W_IN, H_IN).shape == (2, 6)  # a (1, 1470) batch of one is fine


def test_preprocess_is_rgb_cubic_and_encoding_independent():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (36, 64, 3), dtype=np.uint8)
    a = detect.preprocess(rgb, (32, 24))
    b = detect.preprocess(np.ascontiguousarray(rgb[..., ::-1]), (32, 24), "bgr8")
    c = detect.preprocess(np.dstack([rgb[..., ::-1], np.full((36, 64), 255, np.uint8)]), (32, 24), "bgra8")
    assert a.shape == (3, 24, 32) and a.dtype == np.float32
    assert np.array_equal(a, b) and np.array_equal(a, c)
    flat = detect.preprocess(np.full((36, 64, 3), (10, 20, 30), np.uint8), (32, 24))
    assert np.allclose(flat[:, 0, 0], [10, 20, 30], atol=1e-4)  # channel 0 is red
    with pytest.raises(BadInputError, match="unsupported image encoding 'mono8'"):
        detect.preprocess(rgb, (32, 24), "mono8")
    with pytest.raises(BadInputError, match="must be HxWx3"):
        detect.preprocess(rgb[..., :2], (32, 24))


def test_detector_perception_on_a_camera_frame():
    import torch

    from trailnav import nets

    m = nets.build("yolo-small", seed=0)
    seen = {}

    def infer(x):
        seen["shape"] = x.shape
        with torch.no_grad():
            return m(torch.from_numpy(x)).numpy()

    per = DetectorPerception(infer, detect.layout_of(m), (320, 192), prob_threshold=0.01)
    frame = CameraFrame(t=1.0, image=np.full((360, 640, 3), 90, np.uint8))
    det = per(frame, t=1.1)
    assert seen["shape"] == (1, 3, 192, 320)
    assert (det.t, det.frame_t, det.image_width, det.image_height) == (1.1, 1.0, 640, 360)
    same = DetectorPerception.for_model(m, prob_threshold=0.01).rows(frame.image)
    assert np.array_equal(same, per.rows(frame.image))


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "bgra8"])
def test_network_input_in_bgr_is_trailnets_preprocess(encoding):
    """One home for redtail's preprocessing: in BGR at 320x180 it is TrailNet's, to the bit."""
    from trailnav.perception.frames import network_input
    from trailnav.perception.trail import preprocess

    image = np.random.default_rng(1).integers(0, 256, (50, 90, 4 if encoding == "bgra8" else 3), dtype=np.uint8)
    assert np.array_equal(network_input(image, encoding, (320, 180), "bgr"), preprocess(image, encoding))
    for bad in (image.astype(np.float32), image[..., :1]):
        with pytest.raises(BadInputError) as mine:
            network_input(bad, encoding, (320, 180), "bgr")
        with pytest.raises(BadInputError) as trails:
            preprocess(bad, encoding)
        assert str(mine.value) == str(trails.value)
