"""Where a box's object stands: the class-height estimate, the feet on the ground plane, and their combination."""

import math

import numpy as np
import pytest

from trailnav.control.frames import quat_from_euler
from trailnav.messages import Detection
from trailnav.perception.object_position import (ground_point, height_offset_m, lateral_offset_m,
                                                 level_camera_rotation)
from trailnav.sim.camera import CameraConfig, body_camera_rotation, camera_rotation, project
from trailnav.control.frames import quat_to_matrix

CAM = CameraConfig(640, 360, 60.0)


def box_of_person(ahead, right, cam_height, R_level, height=1.7, cut_top=0.0):
    """The box of an upright 1.7 m person (0.5 m wide) standing ``ahead`` / ``right`` of a camera at
    ``cam_height``, in the heading frame; ``cut_top`` of its height hidden from the top."""
    pos = np.array([0.0, 0.0, cam_height])
    pts = np.array([[ahead, -right + dy, z] for dy in (-0.25, 0.25) for z in (0.0, height * (1 - cut_top))])
    uv, depth = project(CAM.K, R_level, pos, pts)
    assert np.all(depth > 0)
    x0, y0 = uv.min(axis=0)
    x1, y1 = uv.max(axis=0)
    return Detection(14, "person", 0.9, float(x0), float(y0), float(x1 - x0), float(y1 - y0))


@pytest.mark.parametrize("ahead, right, pitch_deg, roll_deg", [(10, 0, 8, 0), (12, 3.5, 8, 0), (6, -2, 15, 2),
                                                               (25, 1, 3, -3)])
def test_feet_on_the_ground_plane(ahead, right, pitch_deg, roll_deg):
    R = camera_rotation(0.0, math.radians(pitch_deg), math.radians(roll_deg))
    box = box_of_person(ahead, right, 1.5, R)
    a, r = ground_point(box, CAM.K, R, 1.5)
    assert a == pytest.approx(ahead, rel=0.02) and r == pytest.approx(right, abs=0.03 * ahead)
    # the class-height estimate agrees on a whole, upright person (the box's width makes it approximate)
    assert height_offset_m(box, CAM.width) == pytest.approx(right, abs=0.1 + 0.05 * abs(right))


def test_a_box_cut_short_is_judged_by_its_feet():
    """Undergrowth-free legs but a head cut off (or a crouch): the height estimate puts it far out, the feet
    on the line; the stop rule takes the nearer."""
    R = camera_rotation(0.0, math.radians(8), 0.0)
    box = box_of_person(8.0, 1.0, 1.5, R, cut_top=0.6)
    assert abs(height_offset_m(box, CAM.width)) > 2.0
    assert lateral_offset_m(box, CAM.width, CAM.K, R, 1.5) == pytest.approx(1.0, abs=0.15)
    assert lateral_offset_m(box, CAM.width) == height_offset_m(box, CAM.width)  # no camera model: height only


def test_a_ray_at_or_above_the_horizon_meets_no_ground():
    R = camera_rotation(0.0, 0.0, 0.0)
    box = Detection(14, "person", 0.9, 300, 100, 40, 80)  # feet at row 180 = the horizon of a level camera
    assert ground_point(box, CAM.K, R, 1.5) is None
    assert ground_point(Detection(14, "person", 0.9, 300, 200, 40, 80), CAM.K, R, 0.0) is None  # no height
    assert lateral_offset_m(box, CAM.width, CAM.K, R, 1.5) == height_offset_m(box, CAM.width)


def test_level_rotation_takes_the_yaw_out():
    q = quat_from_euler(math.radians(2), math.radians(-5), 1.3)  # roll, pitch (nose up), yaw
    R_level = level_camera_rotation(q, math.radians(8))
    q0 = quat_from_euler(math.radians(2), math.radians(-5), 0.0)
    assert R_level == pytest.approx(body_camera_rotation(quat_to_matrix(q0), math.radians(8)), abs=1e-9)


@pytest.mark.parametrize("ahead, right, steer_deg, expected", [
    # a zigzag corner: the heading points 1 m from a person 9 m ahead, the path bends 17 deg right, away from them
    (9.0, -1.0, -17.0, 9.0 * math.sin(math.radians(-17)) - 1.0 * math.cos(math.radians(17))),
    # a person standing on the line the drone is turning onto, 2.9 m right of its heading
    (8.0, 8.0 * math.tan(math.radians(20)), -20.0, 0.0),
    (8.0, 1.0, 0.0, 1.0),  # no turn: the heading's offset
])
def test_offset_from_the_line_the_drone_is_steering_along(ahead, right, steer_deg, expected):
    R = camera_rotation(0.0, math.radians(8), 0.0)
    box = box_of_person(ahead, right, 1.5, R)
    steer = math.radians(steer_deg)
    assert lateral_offset_m(box, CAM.width, CAM.K, R, 1.5, steer_rad=steer) == pytest.approx(expected, abs=0.25)
    # the class height alone (no range reading) gives the same answer on an upright person
    assert lateral_offset_m(box, CAM.width, CAM.K, steer_rad=steer) == pytest.approx(expected, abs=0.35)
    # without a camera model the distance ahead is unknown: the heading's offset
    assert lateral_offset_m(box, CAM.width, steer_rad=steer) == height_offset_m(box, CAM.width)
