"""Input sources of ``formation joystick``: a gamepad, the keyboard of a terminal, a scripted profile.

Each source turns "now" into a :class:`~formation.joystick_mapping.Stick` (or the end of input).
The gamepad sits behind the small :class:`GamepadDevice` interface so tests can inject a fake one;
the real one is pygame-ce (SDL2), imported only when a gamepad is asked for.
"""

from __future__ import annotations

import math
import os
import sys
import termios
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from formation.joystick_link import mission_t_of
from formation.joystick_mapping import NEUTRAL, Mapping, Stick, clamp, stick_from_unit
from scenario.model import HumanSegment


@dataclass(frozen=True)
class End:
    """Input is over: send neutral for ``neutral_s`` seconds, then exit with ``code``."""

    reason: str
    code: int
    neutral_s: float


@dataclass(frozen=True)
class Sample:
    stick: Stick
    status: str = ""
    end: End | None = None


class Source(Protocol):
    def fds(self) -> list[int]: ...
    def on_readable(self, fd: int, now: float) -> None: ...
    def on_message(self, msg: Any, now: float) -> None: ...
    def sample(self, now: float) -> Sample: ...
    def close(self) -> None: ...


# ---------------------------------------------------------------------------------------------
# Gamepad


class NoDeviceError(RuntimeError):
    """No gamepad (or no library to read one)."""


class GamepadDevice(Protocol):
    """What the tool needs from a gamepad; axes in [-1, 1]."""

    name: str

    def poll(self) -> bool:
        """Read pending events; False once the device is gone (unplugged)."""
        ...

    def axes(self) -> list[float]: ...
    def buttons(self) -> list[bool]: ...
    def close(self) -> None: ...


class PygameGamepad:
    """A pygame-ce (SDL2) joystick. SDL is set up headless: no window, events in the background."""

    def __init__(self, index: int) -> None:
        # no window is opened, so a dummy video driver is enough; without the hint SDL drops
        # joystick events of an unfocused application
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
        os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame
        except ImportError:
            raise NoDeviceError("gamepad support needs pygame-ce (pip install 'formation[joystick]' or "
                                "pip install pygame-ce); or use --keyboard / a SCENARIO") from None
        self._pg = pygame
        try:
            pygame.display.init()  # the event queue needs the (dummy) video subsystem
            pygame.joystick.init()
        except pygame.error as exc:
            raise NoDeviceError(f"cannot start SDL for the gamepad: {exc}") from None
        count = pygame.joystick.get_count()
        if count == 0:
            pygame.quit()
            raise NoDeviceError("no gamepad found (SDL sees 0 joysticks): plug one in, or use --keyboard / a SCENARIO")
        if not 0 <= index < count:
            names = ", ".join(f"{i}: {pygame.joystick.Joystick(i).get_name()}" for i in range(count))
            pygame.quit()
            raise NoDeviceError(f"no gamepad at --device {index}; found {count}: {names}")
        self._js = pygame.joystick.Joystick(index)
        self._js.init()
        self._instance = self._js.get_instance_id()
        self.name = self._js.get_name()
        self._gone = False

    def poll(self) -> bool:
        pg = self._pg
        for ev in pg.event.get():
            if ev.type == pg.JOYDEVICEREMOVED and getattr(ev, "instance_id", None) == self._instance:
                self._gone = True
        return not self._gone

    def axes(self) -> list[float]:
        return [self._js.get_axis(i) for i in range(self._js.get_numaxes())]

    def buttons(self) -> list[bool]:
        return [bool(self._js.get_button(i)) for i in range(self._js.get_numbuttons())]

    def close(self) -> None:
        self._pg.quit()


class GamepadSource:
    """Gamepad through a mapping. Unplugged: a short neutral burst, then stop (exit code 3)."""

    UNPLUG_NEUTRAL_S = 0.2

    def __init__(self, device: GamepadDevice, mapping: Mapping) -> None:
        self.device = device
        self.mapping = mapping

    def fds(self) -> list[int]:
        return []

    def on_readable(self, fd: int, now: float) -> None:
        pass

    def on_message(self, msg: Any, now: float) -> None:
        pass

    def sample(self, now: float) -> Sample:
        try:
            present = self.device.poll()
            buttons = self.device.buttons() if present else []
            axes = self.device.axes() if present else []
            why = "unplugged"
        except Exception as exc:  # a failing driver counts as a lost device, never a traceback mid-flight
            present, why = False, f"failed ({exc})"
        if not present:
            return Sample(NEUTRAL, "unplugged",
                          End(f"gamepad {self.device.name!r} {why}: sent neutral, stopped sending "
                              "(the ground station's stale-input deadman takes over)", 3, self.UNPLUG_NEUTRAL_S))
        stick = self.mapping.apply(axes, buttons)
        dm = self.mapping.deadman_button
        status = "deadman released" if dm is not None and not (dm < len(buttons) and buttons[dm]) else ""
        return Sample(stick, status)

    def close(self) -> None:
        self.device.close()


# ---------------------------------------------------------------------------------------------
# Keyboard

# key bytes -> (axis, direction)
KEYS: dict[bytes, tuple[str, int]] = {
    b"\x1b[A": ("x", 1), b"\x1bOA": ("x", 1), b"w": ("x", 1),
    b"\x1b[B": ("x", -1), b"\x1bOB": ("x", -1), b"s": ("x", -1),
    b"\x1b[C": ("y", 1), b"\x1bOC": ("y", 1), b"d": ("y", 1),
    b"\x1b[D": ("y", -1), b"\x1bOD": ("y", -1), b"a": ("y", -1),
    b"r": ("z", 1), b"\x1b[5~": ("z", 1),
    b"f": ("z", -1), b"\x1b[6~": ("z", -1),
    b"e": ("r", 1), b"q": ("r", -1),
}
KEYS.update({k.upper(): v for k, v in list(KEYS.items()) if len(k) == 1})  # Shift / Caps Lock
NEUTRAL_KEY = b" "


class KeyboardState:
    """Terminal keys -> stick. A terminal reports presses and auto-repeats, never releases, so a key
    counts as held until no repeat came for a while: ``first_hold_s`` after the first press (longer
    than the usual 250-660 ms auto-repeat delay), ``repeat_hold_s`` once it repeats (about 30 Hz).
    Space is neutral at once; the opposite key cancels the held one."""

    def __init__(self, first_hold_s: float = 0.7, repeat_hold_s: float = 0.2) -> None:
        self.first_hold_s = first_hold_s
        self.repeat_hold_s = repeat_hold_s
        self._held: dict[str, tuple[int, float]] = {}  # axis -> (direction, expires at)
        self._buf = b""

    def feed(self, data: bytes, now: float) -> None:
        buf = self._buf + data
        while buf:
            if buf.startswith(NEUTRAL_KEY):
                self._held.clear()
                buf = buf[1:]
                continue
            hit = next((k for k in KEYS if buf.startswith(k)), None)
            if hit is not None:
                self._press(*KEYS[hit], now)
                buf = buf[len(hit):]
                continue
            if buf.startswith(b"\x1b") and any(k.startswith(buf) for k in KEYS):
                break  # an escape sequence cut between two reads: wait for the rest
            # unknown key or sequence: drop it (a whole CSI sequence if it is one)
            if buf.startswith(b"\x1b[") or buf.startswith(b"\x1bO"):
                end = next((i for i in range(2, len(buf)) if 0x40 <= buf[i] <= 0x7E), len(buf) - 1)
                buf = buf[end + 1:]
            else:
                buf = buf[1:]
        self._buf = buf

    def _press(self, axis: str, direction: int, now: float) -> None:
        prev = self._held.get(axis)
        repeating = prev is not None and prev[0] == direction and prev[1] > now
        self._held[axis] = (direction, now + (self.repeat_hold_s if repeating else self.first_hold_s))

    def stick(self, now: float) -> Stick:
        unit = {a: 0.0 for a in ("x", "y", "z", "r")}
        for axis, (direction, expires) in list(self._held.items()):
            if expires > now:
                unit[axis] = float(direction)
            else:
                del self._held[axis]
        return stick_from_unit(unit["x"], unit["y"], unit["z"], unit["r"])


class Terminal:
    """Raw-ish terminal input (no echo, no line buffering; Ctrl-C still raises SIGINT); restored on close."""

    def __init__(self, fd: int) -> None:
        if not os.isatty(fd):
            raise OSError("--keyboard needs an interactive terminal on standard input")
        self.fd = fd
        self._saved = termios.tcgetattr(fd)
        attrs = termios.tcgetattr(fd)
        attrs[3] &= ~(termios.ICANON | termios.ECHO)  # lflag
        attrs[6][termios.VMIN] = 0
        attrs[6][termios.VTIME] = 0
        termios.tcsetattr(fd, termios.TCSANOW, attrs)

    def read(self) -> bytes:
        try:
            return os.read(self.fd, 256)
        except (BlockingIOError, InterruptedError):
            return b""

    def restore(self) -> None:
        termios.tcsetattr(self.fd, termios.TCSANOW, self._saved)


class KeyboardSource:
    HELP = ("keys: arrows/WASD = forward/back/left/right, R/F or PgUp/PgDn = up/down, Q/E = yaw, "
            "space = neutral, Ctrl-C = quit")

    def __init__(self, fd: int | None = None) -> None:
        self.terminal = Terminal(sys.stdin.fileno() if fd is None else fd)
        self.state = KeyboardState()

    def fds(self) -> list[int]:
        return [self.terminal.fd]

    def on_readable(self, fd: int, now: float) -> None:
        data = self.terminal.read()
        if b"\x03" in data:  # Ctrl-C when the terminal does not turn it into SIGINT
            raise KeyboardInterrupt
        self.state.feed(data, now)

    def on_message(self, msg: Any, now: float) -> None:
        pass

    def sample(self, now: float) -> Sample:
        return Sample(self.state.stick(now))

    def close(self) -> None:
        self.terminal.restore()


# ---------------------------------------------------------------------------------------------
# Scripted profile


def compensate_deadband(s: float, band: float) -> float:
    """The stick value that the receiver's deadband (zero inside, rest rescaled) turns back into s."""
    if s == 0.0 or band <= 0.0:
        return s
    return math.copysign(band + (1.0 - band) * abs(s), s)


def velocity_to_stick(v_enu: Sequence[float], max_speed_m_s: float, deadband: float = 0.0) -> Stick:
    """World-frame mapping: stick x = north, y = east, z = 500 + 500 * up, each / max speed (clamped),
    with the receiver's deadband compensated so it reconstructs v exactly."""
    east, north, up = (float(c) for c in v_enu)

    def unit(c: float) -> float:
        return compensate_deadband(clamp(c / max_speed_m_s, -1.0, 1.0), deadband)

    return stick_from_unit(unit(north), unit(east), unit(up), 0.0)


def profile_velocity(profile: Sequence[HumanSegment], t: float) -> tuple[float, float, float]:
    """u(t): the velocity of the segment that holds t (t_s <= t < t_s + duration_s), else zero."""
    for seg in profile:
        if seg.t_s <= t < seg.t_s + seg.duration_s:
            return seg.velocity_m_s
    return (0.0, 0.0, 0.0)


class WallClock:
    """Mission t = speedup * wall seconds since the tool started."""

    def __init__(self, start: float, speedup: float) -> None:
        self.start = start
        self.speedup = speedup

    def update(self, value: float, now: float) -> None:
        pass

    def t(self, now: float) -> float | None:
        return self.speedup * (now - self.start)


class GcsClock:
    """The ground station's ``mission_t``, extrapolated by local time * speedup between updates."""

    def __init__(self, speedup: float) -> None:
        self.speedup = speedup
        self.value: float | None = None
        self.at = 0.0
        self.updates = 0

    def update(self, value: float, now: float) -> None:
        self.value = value
        self.at = now
        self.updates += 1

    def t(self, now: float) -> float | None:
        if self.value is None:
            return None
        return self.value + (now - self.at) * self.speedup


class ScriptSource:
    END_NEUTRAL_S = 1.0

    def __init__(self, profile: Sequence[HumanSegment], max_speed_m_s: float, deadband: float,
                 clock: WallClock | GcsClock) -> None:
        self.profile = tuple(profile)
        self.max_speed_m_s = max_speed_m_s
        self.deadband = deadband
        self.clock = clock
        self.end_t = max(s.t_s + s.duration_s for s in self.profile)

    def fds(self) -> list[int]:
        return []

    def on_readable(self, fd: int, now: float) -> None:
        pass

    def on_message(self, msg: Any, now: float) -> None:
        value = mission_t_of(msg)
        if value is not None:
            self.clock.update(value, now)

    def sample(self, now: float) -> Sample:
        t = self.clock.t(now)
        if t is None:
            return Sample(NEUTRAL, "waiting for mission_t from the ground station")
        if t >= self.end_t:
            return Sample(NEUTRAL, f"t={t:.1f} s", End(f"profile ended at mission t = {self.end_t:g} s", 0,
                                                       self.END_NEUTRAL_S))
        u = profile_velocity(self.profile, t)
        return Sample(velocity_to_stick(u, self.max_speed_m_s, self.deadband),
                      f"t={t:.1f} s u=({u[0]:+.2f},{u[1]:+.2f},{u[2]:+.2f}) m/s")

    def close(self) -> None:
        pass
