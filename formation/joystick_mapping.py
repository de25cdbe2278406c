"""``formation joystick``'s stick values, gamepad file (``configs/joystick.yaml``) and QGroundControl stick modes.

Two things make a gamepad's MANUAL_CONTROL:

- the pad file says which raw device axis is each physical stick direction (``sticks.left_x``,
  ``left_y``, ``right_x``, ``right_y``), whether it is inverted so that stick right and stick up
  (away from you) read +1, the deadband, and an optional deadman button. Raw axes are in [-1, 1]
  as SDL2 reports them (stick up / left is negative). Every problem names the file and the key;
  unknown keys are errors.
- the stick mode says what each stick does, as QGroundControl's transmitter modes 1-4
  (``JoystickConfigController::_setStickPositions`` and ``Joystick::_mapFunctionMode``), Mode 2 by
  default as in QGroundControl (``FirmwarePlugin::defaultJoystickTXMode``). The functions become the
  MANUAL_CONTROL axes as QGroundControl sends them (``Vehicle::sendJoystickDataThreadSafe``):
  x = pitch (stick up = forward), y = roll (right), z = throttle (up = climb; centred = 500 = hold
  altitude), r = yaw (right = clockwise; the ground station range-checks it and keeps the heading).

==== ============== ============== ============== ==============
mode left stick up   left stick x   right stick up right stick x
==== ============== ============== ============== ==============
1    pitch (x)      yaw (r)        throttle (z)   roll (y)
2    throttle (z)   yaw (r)        pitch (x)      roll (y)
3    pitch (x)      roll (y)       throttle (z)   yaw (r)
4    throttle (z)   roll (y)       pitch (x)      yaw (r)
==== ============== ============== ============== ==============
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenario.yamlfile import KeyedFileError, read_yaml

AXES = ("x", "y", "z", "r")  # MANUAL_CONTROL: forward, right, climb, yaw
STICKS = ("left_x", "left_y", "right_x", "right_y")  # physical stick directions, +1 = right / up
NEUTRAL_Z = 500

#: QGroundControl's transmitter modes: MANUAL_CONTROL axis -> the stick direction that drives it
STICK_MODES: dict[int, dict[str, str]] = {
    1: {"x": "left_y", "y": "right_x", "z": "right_y", "r": "left_x"},
    2: {"x": "right_y", "y": "right_x", "z": "left_y", "r": "left_x"},
    3: {"x": "left_y", "y": "left_x", "z": "right_y", "r": "right_x"},
    4: {"x": "right_y", "y": "left_x", "z": "left_y", "r": "right_x"},
}
DEFAULT_STICK_MODE = 2
_FUNCTION = {"x": "forward", "y": "sideways", "z": "climb", "r": "yaw"}


def describe_stick_mode(mode: int) -> str:
    """What each stick does in ``mode``: "left stick up/down = climb, left/right = yaw; right stick ..."."""
    by_stick = {stick: axis for axis, stick in stick_mode_axes(mode).items()}
    return "; ".join(f"{side} stick up/down = {_FUNCTION[by_stick[side + '_y']]}, "
                     f"left/right = {_FUNCTION[by_stick[side + '_x']]}" for side in ("left", "right"))


def stick_mode_axes(mode: int) -> dict[str, str]:
    """MANUAL_CONTROL axis -> stick direction of QGroundControl's Mode ``mode``; ValueError unless 1..4."""
    if isinstance(mode, bool) or mode not in STICK_MODES:
        raise ValueError(f"stick mode must be 1, 2, 3 or 4 (QGroundControl's transmitter modes), got {mode!r}")
    return STICK_MODES[mode]


# Mirrors configs/joystick.yaml (a test keeps them equal); used when the file is not shipped,
# e.g. in a non-editable install that has no configs/ folder.
DEFAULT_MAPPING: dict[str, Any] = {
    "deadband": 0.08,
    "deadman_button": None,
    "sticks": {
        "left_x": {"axis": 0, "invert": False},
        "left_y": {"axis": 1, "invert": True},
        "right_x": {"axis": 3, "invert": False},
        "right_y": {"axis": 4, "invert": True},
    },
}


def default_mapping_path() -> Path:
    """``configs/joystick.yaml`` of the checkout this package lives in."""
    return Path(__file__).resolve().parents[1] / "configs" / "joystick.yaml"


@dataclass(frozen=True)
class Stick:
    """One MANUAL_CONTROL worth of input: QGroundControl conventions (z 0..1000, 500 neutral)."""

    x: int = 0
    y: int = 0
    z: int = NEUTRAL_Z
    r: int = 0
    buttons: int = 0

    def is_neutral(self) -> bool:
        return self.x == 0 and self.y == 0 and self.z == NEUTRAL_Z and self.r == 0


NEUTRAL = Stick()


def clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def apply_deadband(v: float, band: float) -> float:
    """Zero inside the band, the rest rescaled to reach +-1 continuously (as the ground station does)."""
    if abs(v) <= band:
        return 0.0
    return math.copysign((abs(v) - band) / (1.0 - band), v)


def stick_from_unit(x: float, y: float, z: float, r: float, buttons: int = 0) -> Stick:
    """Stick from axes in [-1, 1] (z: -1 full down, +1 full up); clamped and rounded."""
    return Stick(x=round(1000 * clamp(x, -1, 1)), y=round(1000 * clamp(y, -1, 1)),
                 z=NEUTRAL_Z + round(500 * clamp(z, -1, 1)), r=round(1000 * clamp(r, -1, 1)),
                 buttons=buttons & 0xFFFF)


class MappingError(KeyedFileError):
    """A mapping file that cannot be read or does not match the schema."""


@dataclass(frozen=True)
class AxisMap:
    axis: int  # raw device axis index
    invert: bool
    deadband: float


@dataclass(frozen=True)
class Mapping:
    """A gamepad (its ``sticks``: physical direction -> raw axis) flown in QGroundControl's ``stick_mode``."""

    path: str
    sticks: dict[str, AxisMap]  # keys: left_x, left_y, right_x, right_y
    deadman_button: int | None
    stick_mode: int = DEFAULT_STICK_MODE

    def __post_init__(self) -> None:
        stick_mode_axes(self.stick_mode)  # 1..4 or ValueError

    def max_axis(self) -> int:
        return max(a.axis for a in self.sticks.values())

    def stick_values(self, raw_axes: Sequence[float]) -> dict[str, float]:
        """Raw device axes -> each stick direction in [-1, 1] (+1 = right / up), inverted and deadbanded."""
        out = {}
        for name, a in self.sticks.items():
            v = float(raw_axes[a.axis]) if a.axis < len(raw_axes) else 0.0
            v = clamp(-v if a.invert else v, -1.0, 1.0)
            out[name] = apply_deadband(v, a.deadband)
        return out

    def apply(self, raw_axes: Sequence[float], buttons: Sequence[bool]) -> Stick:
        """Raw device state -> MANUAL_CONTROL through the stick mode. Neutral (buttons still reported) while
        the deadman is released."""
        mask = 0
        for i, pressed in enumerate(buttons[:16]):
            if pressed:
                mask |= 1 << i
        if self.deadman_button is not None:
            held = self.deadman_button < len(buttons) and bool(buttons[self.deadman_button])
            if not held:
                return Stick(buttons=mask)
        stick = self.stick_values(raw_axes)
        unit = {axis: stick[direction] for axis, direction in stick_mode_axes(self.stick_mode).items()}
        return stick_from_unit(unit["x"], unit["y"], unit["z"], unit["r"], mask)


def _number(path: str | Path, key: str, v: Any, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise MappingError(path, key, f"must be a number, got {v!r}")
    if not lo <= float(v) < hi:
        raise MappingError(path, key, f"must be in [{lo}, {hi}), got {v}")
    return float(v)


def _index(path: str | Path, key: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise MappingError(path, key, f"must be a non-negative integer index, got {v!r}")
    return v


def _check_keys(path: str | Path, where: str, data: Any, allowed: set[str], required: set[str]) -> dict:
    if not isinstance(data, dict):
        raise MappingError(path, where or "", f"must be a mapping, got {type(data).__name__}")
    prefix = f"{where}." if where else ""
    for k in data:
        if k not in allowed:
            raise MappingError(path, f"{prefix}{k}", f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for k in sorted(required):
        if k not in data:
            raise MappingError(path, f"{prefix}{k}", "required key is missing")
    return data


def parse_mapping(raw: Any, path: str | Path = "<memory>", stick_mode: int = DEFAULT_STICK_MODE) -> Mapping:
    """A pad file's content -> :class:`Mapping` flown in ``stick_mode`` (ValueError unless 1..4)."""
    stick_mode_axes(stick_mode)
    if isinstance(raw, dict) and "axes" in raw:
        raise MappingError(path, "axes", "the per-function axes (x, y, z, r) of older mapping files are gone: give "
                                         "sticks.left_x, left_y, right_x, right_y (the raw axis of each stick, "
                                         "inverted so that right and up read +1); what each stick does is the "
                                         "QGroundControl stick mode, formation joystick --stick-mode 1-4 (default 2)")
    top = _check_keys(path, "", raw, {"deadband", "deadman_button", "sticks"}, {"sticks"})
    deadband = _number(path, "deadband", top.get("deadband", 0.0), 0.0, 1.0)
    deadman = top.get("deadman_button")
    if deadman is not None:
        deadman = _index(path, "deadman_button", deadman)
    sticks_raw = _check_keys(path, "sticks", top["sticks"], set(STICKS), set(STICKS))
    sticks: dict[str, AxisMap] = {}
    for name in STICKS:
        where = f"sticks.{name}"
        a = _check_keys(path, where, sticks_raw[name], {"axis", "invert", "deadband"}, {"axis"})
        invert = a.get("invert", False)
        if not isinstance(invert, bool):
            raise MappingError(path, f"{where}.invert", f"must be true or false, got {invert!r}")
        band = _number(path, f"{where}.deadband", a["deadband"], 0.0, 1.0) if "deadband" in a else deadband
        sticks[name] = AxisMap(_index(path, f"{where}.axis", a["axis"]), invert, band)
    used: dict[int, str] = {}
    for name, am in sticks.items():
        if am.axis in used:
            raise MappingError(path, f"sticks.{name}.axis", f"axis {am.axis} is already used by sticks.{used[am.axis]}")
        used[am.axis] = name
    return Mapping(str(path), sticks, deadman, stick_mode)


def load_mapping(path: str | Path | None = None, stick_mode: int = DEFAULT_STICK_MODE) -> Mapping:
    """Read a pad file; ``None`` means the default file (or the built-in default if it is absent)."""
    if path is None:
        p = default_mapping_path()
        if not p.is_file():
            return parse_mapping(DEFAULT_MAPPING, "<built-in default mapping>", stick_mode)
    else:
        p = Path(path)
    return parse_mapping(read_yaml(p, MappingError), p, stick_mode)
