"""redtail's joystick mapping and the two teleop backends (a recorded js_event stream stands in for a gamepad)."""

import io
import os

import pytest

from trailnav.control.teleop import (JS_EVENT_AXIS, JS_EVENT_BUTTON, JS_EVENT_INIT, JoystickTeleop,
                                     ScriptedTeleop, dead_zone, decode_js_events, encode_js_event, map_joy)
from trailnav.errors import BadInputError


def test_dead_zone():
    assert dead_zone(0.29) == 0.0
    assert dead_zone(0.31) == 0.31  # not rescaled
    assert dead_zone(-0.31) == -0.31
    assert dead_zone(0.3) == 0.0


@pytest.mark.parametrize("joy_type,lin,ang", [("shield", 3, 2), ("xbox_wireless", 3, 2), ("xbox_wired", 4, 3),
                                              ("shield_2017", 5, 2)])
def test_axis_mapping(joy_type, lin, ang):
    axes = [0.0] * 8
    axes[lin], axes[ang], axes[1], axes[0] = 0.9, -0.5, 0.4, -0.7
    cmd = map_joy(1.0, axes, [0] * 8, joy_type)
    assert (cmd.linear, cmd.angular, cmd.altitude, cmd.yaw) == (0.9, -0.5, 0.4, -0.7)
    assert cmd.moves


def test_buttons():
    cmd = map_joy(0.0, [0.0] * 6, [1, 0, 0, 0, 1, 0])
    assert cmd.enable_dnn and not cmd.disable_dnn and cmd.debug_left and not cmd.debug_right
    assert not cmd.moves
    cmd = map_joy(0.0, [0.0] * 6, [0, 1, 0, 0, 0, 1])
    assert cmd.disable_dnn and cmd.debug_right


def test_unknown_joy_type():
    with pytest.raises(BadInputError):
        map_joy(0.0, [], [], "ps5")


def test_scripted():
    s = ScriptedTeleop([(1.0, 2.0, {"linear": 1.0}), (1.5, 1.6, {"enable_dnn": True})])
    assert s.poll(0.5) is None
    c = s.poll(1.0)
    assert c.linear == 1.0 and c.t == 1.0 and not c.enable_dnn
    assert s.poll(1.55).enable_dnn
    assert not s.poll(1.58).enable_dnn  # buttons fire once
    assert s.poll(2.0) is None
    with pytest.raises(BadInputError):
        ScriptedTeleop([(0.0, 1.0, {"throttle": 1.0})])


def recording():
    ev = [encode_js_event(0, 0, JS_EVENT_AXIS | JS_EVENT_INIT, i) for i in range(6)]
    ev += [encode_js_event(0, 0, JS_EVENT_BUTTON | JS_EVENT_INIT, i) for i in range(8)]
    ev += [encode_js_event(100, -32767, JS_EVENT_AXIS, 3),  # right stick pushed fully up = forward
           encode_js_event(110, 16000, JS_EVENT_AXIS, 2),  # right stick right a bit (0.488 -> turn right)
           encode_js_event(120, 1, JS_EVENT_BUTTON, 0)]  # A pressed
    return b"".join(ev)


def test_js_event_codec():
    data = recording()
    evs = decode_js_events(data + b"\x01\x02")  # a partial record is dropped
    assert len(evs) == 17
    assert evs[-3] == (100, -32767, JS_EVENT_AXIS, 3)


def test_joystick_from_recorded_stream():
    js = JoystickTeleop(io.BytesIO(recording()), joy_type="shield")
    assert js.wait_events(17)
    cmd = js.poll(5.0)
    assert cmd.linear == pytest.approx(1.0)
    assert cmd.angular == pytest.approx(-16000 / 32767)
    assert cmd.enable_dnn  # the press
    again = js.poll(5.05)
    assert again is not None and again.linear == pytest.approx(1.0)  # stick held: repeats
    assert not again.enable_dnn  # the button fired once
    js.close()


def test_joystick_through_a_pipe_like_a_device():
    r, w = os.pipe()
    js = JoystickTeleop(os.fdopen(r, "rb", buffering=0))
    os.write(w, encode_js_event(1, 20000, JS_EVENT_AXIS, 1))  # altitude stick down (kernel + = down)
    assert js.wait_events(1)
    cmd = js.poll(0.0)
    assert cmd.altitude == pytest.approx(-20000 / 32767)
    os.write(w, encode_js_event(2, 5000, JS_EVENT_AXIS, 1))  # inside the dead zone
    assert js.wait_events(2)
    cmd = js.poll(0.1)
    assert cmd is not None and not cmd.moves  # a change to all-zero is reported but does not override
    assert js.poll(0.2) is None
    os.close(w)
    js._thread.join(2)
    assert js.error == "joystick stream ended"
    js.close()


def test_missing_device():
    with pytest.raises(BadInputError, match="cannot open joystick"):
        JoystickTeleop("/dev/input/js_does_not_exist")


def test_a_file_that_is_not_a_recording_is_refused_but_a_recording_plays(tmp_path):
    text = tmp_path / "pilot.yaml"
    text.write_text("beta1_deg: 10\n")  # 15 bytes: would have been read as one random event
    with pytest.raises(BadInputError, match="not a joystick device or a recording"):
        JoystickTeleop(text)
    with pytest.raises(BadInputError, match="is a folder"):
        JoystickTeleop(tmp_path)
    rec = tmp_path / "recording.js"
    rec.write_bytes(recording())
    js = JoystickTeleop(rec)
    assert js.wait_events(17)
    assert js.poll(5.0).linear == pytest.approx(1.0)
    js.close()


@pytest.mark.slow
def test_joystick_check_command(tmp_path):
    import subprocess
    import sys
    import threading

    fifo = tmp_path / "js0"
    os.mkfifo(fifo)

    def gamepad():
        with open(fifo, "wb", buffering=0) as f:
            f.write(encode_js_event(1, -32767, JS_EVENT_AXIS, 3) + encode_js_event(2, 1, JS_EVENT_BUTTON, 0))
            import time
            time.sleep(10.0)  # the gamepad stays plugged in well past --seconds (a loaded CPU stalls the child)

    th = threading.Thread(target=gamepad, daemon=True)
    th.start()
    r = subprocess.run([sys.executable, "-m", "trailnav", "joystick", "--device", str(fifo), "--seconds", "3"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert any("linear +1.00" in line and "enable_dnn" in line for line in lines)
    # a stream that ends (unplugged, or a file that is no gamepad) fails the check, in one line
    r = subprocess.run([sys.executable, "-m", "trailnav", "joystick", "--device", os.devnull, "--seconds", "3"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and r.stderr.strip().splitlines()[-1] == f"error: {os.devnull}: joystick stream ended"


def _wait(pred, timeout=2.0):
    import time

    end = time.monotonic() + timeout
    while not pred() and time.monotonic() < end:
        time.sleep(0.005)
    return pred()


def test_keyboard_a_and_b_lines_are_the_network_buttons():
    from trailnav.control.teleop import KeyboardTeleop

    r, w = os.pipe()
    keys = KeyboardTeleop(os.fdopen(r, "r"))
    try:
        assert keys.poll(0.0) is None
        with os.fdopen(w, "w", buffering=1) as out:
            out.write("hello\nA\n")
            assert _wait(lambda: keys.lines == 1)
            cmd = keys.poll(0.05)
            assert cmd.enable_dnn and not cmd.disable_dnn and not cmd.moves and cmd.t == 0.05
            assert keys.poll(0.1) is None  # one command per line
            out.write(" b \n")
            assert _wait(lambda: keys.lines == 2)
            assert keys.poll(0.15).disable_dnn
        assert _wait(lambda: keys.error is not None)
        assert keys.error == "keyboard input ended" and keys.poll(0.2) is None
    finally:
        keys.close()


def test_merged_teleop_takes_the_gamepad_sticks_and_a_from_either():
    from trailnav.control.teleop import KeyboardTeleop, MergedTeleop

    pad = ScriptedTeleop([(0.0, 1.0, {"linear": 0.5})])
    keys = KeyboardTeleop(io.StringIO("a\n"))
    assert _wait(lambda: keys.lines == 1)
    both = MergedTeleop([pad, None, keys])
    cmd = both.poll(0.1)
    assert cmd.linear == 0.5 and cmd.enable_dnn
    cmd = both.poll(0.2)
    assert cmd.linear == 0.5 and not cmd.enable_dnn
    assert both.poll(1.5) is None
    assert MergedTeleop([None]).poll(0.0) is None


def test_terminal_input_usable(tmp_path):
    from trailnav.control.teleop import terminal_input_usable

    with open(os.devnull) as null:  # what a service or nohup gives: no line ever comes
        assert not terminal_input_usable(null.fileno())
    r, w = os.pipe()
    try:
        assert terminal_input_usable(r)
    finally:
        os.close(r)
        os.close(w)
    assert not terminal_input_usable(r)  # closed
