"""An ArduPilot Rover driven by RC override, redtail's ``apmroverrc`` vehicle type (spec section 5.10).

The pilot runs unchanged with ``PilotConfig(control_mode="MANUAL", takeoff_altitude_m=0)``. Instead of
position setpoints this vehicle sends RC_CHANNELS_OVERRIDE with steering (ch1) and throttle (ch3) computed
from the pilot's body command by ``trailnav.control.rover.rc_channels``. On connection it reads RC1_TRIM,
RC1_DZ, RC3_TRIM and RC3_DZ from the autopilot and sets SYSID_MYGCS to our system id (ArduPilot accepts
overrides only from its GCS), as redtail does.

Unlike redtail, a step without a command (a stop, a fault, the network off) sends the trims, which stops the
rover. redtail sent nothing, and the last override stayed until ArduPilot's override timeout.
"""

from __future__ import annotations

from dataclasses import replace

from ..control.rover import PRESETS, RoverRCConfig, rc_channels
from .px4 import PX4Vehicle, mavlink

# ArduPilot Rover custom modes (HEARTBEAT.custom_mode, DO_SET_MODE param2)
ROVER_MODES = {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW", 7: "SIMPLE",
               10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED", 16: "INITIALISING"}
TRIM_PARAMS = {"RC1_TRIM": "steer_trim", "RC1_DZ": "steer_dz", "RC3_TRIM": "throttle_trim", "RC3_DZ": "throttle_dz"}


class APMRoverRC(PX4Vehicle):
    params_bytewise = False  # ArduPilot casts integer parameters to the float field

    def __init__(self, connection: str, rc: RoverRCConfig | None = None, read_trims: bool = True, **kw):
        self.rc = rc or PRESETS["nomad"]
        self.read_trims = read_trims
        self.overrides_sent = 0
        self._overriding = False
        super().__init__(connection, **kw)

    def _on_autopilot_found(self) -> None:
        self._request_rates()
        if self.read_trims:
            for name in TRIM_PARAMS:
                self._send(lambda m, n=name: m.param_request_read_send(self.target_system, self.target_component,
                                                                       n.encode(), -1))
        self._send(lambda m: m.param_set_send(self.target_system, self.target_component, b"SYSID_MYGCS",
                                              float(self.source_system), mavlink.MAV_PARAM_TYPE_INT32))

    def _decode_mode(self, msg) -> str | None:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return ROVER_MODES.get(int(msg.custom_mode), f"UNKNOWN({int(msg.custom_mode)})")
        return None

    def rc_config(self) -> RoverRCConfig:
        """The RC mapping with the trims and dead zones the autopilot reported (redtail reads them at start)."""
        got = {field: int(self.params[p]) for p, field in TRIM_PARAMS.items() if p in self.params}
        return replace(self.rc, **got) if got and self.read_trims else self.rc

    def state(self):
        s = super().state()
        return None if s is None else replace(s, landed=True)  # a rover is always on the ground

    def send(self, setpoint) -> None:
        """Position setpoints mean nothing to a rover in MANUAL; the pilot loop calls ``send_command``."""

    def send_command(self, command: tuple[float, float], has_command: bool) -> None:
        s = super().state()
        if s is None or s.mode != "MANUAL":  # the operator (or a failsafe) took over: hand the sticks back
            if self._overriding:
                self._send(lambda m: m.rc_channels_override_send(self.target_system, self.target_component,
                                                                 *([0] * 8)))  # 0 = release to RC
                self._overriding = False
            return
        self._overriding = True
        lin, ang = command if has_command else (0.0, 0.0)
        ch = rc_channels(lin, ang, self.rc_config())
        if self.target_system is not None and self._send(
                lambda m: m.rc_channels_override_send(self.target_system, self.target_component, *ch)):
            self.overrides_sent += 1

    def set_offboard(self, wait_s: float = 0.0):
        return self.set_mode(0, 0, wait_s)  # MANUAL: redtail's getOffboardModeName for apmroverrc

    def land(self, wait_s: float = 0.0):
        return self.set_mode(4, 0, wait_s)  # HOLD
