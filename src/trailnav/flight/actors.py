"""Objects that move during a simulated flight: the walking person and the person who steps off the trail.

The object is the last one the world placed (``WorldConfig.placed``, as ``experiment objects`` does); its motion is
``FlightConfig.placed_motion``:

- ``"walk"``: from the start of navigation it walks along the trail, away from the drone, at
  ``placed_speed_mps`` (people: 0.5-1.5 m/s), keeping its distance from the centre line;
- ``"leave"``: it stands until the pilot's object stop has held ``placed_leave_after_s``, then walks off the trail
  sideways at ``placed_speed_mps`` to ``LEAVE_TO_M`` from the centre line and stays there.

Motion is ground truth of the world, not an input of the drone: the camera sees the object where it is, the
physics lets the drone hit it there. The events ``object_leaves`` and ``object_off_trail`` (its nearest point
past the trail's edge) let the objects experiment time the drone's resumption.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import BadInputError

MOTIONS = ("none", "walk", "leave")
LEAVE_TO_M = 6.0  # from the centre line: beyond the trail and the undergrowth at its edge


def check_motion(motion: str, speed_mps: float, leave_after_s: float) -> None:
    if motion not in MOTIONS:
        raise BadInputError(f"placed_motion must be one of {', '.join(MOTIONS)}, got {motion!r}")
    if not (math.isfinite(speed_mps) and 0.0 < speed_mps <= 5.0):
        raise BadInputError(f"placed_speed_mps must be in (0, 5] m/s, got {speed_mps}")
    if not (math.isfinite(leave_after_s) and leave_after_s >= 0.0):
        raise BadInputError(f"placed_leave_after_s must be >= 0 s, got {leave_after_s}")


class PlacedObjectMotion:
    """Moves the world's last placed object each tick; ``tick(t, flight)`` with the SimFlight."""

    def __init__(self, flight, motion: str, speed_mps: float, leave_after_s: float):
        self.motion, self.speed, self.leave_after = motion, float(speed_mps), float(leave_after_s)
        placed = flight.world.config.placed
        if not placed:
            raise BadInputError("placed_motion needs a placed object (world_overrides placed=...)")
        cls = placed[-1][0]
        self.obj = flight.world.objects_of(cls)[-1]
        tp = flight.trail.nearest(self.obj.position[:2])
        self.s, self.lateral = float(tp.s), float(tp.lateral_offset)
        self._t = None
        self._leaving_since = None
        self.off_trail = False
        self.path = [(0.0, float(self.obj.position[0]), float(self.obj.position[1]))]  # (t, x, y) as it moved

    def position_at(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 2): where the object stood at each time (held between its ticks)."""
        p = np.asarray(self.path)
        i = np.clip(np.searchsorted(p[:, 0], np.asarray(t), side="right") - 1, 0, len(p) - 1)
        return p[i, 1:3]

    def tick(self, t: float, flight) -> None:
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        if self.motion == "walk":
            if flight.nav_t0 is None:
                return
            self.s = min(self.s + self.speed * dt, flight.trail.length - 1.0)
        elif self.motion == "leave":
            stops = flight.object_stops
            if self._leaving_since is None:
                if not (stops and flight._object_stop and t - stops[0]["t"] >= self.leave_after - 1e-9):
                    return
                self._leaving_since = t
                flight._event(t, "object_leaves", object=self.obj.name)
                return
            if abs(self.lateral) >= LEAVE_TO_M:
                return
            side = 1.0 if self.lateral >= 0 else -1.0
            self.lateral = side * min(LEAVE_TO_M, abs(self.lateral) + self.speed * dt)
        else:
            return
        p, yaw = flight.trail.pose_at(self.s)
        xy = np.array([p[0] - math.sin(yaw) * self.lateral, p[1] + math.cos(yaw) * self.lateral])
        flight.link.move_object(self.obj, xy)
        self.path.append((t, float(xy[0]), float(xy[1])))
        half = flight.trail.width_at(self.s) / 2
        if not self.off_trail and abs(self.lateral) - self.obj.radius > half:
            self.off_trail = True
            flight._event(t, "object_off_trail", object=self.obj.name, lateral_m=round(self.lateral, 3))
