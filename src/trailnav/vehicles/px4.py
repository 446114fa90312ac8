"""A real PX4 (or ``trailnav sim serve``) over MAVLink with pymavlink.

- Heartbeats at 1 Hz as an onboard computer; the autopilot is the first system that sends an autopilot
  HEARTBEAT (or ``target_system``); messages from any other system or component are counted and ignored.
- Setpoints: SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED with type_mask 2552 (position + yaw),
  converted from ENU in ``trailnav.control.frames``.
- Commands (COMMAND_LONG) never block the caller: arming (MAV_CMD_COMPONENT_ARM_DISARM), OFFBOARD
  (MAV_CMD_DO_SET_MODE with base_mode CUSTOM and PX4 main mode 6), landing (MAV_CMD_NAV_LAND). Their
  COMMAND_ACKs are kept in ``acks``; ``wait_ack`` blocks when a caller wants to.
- A receiver thread reads HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE, EXTENDED_SYS_STATE, DISTANCE_SENSOR,
  COMMAND_ACK and STATUSTEXT. Out-of-order telemetry (older time_boot_ms) is dropped; garbage never stops the thread.
- The downward range finder (DISTANCE_SENSOR with orientation MAV_SENSOR_ROTATION_PITCH_270; others, e.g. a
  forward-looking one, are ignored) is ``state().range_m`` in metres: None for a reading outside the sensor's
  min/max, one flagged invalid (signal_quality 1), or none for ``RANGE_STALE_S``.
- Link loss (no message from the autopilot for ``link_timeout_s``) is reported in ``events`` and in
  ``state().connected``; the link comes back by itself when messages do; a broken port is reopened.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")  # PX4 speaks MAVLink 2; must be set before pymavlink is imported

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from ..control.frames import enu_to_ned, ned_to_enu, quat_from_euler, quat_ned_frd_to_enu_flu, \
    yaw_enu_to_ned  # noqa: E402
from ..errors import BadInputError, TrailnavError  # noqa: E402
from ..messages import Setpoint, VehicleState  # noqa: E402
from .base import Vehicle  # noqa: E402
from .px4_modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED, OFFBOARD_MAIN, \
    decode_custom_mode  # noqa: E402
from .px4_params import decode_param_value  # noqa: E402

log = logging.getLogger("trailnav.px4")
mavlink = mavutil.mavlink

TYPE_MASK_POSITION_YAW = 2552  # ignore velocity, acceleration and yaw rate: 0b0000_1001_1111_1000
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
REBOOT_JUMP_MS = 5000  # a timestamp this far back means the autopilot restarted, not a reordered packet
RANGE_STALE_S = 0.5  # a range reading older than this is no reading (PX4 streams DISTANCE_SENSOR at 10 Hz or more)
RANGE_QUALITY_INVALID = 1  # DISTANCE_SENSOR.signal_quality: 0 unknown, 1 invalid, 100 perfect

ACK_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
             5: "IN_PROGRESS", 6: "CANCELLED"}


def parse_connection(connection: str, baud: int = 921600) -> tuple[str, dict]:
    """trailnav's connection strings -> pymavlink's (device, kwargs).

    ``udp:HOST:PORT`` listens there (like PX4 SITL's offboard peer on 14540, or MAVSDK ``udp://:14540``);
    ``udpout:HOST:PORT`` sends there first; ``tcp:HOST:PORT``; a serial device ``/dev/ttyTHS1`` or
    ``/dev/ttyUSB0:921600`` (baud after the colon).
    """
    c = connection.strip()
    if c.startswith(("udp:", "udpin:", "udpout:", "tcp:", "tcpin:")):
        scheme, _, rest = c.partition(":")
        host, _, port = rest.rpartition(":")
        if not port.isdigit() or not (0 < int(port) < 65536):
            raise BadInputError(f"connection {connection!r}: expected {scheme}:HOST:PORT")
        host = host or ("0.0.0.0" if scheme in ("udp", "udpin", "tcpin") else "127.0.0.1")
        return f"{'udpin' if scheme == 'udp' else scheme}:{host}:{port}", {}
    if c.startswith("/dev/") or c.upper().startswith("COM"):
        dev, _, b = c.partition(":")
        if b and not b.isdigit():
            raise BadInputError(f"connection {connection!r}: baud rate after ':' must be a number")
        return dev, {"baud": int(b) if b else baud}
    raise BadInputError(f"connection {connection!r}: use udp:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a "
                        "serial device path like /dev/ttyTHS1[:921600]")


@dataclass
class Ack:
    command: int
    result: int
    t: float

    @property
    def accepted(self) -> bool:
        return self.result == 0

    @property
    def name(self) -> str:
        return ACK_NAMES.get(self.result, str(self.result))


class PX4Vehicle(Vehicle):
    params_bytewise = True  # PX4 sends integer parameters bytewise (vehicles.px4_params); ArduPilot casts them

    def __init__(self, connection: str, *, baud: int = 921600, target_system: int | None = None,
                 source_system: int = 255, source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
                 link_timeout_s: float = 0.7, heartbeat_hz: float = 1.0):
        self.connection = connection
        self._device, self._kw = parse_connection(connection, baud)
        self.source_system, self.source_component = source_system, source_component
        self.target_system = target_system
        self.target_component = MAV_COMP_ID_AUTOPILOT1
        self.link_timeout_s = link_timeout_s
        self.heartbeat_period = 1.0 / heartbeat_hz
        self.telemetry_rates_hz = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
                                   mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
                                   mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
                                   mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 20.0}
        self.events: deque[tuple[float, str]] = deque(maxlen=500)
        self.statustext: deque[tuple[float, int, str]] = deque(maxlen=200)
        self.acks: dict[int, Ack] = {}
        self.params: dict[str, float] = {}  # PARAM_VALUEs seen
        self.counters = {"received": 0, "wrong_system": 0, "out_of_order": 0, "bad_data": 0, "invalid": 0,
                         "link_losses": 0, "reopens": 0, "setpoints_sent": 0}
        self._send_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._ack_cond = threading.Condition(self._state_lock)
        self._t0 = time.monotonic()
        self._conn = None
        self._rx_addr = self._peer = None  # (UDP listen) last datagram's sender; the autopilot's address
        self._open()
        # telemetry
        self._pos = self._vel = None
        self._att: np.ndarray | None = None
        self._pos_ms = self._att_ms = self._range_ms = -1
        self._pos_t = self._att_t = 0.0
        self._range: tuple[float, float | None] | None = None  # (receipt time, metres or None) of the downward sensor
        self._armed, self._mode, self._landed_state = False, "UNKNOWN", 0
        self.autopilot_type: int | None = None
        self._last_rx: float | None = None  # last message from the autopilot
        self._connected = False
        self._hb_fresh = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="px4-link", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ connection
    def _open(self) -> None:
        try:
            self._conn = mavutil.mavlink_connection(self._device, source_system=self.source_system,
                                                    source_component=self.source_component, autoreconnect=True,
                                                    **self._kw)
        except Exception as e:  # pymavlink raises many kinds (OSError, SerialException, ...)
            self._conn = None
            raise TrailnavError(f"cannot open MAVLink connection {self.connection}: {e}") from None
        if getattr(self._conn, "udp_server", False) and hasattr(self._conn, "port"):
            self._track_senders(self._conn)

    def _track_senders(self, conn) -> None:
        """On a listening UDP port pymavlink sends to every address that ever sent it a datagram, garbage and
        impostors included. Here each message is credited to the datagram it came in (what one datagram holds is
        parsed before the next is read: pymavlink reads first, so a second message in a datagram was credited to
        the next sender), so that ``_send`` can go to the autopilot's address alone once it is known."""
        self._pending_before = None

        def recv_tracked(n=None):
            mav = conn.mav
            pending = mav.buf_len()
            if pending > 0 and pending != self._pending_before:  # the last datagram's rest first (stops when
                self._pending_before = pending  # no progress is made: a fragment waiting for bytes never coming)
                return ""
            self._pending_before = None
            if pending > 0:  # a fragment: a MAVLink message never spans datagrams, and prefixed to the next one
                mav.buf, mav.buf_index = bytearray(), 0  # it turned the autopilot's messages into garbage
                mav.expected_length, mav.have_prefix_error = mavlink.HEADER_LEN_V1 + 2, False
                self.counters["bad_data"] += 1
            try:
                data, addr = conn.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
            except OSError as e:
                if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return ""
                raise
            self._rx_addr = addr
            if self._peer is None or addr == self._peer:
                with self._send_lock:  # pymavlink's write iterates over the clients
                    conn.clients.add(addr)
                    conn.clients_last_alive[addr] = time.time()
            return data

        conn.recv = recv_tracked

    def _reopen(self, why: str) -> None:
        self._event(f"link error ({why}); reopening {self.connection}")
        self._close_conn()
        while not self._stop.is_set():
            try:
                self._open()
                self.counters["reopens"] += 1
                self._event("link reopened")
                return
            except TrailnavError:
                self._check_link(time.monotonic())  # the loss is reported while we wait for the port
                self._stop.wait(0.2)

    def _event(self, text: str) -> None:
        self.events.append((time.monotonic(), text))
        log.info(text)

    def _ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    def _send(self, build) -> bool:
        conn = self._conn
        if conn is None:
            return False
        try:
            with self._send_lock:
                if self._peer is not None and getattr(conn, "udp_server", False):
                    conn.clients.intersection_update({self._peer})
                    conn.clients.add(self._peer)
                build(conn.mav)
            return True
        except Exception as e:  # a dead serial port: the receiver thread will reopen it
            log.debug("send failed: %s", e)
            return False

    # ------------------------------------------------------------------ receiver thread
    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self._send(lambda m: m.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                      mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                      mavlink.MAV_STATE_ACTIVE))
                next_hb = now + self.heartbeat_period
            conn = self._conn
            if conn is None:
                self._check_link(now)
                self._stop.wait(0.1)
                continue
            try:
                msg = conn.recv_match(blocking=True, timeout=0.05)
            except Exception as e:  # port gone (serial unplugged, socket closed)
                if self._stop.is_set():
                    return
                self._reopen(str(e) or type(e).__name__)
                continue
            now = time.monotonic()
            if msg is not None:
                try:
                    self._handle(msg, now)
                except Exception as e:  # a malformed message must never kill the link
                    self.counters["invalid"] += 1
                    log.debug("ignored message %r: %s", msg, e)
            self._check_link(now)

    def _check_link(self, now: float) -> None:
        with self._state_lock:
            # up again only with a fresh HEARTBEAT: the mode and arming state from before the loss are stale
            alive = self._last_rx is not None and now - self._last_rx <= self.link_timeout_s and self._hb_fresh
            if alive == self._connected:
                return
            self._connected = alive
            if not alive:
                self._hb_fresh = False
                self._mode = "UNKNOWN"
                # whatever comes back may be a restarted autopilot whose clock began again at 0
                self._pos_ms = self._att_ms = self._range_ms = -1
        if alive:
            self._event(f"link to system {self.target_system} up")
        else:
            self.counters["link_losses"] += 1
            self._event(f"link lost: nothing from system {self.target_system} for {self.link_timeout_s:.1f} s")

    def _handle(self, msg, now: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN_"):  # (garbage that parses as an unknown message id
            self.counters["bad_data"] += 1                          # carries a random sender: not a system's)
            return
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if self.target_system is None:
            if mtype == "HEARTBEAT" and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and \
                    msg.type != mavlink.MAV_TYPE_GCS:
                self.target_system, self.target_component = src, comp
                self.autopilot_type = int(msg.autopilot)  # MAV_AUTOPILOT_*: PX4 or ArduPilot (fly checks it)
                self._event(f"found autopilot: system {src} component {comp}")
                self._on_autopilot_found()
            else:
                return
        if src != self.target_system or comp != self.target_component:
            self.counters["wrong_system"] += 1
            return
        self.counters["received"] += 1
        if self._rx_addr is not None and mtype == "HEARTBEAT" and (self._peer is None or not self._connected):
            # where the autopilot speaks from, our only destination from now on: taken from its HEARTBEAT and
            # kept while the link is up (a spoofer using its id cannot draw our setpoints away), learnt again
            # after a loss (a restarted PX4 on another port)
            self._peer = self._rx_addr
        with self._state_lock:
            self._last_rx = now
            if mtype == "HEARTBEAT":
                self._hb_fresh = True
                self._armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
                mode = self._decode_mode(msg)
                if mode is not None:
                    self._mode = mode
            elif mtype == "LOCAL_POSITION_NED":
                vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
                if not all(math.isfinite(v) for v in vals):
                    self.counters["invalid"] += 1
                elif self._is_stale(msg.time_boot_ms, self._pos_ms):
                    self.counters["out_of_order"] += 1
                else:
                    self._pos_ms, self._pos_t = msg.time_boot_ms, now
                    self._pos = ned_to_enu(vals[:3])
                    self._vel = ned_to_enu(vals[3:])
            elif mtype == "ATTITUDE":
                vals = (msg.roll, msg.pitch, msg.yaw)
                if not all(math.isfinite(v) for v in vals):
                    self.counters["invalid"] += 1
                elif self._is_stale(msg.time_boot_ms, self._att_ms):
                    self.counters["out_of_order"] += 1
                else:
                    self._att_ms, self._att_t = msg.time_boot_ms, now
                    self._att = quat_ned_frd_to_enu_flu(quat_from_euler(*vals))
            elif mtype == "DISTANCE_SENSOR":
                self._distance_sensor(msg, now)
            elif mtype == "PARAM_VALUE":
                pid = msg.param_id if isinstance(msg.param_id, str) else bytes(msg.param_id).decode("ascii", "replace")
                value = decode_param_value(msg.param_value, msg.param_type) if self.params_bytewise \
                    else float(msg.param_value)
                if math.isfinite(value):
                    self.params[pid.rstrip("\x00")] = value
            elif mtype == "EXTENDED_SYS_STATE":
                self._landed_state = int(msg.landed_state)
            elif mtype == "COMMAND_ACK":
                if getattr(msg, "target_system", 0) in (0, self.source_system):
                    self.acks[int(msg.command)] = Ack(int(msg.command), int(msg.result), now)
                    self._ack_cond.notify_all()
        if mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
            self.statustext.append((now, int(msg.severity), text.rstrip("\x00")))
        elif mtype == "COMMAND_ACK" and int(msg.result) != 0:
            self._event(f"command {int(msg.command)} {ACK_NAMES.get(int(msg.result), msg.result)}")

    def _distance_sensor(self, msg, now: float) -> None:
        """The downward range finder's reading (caller holds the state lock)."""
        if int(msg.orientation) != mavlink.MAV_SENSOR_ROTATION_PITCH_270:
            return
        if self._is_stale(msg.time_boot_ms, self._range_ms):
            self.counters["out_of_order"] += 1
            return
        self._range_ms = msg.time_boot_ms
        cm, lo, hi = int(msg.current_distance), int(msg.min_distance), int(msg.max_distance)
        ok = lo <= cm <= hi and hi > 0 and int(getattr(msg, "signal_quality", 0)) != RANGE_QUALITY_INVALID
        self._range = (now, cm / 100.0 if ok else None)

    def _on_autopilot_found(self) -> None:
        self._request_rates()

    def _decode_mode(self, msg) -> str | None:
        """HEARTBEAT -> mode name (PX4's custom-mode encoding); None keeps the previous name."""
        if msg.base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and msg.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return decode_custom_mode(msg.custom_mode)
        return None

    def _request_rates(self) -> None:
        """Ask for the telemetry the pilot needs at PX4's onboard rates (a telemetry radio port may be slower)."""
        for msg_id, hz in self.telemetry_rates_hz.items():
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / hz)

    @staticmethod
    def _is_stale(ms: int, last_ms: int) -> bool:
        """Older than what we have (out of order), unless it jumped far back (the autopilot rebooted)."""
        return last_ms >= 0 and ms <= last_ms and last_ms - ms < REBOOT_JUMP_MS

    # ------------------------------------------------------------------ Vehicle interface
    def state(self) -> VehicleState | None:
        with self._state_lock:
            if self._pos is None or self._att is None:
                return None
            landed = self._landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND if self._landed_state else \
                not self._armed
            rng = self._range
            range_m = rng[1] if rng is not None and time.monotonic() - rng[0] <= RANGE_STALE_S else None
            return VehicleState(t=min(self._pos_t, self._att_t), position=self._pos.copy(),
                                velocity=self._vel.copy(), attitude=self._att.copy(), armed=self._armed,
                                mode=self._mode, connected=self._connected, landed=landed, range_m=range_m)

    @property
    def connected(self) -> bool:
        return self._connected

    def wait_connected(self, timeout: float = 5.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._connected and self.state() is not None:
                return True
            time.sleep(0.02)
        return False

    def send(self, setpoint: Setpoint | None) -> None:
        if setpoint is None or self.target_system is None:
            return
        x, y, z = enu_to_ned(setpoint.position)
        yaw = yaw_enu_to_ned(setpoint.yaw)
        if self._send(lambda m: m.set_position_target_local_ned_send(
                self._ms(), self.target_system, self.target_component, mavlink.MAV_FRAME_LOCAL_NED,
                TYPE_MASK_POSITION_YAW, x, y, z, 0, 0, 0, 0, 0, 0, yaw, 0)):
            self.counters["setpoints_sent"] += 1

    def command(self, command: int, *params: float) -> float | None:
        """Send a COMMAND_LONG; returns the send time (for ``wait_ack``) or None if it could not be sent."""
        if self.target_system is None:
            return None
        p = list(params) + [0.0] * (7 - len(params))
        t = time.monotonic()
        ok = self._send(lambda m: m.command_long_send(self.target_system, self.target_component, command, 0, *p))
        return t if ok else None

    def wait_ack(self, command: int, since: float, timeout: float = 1.0) -> Ack | None:
        end = time.monotonic() + timeout
        with self._ack_cond:
            while True:
                a = self.acks.get(command)
                if a is not None and a.t >= since:
                    return a
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._ack_cond.wait(left)

    def _maybe_wait(self, command: int, sent: float | None, wait_s: float) -> bool | None:
        if sent is None:
            return False
        if wait_s <= 0:
            return None
        a = self.wait_ack(command, sent, wait_s)
        return bool(a and a.accepted)

    def arm(self, wait_s: float = 0.0) -> bool | None:
        return self._maybe_wait(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), wait_s)

    def disarm(self, force: bool = False, wait_s: float = 0.0) -> bool | None:
        return self._maybe_wait(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0 if force else 0.0),
                                wait_s)

    def set_mode(self, main_mode: int, sub_mode: int = 0, wait_s: float = 0.0) -> bool | None:
        """MAV_CMD_DO_SET_MODE: param1 = base_mode with the custom flag, param2 = PX4 main mode, param3 = sub."""
        sent = self.command(mavlink.MAV_CMD_DO_SET_MODE, float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                            float(main_mode), float(sub_mode))
        return self._maybe_wait(mavlink.MAV_CMD_DO_SET_MODE, sent, wait_s)

    def set_offboard(self, wait_s: float = 0.0) -> bool | None:
        return self.set_mode(OFFBOARD_MAIN, 0, wait_s)

    def hold(self, wait_s: float = 0.0) -> bool | None:
        return self.set_mode(4, 3, wait_s)  # AUTO.LOITER

    def land(self, wait_s: float = 0.0) -> bool | None:
        nan = float("nan")
        return self._maybe_wait(mavlink.MAV_CMD_NAV_LAND,
                                self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan), wait_s)

    def _close_conn(self) -> None:
        try:
            if self._conn is not None:
                self._conn.close()
        except Exception:  # closing a dead socket or vanished serial port may raise anything; it is gone anyway
            pass
        self._conn = None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._close_conn()
