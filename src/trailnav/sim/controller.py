"""A PX4-like cascaded multicopter controller: position P -> velocity PID -> attitude P -> rate PID -> mixer.

The structure and limits follow PX4's mc_pos_control / mc_att_control / mc_rate_control (MPC_XY_P,
MPC_XY_VEL_*_ACC, MPC_XY_VEL_MAX, MPC_TILTMAX_AIR, MC_*_P, MC_*RATE_*). Gains are in physical units (the
rate loop outputs angular acceleration, multiplied by the inertia), tuned for an Iris+-class quad.
All vectors are world ENU / body FLU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class ControllerConfig:
    pos_p_xy: float = 0.95  # MPC_XY_P
    pos_p_z: float = 1.0  # MPC_Z_P
    vel_p_xy: float = 1.8  # MPC_XY_VEL_P_ACC (m/s^2 per m/s)
    vel_i_xy: float = 0.4  # MPC_XY_VEL_I_ACC
    vel_d_xy: float = 0.2  # MPC_XY_VEL_D_ACC
    vel_p_z: float = 4.0  # MPC_Z_VEL_P_ACC
    vel_i_z: float = 2.0  # MPC_Z_VEL_I_ACC
    vel_d_z: float = 0.0
    vel_max_xy: float = 2.5  # MPC_XY_VEL_MAX (PX4 default 12; the paper flew at about 1 m/s)
    vel_max_up: float = 1.5  # MPC_Z_VEL_MAX_UP
    vel_max_down: float = 1.0  # MPC_Z_VEL_MAX_DN
    acc_max_xy: float = 4.0  # MPC_ACC_HOR_MAX
    tilt_max_deg: float = 35.0  # MPC_TILTMAX_AIR
    att_p_rp: float = 6.5  # MC_ROLL_P / MC_PITCH_P
    att_p_yaw: float = 2.8  # MC_YAW_P
    rate_max_rp: float = math.radians(220)
    rate_max_yaw: float = math.radians(120)  # MC_YAWRATE_MAX-like
    rate_p_rp: float = 18.0  # angular acceleration per rad/s of error
    rate_i_rp: float = 10.0
    rate_d_rp: float = 0.25
    rate_p_yaw: float = 8.0
    rate_i_yaw: float = 2.0


def quat_to_rot(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rot_to_quat(R) -> np.ndarray:
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q) * (1 if q[0] >= 0 else -1)


def quat_mul(a, b) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def quat_conj(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


class CascadedController:
    """Turns (position, yaw) setpoints and the vehicle state into four rotor thrusts (N)."""

    def __init__(self, cfg: ControllerConfig, mass: float, inertia: np.ndarray, mixer: np.ndarray,
                 thrust_max: float, gravity: float = 9.81):
        self.cfg, self.mass, self.g = cfg, mass, gravity
        self.J = np.asarray(inertia, dtype=float)
        self.mix_inv = np.linalg.inv(mixer)  # [T, tx, ty, tz] = mixer @ f
        self._mix = [list(map(float, row)) for row in self.mix_inv]
        self._J = tuple(float(v) for v in self.J)
        self.thrust_max = thrust_max
        self.reset()

    def reset(self):
        self.vel_int = np.zeros(3)
        self.rate_int = (0.0, 0.0, 0.0)
        self.prev_vel_err = None
        self.prev_rate = None
        self.att_sp = np.array([1.0, 0, 0, 0])
        self.thrust_sp = self.mass * self.g
        self.rates_sp = np.zeros(3)

    # --- outer loops (run at ~50-100 Hz) ---
    def update_position(self, dt, pos, vel, pos_sp, yaw_sp, vel_ff=None):
        c = self.cfg
        err = pos_sp - pos
        v_sp = np.array([c.pos_p_xy * err[0], c.pos_p_xy * err[1], c.pos_p_z * err[2]])
        if vel_ff is not None:
            v_sp = v_sp + vel_ff
        vxy = math.hypot(v_sp[0], v_sp[1])
        if vxy > c.vel_max_xy:
            v_sp[:2] *= c.vel_max_xy / vxy
        v_sp[2] = min(max(v_sp[2], -c.vel_max_down), c.vel_max_up)
        verr = v_sp - vel
        # Derivative on the measured velocity (no kick when the setpoint jumps), as PX4 does.
        d = np.zeros(3) if self.prev_vel_err is None else -(vel - self.prev_vel_err) / dt
        self.prev_vel_err = vel.copy()
        kp = np.array([c.vel_p_xy, c.vel_p_xy, c.vel_p_z])
        ki = np.array([c.vel_i_xy, c.vel_i_xy, c.vel_i_z])
        kd = np.array([c.vel_d_xy, c.vel_d_xy, c.vel_d_z])
        acc = kp * verr + self.vel_int + kd * d
        axy = math.hypot(acc[0], acc[1])
        saturated = axy > c.acc_max_xy
        if saturated:
            acc[:2] *= c.acc_max_xy / axy
        # Anti-windup (PX4 style): the horizontal integrator only runs while the acceleration is not saturated.
        step = ki * verr * dt
        if saturated:
            step[:2] = 0.0
        self.vel_int = np.clip(self.vel_int + step, -3.0, 3.0)
        f = self.mass * (acc + np.array([0.0, 0.0, self.g]))
        f[2] = max(f[2], 0.1 * self.mass * self.g)
        # Tilt limit.
        tilt_max = math.radians(c.tilt_max_deg)
        fxy = math.hypot(f[0], f[1])
        if fxy > f[2] * math.tan(tilt_max):
            f[:2] *= f[2] * math.tan(tilt_max) / fxy
        z_b = f / np.linalg.norm(f)
        # Desired attitude from body z and yaw (PX4 bodyzToAttitude).
        y_c = np.array([-math.sin(yaw_sp), math.cos(yaw_sp), 0.0])
        x_b = np.cross(y_c, z_b)
        x_b /= np.linalg.norm(x_b)
        y_b = np.cross(z_b, x_b)
        self.att_sp = rot_to_quat(np.column_stack([x_b, y_b, z_b]))
        self.thrust_vec = f
        return v_sp

    # --- inner loops (run at the physics rate) ---
    def update_attitude(self, q):
        c = self.cfg
        R = quat_to_rot(q)
        # Collective thrust: projection of the desired force on the current body z.
        self.thrust_sp = float(np.dot(getattr(self, "thrust_vec", np.array([0, 0, self.mass * self.g])), R[:, 2]))
        qe = quat_mul(quat_conj(q), self.att_sp)
        if qe[0] < 0:
            qe = -qe
        rates = 2.0 * np.array([c.att_p_rp * qe[1], c.att_p_rp * qe[2], c.att_p_yaw * qe[3]])
        rates[:2] = np.clip(rates[:2], -c.rate_max_rp, c.rate_max_rp)
        rates[2] = np.clip(rates[2], -c.rate_max_yaw, c.rate_max_yaw)
        self.rates_sp = rates

    def update_rates(self, dt, omega) -> np.ndarray:
        # Plain floats: this runs every physics step, where numpy's per-call overhead would dominate.
        c = self.cfg
        wx, wy, wz = float(omega[0]), float(omega[1]), float(omega[2])
        sx, sy, sz = (float(v) for v in self.rates_sp)
        if self.prev_rate is None:
            dx = dy = 0.0
        else:
            dx, dy = -(wx - self.prev_rate[0]) / dt, -(wy - self.prev_rate[1]) / dt  # derivative on measurement
        self.prev_rate = (wx, wy, wz)
        ex, ey, ez = sx - wx, sy - wy, sz - wz
        ix, iy, iz = (float(v) for v in self.rate_int)
        ax = c.rate_p_rp * ex + ix + c.rate_d_rp * dx
        ay = c.rate_p_rp * ey + iy + c.rate_d_rp * dy
        az = c.rate_p_yaw * ez + iz
        lim = 2.0
        self.rate_int = (min(max(ix + c.rate_i_rp * ex * dt, -lim), lim), min(max(iy + c.rate_i_rp * ey * dt, -lim), lim),
                         min(max(iz + c.rate_i_yaw * ez * dt, -lim), lim))
        Jx, Jy, Jz = self._J
        # torque = J alpha + omega x (J omega)
        tx = Jx * ax + (wy * Jz * wz - wz * Jy * wy)
        ty = Jy * ay + (wz * Jx * wx - wx * Jz * wz)
        tz = Jz * az + (wx * Jy * wy - wy * Jx * wx)
        return self.mix(self.thrust_sp, (tx, ty, tz))

    def mix(self, thrust: float, torque) -> np.ndarray:
        # Roll/pitch and thrust first, yaw only with what authority is left (PX4's mixer reduces yaw first).
        M = self._mix
        tx, ty, tz = torque
        f_rp = [M[i][0] * thrust + M[i][1] * tx + M[i][2] * ty for i in range(4)]
        hi = max(f_rp)
        if hi > self.thrust_max:
            f_rp = [f - (hi - self.thrust_max) for f in f_rp]
        lo = min(f_rp)
        if lo < 0:
            f_rp = [f - lo for f in f_rp]
        f_y = [M[i][3] * tz for i in range(4)]
        scale = 1.0
        for fi, yi in zip(f_rp, f_y):
            if yi > 1e-12:
                scale = min(scale, (self.thrust_max - fi) / yi)
            elif yi < -1e-12:
                scale = min(scale, fi / -yi)
        scale = max(scale, 0.0)
        tm = self.thrust_max
        return np.array([min(max(fi + scale * yi, 0.0), tm) for fi, yi in zip(f_rp, f_y)])
