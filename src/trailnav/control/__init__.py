"""The pilot: TrailNet steering, safety arbitration and teleoperation (redtail's px4_controller).

- ``steering``  paper Eq. 3: turn angle from the two heads, the carrot waypoint (``turn_angle``, ``next_waypoint``)
- ``frames``    ENU/FLU <-> NED/FRD, the only place they meet
- ``teleop``    redtail's joystick mapping; a Linux gamepad backend and a scripted one
- ``pilot``     the 20 Hz state machine with fixed precedence and stale-input faults (``Pilot``, ``PilotConfig``)
- ``loop``      ``PilotLoop`` (pilot <-> Vehicle) and ``RateTimer`` (absolute 20 Hz schedule with jitter stats)
- ``live``      wall-clock flight: camera thread, TrailNet worker, ``fly_live`` (what ``trailnav fly --connect`` runs)
- ``rover``     redtail's APM rover RC-override mapping
- ``bench``     ``trailnav bench pilot``
See docs/pilot.md.
"""
