"""redtail's APM rover drive by RC override (spec section 5.10, vehicle_type apmroverrc).

For each command with (lin, ang) = (cos a, sin a) (or joystick values), channels 1..8 are CHAN_NOCHANGE
except steering (ch1) and throttle (ch3):

    steer_delta = int(turn_angle_scale * ang);       ch1 = steer_trim + sign(steer_delta) * steer_dz + steer_delta
    thr_delta   = int(linear_speed_scale * linear_speed * lin);  ch3 = thr_trim + sign(thr_delta) * thr_dz + thr_delta

``int`` truncates toward zero (C++ cast) and, as in redtail, nothing clamps to 1100..1900.
"""

from __future__ import annotations

from dataclasses import dataclass

CHAN_NOCHANGE = 65535


@dataclass(frozen=True)
class RoverRCConfig:
    linear_speed: float = 2.0
    linear_speed_scale: float = 120.0  # nomad_ctl.launch
    turn_angle_scale: float = -200.0
    steer_trim: int = 1500  # RC1_TRIM
    steer_dz: int = 30  # RC1_DZ
    throttle_trim: int = 1500  # RC3_TRIM
    throttle_dz: int = 30  # RC3_DZ


PRESETS = {"nomad": RoverRCConfig(), "aion": RoverRCConfig(linear_speed_scale=90.0, turn_angle_scale=-250.0)}


def _sign(v: int) -> int:
    return (v > 0) - (v < 0)


def rc_override(linear: float, angular: float, cfg: RoverRCConfig = RoverRCConfig()) -> tuple[int, int]:
    """(ch1 steering, ch3 throttle) PWM for one command."""
    steer = int(cfg.turn_angle_scale * angular)
    thr = int(cfg.linear_speed_scale * cfg.linear_speed * linear)
    return (cfg.steer_trim + _sign(steer) * cfg.steer_dz + steer,
            cfg.throttle_trim + _sign(thr) * cfg.throttle_dz + thr)


def rc_channels(linear: float, angular: float, cfg: RoverRCConfig = RoverRCConfig()) -> list[int]:
    """The 8 RC_CHANNELS_OVERRIDE values."""
    ch1, ch3 = rc_override(linear, angular, cfg)
    ch = [CHAN_NOCHANGE] * 8
    ch[0], ch[2] = ch1, ch3
    return ch
