"""The shipped TrailNet (models/trailnet.safetensors) on redtail's real test photos, through the steering formula,
each photo on its relevant head alone: this pins the shipped model's four turns (rot_l must turn the vehicle right,
rot_r left; tran_l, shifted left of the centre, right; tran_r left), so a new model file that turns any of them
the wrong way fails here. Skipped only where no model file is present."""

import math

import pytest

from trailnav.control.steering import SteeringConfig, turn_angle

from shared_data import shared_path

PHOTOS = ("rot_l.jpg", "rot_r.jpg", "tran_l.jpg", "tran_r.jpg")


@pytest.fixture(scope="module")
def backend():
    from trailnav.deploy.backends import create_backend
    from trailnav.deploy.weights import default_model_path
    from trailnav.errors import TrailnavError

    try:
        path = default_model_path()
    except TrailnavError:
        pytest.skip("no shipped model (models/trailnet.safetensors)")
    return create_backend("torch-fp32", path), shared_path("realdata/redtail_tests", *PHOTOS)


@pytest.mark.parametrize("name,head,sign", [("rot_l", "vo", -1), ("rot_r", "vo", +1), ("tran_l", "lo", -1),
                                            ("tran_r", "lo", +1)])
def test_real_photo_turns_the_right_way(backend, name, head, sign):
    from trailnav.images import read_image

    be, real = backend
    est = be.predict(read_image(real / f"{name}.jpg"), "rgb8", 0.0)
    # the relevant head alone (the other head's gain set to 0), as the README holds a re-implementation to
    cfg = SteeringConfig(beta1_deg=10.0, beta2_deg=0.0) if head == "vo" else SteeringConfig(beta1_deg=0.0)
    a = turn_angle(est, cfg)
    assert math.copysign(1.0, a) == sign and abs(a) > 0.0, (name, est.raw)
