"""The simulated quadrotor as a PX4 stand-in on MAVLink (``trailnav sim serve``).

Like PX4's software-in-the-loop build it runs the vehicle in real time, sends its telemetry to one given UDP
address (PX4 SITL's offboard link: 127.0.0.1:14540) and answers whoever talks to it, so ``trailnav fly
--connect udp:127.0.0.1:14540`` or a ground station can connect. The commander rules (modes, arming,
offboard entry and loss) are ``trailnav.vehicles.autopilot``; this module is the wire:

- telemetry at PX4's usual rates: HEARTBEAT 1 Hz (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, custom_mode in PX4's
  encoding), ATTITUDE 50 Hz, LOCAL_POSITION_NED 30 Hz, GLOBAL_POSITION_INT 10 Hz and GPS_RAW_INT 5 Hz (local
  NED placed at PX4 SITL's home, ``control.frames.ned_to_global``), HOME_POSITION 0.5 Hz and on request,
  EXTENDED_SYS_STATE 5 Hz, SYS_STATUS 1 Hz (sensor health, the pre-arm check bit while arming would be
  accepted, battery), STATUSTEXT,
  DISTANCE_SENSOR 10 Hz (PX4's onboard-link rate) from the downward range finder (``trailnav.sim.rangefinder``,
  sampled at its own 100 Hz from the true pose: orientation PITCH_270, centimetres; a sample with no return is sent
  as max_distance + 1 cm with signal_quality 1, invalid);
- COMMAND_LONG and COMMAND_INT: COMPONENT_ARM_DISARM, DO_SET_MODE, NAV_LAND, NAV_TAKEOFF (to MIS_TAKEOFF_ALT,
  or param7's altitude AMSL), NAV_RETURN_TO_LAUNCH, DO_REPOSITION, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
  REQUEST_AUTOPILOT_CAPABILITIES (others: UNSUPPORTED), each answered with COMMAND_ACK; a NaN parameter means
  "not given", as MAVLink's command protocol says; SET_MODE; SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED and
  BODY_NED frames, position / velocity / yaw / yaw-rate fields per type_mask) and SET_POSITION_TARGET_GLOBAL_INT
  (the global frames, relative or AMSL altitude); the parameter protocol for the parameters in ``PARAMS``,
  integers encoded bytewise as PX4 does (``vehicles.px4_params``);
- anything else, garbage and messages for other system ids are ignored.

Telemetry goes to every ``--mavlink`` target (PX4 SITL's two: 14540 for the offboard API and a companion,
14550 for a ground station) and to whoever has sent to the server in the last 5 s, so MAVSDK or a ground station
and ``trailnav fly --connect`` can share one simulated PX4.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import select
import socket
import threading
import time
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ..control.frames import (PX4_SITL_HOME, enu_to_ned, euler_from_quat, global_to_ned, ned_to_enu,  # noqa: E402
                              ned_to_global, quat_enu_flu_to_ned_frd, rotate_z, yaw_enu_to_ned,
                              yaw_ned_to_enu)
from ..errors import BadInputError  # noqa: E402
from .rangefinder import RangeFinder, RangeFinderConfig, quadrotor_ground_cast  # noqa: E402
from ..vehicles.autopilot import (MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED,  # noqa: E402
                                  AutopilotConfig, AutopilotEmulator, FORCE_DISARM_MAGIC)
from ..vehicles.px4_modes import base_mode, custom_mode, decode_custom_mode, mode_name  # noqa: E402
from ..vehicles.px4_params import decode_param_value, encode_param_value  # noqa: E402

log = logging.getLogger("trailnav.sim.mavlink")

PEER_TIMEOUT_S = 5.0
PX4_FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0, release: what MAVSDK reads of the version


@dataclass(frozen=True)
class _LocalTarget:
    """A SET_POSITION_TARGET_LOCAL_NED's fields, for setpoints that arrive in another message."""

    type_mask: int
    coordinate_frame: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    yaw: float
    yaw_rate: float


def parse_address(address: str, resolve: bool = False) -> tuple[str, int]:
    """``udp:HOST:PORT`` (or ``udpout:``, or plain ``HOST:PORT``) -> (host, port). ``resolve``: the host as an
    IPv4 address, looked up once here (a name that does not resolve is an error now, not a DNS lookup that stalls
    every telemetry send)."""
    a = address.strip()
    for prefix in ("udpout:", "udp:"):
        if a.startswith(prefix):
            a = a[len(prefix):]
            break
    if a.split(":", 1)[0] in ("tcp", "tcpin", "tcpout", "udpin", "serial"):
        raise BadInputError(f"--mavlink {address!r}: the simulator sends its telemetry over UDP only, like PX4 "
                            "SITL; give udp:HOST:PORT, e.g. udp:127.0.0.1:14540")
    host, _, port = a.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise BadInputError(f"--mavlink {address!r}: expected udp:HOST:PORT, e.g. udp:127.0.0.1:14540")
    if resolve:
        try:
            host = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)[0][4][0]
        except (OSError, UnicodeError) as e:
            raise BadInputError(f"--mavlink {address!r}: cannot resolve {host!r} ({e})") from None
    return host, int(port)


@dataclass(frozen=True)
class ServerConfig:
    target: str | tuple = "udp:127.0.0.1:14540"  # where telemetry goes: one address or several (PX4 SITL: 14540, 14550)
    bind_host: str = "0.0.0.0"
    bind_port: int = 0  # 0 = any free port (PX4 SITL uses 14580)
    system_id: int = 1
    component_id: int = 1
    rates_hz: dict = field(default_factory=lambda: {"HEARTBEAT": 1.0, "ATTITUDE": 50.0, "LOCAL_POSITION_NED": 30.0,
                                                    "EXTENDED_SYS_STATE": 5.0, "SYS_STATUS": 1.0,
                                                    "DISTANCE_SENSOR": 10.0, "GLOBAL_POSITION_INT": 10.0,
                                                    "GPS_RAW_INT": 5.0, "HOME_POSITION": 0.5})
    tick_hz: float = 200.0  # physics/scheduler rate of the real-time loop
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    rangefinder: RangeFinderConfig | None = field(default_factory=RangeFinderConfig)  # None: no range finder
    origin: tuple = PX4_SITL_HOME  # latitude, longitude (deg), AMSL altitude (m) of local NED's origin

    @property
    def targets(self) -> tuple[str, ...]:
        return (self.target,) if isinstance(self.target, str) else tuple(self.target)


class _Wire:
    """The file pymavlink's encoder writes to: one datagram to the target and to every live peer."""

    def __init__(self, sock: socket.socket, targets: list[tuple[str, int]]):
        self.sock, self.targets = sock, list(targets)
        self.peers: dict[tuple[str, int], float] = {}
        self.enabled = True
        self.sent = 0

    def write(self, buf: bytes) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        for addr in {*self.targets, *[a for a, t in self.peers.items() if now - t < PEER_TIMEOUT_S]}:
            try:
                self.sock.sendto(buf, addr)
                self.sent += 1
            except OSError:  # nobody listening (ICMP unreachable) is normal for UDP
                pass


class MavlinkServer:
    def __init__(self, sim, config: ServerConfig | None = None):
        self.config = cfg = config or ServerConfig()
        self.sim = sim
        self.autopilot = AutopilotEmulator(sim, cfg.autopilot)
        self.rangefinder = None if cfg.rangefinder is None else \
            RangeFinder(cfg.rangefinder, seed=getattr(sim, "seed", 0))
        self._ground_cast = None if self.rangefinder is None else quadrotor_ground_cast(sim)
        if not cfg.targets:
            raise BadInputError("--mavlink: give at least one udp:HOST:PORT to send telemetry to")
        self.targets = [parse_address(t, resolve=True) for t in cfg.targets]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((cfg.bind_host, cfg.bind_port))
        except OSError as e:
            raise BadInputError(f"cannot bind UDP {cfg.bind_host}:{cfg.bind_port}: {e.strerror}") from None
        self.sock.setblocking(False)
        self.wire = _Wire(self.sock, self.targets)
        self.mav = mavlink.MAVLink(self.wire, srcSystem=cfg.system_id, srcComponent=cfg.component_id)
        self.mav.robust_parsing = True
        self.parsers: dict[tuple[str, int], mavlink.MAVLink] = {}  # one parser per peer: streams never mix
        self.counters = {"received": 0, "bad_data": 0, "wrong_system": 0, "setpoints": 0, "commands": 0,
                         "errors": 0}
        self.rates_hz = dict(cfg.rates_hz)  # changed by MAV_CMD_SET_MESSAGE_INTERVAL
        self._next_due = {name: 0.0 for name in cfg.rates_hz}
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # the loop vs. test/CLI calls (pause_link)
        self.last_setpoint = None  # the last SET_POSITION_TARGET_LOCAL_NED, as received

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "MavlinkServer":
        self._thread = threading.Thread(target=self.run, name="sim-serve", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self.sock.close()

    def set_link(self, enabled: bool) -> None:
        """Cut or restore the radio: nothing in, nothing out (for link-loss tests and demos)."""
        self.wire.enabled = enabled

    def run(self, duration: float | None = None, on_tick=None) -> None:
        """The real-time loop: receive, step the simulated vehicle by the wall time elapsed, send telemetry."""
        period = 1.0 / self.config.tick_hz
        start = last = time.monotonic()
        sim0 = self.sim.t
        while not self._stop.is_set():
            now = time.monotonic()
            if duration is not None and now - start >= duration:
                break
            self._receive(timeout=max(0.0, period - (now - last)))
            now = time.monotonic()
            # simulated time follows the wall clock (the physics steps in whole steps, so track the lag,
            # not each tick's dt); after a stall it catches up by at most 50 ms, never jumps
            lag = (now - start) - (self.sim.t - sim0)
            if now - last >= period * 0.5:
                last = now
                if lag > 0.2:  # stalled for long: let the simulated clock slip rather than run fast
                    sim0 -= lag - 0.05  # (the lag is wall minus simulated time: move the origin back)
                    lag = 0.05
                try:
                    with self._lock:
                        if lag > 0:
                            self.autopilot.step(min(lag, 0.05))
                        self._sample_range()
                except Exception as e:  # the physics must not take the server down
                    self.counters["errors"] += 1
                    log.warning("simulation step failed: %s", e)
                self._telemetry(now)
                if on_tick is not None:
                    on_tick(self)

    # ------------------------------------------------------------------ input
    def _receive(self, timeout: float) -> None:
        try:
            ready, _, _ = select.select([self.sock], [], [], timeout)
        except (OSError, ValueError):
            return
        if not ready:
            return
        for _ in range(256):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an earlier send, etc.
                continue
            if not self.wire.enabled:
                continue
            parser = self.parsers.get(addr)
            if parser is None:
                parser = mavlink.MAVLink(None, srcSystem=self.config.system_id)
                parser.robust_parsing = True
                self.parsers[addr] = parser
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:
                self.counters["bad_data"] += 1
                parser.buf = bytearray()
                parser.buf_index = 0
                continue
            for m in msgs:
                try:
                    self._handle(m, addr)
                except Exception as e:  # a malformed field must never stop the vehicle
                    self.counters["errors"] += 1
                    log.debug("message %r ignored: %s", m, e)

    def _for_us(self, target_system: int) -> bool:
        if target_system in (0, self.config.system_id):
            return True
        self.counters["wrong_system"] += 1
        return False

    def _handle(self, m, addr) -> None:
        mtype = m.get_type()
        if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN_"):  # garbage that parsed as an unknown id: no peer
            self.counters["bad_data"] += 1
            return
        self.counters["received"] += 1
        self.wire.peers[addr] = time.monotonic()
        with self._lock:
            if mtype == "SET_POSITION_TARGET_LOCAL_NED":
                if self._for_us(m.target_system):
                    self._setpoint(m)
            elif mtype == "COMMAND_LONG":
                if self._for_us(m.target_system):
                    self._command(m, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7])
            elif mtype == "COMMAND_INT":  # x, y: degrees x 1e7 in a global frame
                if self._for_us(m.target_system):
                    self._command(m, [m.param1, m.param2, m.param3, m.param4, m.x * 1e-7, m.y * 1e-7, m.z],
                                  int(m.frame))
            elif mtype == "SET_POSITION_TARGET_GLOBAL_INT":
                if self._for_us(m.target_system):
                    self._global_setpoint(m)
            elif mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
                if self._for_us(m.target_system):
                    self._param(m)
            elif mtype == "MISSION_REQUEST_LIST":
                if self._for_us(m.target_system):  # no mission: ground stations stop asking
                    self.mav.mission_count_send(m.get_srcSystem(), m.get_srcComponent(), 0)
            elif mtype == "SET_MODE":
                if self._for_us(m.target_system):
                    result, text = self.autopilot.command_mode(decode_custom_mode(m.custom_mode))
                    self._ack(mavlink.MAV_CMD_DO_SET_MODE, result, m)

    # PX4 parameter name -> (AutopilotConfig field or None for read-only, MAVLink type, value converter)
    PARAMS = {
        "COM_OF_LOSS_T": ("offboard_loss_timeout_s", mavlink.MAV_PARAM_TYPE_REAL32),
        "COM_OBL_RC_ACT": ("failsafe", mavlink.MAV_PARAM_TYPE_INT32),  # 4 = land, anything else = hold
        "MPC_LAND_SPEED": ("land_speed_mps", mavlink.MAV_PARAM_TYPE_REAL32),
        "MIS_TAKEOFF_ALT": ("takeoff_altitude_m", mavlink.MAV_PARAM_TYPE_REAL32),
        "COM_DISARM_LAND": ("disarm_after_land_s", mavlink.MAV_PARAM_TYPE_REAL32),
        "COM_DISARM_PRFLT": ("preflight_disarm_s", mavlink.MAV_PARAM_TYPE_REAL32),
        "RTL_RETURN_ALT": ("rtl_return_altitude_m", mavlink.MAV_PARAM_TYPE_REAL32),
        "SYSID_THISMAV": (None, mavlink.MAV_PARAM_TYPE_INT32),
    }

    def _param_value(self, name: str) -> float:
        field, _ = self.PARAMS[name]
        if field is None:
            return float(self.config.system_id)
        v = getattr(self.autopilot.config, field)
        return (4.0 if v == "land" else 5.0) if field == "failsafe" else float(v)

    def _send_param(self, name: str) -> None:
        names, ptype = list(self.PARAMS), self.PARAMS[name][1]
        self.mav.param_value_send(name.encode(), encode_param_value(self._param_value(name), ptype), ptype,
                                  len(names), names.index(name))

    def _param(self, m) -> None:
        mtype = m.get_type()
        if mtype == "PARAM_REQUEST_LIST":
            for name in self.PARAMS:
                self._send_param(name)
            return
        pid = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode("ascii", "replace")
        pid = pid.rstrip("\x00")
        if mtype == "PARAM_REQUEST_READ" and pid not in self.PARAMS and 0 <= m.param_index < len(self.PARAMS):
            pid = list(self.PARAMS)[m.param_index]
        if pid not in self.PARAMS:
            return
        if mtype == "PARAM_SET":
            field, ptype = self.PARAMS[pid]
            v = decode_param_value(float(m.param_value), ptype)
            if field is not None and math.isfinite(v) and (field == "failsafe" or v >= 0):
                value = ("land" if int(v) == 4 else "hold") if field == "failsafe" else v
                self.autopilot.config = dataclasses.replace(self.autopilot.config, **{field: value})
        self._send_param(pid)  # PX4 answers a set with the (possibly unchanged) value

    def _setpoint(self, m) -> None:
        mask = int(m.type_mask)
        frame = int(m.coordinate_frame)
        if frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED):
            return
        state = self.sim.true_state()
        pos = vel = yaw = yaw_rate = None
        if mask & 0b111 != 0b111:
            pos = ned_to_enu((m.x, m.y, m.z))
        if mask & 0b111000 != 0b111000:
            v = np.array([m.vx, m.vy, m.vz], dtype=np.float64)
            if frame == mavlink.MAV_FRAME_BODY_NED:  # FRD velocity, rotated by the (estimated) heading only
                v = rotate_z(v, yaw_enu_to_ned(state.yaw + self.sim.estimate_error()[1]))
            vel = ned_to_enu(v)
        if not mask & 1024:
            yaw = yaw_ned_to_enu(m.yaw)
        if not mask & 2048:
            yaw_rate = -float(m.yaw_rate)
        self.counters["setpoints"] += 1
        self.last_setpoint = m
        self.autopilot.setpoint(position=pos, yaw=yaw, velocity=vel, yaw_rate=yaw_rate)

    def _command(self, m, params: list, frame: int | None = None) -> None:
        """COMMAND_LONG / COMMAND_INT (``params``: param1-7, a COMMAND_INT's x / y already in degrees). A NaN
        parameter is one the sender left unset."""
        self.counters["commands"] += 1
        cmd = int(m.command)
        p = [float(v) if v is not None and math.isfinite(float(v)) else None for v in params]
        ap = self.autopilot
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result, _ = ap.command_arm((p[0] or 0.0) >= 0.5, force=round(p[1] or 0.0) == FORCE_DISARM_MAGIC)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if int(p[0] or 0) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result, _ = ap.command_mode(mode_name(int(p[1] or 0), int(p[2] or 0)))
            else:
                result = MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            result, _ = ap.command_mode("AUTO.LAND")
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            result = self._takeoff(p[6])
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result, _ = ap.command_mode("AUTO.RTL")
        elif cmd == mavlink.MAV_CMD_DO_REPOSITION:
            result = self._reposition(p, frame)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(p[0] or 0), p[1] if p[1] is not None else float("nan"))
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or (
                cmd == mavlink.MAV_CMD_REQUEST_MESSAGE and int(p[0] or 0) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION):
            self._autopilot_version()  # what ground stations ask for first
            result = MAV_RESULT_ACCEPTED
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE and int(p[0] or 0) in self._STREAM_IDS:
            self._send_one(self._STREAM_IDS[int(p[0])])
            result = MAV_RESULT_ACCEPTED
        else:
            result = MAV_RESULT_UNSUPPORTED
        self._ack(cmd, result, m)

    def _takeoff(self, altitude_amsl: float | None) -> int:
        """NAV_TAKEOFF: to MIS_TAKEOFF_ALT over home, or to param7's altitude AMSL when that is higher."""
        above = None if altitude_amsl is None else altitude_amsl - self.config.origin[2] - self.autopilot.home[2]
        return self.autopilot.command_takeoff(above)[0]

    def _reposition(self, p: list, frame: int | None) -> int:
        """DO_REPOSITION (MAVSDK's goto_location): param4 yaw (deg, NaN = keep), param5/6 latitude / longitude
        (deg, NaN = stay), param7 altitude in ``frame`` (AMSL unless a relative-altitude frame; NaN = keep)."""
        here = np.asarray(self.autopilot.sim.true_state().position, float)
        target = here.copy()
        if p[4] is not None and p[5] is not None:
            north, east = global_to_ned(p[4], p[5], self.config.origin)
            target[:2] = ned_to_enu((north, east, 0.0))[:2]
        if p[6] is not None:
            relative = frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            target[2] = (p[6] + self.autopilot.home[2]) if relative else p[6] - self.config.origin[2]
        yaw = None if p[3] is None else yaw_ned_to_enu(math.radians(p[3]))
        return self.autopilot.command_reposition(target, yaw)[0]

    def _amsl(self, z_enu: float) -> float:
        return self.config.origin[2] + z_enu

    def _global_setpoint(self, m) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT: a position in degrees x 1e7 (altitude AMSL, or above home in the
        relative frames), velocities in NED, as an offboard setpoint; masks as the local message's."""
        frame = int(m.coordinate_frame)
        if frame not in (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            return
        mask = int(m.type_mask)
        north = east = down = float("nan")
        if mask & 0b111 != 0b111:
            north, east = global_to_ned(m.lat_int * 1e-7, m.lon_int * 1e-7, self.config.origin)
            relative = frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT)
            down = -((m.alt + self.autopilot.home[2]) if relative else m.alt - self.config.origin[2])
        local = _LocalTarget(mask, mavlink.MAV_FRAME_LOCAL_NED, north, east, down, m.vx, m.vy, m.vz, m.yaw,
                             m.yaw_rate)
        self._setpoint(local)

    _STREAM_IDS = {mavlink.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT", mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
                   mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
                   mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
                   mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
                   mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: "DISTANCE_SENSOR",
                   mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
                   mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
                   mavlink.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION"}

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        """param2: microseconds between messages, -1 = stop, 0 = PX4's default rate."""
        name = self._STREAM_IDS.get(msg_id)
        if name is None or not math.isfinite(interval_us):
            return MAV_RESULT_DENIED
        if interval_us == 0:
            self.rates_hz[name] = self.config.rates_hz.get(name, 0.0)
        elif interval_us < 0:
            self.rates_hz[name] = 0.0
        else:
            self.rates_hz[name] = min(1e6 / interval_us, self.config.tick_hz)
        return MAV_RESULT_ACCEPTED

    def _ack(self, cmd: int, result: int, m) -> None:
        self.mav.command_ack_send(cmd, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())

    def _autopilot_version(self) -> None:
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
        self.mav.autopilot_version_send(caps, PX4_FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                        self.config.system_id)

    # ------------------------------------------------------------------ output
    def _sample_range(self) -> None:
        """The range finder takes its sample when one is due (its own rate; the loop runs faster)."""
        rf = self.rangefinder
        if rf is None or not rf.due(self.sim.t):
            return
        s = self.sim.true_state()
        if all(math.isfinite(v) for v in s.position):
            rf.measure(s.t, s.position, s.attitude, self._ground_cast, in_flight=self.sim.armed and not self.sim.landed)

    def _distance_sensor(self) -> None:
        rf = self.rangefinder
        if rf is None or rf.reading is None:
            return
        cfg = rf.cfg
        lo, hi = int(round(cfg.min_range_m * 100)), min(int(round(cfg.max_range_m * 100)), 65534)
        r = rf.reading.range_m
        current, quality = (hi + 1, 1) if r is None else (min(max(int(round(r * 100)), lo), hi), 100)
        variance_cm2 = min(254, int(round((cfg.noise_m * 100) ** 2)))
        self.mav.distance_sensor_send(self._ms(), lo, hi, current, mavlink.MAV_DISTANCE_SENSOR_LASER, 0,
                                      mavlink.MAV_SENSOR_ROTATION_PITCH_270, variance_cm2, signal_quality=quality)

    def _ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    def _telemetry(self, now: float) -> None:
        for severity, text in self._drain_messages():
            self.mav.statustext_send(severity, text.encode()[:50])
        for name, hz in self.rates_hz.items():
            if hz <= 0 or now < self._next_due.get(name, 0.0):
                continue
            due = self._next_due.get(name, 0.0) + 1.0 / hz
            self._next_due[name] = due if due > now else now + 1.0 / hz  # behind after a stall: no burst
            try:
                self._send_one(name)
            except Exception as e:
                self.counters["errors"] += 1
                log.debug("telemetry %s failed: %s", name, e)

    def _drain_messages(self):
        out = []
        q = self.autopilot.messages
        while q:
            out.append(q.popleft())
        return out

    def _send_one(self, name: str) -> None:
        ap = self.autopilot
        if name == "HEARTBEAT":
            armed = ap.armed
            status = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
            self.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                    base_mode(ap.mode, armed), custom_mode(ap.mode), status)
            return
        if name == "DISTANCE_SENSOR":
            self._distance_sensor()
            return
        s = ap.state(odometry=True)
        if name == "ATTITUDE":
            roll, pitch, yaw = euler_from_quat(quat_enu_flu_to_ned_frd(s.attitude))
            self.mav.attitude_send(self._ms(), roll, pitch, yaw, 0.0, 0.0, 0.0)
        elif name == "LOCAL_POSITION_NED":
            x, y, z = enu_to_ned(s.position)
            vx, vy, vz = enu_to_ned(s.velocity)
            self.mav.local_position_ned_send(self._ms(), x, y, z, vx, vy, vz)
        elif name == "EXTENDED_SYS_STATE":
            if s.landed:
                landed = mavlink.MAV_LANDED_STATE_ON_GROUND
            elif ap.mode == "AUTO.LAND":
                landed = mavlink.MAV_LANDED_STATE_LANDING
            elif ap.mode == "AUTO.TAKEOFF":
                landed = mavlink.MAV_LANDED_STATE_TAKEOFF
            else:
                landed = mavlink.MAV_LANDED_STATE_IN_AIR
            self.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        elif name == "SYS_STATUS":
            sensors = 0x3FFF  # gyro .. GPS .. motors: all present, enabled and healthy
            health = sensors | (mavlink.MAV_SYS_STATUS_PREARM_CHECK if ap.arm_refusal() is None or ap.armed else 0)
            present = sensors | mavlink.MAV_SYS_STATUS_PREARM_CHECK
            self.mav.sys_status_send(present, present, health, 100, 12600, -1, 100, 0, 0, 0, 0, 0, 0)
        elif name == "GLOBAL_POSITION_INT":
            north, east, down = enu_to_ned(s.position)
            lat, lon = ned_to_global(north, east, self.config.origin)
            vn, ve, vd = enu_to_ned(s.velocity)
            hdg = int(round(math.degrees(yaw_enu_to_ned(s.yaw)) % 360.0 * 100)) % 36000
            self.mav.global_position_int_send(self._ms(), round(lat * 1e7), round(lon * 1e7),
                                              round(self._amsl(-down) * 1000),
                                              round((-down - ap.home[2]) * 1000), round(vn * 100), round(ve * 100),
                                              round(vd * 100), hdg)
        elif name == "GPS_RAW_INT":
            north, east, down = enu_to_ned(s.position)
            lat, lon = ned_to_global(north, east, self.config.origin)
            vn, ve, _ = enu_to_ned(s.velocity)
            cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000
            self.mav.gps_raw_int_send(int(time.time() * 1e6), mavlink.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7),
                                      round(lon * 1e7), round(self._amsl(-down) * 1000), 80, 120,
                                      round(math.hypot(vn, ve) * 100), cog, 12)
        elif name == "HOME_POSITION":
            home = ap.home
            north, east, down = enu_to_ned(home)
            lat, lon = ned_to_global(north, east, self.config.origin)
            self.mav.home_position_send(round(lat * 1e7), round(lon * 1e7), round(self._amsl(home[2]) * 1000),
                                        north, east, down, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                        time_usec=int(time.time() * 1e6))
