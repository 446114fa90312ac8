import math

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.sim.camera import CameraConfig, CameraResponse, camera_rotation, parse_size, project


def test_intrinsics_match_the_field_of_view():
    cam = CameraConfig(640, 360, 60.0)
    assert cam.K[0, 0] == pytest.approx(320 / math.tan(math.radians(30)))
    assert cam.vfov_deg == pytest.approx(2 * math.degrees(math.atan(math.tan(math.radians(30)) * 360 / 640)))
    # A point 30 deg to the right of the optical axis lands on the right image edge.
    R = camera_rotation(0.0, 0.0)
    uv, d = project(cam.K, R, np.zeros(3), np.array([[10.0, -10.0 * math.tan(math.radians(30)), 0.0]]))
    assert uv[0, 0] == pytest.approx(640) and uv[0, 1] == pytest.approx(180) and d[0] == pytest.approx(10.0)


def test_camera_rotation_is_a_rotation_and_pitch_looks_down():
    R = camera_rotation(0.7, math.radians(15), 0.05)
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    fwd = -R[:, 2]
    assert fwd[2] == pytest.approx(-math.sin(math.radians(15)))
    assert math.atan2(fwd[1], fwd[0]) == pytest.approx(0.7)


def test_parse_size_errors():
    assert parse_size("320x180") == (320, 180)
    for bad in ("320", "x", "0x10", "99999x2"):
        with pytest.raises(BadInputError):
            parse_size(bad)


def test_camera_response_is_monotone_and_identity_by_default():
    img = np.tile(np.arange(256, dtype=np.uint8)[:, None, None], (1, 2, 3))
    assert np.array_equal(CameraResponse().apply(img), img)
    r = CameraResponse.random(np.random.default_rng(0))
    out = r.apply(img).astype(int)
    assert (np.diff(out[:, 0, :], axis=0) >= 0).all()  # brighter stays brighter
    assert out[0, 0].max() <= 2 and out[-1, 0].min() >= 190  # black stays black, white stays bright
