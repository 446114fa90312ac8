"""The quadrotor: hover, a position step (settling time), yaw, collisions, landing, noisy odometry."""

import math

import numpy as np
import pytest

from trailnav.sim.quadrotor import QuadrotorConfig, QuadrotorSim
from trailnav.sim.world import WorldConfig, generate_world

# Stated settling time (5% band, 0.25 m) of a 5 m step with PX4's default gains (MPC_XY_P = 0.95) and
# MPC_XY_VEL_MAX = 2.5 m/s; measured 4.2 s.
SETTLE_S = 5.0


def _tilt(q):
    w, x, y, z = q
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))


def test_hover_is_stable():
    sim = QuadrotorSim(None, seed=1)
    sim.reset(np.zeros(3))
    assert sim.landed
    sim.arm()
    sim.set_setpoint(np.array([0, 0, 1.5]), 0.0)
    sim.step(4.0)
    zs, tilts = [], []
    for _ in range(30):
        sim.step(0.1)
        s = sim.true_state()
        zs.append(s.position[2])
        tilts.append(_tilt(s.attitude))
        assert np.linalg.norm(s.position[:2]) < 0.05
    assert abs(np.mean(zs) - 1.5) < 0.05 and np.ptp(zs) < 0.03
    assert max(tilts) < 1.0 and not sim.landed and not sim.collisions


def test_position_step_settles_within_stated_time():
    sim = QuadrotorSim(None, seed=2)
    sim.reset(np.array([0, 0, 1.5]))
    sim.arm()
    sim.set_setpoint(np.array([0, 0, 1.5]), 0.0)
    sim.step(2.0)
    target = np.array([5.0, 0.0, 1.5])
    sim.set_setpoint(target, 0.0)
    t0 = sim.t
    errs, speeds, xs_pos = [], [], []
    while sim.t - t0 < 8.0:
        sim.step(0.05)
        s = sim.true_state()
        xs_pos.append(s.position[0])
        errs.append((sim.t - t0, np.linalg.norm(s.position - target)))
        speeds.append(np.linalg.norm(s.velocity[:2]))
    outside = [t for t, e in errs if e > 0.25]
    assert outside and max(outside) < SETTLE_S
    assert min(e for t, e in errs if t > 1.0) < 0.05  # it gets there
    assert max(speeds) <= QuadrotorConfig().controller.vel_max_xy * 1.15  # MPC_XY_VEL_MAX-like limit
    assert max(xs_pos) < 5.0 + 0.5  # overshoot under 10 %


def test_yaw_setpoint_is_tracked():
    sim = QuadrotorSim(None)
    sim.reset(np.array([0, 0, 1.0]))
    sim.arm()
    sim.set_setpoint(np.array([0, 0, 1.0]), 1.2)
    sim.step(4.0)
    assert sim.true_state().yaw == pytest.approx(1.2, abs=0.05)


def test_collision_with_a_tree_is_reported():
    w = generate_world(3, WorldConfig.preset("tiny", undergrowth_density=0.0))
    tree = min(w.objects_of("tree"), key=lambda o: o.radius * -1)
    start = tree.position + np.array([-4.0, 0.0, 0.0])
    sim = QuadrotorSim(w, seed=0)
    sim.reset(start + [0, 0, 0.1], 0.0)
    sim.arm()
    sim.set_setpoint(start + [0, 0, 1.5], 0.0)
    sim.step(3.0)
    sim.set_setpoint(tree.position + np.array([4.0, 0.0, 1.5]), 0.0)  # straight through the trunk
    sim.step(6.0)
    assert sim.collisions, "flying through a trunk must be reported"
    ev = sim.collisions[0]
    assert ev.cls == "tree" and ev.what == tree.name and ev.t > 3.0


def test_disarm_lands_and_odometry_is_noisy_but_close():
    sim = QuadrotorSim(None, seed=4)
    sim.reset(np.zeros(3))
    sim.arm()
    sim.set_setpoint(np.array([0, 0, 1.0]), 0.0)
    sim.step(3.0)
    odo, true = sim.odometry(), sim.true_state()
    assert 0 < np.linalg.norm(odo.velocity - true.velocity) < 0.3
    assert np.linalg.norm(odo.position - true.position) < 0.3
    sim.set_setpoint(np.array([0, 0, 0.0]), 0.0)
    sim.step(3.0)
    sim.disarm()
    sim.step(1.0)
    assert sim.landed and not sim.collisions


def test_render_camera_returns_frame_with_intrinsics_and_pose():
    from trailnav.sim.camera import CameraConfig

    sim = QuadrotorSim(None, camera=CameraConfig(width=64, height=36))
    sim.reset(np.array([0, 0, 1.0]), 0.5)
    f = sim.render_camera()
    assert f.image.shape == (36, 64, 3) and f.encoding == "rgb8"
    assert f.K[0, 2] == 32 and f.K[1, 2] == 18
    assert np.linalg.norm(f.pose[0] - sim.true_state().position) < 0.2
    frame, depth = sim.render_rgbd()
    assert depth.depth.shape == (36, 64) and np.isfinite(depth.depth[-1]).all()
    # Bottom row looks at the ground ~1 m below: depth a few metres, never less than the height.
    assert 0.9 < float(np.min(depth.depth[-1])) < 10.0


def test_physics_ground_matches_the_terrain():
    """The collision height field lies where the rendered terrain is (rays from above hit the terrain)."""
    import mujoco

    w = generate_world(9, WorldConfig.preset("tiny", hill_amplitude_m=4.0, tree_density=0.0, undergrowth_density=0.0,
                                             rock_density=0.0, branch_density=0.0))
    sim = QuadrotorSim(w)
    mujoco.mj_forward(sim.model, sim.data)
    rng = np.random.default_rng(0)
    geomid = np.zeros(1, np.int32)
    for s in rng.uniform(0, w.trail.length, 10):
        p, _ = w.trail.pose_at(s)
        x, y = p[0] + rng.uniform(-3, 3), p[1] + rng.uniform(-3, 3)
        dist = mujoco.mj_ray(sim.model, sim.data, np.array([x, y, 50.0]), np.array([0, 0, -1.0]), None, 1, -1, geomid)
        assert dist > 0
        assert 50.0 - dist == pytest.approx(w.terrain.height_at(x, y), abs=0.08)
    ground = w.terrain.height_at(*w.trail.points[0][:2])
    sim.reset(w.trail.points[0], 0.0)
    sim.step(1.0)  # resting on the ground, not falling through or hovering above it
    assert sim.true_state().position[2] == pytest.approx(ground, abs=0.15) and sim.landed


def test_wind_gusts_push_but_the_controller_holds():
    calm = QuadrotorSim(None, seed=5)
    gusty = QuadrotorSim(None, QuadrotorConfig(wind_mean_mps=(2.0, 0.0, 0.0), wind_gust_mps=1.5), seed=5)
    devs = []
    for sim in (calm, gusty):
        sim.reset(np.array([0, 0, 1.5]))
        sim.arm()
        sim.set_setpoint(np.array([0, 0, 1.5]), 0.0)
        sim.step(3.0)
        d = []
        for _ in range(40):
            sim.step(0.1)
            d.append(np.linalg.norm(sim.true_state().position - [0, 0, 1.5]))
        devs.append(max(d))
    assert devs[1] > 2 * devs[0] + 0.01  # the gusts do something
    assert devs[1] < 0.6 and not gusty.collisions


def test_fixed_dt_steps_keep_simulated_time_exact():
    sim = QuadrotorSim(None, seed=0)
    for _ in range(300):  # 10 s at 30 Hz: 33.3 ms is not a whole number of 2 ms physics steps
        sim.step(1 / 30)
    assert sim.t == pytest.approx(10.0, abs=sim.cfg.timestep_s)
