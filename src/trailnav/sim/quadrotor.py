"""A MuJoCo quadrotor of the paper's class (3DR Iris+: about 1.4 kg, 550 mm motor-to-motor) with a PX4-like
cascaded controller, noisy odometry, optional wind gusts, a 30 Hz camera and collision reporting.

Physics runs at 500 Hz; the rate and attitude loops run every physics step, the position/velocity loop at
50 Hz (as PX4's mc_pos_control). Rotors are MuJoCo motor actuators on sites at the arm tips with a
first-order motor lag; each makes thrust along body z and a drag (yaw) torque ``km * thrust``.

The physics model holds only what the vehicle can touch (ground, tree trunks, rocks, obstacles, people,
animals, vehicles); rendering uses ``trailnav.sim.render`` with the full visual scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..control.frames import rotate_z
from ..errors import BadInputError
from ..messages import CameraFrame, DepthFrame, VehicleState
from .camera import CameraConfig, body_camera_rotation
from .controller import CascadedController, ControllerConfig, quat_mul, quat_to_rot, rot_to_quat
from .world import World

GROUND_NAME = "ground"


@dataclass
class QuadrotorConfig:
    mass_kg: float = 1.4  # Iris+ with a small companion computer and camera
    arm_m: float = 0.275  # centre to motor (550 mm diagonal)
    inertia: tuple[float, float, float] = (0.029, 0.029, 0.055)
    thrust_max_n: float = 8.5  # per motor (thrust/weight ~2.5)
    drag_torque_m: float = 0.016  # km: yaw torque per newton of thrust
    motor_tau_s: float = 0.03
    linear_drag: float = 0.25  # N per m/s of airspeed
    timestep_s: float = 0.002
    position_loop_hz: float = 50.0
    camera_rate_hz: float = 30.0
    camera_offset_m: tuple[float, float, float] = (0.12, 0.0, -0.04)  # FLU, camera under the nose
    # Noise of the odometry (PX4FLOW + EKF role).
    vel_noise_mps: float = 0.04
    pos_drift_mps: float = 0.02  # horizontal random-walk rate of the position estimate
    height_noise_m: float = 0.02
    att_noise_rad: float = 0.005
    yaw_drift_rad_per_s: float = 0.002
    wind_mean_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_gust_mps: float = 0.0  # std of the gust process (0 = calm)
    wind_tau_s: float = 2.0
    controller: ControllerConfig = field(default_factory=ControllerConfig)


@dataclass(frozen=True)
class CollisionEvent:
    t: float
    what: str  # object name (e.g. "conifer12", "low_branch3", "ground")
    cls: str  # object class (tree, rock, obstacle, person, ..., ground)
    position: np.ndarray
    speed: float


def _rotor_layout(arm: float):
    """PX4 quad-X order: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW (FLU)."""
    d = arm / math.sqrt(2)
    pos = [(d, -d), (-d, d), (d, d), (-d, -d)]
    spin = [1, 1, -1, -1]  # +1 = CCW seen from above: reaction torque on the body is clockwise (-z)
    return pos, spin


def build_physics_spec(world: World | None, cfg: QuadrotorConfig) -> tuple[mujoco.MjSpec, dict]:
    spec = mujoco.MjSpec()
    spec.option.timestep = cfg.timestep_s
    spec.option.gravity = [0, 0, -9.81]
    wb = spec.worldbody
    geom_info: dict[str, tuple[str, str]] = {}
    if world is None:
        g = wb.add_geom(name=GROUND_NAME, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[500, 500, 1])
        geom_info[GROUND_NAME] = (GROUND_NAME, "ground")
    else:
        lo, hi = world.bounds
        res = 1.0
        nx, ny = int(math.ceil((hi[0] - lo[0]) / res)) + 1, int(math.ceil((hi[1] - lo[1]) / res)) + 1
        xs, ys = np.linspace(lo[0], hi[0], nx), np.linspace(lo[1], hi[1], ny)
        X, Y = np.meshgrid(xs, ys)
        Z = world.terrain.height(X, Y)
        # MuJoCo rescales height-field data to [0, 1]; give it exactly that range so that
        # elevation = geom z + data * size_z reproduces the terrain.
        zmin, zmax = float(Z.min()), float(Z.max())
        if zmax - zmin < 1e-4:
            zmax = zmin + 1e-4
            Z = Z.copy()
            Z.flat[0] = zmax
        hf = spec.add_hfield(name="terrain", nrow=ny, ncol=nx,
                             size=[(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, zmax - zmin, 1.0])
        hf.userdata = ((Z - zmin) / (zmax - zmin)).ravel().tolist()
        wb.add_geom(name=GROUND_NAME, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain",
                    pos=[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, zmin])
        geom_info[GROUND_NAME] = (GROUND_NAME, "ground")
        kinds = {"cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
                 "box": mujoco.mjtGeom.mjGEOM_BOX, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
                 "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID}
        for obj in world.objects:
            if not obj.collide:
                continue
            prims = obj.prims[:1] if obj.cls == "tree" else obj.prims  # trunks only: crowns are above flight height
            for k, p in enumerate(prims):
                if p.kind not in kinds:
                    continue
                name = f"{obj.name}_{k}"
                wb.add_geom(name=name, type=kinds[p.kind], pos=p.pos, quat=p.quat, size=p.size)
                geom_info[name] = (obj.name, obj.cls)
    body = wb.add_body(name="quad", pos=[0, 0, 0.2])
    body.add_freejoint(name="root")
    ix, iy, iz = cfg.inertia
    body.add_geom(name="quad_core", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.09, 0.06, 0.04], mass=cfg.mass_kg * 0.7,
                  rgba=[0.15, 0.15, 0.15, 1])
    pos, spin = _rotor_layout(cfg.arm_m)
    for i, ((x, y), s) in enumerate(zip(pos, spin)):
        body.add_geom(name=f"quad_rotor{i + 1}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[x, y, 0.03],
                      size=[0.12, 0.01, 0], mass=cfg.mass_kg * 0.075, rgba=[0.8, 0.8, 0.8, 0.6])
        body.add_site(name=f"rotor{i + 1}", pos=[x, y, 0.03])
    # Explicit inertia so the vehicle has the Iris-like tensor whatever the geoms say.
    body.explicitinertial = True
    body.mass = cfg.mass_kg
    body.inertia = [ix, iy, iz]
    for i, s in enumerate(spin):
        act = spec.add_actuator(name=f"motor{i + 1}", target=f"rotor{i + 1}",
                                trntype=mujoco.mjtTrn.mjTRN_SITE)
        act.gear = [0, 0, 1, 0, 0, -s * cfg.drag_torque_m]
        act.ctrllimited = True
        act.ctrlrange = [0, cfg.thrust_max_n]
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
        act.dynprm[0] = cfg.motor_tau_s
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_NONE
        act.gainprm[0] = 1.0
    return spec, geom_info


class QuadrotorSim:
    """See the module docstring. API per interfaces.md; positions/velocities ENU, attitude wxyz (FLU->ENU)."""

    def __init__(self, world: World | None = None, config: QuadrotorConfig | None = None, seed: int = 0,
                 camera: CameraConfig | None = None):
        self.world = world
        self.cfg = config or QuadrotorConfig()
        self.camera_config = (camera or CameraConfig()).validate()
        spec, self._geom_info = build_physics_spec(world, self.cfg)
        try:
            self.model = spec.compile()
        except Exception as e:  # mujoco raises ValueError with the compiler message
            raise BadInputError(f"cannot build the quadrotor physics model: {e}") from None
        self.data = mujoco.MjData(self.model)
        self._quad_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "quad")
        self._ground_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, GROUND_NAME)
        self._geom_names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(self.model.ngeom)]
        pos, spin = _rotor_layout(self.cfg.arm_m)
        mixer = np.array([[1, 1, 1, 1], [p[1] for p in pos], [-p[0] for p in pos],
                          [-s * self.cfg.drag_torque_m for s in spin]], dtype=float)
        self.controller = CascadedController(self.cfg.controller, self.cfg.mass_kg, np.array(self.cfg.inertia),
                                             mixer, self.cfg.thrust_max_n)
        self._renderer = None
        self.seed = int(seed)
        self.reset(np.array([0.0, 0.0, 0.0]) if world is None else world.trail.points[0].copy(), 0.0
                   if world is None else float(world.trail.yaw[0]))

    # ------------------------------------------------------------------ lifecycle
    def reset(self, position, yaw: float = 0.0):
        p = np.asarray(position, dtype=float).reshape(3)
        ground = self.ground_height(p[0], p[1])
        p[2] = max(p[2], ground + 0.06)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:3] = p
        self.data.qpos[3:7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
        mujoco.mj_forward(self.model, self.data)
        self.rng = np.random.default_rng(self.seed)
        self.controller.reset()
        self._armed = False
        self._sp_pos = p.copy()
        self._sp_yaw = float(yaw)
        self._vel_ff = None
        self._steps = 0
        self._dt_carry = 0.0
        self._pos_every = max(1, int(round(1.0 / (self.cfg.position_loop_hz * self.cfg.timestep_s))))
        self._odo_pos_err = np.zeros(3)
        self._odo_yaw_err = 0.0
        self._odo_t = 0.0
        self._wind = np.array(self.cfg.wind_mean_mps, dtype=float)
        self._touching: set[int] = set()
        self.collisions: list[CollisionEvent] = []
        self._last_frame_t = -1e9
        self._frame_seq = 0
        self._landed = True

    def arm(self):
        if not self._armed:
            self._armed = True
            self.controller.reset()

    def disarm(self):
        self._armed = False
        self.data.ctrl[:] = 0.0

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def t(self) -> float:
        return float(self.data.time)

    @property
    def landed(self) -> bool:
        return self._landed

    def set_setpoint(self, position, yaw: float, velocity_ff=None):
        p = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)) or not math.isfinite(yaw):
            raise BadInputError("setpoint must be finite")
        self._sp_pos, self._sp_yaw = p, float(yaw)
        self._vel_ff = None if velocity_ff is None else np.asarray(velocity_ff, dtype=float).reshape(3)

    @property
    def setpoint(self) -> tuple[np.ndarray, float]:
        return self._sp_pos.copy(), self._sp_yaw

    def ground_height(self, x: float, y: float) -> float:
        return 0.0 if self.world is None else self.world.terrain.height_at(x, y)

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float):
        """Advance ``dt`` simulated seconds in whole physics steps; the part of a step left over is carried to the
        next call, so fixed-dt callers (a 30 Hz env: 33.3 ms = 16.67 steps of 2 ms) keep simulated time exact."""
        h = self.cfg.timestep_s
        total = self._dt_carry + float(dt)
        n = max(0, int(round(total / h)))
        self._dt_carry = total - n * h
        m, d, c = self.model, self.data, self.controller
        for _ in range(n):
            pos, q = d.qpos[:3], d.qpos[3:7]
            vel, omega = d.qvel[:3], d.qvel[3:6]
            if self._armed:
                if self._steps % self._pos_every == 0:
                    c.update_position(h * self._pos_every, pos.copy(), vel.copy(), self._sp_pos, self._sp_yaw,
                                      self._vel_ff)
                if self._steps % 2 == 0:  # attitude loop at 250 Hz, rate loop at 500 Hz (PX4: 250 Hz / 1 kHz)
                    c.update_attitude(q.copy())
                d.ctrl[:] = c.update_rates(h, omega.copy())
            else:
                d.ctrl[:] = 0.0
            self._apply_wind(h)
            mujoco.mj_step(m, d)
            self._steps += 1
            if d.ncon or self._touching:
                self._check_contacts()
            else:
                self._update_landed(False)

    def _apply_wind(self, h):
        cfg = self.cfg
        if cfg.wind_gust_mps > 0:
            a = h / cfg.wind_tau_s
            mean = np.array(cfg.wind_mean_mps)
            self._wind += -a * (self._wind - mean) + cfg.wind_gust_mps * math.sqrt(2 * a) * self.rng.standard_normal(3) * np.array([1, 1, 0.3])
        air = self._wind - self.data.qvel[:3]
        self.data.xfrc_applied[self._quad_body, :3] = cfg.linear_drag * air

    def _odometry_drift(self):
        """Advance the estimate's random walks to now (one draw per query: the same distribution as per step)."""
        cfg = self.cfg
        dt = self.t - self._odo_t
        if dt <= 0:
            return
        sq = math.sqrt(dt)
        self._odo_pos_err[:2] += cfg.pos_drift_mps * sq * self.rng.standard_normal(2)
        self._odo_yaw_err += cfg.yaw_drift_rad_per_s * sq * self.rng.standard_normal()
        self._odo_t = self.t

    def _check_contacts(self):
        d, m = self.data, self.model
        now: set[int] = set()
        on_ground = False
        for i in range(d.ncon):
            con = d.contact[i]
            b1, b2 = m.geom_bodyid[con.geom1], m.geom_bodyid[con.geom2]
            if (b1 == self._quad_body) == (b2 == self._quad_body):
                continue
            other = con.geom2 if b1 == self._quad_body else con.geom1
            if other == self._ground_geom:
                on_ground = True
            now.add(int(other))
        speed = float(np.linalg.norm(d.qvel[:3]))
        for g in now - self._touching:
            name = self._geom_names[g] or f"geom{g}"
            obj, cls = self._geom_info.get(name, (name, "unknown"))
            if g == self._ground_geom and speed < 1.5:
                continue  # a landing, not a crash
            self.collisions.append(CollisionEvent(self.t, obj, cls, d.qpos[:3].copy(), speed))
        self._touching = now
        self._update_landed(on_ground, speed)

    def _update_landed(self, on_ground: bool, speed: float = 0.0):
        if not on_ground:
            self._landed = False
            return
        thrust = float(np.sum(self.data.ctrl)) if self._armed else 0.0
        self._landed = speed < 0.5 and thrust < 1.05 * self.cfg.mass_kg * 9.81

    # ------------------------------------------------------------------ sensors
    def true_state(self) -> VehicleState:
        d = self.data
        return VehicleState(t=self.t, position=d.qpos[:3].copy(), velocity=d.qvel[:3].copy(),
                            attitude=d.qpos[3:7].copy(), armed=self._armed, mode="OFFBOARD" if self._armed else "MANUAL",
                            landed=self._landed)

    def estimate_error(self) -> tuple[np.ndarray, float]:
        """(position error ENU, yaw error rad) of the odometry as last reported: estimate = truth + error.

        See ``estimate_to_truth`` for what an autopilot flying on this estimate makes of a setpoint."""
        return self._odo_pos_err.copy(), float(self._odo_yaw_err)

    def estimate_to_truth(self, position=None, yaw=None, velocity=None):
        """A setpoint in the odometry's frame -> the truth frame the physics flies in (None stays None).

        An autopilot flies on its estimate (estimate = truth + error): a position ``p`` is reached where the
        estimate reads ``p``, i.e. at truth ``p - error``; a yaw likewise; a velocity in the estimate's local frame
        is turned by the heading error (that frame is rotated with the estimated heading)."""
        err, yaw_err = self._odo_pos_err, self._odo_yaw_err
        pos = None if position is None else np.asarray(position, dtype=float) - err
        yaw = None if yaw is None else float(yaw) - yaw_err
        vel = None if velocity is None else rotate_z(velocity, -yaw_err)
        return pos, yaw, vel

    def odometry(self) -> VehicleState:
        """What PX4FLOW + the EKF would report: drifting horizontal position, noisy velocity and height."""
        self._odometry_drift()
        d, cfg, r = self.data, self.cfg, self.rng
        pos = d.qpos[:3] + self._odo_pos_err
        pos = pos + np.array([0.0, 0.0, cfg.height_noise_m * r.standard_normal()])
        vel = d.qvel[:3] + cfg.vel_noise_mps * r.standard_normal(3)
        dq = np.concatenate([[1.0], 0.5 * cfg.att_noise_rad * r.standard_normal(3)])
        dq[3] += 0.5 * self._odo_yaw_err
        att = quat_mul(dq, d.qpos[3:7])
        att /= np.linalg.norm(att)
        return VehicleState(t=self.t, position=pos, velocity=vel, attitude=att, armed=self._armed,
                            mode="OFFBOARD" if self._armed else "MANUAL", landed=self._landed)

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position ENU, world-from-camera rotation) of the onboard camera now."""
        R = quat_to_rot(self.data.qpos[3:7])
        pos = self.data.qpos[:3] + R @ np.array(self.cfg.camera_offset_m)
        return pos, body_camera_rotation(R, math.radians(self.camera_config.pitch_deg))

    def camera_due(self) -> bool:
        """True when a 30 Hz camera would have produced a new frame since the last render."""
        return self.t - self._last_frame_t >= 1.0 / self.cfg.camera_rate_hz - 1e-9

    def render_camera(self, depth: bool = False) -> CameraFrame:
        from .render import WorldRenderer

        if self._renderer is None:
            self._renderer = WorldRenderer(self.world, self.camera_config)
        pos, R = self.camera_pose()
        out = self._renderer.render(pos, R, depth=depth)
        self._last_frame_t = self.t
        self._frame_seq += 1
        self.last_depth = out.get("depth")
        return CameraFrame(t=self.t, image=out["rgb"], encoding="rgb8", K=self.camera_config.K,
                           pose=(pos, rot_to_quat(R)), seq=self._frame_seq)

    def render_rgbd(self) -> tuple[CameraFrame, DepthFrame]:
        """The onboard camera frame and its metric depth (ground truth for odometry/obstacle modules)."""
        frame = self.render_camera(depth=True)
        depth = DepthFrame(t=frame.t, depth=self.last_depth, K=self.camera_config.K, scale_confident=True,
                           frame_t=frame.t)
        return frame, depth

    def move_object(self, obj, xy) -> None:
        """Move a world object (a person walking, a person stepping off the trail) to the ground at ``xy``: the
        world's description, its collision geoms here and its geoms in the camera's scenes."""
        from .world import shift_object

        delta = shift_object(self.world, obj, xy)
        prefix = f"{obj.name}_"
        for gid, name in enumerate(self._geom_names):
            if name and name.startswith(prefix) and self._geom_info.get(name, ("",))[0] == obj.name:
                self.model.geom_pos[gid] += delta
        if self._renderer is not None:
            self._renderer.shift_object(obj.id, delta)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
