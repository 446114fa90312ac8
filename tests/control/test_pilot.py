"""Every transition, arbitration case and stale-input fault of the pilot."""

import math

import numpy as np
import pytest

from trailnav.control.frames import quat_from_yaw
from trailnav.control.pilot import (ARMING, HOVER, IDLE, LAND, LANDED, NAVIGATE, TAKEOFF, Pilot, PilotConfig)
from trailnav.messages import Detection, Detections, Obstacles, TeleopCommand, TrailEstimate, VehicleState

ROT_L = [0.932, 0.060, 0.006, 0.080, 0.848, 0.071]
STRAIGHT = [0.0, 1.0, 0.0, 0.0, 1.0, 0.0]


def S(t, pos=(0.0, 0.0, 1.5), yaw=0.0, mode="OFFBOARD", armed=True, landed=False, connected=True):
    return VehicleState(t=t, position=np.array(pos, float), velocity=np.zeros(3), attitude=quat_from_yaw(yaw),
                        armed=armed, mode=mode, landed=landed, connected=connected)


def trail(t, p=ROT_L):
    return TrailEstimate.from_raw(t, p)


def person(t, h, prob=0.6, name="person", H=360):
    return Detections(t=t, boxes=(Detection(14, name, prob, 300, 100, 40, h),), image_width=640, image_height=H)


def flying(cfg=None, pos=(0.0, 0.0, 1.5), yaw=0.0):
    """A pilot already navigating at `pos` (altitude latched there)."""
    p = Pilot(cfg or PilotConfig())
    p.start()
    p.step(0.0, S(0.0, pos=(pos[0], pos[1], pos[2] - 1.5), yaw=yaw))
    p.step(0.05, S(0.05, pos=pos, yaw=yaw))
    assert p.mode == NAVIGATE and p.altitude == pytest.approx(pos[2])
    return p


# ---------------------------------------------------------------- start-up sequence

def test_idle_mirrors_pose_and_requests_nothing():
    p = Pilot()
    sp = p.step(0.0, S(0.0, pos=(1, 2, 0), yaw=0.4, mode="AUTO.LOITER", armed=False, landed=True))
    assert p.mode == IDLE and p.request is None
    assert sp.position == pytest.approx([1, 2, 0]) and sp.yaw == pytest.approx(0.4) and sp.source == "idle"


def test_no_state_ever_gives_no_setpoint():
    p = Pilot()
    assert p.step(0.0, None) is None
    assert p.fault == "no vehicle state"


def test_offboard_then_arm_then_takeoff_then_navigate():
    p = Pilot(PilotConfig(takeoff_altitude_m=1.5))
    p.start()
    ground = dict(pos=(3, 4, 0), yaw=1.0, landed=True)
    sp = p.step(0.0, S(0.0, mode="AUTO.LOITER", armed=False, **ground))
    assert p.mode == ARMING and p.request is None  # first stream setpoints (PX4 needs > 2 Hz before OFFBOARD)
    assert sp.position == pytest.approx([3, 4, 0])  # the current pose, so nothing flies off
    sp = p.step(1.0, S(1.0, mode="AUTO.LOITER", armed=False, **ground))
    assert p.request == "offboard" and sp.position == pytest.approx([3, 4, 0])
    p.step(1.05, S(1.05, mode="OFFBOARD", armed=False, **ground))
    assert p.request == "arm"
    sp = p.step(1.1, S(1.1, mode="OFFBOARD", armed=True, **ground))
    assert p.mode == TAKEOFF and p.request is None
    assert sp.position == pytest.approx([3, 4, 1.5]) and sp.source == "takeoff" and sp.yaw == pytest.approx(1.0)
    p.step(1.15, S(1.15, pos=(3, 4, 1.19)))  # 0.31 m short: not yet
    assert p.mode == TAKEOFF
    sp = p.step(1.2, S(1.2, pos=(3, 4, 1.21)))
    assert p.mode == NAVIGATE and p.altitude == pytest.approx(1.21)  # latched at the switch
    assert sp.position == pytest.approx([3, 4, 1.5])


def test_arming_timeout():
    p = Pilot(PilotConfig(arm_timeout_s=2.0))
    p.start()
    p.step(0.0, S(0.0, mode="POSCTL", armed=False))
    p.step(1.9, S(1.9, mode="POSCTL", armed=False))
    assert p.mode == ARMING
    p.step(2.1, S(2.1, mode="POSCTL", armed=False))
    assert p.mode == IDLE and "could not enter OFFBOARD" in p.fault


# ---------------------------------------------------------------- steering

def test_navigate_follows_trailnet():
    p = flying(pos=(10, 0, 1.5), yaw=math.pi / 2)
    sp = p.step(0.1, S(0.1, pos=(10, 0, 1.7), yaw=math.pi / 2), trail(0.09))
    a = math.radians(-9.3686) + math.pi / 2
    assert sp.source == "trail" and p.fault is None and p.mode == NAVIGATE
    assert sp.position == pytest.approx([10 + 2 * math.cos(a), 2 * math.sin(a), 1.5], abs=1e-3)  # held altitude
    assert sp.yaw == pytest.approx(a, abs=1e-4)
    assert sp.position[0] > 10  # rot_l: turn right (north-facing -> towards east)


def test_filter_updates_once_per_estimate():
    cfg = PilotConfig()
    cfg = PilotConfig(steering=type(cfg.steering)(filter_innov_coeff=0.5))
    p = flying(cfg)
    lb = TrailEstimate.from_raw(0.1, [0, 0, 1, 0, 1, 0])
    p.step(0.1, S(0.1), lb)
    assert math.degrees(p.turn_angle) == pytest.approx(5.0)
    p.step(0.15, S(0.15), lb)  # the same estimate again: no second filter update
    assert math.degrees(p.turn_angle) == pytest.approx(5.0)
    p.step(0.2, S(0.2), TrailEstimate.from_raw(0.2, [0, 0, 1, 0, 1, 0]))
    assert math.degrees(p.turn_angle) == pytest.approx(7.5)


# ---------------------------------------------------------------- stale-input faults

def test_trail_timeout():
    p = flying()
    p.step(0.1, S(0.1), trail(0.1, STRAIGHT))
    sp = p.step(0.6, S(0.6, pos=(0.5, 0, 1.5)))  # 0.5 s old: still fine
    assert p.fault is None and sp.source == "trail"
    sp = p.step(0.65, S(0.65, pos=(0.6, 0.1, 1.5)))
    assert p.fault == "no trail estimate for 0.55 s" and p.mode == HOVER and sp.source == "hover"
    assert sp.position == pytest.approx([0.6, 0.1, 1.5])
    sp = p.step(0.7, S(0.7, pos=(0.7, 0.1, 1.5)))
    assert sp.position == pytest.approx([0.6, 0.1, 1.5])  # the hover point is latched, not re-planned
    sp = p.step(0.75, S(0.75, pos=(0.7, 0.1, 1.5)), trail(0.75, STRAIGHT))
    assert p.fault is None and p.mode == NAVIGATE  # recovers


def test_no_trail_yet():
    p = flying()
    p.step(0.1, S(0.1))
    assert p.fault == "no trail estimate yet" and p.mode == HOVER


@pytest.mark.parametrize("bad,expect", [
    (None, "no vehicle state"),
    (S(0.0), "no vehicle state for 0.60 s"),
    (S(0.6, connected=False), "vehicle link lost"),
    (VehicleState(0.6, np.array([np.nan, 0, 1.5]), np.zeros(3), np.array([1.0, 0, 0, 0]), True, "OFFBOARD"),
     "NaN in vehicle state"),
])
def test_vehicle_state_faults_hover_at_last_known_position(bad, expect):
    p = flying()
    carrot = p.step(0.55, S(0.55, pos=(0.4, 0.1, 1.6)), trail(0.55, STRAIGHT))
    assert carrot.position[0] == pytest.approx(2.4)
    sp = p.step(0.6, bad, trail(0.6, STRAIGHT))
    assert p.fault == expect and sp.source == "hover" and p.mode == HOVER
    assert sp.position == pytest.approx([0.4, 0.1, 1.5])  # last known x, y at the held altitude
    sp = p.step(0.65, bad, trail(0.65, STRAIGHT))
    assert sp.position == pytest.approx([0.4, 0.1, 1.5])  # and it stays there


def test_vehicle_state_fault_while_landing_keeps_descending():
    p = flying()
    p.land()
    down = p.step(0.1, S(0.1, pos=(1, 1, 1.0)))
    sp = p.step(0.15, None)
    assert sp.position == pytest.approx(down.position) and p.mode == "land"


@pytest.mark.parametrize("kw,what", [
    ({"trail": TrailEstimate.from_raw(0.1, [np.nan, 0.5, 0.5, 0, 1, 0])}, "trail estimate"),
    ({"detections": Detections(0.1, (Detection(14, "person", np.nan, 0, 0, 1, 1),), 640, 360)}, "detections"),
    ({"obstacles": Obstacles(0.1, nearest_m=np.nan)}, "obstacles"),
    ({"teleop": TeleopCommand(0.1, linear=np.nan)}, "teleop"),
])
def test_nan_anywhere_hovers(kw, what):
    p = flying()
    p.step(0.05, S(0.05), trail(0.05, STRAIGHT))
    args = {"trail": trail(0.1, STRAIGHT), **kw}
    sp = p.step(0.1, S(0.1, pos=(0.2, 0, 1.5)), **args)
    assert p.fault == f"NaN in {what}" and sp.source == "hover" and p.mode == HOVER


# ---------------------------------------------------------------- arbitration

def test_teleop_overrides_everything():
    p = flying()
    sp = p.step(0.1, S(0.1), trail(0.1), person(0.1, 200), Obstacles(0.1, 0.5),
                TeleopCommand(0.1, linear=1.0, angular=0.5))
    assert sp.source == "teleop"
    assert sp.position == pytest.approx([2.0, 1.0, 1.5])  # (lin, ang) * 2 m, raw stick values
    assert p.counters["joy_commands"] == 1 and p.counters["dnn_commands"] == 0


def test_all_zero_teleop_does_not_override():
    p = flying()
    sp = p.step(0.1, S(0.1), trail(0.1), teleop=TeleopCommand(0.1))
    assert sp.source == "trail"


def test_teleop_message_used_once():
    p = flying()
    cmd = TeleopCommand(0.1, altitude=1.0)
    p.step(0.1, S(0.1), trail(0.1), teleop=cmd)
    p.step(0.15, S(0.15), trail(0.15), teleop=cmd)  # the same message again
    assert p.altitude == pytest.approx(1.53)


def test_object_stop_beats_obstacle_stop_and_latches():
    p = flying()
    sp = p.step(0.1, S(0.1, pos=(0.3, 0, 1.5)), trail(0.1), person(0.1, 100), Obstacles(0.1, 0.5))
    assert sp.source == "hover" and sp.reason.startswith("person ahead") and p.mode == HOVER
    assert sp.position == pytest.approx([0.3, 0, 1.5]) and not p.dnn_enabled
    sp = p.step(3.0, S(3.0), trail(3.0))  # the person is gone: still latched (redtail)
    assert sp.source == "hover" and "press A" in sp.reason
    sp = p.step(3.05, S(3.05), trail(3.05), teleop=TeleopCommand(3.05, enable_dnn=True))
    assert sp.source == "trail" and p.dnn_enabled


@pytest.mark.parametrize("det,stops", [
    (person(0.1, 95, H=360), True),  # 95/360 > 0.25 (redtail's h/180 > 0.5 on a 360 px frame)
    (person(0.1, 90, H=360), False),  # exactly the fraction: not greater
    (person(0.1, 200, prob=0.1), False),  # probability too low
    (person(0.1, 300, name="car"), False),  # not a person or an animal
    (person(0.1, 300, name="dog"), True),
    (person(-2.5, 300), False),  # older than 2 s: ignored
])
def test_object_stop_rule(det, stops):
    p = flying()
    sp = p.step(0.1, S(0.1), trail(0.1), det)
    assert (sp.source == "hover") == stops


@pytest.mark.parametrize("name, prob, by_class, stops", [
    ("dog", 0.4, None, False),  # under the one threshold (0.5)
    ("dog", 0.4, {"dog": 0.35}, True),  # the dog's own threshold
    ("person", 0.4, {"dog": 0.35}, False),  # other classes keep the one threshold
    ("person", 0.55, {"person": 0.6}, False),  # a class's own threshold may be higher too
])
def test_object_stop_per_class_threshold(name, prob, by_class, stops):
    p = flying(PilotConfig(object_stop_min_prob=0.5, object_stop_class_min_prob=by_class))
    assert (p.step(0.1, S(0.1), trail(0.1), person(0.1, 300, prob=prob, name=name)).source == "hover") == stops


def test_object_stop_classes_configurable_and_unlatched():
    p = flying(PilotConfig(object_stop_classes=("car",), object_stop_latch=False))
    assert p.step(0.1, S(0.1), trail(0.1), person(0.1, 300)).source == "trail"
    assert p.step(0.15, S(0.15), trail(0.15), person(0.15, 300, name="car")).source == "hover"
    assert p.step(2.5, S(2.5), trail(2.5)).source == "trail"  # detection aged out, no latch


@pytest.mark.parametrize("x, band, stops", [
    (300, 1.0, True), (600, 1.0, True),  # redtail's rule: anywhere in the frame
    (300, 0.5, True),  # centre 320 of 640: in the middle half
    (600, 0.5, False),  # centre 620: near the right edge (a person beside the trail)
    (470, 0.5, False), (460, 0.5, True),  # the band's edge at 0.75 of the width: centres 490 and 480
])
def test_object_stop_centre_band(x, band, stops):
    p = flying(PilotConfig(object_stop_centre_fraction=band, object_stop_lateral_m=None))
    det = Detections(t=0.1, boxes=(Detection(14, "person", 0.6, x, 100, 40, 200),), image_width=640, image_height=360)
    assert (p.step(0.1, S(0.1), trail(0.1), det).source == "hover") == stops


@pytest.mark.parametrize("x, w, h, name, limit, stops", [
    # a person 200 px tall (1.7 m) centred 100 px right of the centre: 0.85 m to the side
    (400, 40, 200, "person", 2.0, True),
    # 100 px tall, centred 280 px right: 4.76 m to the side, a person beside the trail
    (580, 40, 100, "person", 2.0, False),
    (580, 40, 100, "person", None, True),  # redtail's rule: any
    (20, 40, 100, "person", 2.0, False),  # as far left of the axis: the same
    # a dog 100 px tall (0.6 m) centred 200 px right: 1.2 m, in the path
    (500, 40, 100, "dog", 2.0, True),
])
def test_object_stop_lateral_limit(x, w, h, name, limit, stops):
    assert PilotConfig().object_stop_lateral_m == 2.0  # the default (None: redtail's rule)
    p = flying(PilotConfig(object_stop_lateral_m=limit))
    det = Detections(t=0.1, boxes=(Detection(14, name, 0.6, x, 100, w, h),), image_width=640, image_height=360)
    assert (p.step(0.1, S(0.1), trail(0.1), det).source == "hover") == stops


def test_lateral_offset_from_the_box_and_the_class_height():
    from trailnav.perception.object_position import lateral_offset_m

    box = Detection(14, "person", 0.6, 400, 100, 40, 200)  # centre 420 of 640: 100 px right, 200 px tall
    assert lateral_offset_m(box, 640) == pytest.approx(1.7 * 100 / 200)
    assert lateral_offset_m(Detection(14, "person", 0.6, 280, 0, 80, 100), 640) == pytest.approx(0.0)
    assert lateral_offset_m(Detection(6, "car", 0.6, 0, 0, 50, 50), 640) is None  # no typical height
    assert lateral_offset_m(Detection(14, "person", 0.6, 0, 0, 50, 0), 640) is None


def test_object_stop_lateral_limit_places_the_feet_on_the_ground():
    """With the camera model and a range-finder reading, a box cut short (a deer half hidden at the top of
    the frame: its height says 5 m out) whose feet stand on the line stops the drone; the same box beside the
    line does not; without the range reading the height estimate alone decides."""
    import dataclasses

    cfg = PilotConfig(object_stop_lateral_m=2.0, camera_hfov_deg=60.0, camera_pitch_deg=8.0,
                      object_stop_height_fraction=0.05)
    f = 320 / math.tan(math.radians(30))
    # feet 8 m ahead from 1.5 m up with the camera tilted 8 deg down: row 180 + f * tan(atan(1.5/8) - 8 deg)
    foot_v = 180 + f * math.tan(math.atan2(1.5, 8) - math.radians(8))
    for centre_u, stops in ((320 + f * 0.5 / 8, True), (320 + f * 4.0 / 8, False)):  # 0.5 m and 4 m right
        box = Detection(12, "horse", 0.6, centre_u - 20, foot_v - 20, 40, 20)  # 20 px: 1.6 m * 35 / 20 = 2.8 m out
        p = flying(cfg)
        det = Detections(t=0.1, boxes=(box,), image_width=640, image_height=360)
        state = dataclasses.replace(S(0.1), range_m=1.5)
        assert (p.step(0.1, state, trail(0.1), det).source == "hover") == stops
        p = flying(cfg)
        assert p.step(0.1, S(0.1), trail(0.1), det).source == "trail"  # no range reading: 2.8 m or more


def test_an_object_near_ahead_stops_the_drone_wherever_it_stands():
    """A person 1.9 m to the side (beyond a 1.5 m limit) but only 3.8 m ahead (a turn would bring them into the
    path) stops the drone; 10 m ahead and as far to the side they do not; object_stop_near_m=0 keeps only the
    lateral limit."""
    import dataclasses

    from trailnav.sim.camera import CameraConfig, camera_rotation, project

    cam = CameraConfig(640, 360, 60.0)
    R = camera_rotation(0.0, math.radians(15.0))
    for ahead, near_m, stops in ((3.8, 4.0, True), (10.0, 4.0, False), (3.8, 0.0, False)):
        cfg = PilotConfig(camera_hfov_deg=60.0, camera_pitch_deg=15.0, object_stop_near_m=near_m,
                          object_stop_lateral_m=1.5, object_stop_height_fraction=0.05)
        corners = np.array([[ahead, -1.9 + dy, z] for dy in (-0.25, 0.25) for z in (0.0, 1.7)])
        uv, _ = project(cam.K, R, np.array([0.0, 0.0, 1.5]), corners)
        (x0, y0), (x1, y1) = np.clip(uv.min(axis=0), 0, None), np.minimum(uv.max(axis=0), [640, 360])
        det = Detections(t=0.1, boxes=(Detection(14, "person", 0.6, x0, y0, x1 - x0, y1 - y0),), image_width=640,
                         image_height=360)
        p = flying(cfg)
        assert (p.step(0.1, dataclasses.replace(S(0.1), range_m=1.5), trail(0.1), det).source == "hover") == stops


def test_the_lateral_limit_is_measured_from_the_line_the_pilot_is_turning_onto():
    """A person 9 m ahead and 1.5 m left of the heading stops a drone flying straight; a drone turning right
    (ROT_L: a zigzag corner, the trail bends away from them) steers past them, so the same box does not stop it
    (the far limit off, which alone would pass them both)."""
    import dataclasses

    from trailnav.sim.camera import CameraConfig, camera_rotation, project

    cam = CameraConfig(640, 360, 60.0)
    R = camera_rotation(0.0, math.radians(15.0))
    corners = np.array([[9.0, 1.5 + dy, z] for dy in (-0.25, 0.25) for z in (0.0, 1.7)])
    uv, _ = project(cam.K, R, np.array([0.0, 0.0, 1.5]), corners)
    (x0, y0), (x1, y1) = uv.min(axis=0), uv.max(axis=0)
    cfg = PilotConfig(camera_hfov_deg=60.0, camera_pitch_deg=15.0, object_stop_height_fraction=0.05,
                      object_stop_far_m=None)
    for estimate, stops in ((STRAIGHT, True), (ROT_L, False)):
        p = flying(cfg)
        for k in range(1, 6):  # the filtered turn angle settles
            p.step(0.1 * k, S(0.1 * k), trail(0.1 * k, estimate))
        assert (p.turn_angle < -math.radians(5)) == (estimate is ROT_L)
        det = Detections(t=0.6, boxes=(Detection(14, "person", 0.6, x0, y0, x1 - x0, y1 - y0),), image_width=640,
                         image_height=360)
        state = dataclasses.replace(S(0.6), range_m=1.5)
        assert (p.step(0.6, state, trail(0.6, estimate), det).source == "hover") == stops
    # a swing of the turn angle toward a person 3.5 m beside a straight trail does not bring them into the path
    corners = np.array([[10.0, 3.5 + dy, z] for dy in (-0.25, 0.25) for z in (0.0, 1.7)])
    uv, _ = project(cam.K, R, np.array([0.0, 0.0, 1.5]), corners)
    (x0, y0), (x1, y1) = uv.min(axis=0), uv.max(axis=0)
    p = flying(cfg)
    rot_r = list(reversed(ROT_L[:3])) + list(reversed(ROT_L[3:]))  # the mirror image: turn left
    for k in range(1, 6):
        p.step(0.1 * k, S(0.1 * k), trail(0.1 * k, rot_r))
    steer_offset = 10.0 * math.sin(p.turn_angle) - 3.5 * math.cos(p.turn_angle)
    assert p.turn_angle > math.radians(5) and abs(steer_offset) < 2.0  # the steering line alone would stop
    det = Detections(t=0.6, boxes=(Detection(14, "person", 0.6, x0, y0, x1 - x0, y1 - y0),), image_width=640,
                     image_height=360)
    assert p.step(0.6, dataclasses.replace(S(0.6), range_m=1.5), trail(0.6, rot_r), det).source == "trail"


def test_beyond_the_far_distance_only_objects_near_the_heading_stop_the_drone():
    """Farther ahead than object_stop_far_m (7 m) a person must stand within object_stop_far_lateral_m (1 m) of
    the heading: 9.5 m ahead, 1.5 m off (a person beside the trail before a corner) does not stop the drone, 0.5 m
    off does; 5 m ahead, 1.5 m off, the 2 m limit holds and it stops; with the far limit off, 9.5 m / 1.5 m stops."""
    import dataclasses

    from trailnav.sim.camera import CameraConfig, camera_rotation, project

    cam = CameraConfig(640, 360, 60.0)
    R = camera_rotation(0.0, math.radians(15.0))
    for ahead, side, far_m, stops in ((9.5, 1.5, 7.0, False), (9.5, 0.5, 7.0, True), (5.0, 1.5, 7.0, True),
                                      (9.5, 1.5, None, True)):
        corners = np.array([[ahead, side + dy, z] for dy in (-0.25, 0.25) for z in (0.0, 1.7)])
        uv, _ = project(cam.K, R, np.array([0.0, 0.0, 1.5]), corners)
        (x0, y0), (x1, y1) = uv.min(axis=0), uv.max(axis=0)
        cfg = PilotConfig(camera_hfov_deg=60.0, camera_pitch_deg=15.0, object_stop_height_fraction=0.05,
                          object_stop_far_m=far_m)
        det = Detections(t=0.1, boxes=(Detection(14, "person", 0.6, x0, y0, x1 - x0, y1 - y0),), image_width=640,
                         image_height=360)
        p = flying(cfg)
        assert (p.step(0.1, dataclasses.replace(S(0.1), range_m=1.5), trail(0.1), det).source == "hover") == stops, \
            (ahead, side, far_m)


def test_an_unlatched_object_stop_holds_until_no_box_for_the_release_time():
    p = flying(PilotConfig(object_stop_latch=False, object_stop_release_s=1.0))
    assert p.step(0.1, S(0.1), trail(0.1), person(0.1, 300)).source == "hover"
    assert p.step(0.2, S(0.2), trail(0.2), person(0.2, 300, prob=0.1)).source == "hover"  # box gone: held
    assert p.step(1.05, S(1.05), trail(1.05)).source == "hover"
    assert p.step(1.15, S(1.15), trail(1.15)).source == "trail"
    p = flying(PilotConfig(object_stop_latch=False, object_stop_release_s=0.0))
    assert p.step(0.1, S(0.1), trail(0.1), person(0.1, 300)).source == "hover"
    assert p.step(0.2, S(0.2), trail(0.2), person(0.2, 300, prob=0.1)).source == "trail"


def test_an_obstacle_stop_ends_only_after_the_corridor_reads_clear_for_the_release_time():
    """The odometry's points on an obstacle come and go: one clear frame does not end the stop, a second of
    clear ones does (unlatched); stale obstacles start no stop (the stale-input rule)."""
    assert PilotConfig().obstacle_release_s == 1.0
    p = flying(PilotConfig(obstacle_stop_m=1.5, obstacle_resume_m=2.0, obstacle_stop_latch=False))
    assert p.step(0.1, S(0.1), trail(0.1), obstacles=Obstacles(0.1, 1.4)).source == "hover"
    sp = p.step(0.15, S(0.15), trail(0.15), obstacles=Obstacles(0.15, math.inf))  # the points gone for a frame
    assert sp.source == "hover" and sp.reason == "obstacle at 1.40 m (held: clear for 0.0 s)"
    assert p.step(0.5, S(0.5), trail(0.5), obstacles=Obstacles(0.5, 1.7)).source == "hover"  # back: timer reset
    assert p.step(1.0, S(1.0), trail(1.0), obstacles=Obstacles(1.0, 2.5)).source == "hover"
    assert p.step(1.9, S(1.9), trail(1.9), obstacles=Obstacles(1.9, 2.5)).source == "hover"  # clear 0.9 s
    assert p.step(2.05, S(2.05), trail(2.05), obstacles=Obstacles(2.05, 2.5)).source == "trail"  # clear 1.05 s
    p = flying(PilotConfig(obstacle_stop_m=1.5, obstacle_stop_latch=False))
    assert p.step(1.2, S(1.2), trail(1.2), obstacles=Obstacles(0.1, 1.4)).source == "trail"  # 1.1 s old: stale
    with pytest.raises(ValueError, match="obstacle_release_s"):
        PilotConfig(obstacle_release_s=-1.0)


def test_an_obstacle_stop_latches_until_a():
    """A hovering monocular odometry cannot tell whether the obstacle is still there: by default the stop holds
    whatever the corridor reads next (clear, unknown) until A is pressed; the sticks fly the drone meanwhile."""
    assert PilotConfig().obstacle_stop_latch
    p = flying(PilotConfig(obstacle_stop_m=1.5))
    assert p.step(0.1, S(0.1), trail(0.1), obstacles=Obstacles(0.1, 1.4)).source == "hover"
    for t in (1.0, 3.0, 30.0):
        sp = p.step(t, S(t), trail(t), obstacles=Obstacles(t, math.inf) if t < 5 else None)
        assert sp.source == "hover" and sp.reason == "obstacle at 1.40 m (latched: A goes on)"
    assert p.step(30.05, S(30.05), trail(30.05), teleop=TeleopCommand(30.05, linear=0.5)).source == "teleop"
    assert p.step(30.1, S(30.1), trail(30.1)).source == "hover"
    assert p.step(30.15, S(30.15), trail(30.15), teleop=TeleopCommand(30.15, enable_dnn=True)).source == "trail"
    assert p.step(30.2, S(30.2), trail(30.2), obstacles=Obstacles(30.2, 2.5)).source == "trail"


def test_an_unlatched_obstacle_stop_holds_while_the_corridor_is_unknown():
    """Stale obstacles keep an unlatched stop that holds (unknown is not clear), never start one; the stop ends once
    the corridor reads clear for the release time."""
    p = flying(PilotConfig(obstacle_stop_m=1.5, obstacle_resume_m=2.0, obstacle_release_s=1.0,
                           obstacle_stop_latch=False))
    assert p.step(0.1, S(0.1), trail(0.1), obstacles=Obstacles(0.1, 1.4)).source == "hover"
    for t in (1.2, 5.0, 30.0):  # the odometry lost: nothing new, the last message ever older
        sp = p.step(t, S(t), trail(t))
        assert sp.source == "hover" and sp.reason == "obstacle at 1.40 m (held: the corridor is unknown)"
    assert p.step(30.1, S(30.1), trail(30.1), obstacles=Obstacles(30.1, math.inf)).source == "hover"
    assert p.step(31.2, S(31.2), trail(31.2), obstacles=Obstacles(31.2, math.inf)).source == "trail"  # clear 1.1 s
    assert p.step(33.0, S(33.0), trail(33.0)).source == "trail"  # stale: starts no stop


def test_obstacle_stop_with_hysteresis():
    p = flying(PilotConfig(obstacle_stop_m=1.5, obstacle_resume_m=2.0, obstacle_release_s=0.0,
                           obstacle_stop_latch=False))
    assert p.step(0.1, S(0.1), trail(0.1), obstacles=Obstacles(0.1, 1.6)).source == "trail"
    sp = p.step(0.15, S(0.15), trail(0.15), obstacles=Obstacles(0.15, 1.4))
    assert sp.source == "hover" and sp.reason == "obstacle at 1.40 m" and p.mode == HOVER
    assert p.step(0.2, S(0.2), trail(0.2), obstacles=Obstacles(0.2, 1.8)).source == "hover"
    assert p.step(0.25, S(0.25), trail(0.25), obstacles=Obstacles(0.25, 2.1)).source == "trail"
    assert p.step(0.3, S(0.3), trail(0.3), obstacles=Obstacles(0.3, math.inf)).source == "trail"


def test_b_disables_a_enables():
    p = flying()
    sp = p.step(0.1, S(0.1), trail(0.1), teleop=TeleopCommand(0.1, disable_dnn=True))
    assert sp.source == "hover" and sp.reason == "network off" and not p.dnn_enabled
    sp = p.step(0.15, S(0.15), trail(0.15), teleop=TeleopCommand(0.15, linear=0.5))  # sticks still work
    assert sp.source == "teleop"
    sp = p.step(0.2, S(0.2), trail(0.2), teleop=TeleopCommand(0.2, enable_dnn=True))
    assert sp.source == "trail"


def test_debug_buttons_turn_by_beta1():
    p = flying()
    sp = p.step(0.1, S(0.1), trail(0.1), teleop=TeleopCommand(0.1, debug_left=True))
    assert sp.source == "teleop" and sp.yaw == pytest.approx(math.radians(10.0))
    assert sp.position[:2] == pytest.approx([1.9696, 0.3473], abs=1e-4)
    sp = p.step(0.15, S(0.15), trail(0.15), teleop=TeleopCommand(0.15, debug_right=True))
    assert sp.yaw == pytest.approx(math.radians(-10.0))


def test_altitude_and_yaw_sticks():
    p = flying()
    p.step(0.1, S(0.1), trail(0.1), teleop=TeleopCommand(0.1, altitude=1.0))
    assert p.altitude == pytest.approx(1.53)
    before = p.step(0.15, S(0.15, pos=(1, 1, 1.5)), teleop=TeleopCommand(0.15, linear=-0.5)).position
    sp = p.step(0.2, S(0.2, pos=(1.2, 1, 1.5), yaw=0.2), teleop=TeleopCommand(0.2, yaw=1.0))
    assert sp.yaw == pytest.approx(0.2 + math.asin(0.3), abs=1e-9)  # +17.46 deg from the current heading
    assert sp.position == pytest.approx(before)  # position unchanged


def test_backwards_stick_keeps_orientation():
    p = flying(yaw=0.3)
    sp = p.step(0.1, S(0.1, yaw=0.3), teleop=TeleopCommand(0.1, linear=-1.0))
    assert sp.yaw == pytest.approx(0.3)
    assert sp.position[0] < 0


def test_leaving_offboard_mirrors_pose_and_resumes():
    p = flying()
    sp = p.step(0.1, S(0.1, pos=(5, 5, 3), mode="POSCTL"), trail(0.1))
    assert sp.source == "mirror" and sp.position == pytest.approx([5, 5, 3]) and "POSCTL" in sp.reason
    sp = p.step(0.15, S(0.15, pos=(5, 5, 3)), trail(0.15))
    assert sp.source == "trail"


def test_land():
    p = flying()
    p.land()
    sp = p.step(0.1, S(0.1, pos=(2, 3, 1.5)), trail(0.1))
    assert p.mode == LAND and p.request == "land" and sp.source == "land"
    assert sp.position[:2] == pytest.approx([2, 3]) and sp.position[2] < 1.5
    p.step(0.2, S(0.2, pos=(2.1, 3, 0.05), landed=True))
    assert p.mode == LANDED and p.request is None


def test_ai_score():
    p = flying()
    for i in range(3):
        p.step(0.1 + i * 0.05, S(0.1 + i * 0.05), trail(0.1 + i * 0.05))
    p.step(0.3, S(0.3), trail(0.3), teleop=TeleopCommand(0.3, linear=1.0))
    assert p.ai_score == pytest.approx(0.75)


def test_no_reclaim_after_a_link_loss_by_default():
    """PX4's failsafe owns the vehicle after a link loss: the pilot only mirrors it."""
    p = flying()
    p.step(0.1, S(0.1), trail(0.1))
    p.step(0.15, S(0.15, connected=False), trail(0.15))
    assert p.fault == "vehicle link lost"
    for i in range(40):  # two seconds of the failsafe's hold after the link came back
        t = 1.5 + 0.05 * i
        sp = p.step(t, S(t, pos=(1, 0, 1.5), mode="AUTO.LOITER"), trail(t))
        assert p.request is None and sp.source == "mirror" and sp.position == pytest.approx([1, 0, 1.5])


def test_reclaims_offboard_only_after_a_link_loss():
    p = flying(PilotConfig(reclaim_offboard_after_link_loss=True))
    p.step(0.1, S(0.1), trail(0.1))
    sp = p.step(0.15, S(0.15, connected=False), trail(0.15))
    assert p.fault == "vehicle link lost" and sp.source == "hover"
    p.step(1.5, S(1.5, pos=(1, 0, 1.5), mode="AUTO.LOITER"), trail(1.5))  # PX4's failsafe held position
    assert p.request == "offboard"
    p.step(1.55, S(1.55, pos=(1, 0, 1.5), mode="POSCTL"), trail(1.55))  # the operator took over: leave it
    assert p.request is None
    assert p.step(1.6, S(1.6, pos=(1, 0, 1.5)), trail(1.6)).source == "trail"
    p.step(1.65, S(1.65, pos=(1, 0, 1.5), mode="AUTO.LOITER"), trail(1.65))  # a switch without a link loss
    assert p.request is None


def test_takeoff_interrupted_by_a_mode_switch_mirrors_then_resumes():
    p = Pilot(PilotConfig(offboard_warmup_s=0.0))
    p.start()
    p.step(0.0, S(0.0, pos=(0, 0, 0), mode="OFFBOARD", armed=True))
    assert p.mode == TAKEOFF
    sp = p.step(0.05, S(0.05, pos=(0, 0, 0.5), mode="AUTO.LOITER"))
    assert p.mode == TAKEOFF and sp.source == "mirror" and sp.position == pytest.approx([0, 0, 0.5])
    sp = p.step(0.1, S(0.1, pos=(0, 0, 0.6)))
    assert sp.source == "takeoff" and sp.position == pytest.approx([0, 0, 1.5])  # the original target


def test_land_during_takeoff_and_fly_again():
    p = Pilot(PilotConfig(offboard_warmup_s=0.0))
    p.start()
    p.step(0.0, S(0.0, pos=(0, 0, 0), mode="OFFBOARD", armed=True))
    p.land()
    assert p.mode == LAND
    p.step(0.1, S(0.1, pos=(0, 0, 0.0), landed=True, armed=False))
    assert p.mode == LANDED
    p.start()
    assert p.mode == ARMING
    p.step(0.2, S(0.2, pos=(0, 0, 0), mode="OFFBOARD", armed=False, landed=True))
    assert p.request == "arm"


def test_land_and_start_ignored_when_they_make_no_sense():
    p = Pilot()
    p.land()  # not flying
    assert p.mode == IDLE
    p.start()
    p.start()  # twice is once
    assert p.mode == ARMING


def test_landed_and_disarmed_by_someone_else_ends_the_flight():
    p = flying()
    p.step(0.1, S(0.1, pos=(1, 0, 0.8), mode="AUTO.LAND"))
    assert p.mode == NAVIGATE  # still in the air: mirror and wait
    sp = p.step(0.2, S(0.2, pos=(1, 0, 0.0), mode="AUTO.LAND", armed=False, landed=True))
    assert p.mode == LANDED and "landed and disarmed in AUTO.LAND" in sp.reason


def test_malformed_trail_estimate_is_ignored():
    p = flying()
    p.step(0.05, S(0.05), trail(0.05, STRAIGHT))
    sp = p.step(0.1, S(0.1), TrailEstimate(0.1, (0.1, 0.9), (0.0, 1.0, 0.0)))
    assert p.fault.startswith("malformed trail estimate") and sp.source == "hover"


def H(t, rows, H=360):
    """redtail rows [cls, prob, x, y, w, h] on a 640x360 frame (VOC: 11 = dog, 14 = person)."""
    names = {11: "dog", 14: "person"}
    return Detections(t, tuple(Detection(c, names[c], p, x, y, w, h) for c, p, x, y, w, h in rows), 640, H)


@pytest.mark.parametrize("row,stops", [
    ([14, 0.6, 10, 10, 30, 95], True),  # 95/180 = 0.53 > 0.5
    ([14, 0.6, 10, 10, 30, 90], False),  # 0.5 is not > 0.5
    ([14, 0.4, 10, 10, 30, 200], False),  # probability below obj_det_limit 0.5
    ([11, 0.9, 10, 10, 30, 300], False),  # not a person
])
def test_object_stop_as_redtail(row, stops):
    """Spec section 10 'object stop (obj_det_limit = 0.5, 640x360 camera)' with redtail's person-only rule (any
    box, wherever it stands: the spec's rows sit at the frame's left edge)."""
    p = flying(PilotConfig(object_stop_classes=("person",), object_stop_min_prob=0.5, object_stop_lateral_m=None))
    sp = p.step(0.1, S(0.1, pos=(0.7, 0.2, 1.6)), trail(0.1), H(0.1, [row]))
    assert (sp.source == "hover") == stops
    if stops:  # DNN off; the goto is the current x, y at the held altitude
        assert not p.dnn_enabled and sp.position == pytest.approx([0.7, 0.2, 1.5])


def test_object_stop_on_the_yolo_test_image_reports_the_first_person():
    # redtail's YOLO on yolo_2_obj.png (665x374), obj_det_limit 0.2: both people qualify, the first row is reported
    p = flying(PilotConfig(object_stop_min_prob=0.2))
    det = H(0.1, [[14, 0.290, 184, 128, 72, 158], [14, 0.660, 529, 84, 105, 239]], H=374)
    sp = p.step(0.1, S(0.1), trail(0.1), det)
    assert sp.source == "hover" and sp.reason == f"person ahead (box {158 / 374:.2f} of frame height)"


# ---------------------------------------------------------------- no new estimate (redtail 5.5 step 4c)

def test_without_a_new_estimate_the_setpoint_stays_and_nothing_is_counted():
    p = flying()
    first = p.step(0.1, S(0.1), trail(0.1))
    assert first.source == "trail" and p.has_command and p.counters["dnn_commands"] == 1
    command = p.command
    for i in range(1, 6):  # 0.25 s on the same estimate while the vehicle moves on
        t = 0.1 + 0.05 * i
        sp = p.step(t, S(t, pos=(0.3 * i, 0.0, 1.5)), trail(0.1))
        assert sp.position == pytest.approx(first.position) and sp.yaw == pytest.approx(first.yaw)
        assert sp.source == "trail" and sp.reason == "no new estimate" and p.mode == NAVIGATE
        assert not p.has_command and p.command == command  # the last command stays in force
        assert p.fault is None
    assert p.counters["dnn_commands"] == 1
    sp = p.step(0.45, S(0.45, pos=(1.5, 0.0, 1.5)), trail(0.42))  # a new estimate: re-planned from here
    assert sp.position[0] == pytest.approx(1.5 + first.position[0], abs=1e-6) and p.has_command
    assert p.counters["dnn_commands"] == 2
    sp = p.step(1.0, S(1.0, pos=(2.0, 0.0, 1.5)))  # the stale rule still hovers
    assert p.fault == "no trail estimate for 0.58 s" and sp.source == "hover" and p.mode == HOVER
    assert p.command == (0.0, 0.0) and not p.has_command


def test_ai_score_counts_estimates_not_steps():
    p = flying()
    for i in range(20):  # 1 s at 20 Hz, an estimate every other step (10 Hz inference)
        t = 0.1 + 0.05 * i
        p.step(t, S(t), trail(0.1 + 0.1 * (i // 2)))
    p.step(1.1, S(1.1), trail(1.1), teleop=TeleopCommand(1.1, linear=1.0))
    assert p.counters["dnn_commands"] == 10 and p.counters["joy_commands"] == 1
    assert p.ai_score == pytest.approx(10 / 11)


def test_replan_option_carries_the_carrot_on_the_last_turn_angle():
    p = flying(PilotConfig(replan_without_new_estimate=True))
    first = p.step(0.1, S(0.1), trail(0.1))
    sp = p.step(0.15, S(0.15, pos=(0.5, 0.2, 1.5)), trail(0.1))
    offset = np.asarray(first.position) - np.array([0.0, 0.0, 1.5])
    assert sp.position == pytest.approx(np.array([0.5, 0.2, 1.5]) + offset)  # 2 m ahead of the new position
    assert sp.source == "trail" and sp.reason == "re-planned on the last estimate" and p.has_command
    assert p.counters["dnn_commands"] == 1  # still one command per estimate


def test_a_stop_without_a_new_estimate_still_stops():
    p = flying(PilotConfig(obstacle_release_s=0.0, obstacle_stop_latch=False))
    p.step(0.1, S(0.1), trail(0.1))
    sp = p.step(0.15, S(0.15, pos=(0.3, 0, 1.5)), trail(0.1), obstacles=Obstacles(0.15, 1.0))
    assert sp.source == "hover" and sp.position == pytest.approx([0.3, 0, 1.5]) and p.command == (0.0, 0.0)
    sp = p.step(0.2, S(0.2, pos=(0.35, 0, 1.5)), trail(0.1), obstacles=Obstacles(0.2, 3.0))
    assert sp.source == "hover" and sp.position == pytest.approx([0.3, 0, 1.5])  # resumes on a new estimate
    assert p.step(0.25, S(0.25, pos=(0.35, 0, 1.5)), trail(0.25)).source == "trail"


def test_an_estimate_that_cannot_be_normalised_keeps_the_vehicle_hovering():
    p = flying()
    p.step(0.1, S(0.1), trail(0.1))
    zero = TrailEstimate.from_raw(0.15, [0, 0, 0, 0, 1, 0])
    for t in (0.15, 0.2, 0.25):
        sp = p.step(t, S(t, pos=(0.3, 0, 1.5)), zero)
        assert sp.source == "hover" and p.fault == "trail estimate cannot be normalised"
        assert sp.position == pytest.approx([0.3, 0, 1.5])
    assert p.step(0.3, S(0.3), trail(0.3)).source == "trail"


def test_the_network_starts_off_when_configured_and_a_during_the_climb_switches_it_on():
    p = Pilot(PilotConfig(dnn_enabled_at_start=False, offboard_warmup_s=0.0))
    p.start()
    p.step(0.0, S(0.0, pos=(0, 0, 0), mode="OFFBOARD", armed=True))
    assert p.mode == TAKEOFF and not p.dnn_enabled
    p.step(0.05, S(0.05, pos=(0, 0, 1.5)))
    sp = p.step(0.1, S(0.1, pos=(0, 0, 1.5)), trail(0.1))
    assert sp.source == "hover" and sp.reason == "network off" and p.counters["dnn_commands"] == 0
    q = Pilot(PilotConfig(dnn_enabled_at_start=False, offboard_warmup_s=0.0))
    q.start()
    q.step(0.0, S(0.0, pos=(0, 0, 0), mode="OFFBOARD", armed=True))
    q.step(0.05, S(0.05, pos=(0, 0, 0.7)), teleop=TeleopCommand(0.05, enable_dnn=True))  # A while climbing
    assert q.mode == TAKEOFF and q.dnn_enabled
    q.step(0.1, S(0.1, pos=(0, 0, 1.5)))
    assert q.step(0.15, S(0.15, pos=(0, 0, 1.5)), trail(0.15)).source == "trail"
