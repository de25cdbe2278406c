"""Stick values and the gamepad mapping file (``configs/joystick.yaml``) of ``formation joystick``.

A mapping says which raw device axis drives each MANUAL_CONTROL axis (x forward, y right, z up,
r yaw), whether it is inverted, the deadband, and an optional deadman button. Raw axes are in
[-1, 1] as SDL2 reports them (stick up / left is negative). Every problem names the file and the
key; unknown keys are errors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenario.yamlfile import KeyedFileError, read_yaml

AXES = ("x", "y", "z", "r")
NEUTRAL_Z = 500

# Mirrors configs/joystick.yaml (a test keeps them equal); used when the file is not shipped,
# e.g. in a non-editable install that has no configs/ folder.
DEFAULT_MAPPING: dict[str, Any] = {
    "deadband": 0.08,
    "deadman_button": None,
    "axes": {
        "x": {"axis": 1, "invert": True},
        "y": {"axis": 0, "invert": False},
        "z": {"axis": 4, "invert": True},
        "r": {"axis": 3, "invert": False},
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
    path: str
    axes: dict[str, AxisMap]  # keys: x, y, z, r
    deadman_button: int | None

    def max_axis(self) -> int:
        return max(a.axis for a in self.axes.values())

    def apply(self, raw_axes: Sequence[float], buttons: Sequence[bool]) -> Stick:
        """Raw device state -> stick. Neutral (buttons still reported) while the deadman is released."""
        mask = 0
        for i, pressed in enumerate(buttons[:16]):
            if pressed:
                mask |= 1 << i
        if self.deadman_button is not None:
            held = self.deadman_button < len(buttons) and bool(buttons[self.deadman_button])
            if not held:
                return Stick(buttons=mask)
        unit = {}
        for name, a in self.axes.items():
            v = float(raw_axes[a.axis]) if a.axis < len(raw_axes) else 0.0
            v = clamp(-v if a.invert else v, -1.0, 1.0)
            unit[name] = apply_deadband(v, a.deadband)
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


def parse_mapping(raw: Any, path: str | Path = "<memory>") -> Mapping:
    top = _check_keys(path, "", raw, {"deadband", "deadman_button", "axes"}, {"axes"})
    deadband = _number(path, "deadband", top.get("deadband", 0.0), 0.0, 1.0)
    deadman = top.get("deadman_button")
    if deadman is not None:
        deadman = _index(path, "deadman_button", deadman)
    axes_raw = _check_keys(path, "axes", top["axes"], set(AXES), set(AXES))
    axes: dict[str, AxisMap] = {}
    for name in AXES:
        where = f"axes.{name}"
        a = _check_keys(path, where, axes_raw[name], {"axis", "invert", "deadband"}, {"axis"})
        invert = a.get("invert", False)
        if not isinstance(invert, bool):
            raise MappingError(path, f"{where}.invert", f"must be true or false, got {invert!r}")
        band = _number(path, f"{where}.deadband", a["deadband"], 0.0, 1.0) if "deadband" in a else deadband
        axes[name] = AxisMap(_index(path, f"{where}.axis", a["axis"]), invert, band)
    used: dict[int, str] = {}
    for name, a in axes.items():
        if a.axis in used:
            raise MappingError(path, f"axes.{name}.axis", f"axis {a.axis} is already used by axes.{used[a.axis]}")
        used[a.axis] = name
    return Mapping(str(path), axes, deadman)


def load_mapping(path: str | Path | None = None) -> Mapping:
    """Read a mapping file; ``None`` means the default file (or the built-in default if it is absent)."""
    if path is None:
        p = default_mapping_path()
        if not p.is_file():
            return parse_mapping(DEFAULT_MAPPING, "<built-in default mapping>")
    else:
        p = Path(path)
    return parse_mapping(read_yaml(p, MappingError), p)
