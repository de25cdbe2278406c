"""``formation joystick`` without hardware: injected gamepad, a pseudo-terminal for --keyboard, and
a SCENARIO against a listening UDP socket (the test plays the ground station). Fields are checked on
the wire; rates are counted in packets against the tool's own clock, with loose bounds."""

from __future__ import annotations

import fcntl
import os
import pty
import random
import select
import signal
import socket
import subprocess
import sys
import termios
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from formation import joystick
from formation.joystick_link import mission_t_of
from formation.joystick_mapping import (
    DEFAULT_MAPPING,
    NEUTRAL,
    STICK_MODES,
    MappingError,
    Stick,
    default_mapping_path,
    describe_stick_mode,
    load_mapping,
    parse_mapping,
)
from formation.joystick_sources import (
    GcsClock,
    KeyboardState,
    NoDeviceError,
    ScriptSource,
    profile_velocity,
    velocity_to_stick,
)
from mavio.signing import signing_timestamp

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
TIMEOUT_S = 15.0  # generous guard against hangs; never a pass/fail threshold on its own


# ---------------------------------------------------------------------------------------------
# helpers: a listening "ground station" socket


class Listener:
    """UDP socket on 127.0.0.1 in 28000-28999 that decodes MAVLink 2 packets."""

    def __init__(self, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(200):
            port = random.randint(28000, 28999)
            try:
                self.sock.bind(("127.0.0.1", port))
                break
            except OSError:
                continue
        else:
            raise RuntimeError("no free UDP port in 28000-28999")
        self.port = port
        self.url = f"udpout:127.0.0.1:{port}"
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=1)
        if key is not None:
            self.mav.signing.secret_key = key
        self.manual: list[Any] = []  # MANUAL_CONTROL in arrival order
        self.raw_manual: list[bytes] = []
        self.heartbeats: list[Any] = []
        self.peer: tuple[str, int] | None = None

    def poll(self, timeout: float) -> list[Any]:
        """Messages that arrive within timeout (returns as soon as one datagram is read)."""
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return []
        data, addr = self.sock.recvfrom(65535)
        self.peer = addr
        try:
            msgs = self.mav.parse_buffer(data) or []
        except mavlink2.MAVError:
            return [None]  # e.g. a bad signature: counted by mav.signing, nothing to decode
        for m in msgs:
            if m.get_type() == "MANUAL_CONTROL":
                self.manual.append(m)
                self.raw_manual.append(data)
            elif m.get_type() == "HEARTBEAT":
                self.heartbeats.append(m)
        return msgs

    def wait_manual(self, pred: Callable[[Any], bool], timeout: float = TIMEOUT_S,
                    each: Callable[[Any], None] | None = None) -> Any:
        """Read until a MANUAL_CONTROL satisfies pred; returns it (fails the test on timeout)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for m in self.poll(0.1):
                if m is not None and m.get_type() == "MANUAL_CONTROL":
                    if each is not None:
                        each(m)
                    if pred(m):
                        return m
        raise AssertionError("expected MANUAL_CONTROL did not arrive")

    def drain_until_exit(self, proc: subprocess.Popen | threading.Thread) -> None:
        deadline = time.monotonic() + TIMEOUT_S
        alive = (lambda: proc.poll() is None) if isinstance(proc, subprocess.Popen) else proc.is_alive
        while alive() and time.monotonic() < deadline:
            self.poll(0.05)
        while self.poll(0.2):
            pass

    def reply_mission_t(self, value: float) -> None:
        assert self.peer is not None
        msg = self.mav.named_value_float_encode(0, b"mission_t", value)
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def close(self) -> None:
        self.sock.close()


def stick_of(m: Any) -> tuple[int, int, int, int]:
    return (m.x, m.y, m.z, m.r)


NEUTRAL_T = (0, 0, 500, 0)


def runs(values: list[Any]) -> list[tuple[Any, int]]:
    """Run-length encoding: [(value, count), ...]."""
    out: list[tuple[Any, int]] = []
    for v in values:
        if out and out[-1][0] == v:
            out[-1] = (v, out[-1][1] + 1)
        else:
            out.append((v, 1))
    return out


def scenario_file(tmp_path: Path, profile: list[dict], **human: Any) -> Path:
    raw = yaml.safe_load((ROOT / "configs" / "scenario2.yaml").read_text())
    raw["human"]["profile"] = profile
    raw["human"].update(human)
    p = tmp_path / "scenario.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


def start(args: list[str], **kw: Any) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([PY, "-m", "formation.cli", "joystick", *args], cwd=ROOT, env=env, **kw)


@pytest.fixture
def listener():
    lst = Listener()
    yield lst
    lst.close()


# ---------------------------------------------------------------------------------------------
# mapping file


def test_default_mapping_file_equals_builtin_default():
    assert yaml.safe_load(default_mapping_path().read_text()) == DEFAULT_MAPPING
    m = load_mapping(None)
    assert {k: (a.axis, a.invert) for k, a in m.sticks.items()} == {"left_x": (0, False), "left_y": (1, True),
                                                                    "right_x": (3, False), "right_y": (4, True)}
    assert m.deadman_button is None
    assert m.stick_mode == 2  # QGroundControl's default transmitter mode


# the pad of the old per-function mapping tests, flown in Mode 3 (left stick x/y, right stick z/r: their layout)
PAD = {"left_x": {"axis": 0}, "left_y": {"axis": 1, "invert": True}, "right_x": {"axis": 3},
       "right_y": {"axis": 4, "invert": True}}


def test_mapping_deadband_and_inversion():
    m = parse_mapping({"deadband": 0.1, "sticks": {**PAD, "right_x": {"axis": 3, "deadband": 0.5}}}, stick_mode=3)
    axes = [0.05, -0.55, 0.0, 0.75, -1.0]
    s = m.apply(axes, [False, True])
    assert s.x == 500  # stick up half (SDL -0.55) -> inverted +0.55 -> (0.55 - 0.1) / 0.9
    assert s.y == 0  # 0.05 is inside the deadband
    assert s.z == 1000  # right stick fully up -> full climb
    assert s.r == 500  # per-axis deadband 0.5: (0.75 - 0.5) / 0.5
    assert s.buttons == 0b10
    s = m.apply([-0.55, 0.55, 0.0, -0.75, 1.0], [])
    assert (s.x, s.y, s.z, s.r) == (-500, -500, 0, -500)


def test_mapping_deadman_button():
    m = parse_mapping({"deadman_button": 2, "sticks": PAD}, stick_mode=3)
    axes = [1.0, -1.0, 0.0, 0.0, 0.0]
    released = m.apply(axes, [True, False, False])
    assert (released.x, released.y, released.z, released.r) == (0, 0, 500, 0)
    assert released.buttons == 0b001
    held = m.apply(axes, [False, False, True])
    assert (held.x, held.y, held.buttons) == (1000, 1000, 0b100)


# the stick modes: the same raw gamepad state through each of QGroundControl's Modes 1-4. Raw SDL axes
# (Linux pad: 0 left-x, 1 left-y, 3 right-x, 4 right-y; up is negative): left stick right 0.5 and up 0.25,
# right stick left 0.75 and fully down; no deadband, so the numbers go straight through.
RAW = [0.5, -0.25, 0.0, -0.75, 1.0, 0.0]  # -> left_x +0.5, left_y +0.25, right_x -0.75, right_y -1.0


@pytest.mark.parametrize("mode, expected", [
    (1, (250, -750, 0, 500)),      # x = left up/down, y = right left/right, z = right up/down, r = left left/right
    (2, (-1000, -750, 625, 500)),  # x = right up/down, y = right left/right, z = left up/down, r = left left/right
    (3, (250, 500, 0, -750)),      # x = left up/down, y = left left/right, z = right up/down, r = right left/right
    (4, (-1000, 500, 625, -750)),  # x = right up/down, y = left left/right, z = left up/down, r = right left/right
])
def test_stick_modes_map_raw_axes_to_manual_control(mode, expected):
    m = parse_mapping({**DEFAULT_MAPPING, "deadband": 0.0}, stick_mode=mode)
    s = m.apply(RAW, [])
    # x forward (pitch), y right (roll), z 0..1000 with 500 = hold altitude (throttle), r yaw
    assert (s.x, s.y, s.z, s.r) == expected
    assert m.stick_values(RAW) == {"left_x": 0.5, "left_y": 0.25, "right_x": -0.75, "right_y": -1.0}


def test_default_stick_mode_is_2_and_a_bad_one_is_refused(listener, capsys):
    assert load_mapping(None).stick_mode == 2
    pad = FakeGamepad()
    pad.set(axes={1: -1.0})  # left stick fully up
    src = joystick._make_source(joystick_args("--to", listener.url), lambda i: pad, sys.stderr)
    assert src.sample(0.0).stick.z == 1000  # climb: Mode 2 (Mode 3, the old layout, would fly forward)
    assert "stick mode 2 (left stick up/down = climb, left/right = yaw; right stick up/down = forward" in \
        capsys.readouterr().err
    for bad in (["--stick-mode", "5"], ["--stick-mode", "0"], ["--stick-mode", "two"]):
        assert joystick.main(["--to", listener.url, *bad], device_opener=lambda i: pad) == 2
        assert "--stick-mode: invalid" in capsys.readouterr().err
    with pytest.raises(ValueError, match="stick mode must be 1, 2, 3 or 4"):
        load_mapping(None, stick_mode=5)
    assert listener.poll(0.2) == []  # nothing was sent


def test_stick_mode_is_for_the_gamepad_only(listener, capsys):
    pad = FakeGamepad()
    pad.set(axes={1: -1.0})
    src = joystick._make_source(joystick_args("--to", listener.url, "--stick-mode", "3"), lambda i: pad, sys.stderr)
    assert src.sample(0.0).stick.x == 1000  # Mode 3: left stick up = forward
    src = joystick._make_source(joystick_args("configs/scenario2.yaml", "--stick-mode", "1"),
                                lambda i: pad, sys.stderr)
    assert "--stick-mode is for a gamepad (the keyboard's keys are fixed); ignored" in capsys.readouterr().err


def test_help_and_readme_say_what_each_stick_does():
    out = subprocess.run([PY, "-m", "formation.cli", "joystick", "--help"], cwd=ROOT, capture_output=True, text=True,
                         timeout=TIMEOUT_S)
    assert out.returncode == 0
    text = " ".join(out.stdout.split())  # argparse wraps the help text
    readme = (ROOT / "README.md").read_text()
    names = {"x": "forward/back (x)", "y": "right/left (y)", "z": "climb/descend (z)", "r": "yaw (r)"}
    for mode, axes in STICK_MODES.items():
        assert f"Mode {mode}: {describe_stick_mode(mode)}." in text
        by_stick = {stick: names[axis] for axis, stick in axes.items()}
        row = " | ".join(by_stick[k] for k in ("left_y", "left_x", "right_y", "right_x"))
        assert f"| {mode}{' (default)' if mode == 2 else ''} | {row} |" in readme


def joystick_args(*argv: str):
    import argparse

    p = argparse.ArgumentParser()
    joystick.add_arguments(p)
    return p.parse_args(list(argv))


S = "left_x: {axis: 0}, left_y: {axis: 1}, right_x: {axis: 3}"  # three of the four stick directions


@pytest.mark.parametrize("text, key", [
    ("deadzone: 0.1\nsticks: {}\n", "deadzone"),
    (f"sticks: {{{S}}}\n", "sticks.right_y"),
    ("sticks: {left_x: {axis: one}, left_y: {axis: 1}, right_x: {axis: 3}, right_y: {axis: 4}}\n",
     "sticks.left_x.axis"),
    (f"sticks: {{{S}, right_y: {{axis: 4, invert: yes please}}}}\n", "sticks.right_y.invert"),
    (f"sticks: {{{S}, right_y: {{axis: 4, gain: 2}}}}\n", "sticks.right_y.gain"),
    (f"sticks: {{{S}, right_y: {{axis: 4}}, throttle: {{axis: 5}}}}\n", "sticks.throttle"),
    (f"deadband: 1.5\nsticks: {{{S}, right_y: {{axis: 4}}}}\n", "deadband"),
    (f"deadman_button: -1\nsticks: {{{S}, right_y: {{axis: 4}}}}\n", "deadman_button"),
    (f"sticks: {{{S}, right_y: {{axis: 1}}}}\n", "sticks.right_y.axis"),
    ("axes: {x: {axis: 1}, y: {axis: 0}, z: {axis: 4}, r: {axis: 3}}\n", "axes"),  # the old per-function file
    ("sticks: [1, 2\n", ""),
])
def test_mapping_errors_name_file_and_key(tmp_path, text, key):
    p = tmp_path / "pad.yaml"
    p.write_text(text)
    with pytest.raises(MappingError) as exc:
        load_mapping(p)
    assert exc.value.key == key
    assert str(exc.value).startswith(f"{p}: ")


class FakeGamepad:
    """An injected device: the test sets axes/buttons and can unplug it."""

    def __init__(self, n_axes: int = 6, n_buttons: int = 8) -> None:
        self.name = "Fake Pad"
        self._axes = [0.0] * n_axes
        self._buttons = [False] * n_buttons
        self.connected = True
        self.closed = False
        self.lock = threading.Lock()

    def set(self, axes: dict[int, float] | None = None, buttons: dict[int, bool] | None = None) -> None:
        with self.lock:
            for i, v in (axes or {}).items():
                self._axes[i] = v
            for i, b in (buttons or {}).items():
                self._buttons[i] = b

    def poll(self) -> bool:
        return self.connected

    def axes(self) -> list[float]:
        with self.lock:
            return list(self._axes)

    def buttons(self) -> list[bool]:
        with self.lock:
            return list(self._buttons)

    def close(self) -> None:
        self.closed = True


def test_mapping_error_through_cli_exit_2(tmp_path, capsys, listener):
    p = tmp_path / "pad.yaml"
    p.write_text("sticks: {left_x: {axis: 0}, left_y: {axis: 1}, right_x: {axis: 3}, right_y: {axis: 9}}\n")
    pad = FakeGamepad(n_axes=6)
    rc = joystick.main(["--to", listener.url, "--mapping", str(p)], device_opener=lambda i: pad)
    err = capsys.readouterr().err
    assert rc == 2
    assert f"{p}: sticks.right_y.axis: axis 9" in err and "6 axes" in err
    assert pad.closed
    assert listener.poll(0.2) == []  # nothing was sent


def test_no_device_exit_3(listener, capsys):
    def opener(index: int):
        raise NoDeviceError("no gamepad found (SDL sees 0 joysticks)")

    assert joystick.main(["--to", listener.url], device_opener=opener) == 3
    assert "no gamepad found" in capsys.readouterr().err


def test_no_device_real_backend_exit_3(listener):
    # the real pygame path under SDL's dummy drivers (or pygame missing): either way "no device"
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    out = subprocess.run([PY, "-m", "formation.cli", "joystick", "--to", listener.url, "--device", "0"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert out.returncode == 3
    assert "gamepad" in out.stderr and "--keyboard" in out.stderr


# ---------------------------------------------------------------------------------------------
# gamepad mode on the wire


def test_gamepad_fields_on_wire_and_unplug(listener, tmp_path):
    mapping = tmp_path / "pad.yaml"
    mapping.write_text("deadband: 0.1\ndeadman_button: 4\nsticks:\n  left_x: {axis: 0}\n"
                       "  left_y: {axis: 1, invert: true}\n  right_x: {axis: 3}\n  right_y: {axis: 4, invert: true}\n")
    pad = FakeGamepad()
    result: list[int] = []
    t = threading.Thread(target=lambda: result.append(joystick.main(
        ["--to", listener.url, "--target", "3", "--mapping", str(mapping)], device_opener=lambda i: pad)))
    pad.set(axes={1: -1.0, 0: 0.55, 4: -0.05, 3: -0.325})
    t.start()
    try:
        # deadman (button 4) released: neutral although the sticks are deflected
        first = listener.wait_manual(lambda m: True)
        assert stick_of(first) == NEUTRAL_T
        pad.set(buttons={4: True})
        m = listener.wait_manual(lambda m: m.z != 500)
        # the default Mode 2: left stick up = climb (z), left x = yaw (r), right y = forward (x, inside the
        # deadband), right x = sideways (y): -(0.325 - 0.1) / 0.9
        assert stick_of(m) == (0, -250, 1000, 500)
        assert m.buttons == 1 << 4
        assert m.target == 3
        assert m.get_srcSystem() == 255 and m.get_srcComponent() == 190
        assert listener.raw_manual[-1][0] == 0xFD  # MAVLink 2 frame
        pad.set(axes={1: 0.0, 0: 0.0, 4: -1.0, 3: 0.0})
        m = listener.wait_manual(lambda m: m.x != 0)
        assert stick_of(m) == (1000, 0, 500, 0)  # right stick fully up: full forward
        pad.connected = False
        n_before = len(listener.manual)
        listener.drain_until_exit(t)
    finally:
        pad.connected = False
        t.join(TIMEOUT_S)
    assert result == [3]
    after = [stick_of(m) for m in listener.manual[n_before:]]
    # a short neutral burst, then silence (the ground station's deadman takes over)
    assert after and set(after) == {NEUTRAL_T}
    assert len(after) <= 10
    assert listener.poll(0.3) == []
    assert pad.closed
    assert any(h.type == mavlink2.MAV_TYPE_GCS and h.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
               and h.get_srcSystem() == 255 and h.get_srcComponent() == 190 for h in listener.heartbeats)


def test_failing_driver_counts_as_unplugged():
    from formation.joystick_sources import GamepadSource

    pad = FakeGamepad()

    def broken() -> list[float]:
        raise OSError("device read error")

    src = GamepadSource(pad, load_mapping(None))
    pad.set(axes={0: 1.0})
    assert src.sample(0.0).stick.r == 1000 and src.sample(0.0).end is None  # left stick right: yaw in Mode 2
    pad.axes = broken  # type: ignore[method-assign]
    sample = src.sample(0.1)
    assert sample.stick == NEUTRAL and sample.end is not None and sample.end.code == 3
    assert "device read error" in sample.end.reason


def test_show_axes_prints_raw_state(listener, capsys):
    pad = FakeGamepad(n_axes=3, n_buttons=4)
    pad.set(axes={1: 0.5}, buttons={2: True})
    polls = iter([True, True, False])
    pad.poll = lambda: next(polls)  # type: ignore[method-assign]
    assert joystick.main(["--show-axes", "--to", listener.url], device_opener=lambda i: pad) == 3
    err = capsys.readouterr().err
    assert "axes 0:+0.00 1:+0.50 2:+0.00 | buttons [2]" in err and "unplugged" in err
    assert pad.closed and listener.poll(0.2) == []


# ---------------------------------------------------------------------------------------------
# keyboard


def test_keyboard_state_hold_and_release():
    k = KeyboardState(first_hold_s=0.7, repeat_hold_s=0.2)
    k.feed(b"w", 0.0)
    assert k.stick(0.69).x == 1000  # survives the auto-repeat delay
    assert k.stick(0.71) == NEUTRAL  # released
    k.feed(b"d", 1.0)
    k.feed(b"d", 1.5)  # auto-repeat: from now on a short hold
    assert k.stick(1.69).y == 1000
    assert k.stick(1.71) == NEUTRAL
    k.feed(b"\x1b[", 2.0)  # an arrow cut between two reads
    assert k.stick(2.0) == NEUTRAL
    k.feed(b"D", 2.0)
    assert k.stick(2.1).y == -1000
    k.feed(b"\x1b[6~E", 2.1)  # PageDown + Shift-E
    s = k.stick(2.2)
    assert (s.x, s.y, s.z, s.r) == (0, -1000, 0, 1000)
    k.feed(b"\x1b[2~ ", 2.2)  # unknown key (Insert) is dropped, space is neutral
    assert k.stick(2.3) == NEUTRAL
    k.feed(b"r", 3.0)
    k.feed(b"f", 3.1)  # the opposite key replaces the held one
    assert k.stick(3.2).z == 0
    k.feed(b"\x1b[5~q", 3.3)
    s = k.stick(3.4)
    assert (s.z, s.r) == (1000, -1000)


def _spawn_in_pty(args: list[str]) -> tuple[subprocess.Popen, int, int]:
    master, slave = pty.openpty()

    def controlling_tty() -> None:  # after setsid: make the pty our terminal, so Ctrl-C is SIGINT
        fcntl.ioctl(0, termios.TIOCSCTTY, 0)

    proc = start(args, stdin=slave, stdout=slave, stderr=slave, start_new_session=True,
                 preexec_fn=controlling_tty)
    return proc, master, slave


def _read_pty(master: int) -> bytes:
    out = b""
    while select.select([master], [], [], 0)[0]:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
    return out


def test_keyboard_through_pty(listener):
    proc, master, slave = _spawn_in_pty(["--keyboard", "--to", listener.url, "--target", "2"])
    screen = b""
    try:
        listener.wait_manual(lambda m: True)
        os.write(master, b"w")
        m = listener.wait_manual(lambda m: m.x != 0)
        assert stick_of(m) == (1000, 0, 500, 0) and m.target == 2 and m.get_srcSystem() == 255
        listener.wait_manual(lambda m: stick_of(m) == NEUTRAL_T)  # released key -> neutral
        for key, expected in ((b"\x1b[C", (0, 1000, 500, 0)), (b"\x1b[6~", (0, 0, 0, 0)),
                              (b"Q", (0, 0, 500, -1000)), (b"\x1b[B", (-1000, 0, 500, 0))):
            os.write(master, key)
            assert stick_of(listener.wait_manual(lambda m, e=expected: stick_of(m) == e)) == expected
            os.write(master, b" ")  # space: neutral at once
            listener.wait_manual(lambda m: stick_of(m) == NEUTRAL_T)
            screen += _read_pty(master)
        os.write(master, b"a")
        listener.wait_manual(lambda m: m.y == -1000)
        n_held = len(listener.manual)
        os.write(master, b"\x03")  # Ctrl-C on the terminal
        listener.drain_until_exit(proc)
        assert proc.wait(TIMEOUT_S) == 130
        screen += _read_pty(master)
        tail = [stick_of(m) for m in listener.manual[n_held:]]
        assert tail[-joystick.STOP_NEUTRAL_PACKETS:] == [NEUTRAL_T] * joystick.STOP_NEUTRAL_PACKETS
        lflag = termios.tcgetattr(slave)[3]
        assert lflag & termios.ECHO and lflag & termios.ICANON  # terminal restored
        assert b"x=" in screen and b"z= 500" in screen  # the status line
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
        os.close(slave)


# ---------------------------------------------------------------------------------------------
# script mode


def test_velocity_to_stick_round_trips_through_ground_station():
    from gcs.human import HumanInput

    class Msg:
        def __init__(self, s: Stick) -> None:
            self.x, self.y, self.z, self.r, self.target = s.x, s.y, s.z, s.r, 1

        def get_srcSystem(self) -> int:
            return 255

    for v in [(0.6, -0.9, 0.3), (0.0, -1.5, 0.0), (-1.5, 0.0, 0.0), (0.1, 0.0, -0.2), (0.0, 0.0, 0.0)]:
        s = velocity_to_stick(v, 1.5, 0.05)
        h = HumanInput(1, 1.5, "world", 0.5, 0.05)
        assert h.handle(Msg(s), wall_s=0.0)
        u = h.velocity_enu(None, wall_s=0.0)
        assert max(abs(a - b) for a, b in zip(u, v, strict=True)) < 2e-3  # only integer rounding


def test_velocity_to_stick_world_mapping_and_clamp():
    assert velocity_to_stick((0.6, -0.9, 0.3), 1.5) == Stick(x=-600, y=400, z=600, r=0)
    assert velocity_to_stick((3.0, 0.0, -3.0), 1.5) == Stick(x=0, y=1000, z=0, r=0)
    # the deadband is pre-compensated: 0.4 -> 0.05 + 0.95 * 0.4
    assert velocity_to_stick((0.6, 0.0, 0.0), 1.5, 0.05) == Stick(x=0, y=430, z=500)


def test_profile_velocity_segment_bounds(scenario1):
    from scenario.model import HumanSegment

    prof = (HumanSegment(1.0, 9.0, (0.0, -1.5, 0.0)), HumanSegment(28.0, 10.0, (-1.5, 0.0, 0.0)))
    assert profile_velocity(prof, 0.999) == (0.0, 0.0, 0.0)
    assert profile_velocity(prof, 1.0) == (0.0, -1.5, 0.0)
    assert profile_velocity(prof, 9.999) == (0.0, -1.5, 0.0)
    assert profile_velocity(prof, 10.0) == (0.0, 0.0, 0.0)
    assert profile_velocity(prof, 37.9) == (-1.5, 0.0, 0.0)
    src = ScriptSource(prof, 1.5, 0.0, GcsClock(1.0))
    assert src.sample(0.0).stick == NEUTRAL and src.sample(0.0).end is None  # no mission_t yet
    src.clock.update(37.5, now=100.0)
    assert src.sample(100.2).stick == Stick(x=0, y=-1000, z=500)
    assert src.sample(100.5).end is not None  # 37.5 + 0.5 s: the profile is over


def test_script_wall_clock_on_wire(listener, tmp_path):
    scen = scenario_file(tmp_path, [{"t_s": 1.0, "duration_s": 2.0, "velocity_m_s": [0.6, -0.9, 0.3]},
                                    {"t_s": 4.0, "duration_s": 2.0, "velocity_m_s": [-1.5, 0.0, 0.0]}],
                         deadband=0.05)
    proc = start([str(scen), "--clock", "wall", "--speedup", "4", "--to", listener.url,
                  "--target", "1"], stderr=subprocess.PIPE, text=True)
    listener.drain_until_exit(proc)
    _, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 0, err
    seg1, seg2 = (-620, 430, 620, 0), (0, -1000, 500, 0)  # deadband 0.05 pre-compensated
    rle = runs([stick_of(m) for m in listener.manual])
    assert [v for v, _ in rle] == [NEUTRAL_T, seg1, NEUTRAL_T, seg2, NEUTRAL_T]
    counts = dict((v, n) for v, n in rle if v != NEUTRAL_T)
    # each segment is 2 mission s = 0.5 wall s at speedup 4: 12.5 packets at 25 Hz
    assert 20 <= counts[seg1] + counts[seg2] <= 30
    assert rle[-1][1] >= 15  # about 1 s of neutral after the end
    assert all(m.target == 1 and m.get_srcSystem() == 255 and m.get_srcComponent() == 190
               for m in listener.manual)
    assert "profile ended" in err


def test_script_gcs_clock(listener, tmp_path):
    scen = scenario_file(tmp_path, [{"t_s": 2.0, "duration_s": 1.0, "velocity_m_s": [0.0, 1.5, 0.0]}])
    proc = start([str(scen), "--to", listener.url], stderr=subprocess.PIPE, text=True)
    seg = (1000, 0, 500, 0)  # north at full speed = full forward
    try:
        # before engagement (no mission_t): neutral
        for _ in range(10):
            assert stick_of(listener.wait_manual(lambda m: True)) == NEUTRAL_T
        # engaged, before the segment: still neutral
        for _ in range(10):
            assert stick_of(listener.wait_manual(lambda m: True)) == NEUTRAL_T
            listener.reply_mission_t(1.0)
        # inside the segment (one packet may already be on its way before the reply is read)
        seen = []
        for _ in range(12):
            seen.append(stick_of(listener.wait_manual(lambda m: True)))
            listener.reply_mission_t(2.2)
        rle = runs(seen)  # neutral until our first reply is read, the segment from then on
        assert [v for v, _ in rle] == [NEUTRAL_T, seg] and rle[1][1] >= 6
        # one last update, then silence: the tool extrapolates past the end (3.0) and exits
        listener.reply_mission_t(2.9)
        n = len(listener.manual)
        listener.drain_until_exit(proc)
        assert proc.wait(TIMEOUT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=TIMEOUT_S)
    tail = runs([stick_of(m) for m in listener.manual[n:]])
    assert tail[-1][0] == NEUTRAL_T and tail[-1][1] >= 15
    assert {v for v, _ in tail} <= {seg, NEUTRAL_T}
    assert "profile ended" in err


def test_script_sigterm_sends_neutral(listener, tmp_path):
    scen = scenario_file(tmp_path, [{"t_s": 0.0, "duration_s": 100.0, "velocity_m_s": [0.0, 0.0, 0.75]}],
                         deadband=0.0)
    proc = start([str(scen), "--clock", "wall", "--to", listener.url], stderr=subprocess.PIPE)
    try:
        listener.wait_manual(lambda m: m.z == 750)
        n = len(listener.manual)
        proc.send_signal(signal.SIGTERM)
        listener.drain_until_exit(proc)
        assert proc.wait(TIMEOUT_S) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=TIMEOUT_S)
    tail = [stick_of(m) for m in listener.manual[n:]]
    assert tail[-joystick.STOP_NEUTRAL_PACKETS:] == [NEUTRAL_T] * joystick.STOP_NEUTRAL_PACKETS
    assert set(tail) <= {(0, 0, 750, 0), NEUTRAL_T}


@pytest.mark.parametrize("human, text", [
    ({"frame": "heading"}, "human.frame"),
    ({"profile": []}, "human.profile"),
])
def test_script_refuses_unusable_scenarios(tmp_path, capsys, listener, human, text):
    profile = human.pop("profile", [{"t_s": 0.0, "duration_s": 1.0, "velocity_m_s": [1.0, 0.0, 0.0]}])
    scen = scenario_file(tmp_path, profile, **human)
    assert joystick.main([str(scen), "--to", listener.url]) == 2
    assert text in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--to", "udpin:127.0.0.1:28001"], ["--to", "udpout:127.0.0.1:x"],
                                  ["--rate-hz", "0"], ["--speedup", "-1"], ["--target", "300"]])
def test_bad_arguments_exit_2(argv, capsys):
    assert joystick.main([*argv, "--keyboard"]) == 2
    assert capsys.readouterr().err.startswith("formation joystick: ")


# ---------------------------------------------------------------------------------------------
# signing


def test_signed_packets_verify_with_the_key(tmp_path, capsys):
    key = bytes(range(32))
    key_file = tmp_path / "joystick.key"
    key_file.write_bytes(key)
    key_file.chmod(0o600)
    lst = Listener(key=key)
    scen = scenario_file(tmp_path, [{"t_s": 0.0, "duration_s": 0.4, "velocity_m_s": [0.0, 1.5, 0.0]}])
    try:
        rc = joystick.main([str(scen), "--clock", "wall", "--to", lst.url, "--key", str(key_file)])
        while lst.poll(0.2):
            pass
    finally:
        lst.close()
    assert rc == 0
    assert len(lst.manual) >= 10 and lst.heartbeats
    assert lst.mav.signing.goodsig_count == len(lst.manual) + len(lst.heartbeats)
    assert lst.mav.signing.badsig_count == 0
    stamps = [int.from_bytes(raw[-12:-6], "little") for raw in lst.raw_manual]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))  # strictly increasing
    assert abs(stamps[-1] - signing_timestamp()) < 60 * 100_000  # 10 us units since 2015, near now
    out = capsys.readouterr()
    assert key.hex() not in out.err + out.out


def test_wrong_key_is_rejected_and_bad_key_file(tmp_path, capsys):
    key_file = tmp_path / "joystick.key"
    key_file.write_bytes(b"\x01" * 32)
    lst = Listener(key=b"\x02" * 32)
    scen = scenario_file(tmp_path, [{"t_s": 0.0, "duration_s": 0.2, "velocity_m_s": [0.0, 1.5, 0.0]}])
    try:
        assert joystick.main([str(scen), "--clock", "wall", "--to", lst.url,
                              "--key", str(key_file)]) == 0
        while lst.poll(0.2):
            pass
    finally:
        lst.close()
    assert lst.manual == [] and lst.mav.signing.badsig_count > 0
    bad = tmp_path / "short.key"
    bad.write_bytes(b"secret-passphrase-31-bytes-long")
    assert joystick.main(["--keyboard", "--key", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "exactly 32 bytes" in err and "secret-passphrase" not in err


def test_mission_t_parsing():
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=1)
    msgs = mav.parse_buffer(mav.named_value_float_encode(0, b"mission_t", 12.5).pack(mav)) or []
    assert [mission_t_of(m) for m in msgs] == [12.5]
    msgs = mav.parse_buffer(mav.named_value_float_encode(0, b"mission_x", 1.0).pack(mav)) or []
    assert [mission_t_of(m) for m in msgs] == [None]
