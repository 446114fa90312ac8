"""Vehicles behind one interface (``base.Vehicle``): state in, setpoints and mode/arming commands out.

- ``sim``        ``SimulatedVehicle``: the MuJoCo quadrotor in process, stepped in simulated time
- ``autopilot``  PX4's commander rules (offboard entry/loss, arming, failsafes), shared with ``sim serve``
- ``px4``        ``PX4Vehicle``: a real PX4 (or ``trailnav sim serve``) over MAVLink with pymavlink
- ``px4_modes``  PX4's custom-mode encoding
- ``apm_rover``  ``APMRoverRC``: an ArduPilot Rover by RC override (redtail's apmroverrc)
See docs/pilot.md.
"""
