"""Teleoperation as in redtail (spec section 5.8): joystick mapping, dead zone, A/B network on/off, LB/RB debug.

Two backends produce :class:`~trailnav.messages.TeleopCommand` messages:

- :class:`JoystickTeleop` reads a real gamepad through the Linux joystick API (``/dev/input/js*``, 8-byte
  ``struct js_event`` records), with no extra dependency. Any byte stream of such records works, so it is tested
  with recorded events.
- :class:`ScriptedTeleop` plays a list of timed commands, for tests and simulation.

Axes follow ROS ``joy`` (what redtail consumed): +1 = left / up / forward, i.e. the kernel's value negated and
scaled by 1/32767.
"""

from __future__ import annotations

import os
import stat
import struct
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import BinaryIO, Iterable

from ..errors import BadInputError
from ..messages import TeleopCommand

DEAD_ZONE = 0.3  # redtail: a value is used only if |v| > 0.3, not rescaled

# joy_type -> axis index of (linear, angular, altitude, yaw) (spec 5.8 table)
JOY_AXES = {
    "shield": (3, 2, 1, 0),
    "xbox_wireless": (3, 2, 1, 0),
    "xbox_wired": (4, 3, 1, 0),
    "shield_2017": (5, 2, 1, 0),
}
BUTTON_A, BUTTON_B, BUTTON_LB, BUTTON_RB = 0, 1, 4, 5

# Linux joystick API (linux/joystick.h)
JS_EVENT_FORMAT = "<IhBB"  # __u32 time (ms), __s16 value, __u8 type, __u8 number
JS_EVENT_SIZE = struct.calcsize(JS_EVENT_FORMAT)
JS_EVENT_BUTTON, JS_EVENT_AXIS, JS_EVENT_INIT = 0x01, 0x02, 0x80


def dead_zone(v: float, dz: float = DEAD_ZONE) -> float:
    """redtail's dead zone: 0.29 -> 0, 0.31 -> 0.31 (no rescaling)."""
    return float(v) if abs(v) > dz else 0.0


def map_joy(t: float, axes: list[float], buttons: list[int], joy_type: str = "shield",
            dz: float = DEAD_ZONE) -> TeleopCommand:
    """One ROS-style Joy message (axes +1 = left/up, buttons 0/1) -> TeleopCommand."""
    try:
        ia = JOY_AXES[joy_type.lower()]
    except KeyError:
        raise BadInputError(f"unknown joy_type {joy_type!r}; use one of {sorted(JOY_AXES)}") from None

    def axis(i: int) -> float:
        return dead_zone(axes[i], dz) if i < len(axes) else 0.0

    def button(i: int) -> bool:
        return i < len(buttons) and bool(buttons[i])

    return TeleopCommand(t=t, linear=axis(ia[0]), angular=axis(ia[1]), altitude=axis(ia[2]), yaw=axis(ia[3]),
                         enable_dnn=button(BUTTON_A), disable_dnn=button(BUTTON_B),
                         debug_left=button(BUTTON_LB), debug_right=button(BUTTON_RB))


class ScriptedTeleop:
    """Timed commands: ``[(t_start, t_end, {"linear": 1.0, ...}), ...]``.

    ``poll(t)`` returns a TeleopCommand stamped ``t`` for every active entry (like a stick held and a joystick
    node auto-repeating at the pilot rate); button fields fire once, on the first poll inside their window.
    """

    def __init__(self, script: Iterable[tuple[float, float, dict]] = ()):
        self.script = [(float(a), float(b), dict(kw)) for a, b, kw in script]
        for a, b, kw in self.script:
            unknown = set(kw) - set(TeleopCommand.__dataclass_fields__) - {"t"}
            if unknown or b < a:
                raise BadInputError(f"bad teleop script entry ({a}, {b}, {kw})")
        self._fired: set[int] = set()

    def poll(self, t: float) -> TeleopCommand | None:
        fields: dict = {}
        for i, (a, b, kw) in enumerate(self.script):
            if a <= t < b:
                for k, v in kw.items():
                    if isinstance(v, bool):
                        if v and i not in self._fired:
                            fields[k] = True
                    else:
                        fields[k] = float(v)
                self._fired.add(i)
        return TeleopCommand(t=t, **fields) if fields else None


@dataclass
class JoystickState:
    axes: list[float]
    buttons: list[int]
    changed: bool = False


def decode_js_events(data: bytes) -> list[tuple[int, int, int, int]]:
    """Split raw bytes into (time_ms, value, type, number) records (a trailing partial record is dropped)."""
    n = len(data) // JS_EVENT_SIZE
    return [struct.unpack_from(JS_EVENT_FORMAT, data, i * JS_EVENT_SIZE) for i in range(n)]


def encode_js_event(time_ms: int, value: int, etype: int, number: int) -> bytes:
    """One ``struct js_event`` (for recording and tests)."""
    return struct.pack(JS_EVENT_FORMAT, time_ms & 0xFFFFFFFF, value, etype, number)


class JoystickTeleop:
    """A gamepad on the Linux joystick API. A reader thread applies events; ``poll(t)`` maps the current state.

    ``source``: a device path (``/dev/input/js0``) or an open binary stream (a pipe, a recording). ``poll``
    returns a command when the state changed since the last poll, and keeps returning one each poll while any
    stick is deflected (the auto-repeat a held stick needs, since redtail takes one command per message);
    otherwise None. Unplugging is reported in ``error`` and poll returns None from then on.
    """

    def __init__(self, source: str | Path | BinaryIO = "/dev/input/js0", joy_type: str = "shield",
                 dz: float = DEAD_ZONE):
        if joy_type.lower() not in JOY_AXES:
            raise BadInputError(f"unknown joy_type {joy_type!r}; use one of {sorted(JOY_AXES)}")
        self.joy_type, self.dz = joy_type.lower(), dz
        if isinstance(source, (str, Path)):
            try:
                self._fd = os.open(str(source), os.O_RDONLY)
                st = os.fstat(self._fd)
            except OSError as e:
                raise BadInputError(f"cannot open joystick {source}: {e.strerror}") from None
            # a recording is a whole number of 8-byte js_events; any other regular file (a typo'd path to a
            # config, a log) would be read as random stick and button presses
            if stat.S_ISREG(st.st_mode) and st.st_size % JS_EVENT_SIZE:
                os.close(self._fd)
                raise BadInputError(f"{source}: not a joystick device or a recording of js_event records "
                                    f"({st.st_size} bytes is not a multiple of {JS_EVENT_SIZE})")
            if stat.S_ISDIR(st.st_mode):
                os.close(self._fd)
                raise BadInputError(f"{source}: is a folder, not a joystick device")
            self._stream = None
        else:
            self._fd, self._stream = None, source
        self._state = JoystickState(axes=[0.0] * 8, buttons=[0] * 12)
        self._lock = threading.Lock()
        self._last_buttons: list[int] = []
        self.error: str | None = None
        self.events = 0
        self._stop = False
        self._thread = threading.Thread(target=self._read_loop, name="joystick", daemon=True)
        self._thread.start()

    def _read(self, n: int) -> bytes:
        if self._stream is not None:
            return self._stream.read(n) or b""
        return os.read(self._fd, n)

    def _read_loop(self) -> None:
        buf = b""
        while not self._stop:
            try:
                chunk = self._read(JS_EVENT_SIZE * 16)
            except OSError as e:
                self.error = f"joystick read failed: {e.strerror}"
                return
            if not chunk:  # end of a recording, or the device went away
                self.error = self.error or "joystick stream ended"
                return
            buf += chunk
            n = len(buf) // JS_EVENT_SIZE * JS_EVENT_SIZE
            for _, value, etype, number in decode_js_events(buf[:n]):
                self.apply(value, etype, number)
            buf = buf[n:]

    def apply(self, value: int, etype: int, number: int) -> None:
        """Apply one js_event (INIT events carry the initial state and are applied the same way)."""
        kind = etype & ~JS_EVENT_INIT
        with self._lock:
            if kind == JS_EVENT_AXIS and number < 64:
                if number >= len(self._state.axes):
                    self._state.axes.extend([0.0] * (number + 1 - len(self._state.axes)))
                self._state.axes[number] = -max(-32767, value) / 32767.0  # ROS joy sign: +1 = left/up
            elif kind == JS_EVENT_BUTTON and number < 64:
                if number >= len(self._state.buttons):
                    self._state.buttons.extend([0] * (number + 1 - len(self._state.buttons)))
                self._state.buttons[number] = 1 if value else 0
            else:
                return
            self._state.changed = True
            self.events += 1

    def wait_events(self, n: int, timeout: float = 2.0) -> bool:
        """Block until ``n`` events were applied (for tests with recordings)."""
        end = time.monotonic() + timeout
        while self.events < n and time.monotonic() < end and self._thread.is_alive():
            time.sleep(0.005)
        return self.events >= n

    def poll(self, t: float) -> TeleopCommand | None:
        """A/B fire on the press only; sticks and LB/RB count while held."""
        with self._lock:
            changed = self._state.changed
            self._state.changed = False
            buttons = list(self._state.buttons)
            cmd = map_joy(t, list(self._state.axes), buttons, self.joy_type, self.dz)
        pressed = [b and not p for b, p in zip(buttons, self._last_buttons + [0] * len(buttons))]
        self._last_buttons = buttons
        cmd = replace(cmd, enable_dnn=bool(pressed[BUTTON_A]) if len(pressed) > BUTTON_A else False,
                      disable_dnn=bool(pressed[BUTTON_B]) if len(pressed) > BUTTON_B else False)
        held = cmd.moves or cmd.debug_left or cmd.debug_right
        if held or cmd.enable_dnn or cmd.disable_dnn or changed:
            return cmd
        return None

    def close(self) -> None:
        self._stop = True
        if self._fd is not None:
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._fd = None


class KeyboardTeleop:
    """The network switch from a terminal, for an operator without a gamepad: a line ``a`` is the A button
    (network on), a line ``b`` the B button (network off); other lines are ignored. ``stream`` is a text stream
    (``sys.stdin``). A reader thread waits for lines; ``poll(t)`` returns one command per line read. When the
    stream ends, ``error`` is set and poll returns None from then on."""

    KEYS = {"a": "enable_dnn", "b": "disable_dnn"}

    def __init__(self, stream):
        self._stream = stream
        self._pending: list[str] = []
        self._lock = threading.Lock()
        self.error: str | None = None
        self.lines = 0
        self._thread = threading.Thread(target=self._read_loop, name="keyboard", daemon=True)
        self._thread.start()

    def _read_loop(self) -> None:
        while True:
            try:
                line = self._stream.readline()
            except (OSError, ValueError) as e:  # closed under us
                self.error = f"keyboard read failed: {e}"
                return
            if not line:
                self.error = "keyboard input ended"
                return
            field = self.KEYS.get(line.strip().lower())
            if field is not None:
                with self._lock:
                    self._pending.append(field)
                    self.lines += 1

    def poll(self, t: float) -> TeleopCommand | None:
        with self._lock:
            if not self._pending:
                return None
            field = self._pending.pop(0)
        return TeleopCommand(t=t, **{field: True})

    def close(self) -> None:
        """The reader thread is a daemon blocked in readline; it ends with the process."""


class MergedTeleop:
    """Several teleop sources as one: the first source's sticks win; A/B from any source count."""

    def __init__(self, sources):
        self.sources = [s for s in sources if s is not None]

    def poll(self, t: float) -> TeleopCommand | None:
        cmds = [c for c in (s.poll(t) for s in self.sources) if c is not None]
        if not cmds:
            return None
        return replace(cmds[0], enable_dnn=any(c.enable_dnn for c in cmds),
                       disable_dnn=any(c.disable_dnn for c in cmds))

    def close(self) -> None:
        for s in self.sources:
            s.close()


def terminal_input_usable(fd: int = 0) -> bool:
    """Whether a KeyboardTeleop on ``fd`` can ever read a line: a terminal, a pipe, a socket or a file, but not
    a character device that is not a terminal (``/dev/null``, what a service or ``nohup`` gives) or a closed fd."""
    try:
        st = os.fstat(fd)
    except OSError:
        return False
    return not (stat.S_ISCHR(st.st_mode) and not os.isatty(fd))
