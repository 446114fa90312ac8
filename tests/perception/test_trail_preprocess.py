"""redtail's preprocessing against a hand-written OpenCV-bicubic reference, and the encodings."""

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.messages import CameraFrame
from trailnav.perception.trail import TrailPerception, estimate_from_probabilities, preprocess

A = -0.75  # OpenCV's INTER_CUBIC kernel parameter


def cubic_weights(t):
    """OpenCV's 4 cubic coefficients for fractional offset t in [0, 1)."""
    w0 = ((A * (t + 1) - 5 * A) * (t + 1) + 8 * A) * (t + 1) - 4 * A
    w1 = ((A + 2) * t - (A + 3)) * t * t + 1
    w2 = ((A + 2) * (1 - t) - (A + 3)) * (1 - t) * (1 - t) + 1
    return np.stack([w0, w1, w2, 1 - w0 - w1 - w2], -1)


def resize_matrix(n_src, n_dst):
    """The (n_dst, n_src) linear map of OpenCV's 1-D cubic resize: half-pixel centres, replicated border."""
    m = np.zeros((n_dst, n_src))
    for d in range(n_dst):
        f = (d + 0.5) * n_src / n_dst - 0.5
        s = int(np.floor(f))
        for k, w in enumerate(cubic_weights(f - s)):
            m[d, min(max(s - 1 + k, 0), n_src - 1)] += w
    return m


def reference_preprocess_rgb(img):
    bgr = img[..., ::-1].astype(np.float64)
    ry, rx = resize_matrix(img.shape[0], 180), resize_matrix(img.shape[1], 320)
    return np.stack([ry @ bgr[..., c] @ rx.T for c in range(3)])


@pytest.mark.parametrize("shape", [(7, 11), (9, 16), (360, 640), (504, 640)])
def test_matches_hand_computed_bicubic(shape):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    got = preprocess(img, "rgb8")
    assert got.dtype == np.float32 and got.shape == (3, 180, 320)
    ref = reference_preprocess_rgb(img)
    assert np.abs(got - ref).max() < 2e-3
    if shape[0] < 180:  # upscaling random noise overshoots 0..255, as redtail's does (no clipping)
        assert got.min() < 0 and got.max() > 255


def test_small_case_by_hand():
    # A 1x2 image (left pixel 0, right 100) resized to 320 wide. Output column 100 maps to source
    # f = (100 + 0.5) * 2/320 - 0.5 = 0.128125: taps at -1, 0, 1, 2 -> (replicated) pixels 0, 0, 1, 1.
    img = np.zeros((1, 2, 3), np.uint8)
    img[0, 1] = 100
    row = preprocess(img, "bgr8")[0, 0]
    t = 0.128125
    w = cubic_weights(np.float64(t))
    assert row[100] == pytest.approx(100 * (w[2] + w[3]), abs=1e-3)
    assert row.min() < 0.0 and row.max() > 100.0  # bicubic under- and overshoot, not clipped (as redtail)


def test_encodings_give_the_same_tensor_and_bgr_order():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (50, 80, 3), dtype=np.uint8)
    bgr = rgb[..., ::-1].copy()
    bgra = np.concatenate([bgr, np.full((50, 80, 1), 7, np.uint8)], -1)
    a, b, c = preprocess(rgb, "rgb8"), preprocess(bgr, "bgr8"), preprocess(bgra, "bgra8")
    assert np.array_equal(a, b) and np.array_equal(a, c)
    red = np.zeros((4, 4, 3), np.uint8)
    red[..., 0] = 255  # RGB red
    x = preprocess(red, "rgb8")
    assert np.allclose(x[2], 255) and np.allclose(x[:2], 0)  # channel 2 is R in BGR


@pytest.mark.parametrize("image,encoding,msg", [
    (np.zeros((4, 4, 3), np.uint8), "mono8", "unsupported image encoding"),
    (np.zeros((4, 4, 3), np.float32), "rgb8", "uint8"),
    (np.zeros((4, 4), np.uint8), "rgb8", "HxWx3"),
    (np.zeros((4, 4, 3), np.uint8), "bgra8", "HxWx4"),
    (np.zeros((0, 4, 3), np.uint8), "rgb8", "HxWx3"),
])
def test_bad_frames_are_clear_errors(image, encoding, msg):
    with pytest.raises(BadInputError, match=msg):
        preprocess(image, encoding)


def test_estimate_and_perception_module():
    est = estimate_from_probabilities([0.7, 0.2, 0.1, 0.1, 0.3, 0.6], t=2.0)
    assert est.vo == (0.7, 0.2, 0.1) and est.lo == (0.1, 0.3, 0.6) and est.has_lateral

    class Fixed:  # a backend: preprocessed frames in, probabilities out
        def infer(self, batch):
            assert batch.shape == (1, 3, 180, 320) and batch.dtype == np.float32
            return np.array([[0.2, 0.5, 0.3]], np.float32)

    est = TrailPerception(Fixed())(CameraFrame(t=1.5, image=np.zeros((9, 9, 3), np.uint8)))
    assert est.t == 1.5 and est.frame_t == 1.5 and not est.has_lateral and est.lo == (0.0, 1.0, 0.0)
    assert est.vo == pytest.approx((0.2, 0.5, 0.3)) and est.latency_s > 0
    est = TrailPerception(Fixed())(CameraFrame(t=1.5, image=np.zeros((9, 9, 3), np.uint8)), t=2.0)
    assert est.t == 2.0 and est.frame_t == 1.5


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "bgra8"])
def test_a_backend_predicts_through_perceptions_preprocessing_with_the_same_numbers(encoding):
    """The deployment backends run only the network: a raw frame goes through perception's preprocessing, and
    the estimate is exactly the network's probabilities on ``preprocess(frame)``."""
    from trailnav import nets
    from trailnav.deploy.backends import create_backend

    be = create_backend("torch-fp32", model=nets.build("trailnet", seed=1), mirror=False)
    image = np.random.default_rng(3).integers(0, 256, (120, 200, 4 if encoding == "bgra8" else 3), np.uint8)
    reference = be.infer(preprocess(image, encoding)[None])[0]
    assert np.array_equal(np.array(be.predict(image, encoding, t=0.5).raw), reference)
    est = TrailPerception(be).estimate(image, encoding, t=0.5)
    assert np.array_equal(np.array(est.raw), reference) and est.t == 0.5
