"""Scripted faults applied by the simulator at their simulated time (``faults:`` in a scenario).

Each fault is read by duck typing from :class:`scenario.model.Fault` (``t_s``, ``kind``,
``vehicle``, ``duration_s``, ``motor``, ``thrust_factor``, ``mode``, ``velocity_m_s``); ``t_s`` is
simulated seconds since the simulator started. Kinds:

* ``silent``: the vehicle's radio dies: it neither sends nor processes MAVLink (datagrams to it are
  discarded unread, its packets are discarded unsent) for ``duration_s``, or for good when None.
  Its autopilot keeps flying on its own timeouts (GUID_TIMEOUT, COM_OF_LOSS_T, ...).
* ``motor``: rotor ``motor`` (0..3) produces ``thrust_factor`` of its thrust
  (:meth:`sim.fleet.Fleet.set_motor_health`); healthy again after ``duration_s`` if given.
* ``mode``: a pilot takes over with an RC transmitter (sticks centred, throttle mid) and flips the
  mode switch to ``mode`` (a mode name of the simulated autopilot: ArduCopter LOITER, ALT_HOLD,
  STABILIZE, LAND, RTL, BRAKE, ...; PX4 POSCTL, ALTCTL, AUTO.LOITER / HOLD, AUTO.RTL / RTL,
  AUTO.LAND / LAND, ...). The autopilot's own mode rules apply (a refusal is logged); the next
  heartbeat shows the new mode. ``duration_s`` is ignored: the pilot keeps control.
* ``gust``: extra wind ``velocity_m_s`` (mission ENU, m/s) on ``vehicle`` (all vehicles when None)
  for ``duration_s``; overlapping gusts add up.

Every start (and the end of a timed silent / motor / gust fault) is an event: kind ``fault`` with
``detail.fault`` = the kind and ``detail.phase`` = ``start`` or ``end``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

FAULT_KINDS = ("silent", "motor", "mode", "gust")


@dataclass(frozen=True)
class ScriptedFault:
    """One fault, validated (see the module docstring)."""

    t_s: float
    kind: str
    vehicle: int | None
    duration_s: float | None = None
    motor: int | None = None
    thrust_factor: float | None = None
    mode: str | None = None
    velocity_enu_m_s: tuple[float, float, float] | None = None

    def detail(self) -> dict[str, Any]:
        d: dict[str, Any] = {"fault": self.kind, "t_s": self.t_s}
        if self.duration_s is not None:
            d["duration_s"] = self.duration_s
        if self.kind == "motor":
            d["motor"], d["thrust_factor"] = self.motor, self.thrust_factor
        elif self.kind == "mode":
            d["mode"] = self.mode
        elif self.kind == "gust":
            d["velocity_enu_m_s"] = list(self.velocity_enu_m_s or ())
        return d


def _num(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{what} must be a finite number, got {v!r}")
    return float(v)


def scripted_faults(items: Sequence[Any], count: int) -> tuple[ScriptedFault, ...]:
    """Validate duck-typed faults against ``count`` vehicles; sorted by time (stable)."""
    out = []
    for k, f in enumerate(items):
        where = f"fault {k}"
        kind = getattr(f, "kind", None)
        if kind not in FAULT_KINDS:
            raise ValueError(f"{where}: kind must be one of {', '.join(FAULT_KINDS)}, got {kind!r}")
        t = _num(getattr(f, "t_s", None), f"{where}: t_s")
        if t < 0:
            raise ValueError(f"{where}: t_s must be >= 0, got {t}")
        vehicle = getattr(f, "vehicle", None)
        if vehicle is not None and (isinstance(vehicle, bool) or not isinstance(vehicle, int | np.integer)
                                    or not 0 <= int(vehicle) < count):
            raise ValueError(f"{where}: vehicle must be an index 0..{count - 1}, got {vehicle!r}")
        if vehicle is None and kind != "gust":
            raise ValueError(f"{where}: a {kind} fault needs a vehicle")
        vehicle = None if vehicle is None else int(vehicle)
        dur = getattr(f, "duration_s", None)
        if dur is not None:
            dur = _num(dur, f"{where}: duration_s")
            if dur <= 0:
                raise ValueError(f"{where}: duration_s must be > 0, got {dur}")
        motor = factor = mode = vel = None
        if kind == "motor":
            motor = getattr(f, "motor", None)
            if isinstance(motor, bool) or not isinstance(motor, int | np.integer) or not 0 <= motor <= 3:
                raise ValueError(f"{where}: motor must be a rotor index 0..3, got {motor!r}")
            motor = int(motor)
            factor = getattr(f, "thrust_factor", None)
            factor = 0.0 if factor is None else _num(factor, f"{where}: thrust_factor")
            if not 0.0 <= factor <= 1.0:
                raise ValueError(f"{where}: thrust_factor must be within 0..1, got {factor}")
        elif kind == "mode":
            mode = getattr(f, "mode", None)
            if not isinstance(mode, str) or not mode:
                raise ValueError(f"{where}: mode must be a mode name, got {mode!r}")
            mode = mode.upper()
        elif kind == "gust":
            raw = getattr(f, "velocity_m_s", None)
            if raw is None or len(raw) != 3:
                raise ValueError(f"{where}: a gust needs velocity_m_s (3 numbers, mission ENU)")
            vel = tuple(_num(v, f"{where}: velocity_m_s") for v in raw)
            if dur is None:
                raise ValueError(f"{where}: a gust needs duration_s")
        out.append(ScriptedFault(t, kind, vehicle, dur, motor, factor, mode, vel))  # type: ignore[arg-type]
    return tuple(sorted(out, key=lambda f: f.t_s))


class FaultRunner:
    """Applies a fault timeline to a fleet and its autopilots as simulated time passes.

    ``silent(i)`` tells the server whether vehicle i's radio is dead now. ``tick(t)`` is called
    once per physics chunk; a fault starts in the first chunk that ends at or after its ``t_s``
    (so within ``chunk_s``, 10 ms by default, of the scripted time).
    """

    def __init__(self, faults: Sequence[ScriptedFault], fleet: Any, autopilots: Sequence[Any],
                 emit: Callable[[int | None, str, Any], None]) -> None:
        self.fleet = fleet
        self.autopilots = autopilots
        self.emit = emit
        n = fleet.n
        for f in faults:
            if f.kind == "mode" and any(ap.mode_number(f.mode) is None
                                        for ap in (autopilots if f.vehicle is None else [autopilots[f.vehicle]])):
                raise ValueError(f"fault at t = {f.t_s} s: mode {f.mode!r} is not a mode of the "
                                 f"{autopilots[0].NAME} autopilot")
        self.pending = list(faults)
        self._ends: list[tuple[float, int, ScriptedFault]] = []  # (t_end, order, fault)
        self._order = 0
        self._silent = [0] * n  # active silent faults per vehicle (float('inf') ends never)
        self._gusts: list[ScriptedFault] = []
        self.applied: list[dict[str, Any]] = []

    @property
    def active(self) -> bool:
        return bool(self.pending or self._ends)

    def silent(self, i: int) -> bool:
        return self._silent[i] > 0

    def tick(self, t: float) -> None:
        eps = 1e-9
        while self._ends and self._ends[0][0] <= t + eps:
            _, _, f = self._ends.pop(0)
            self._end(f)
        while self.pending and self.pending[0].t_s <= t + eps:
            f = self.pending.pop(0)
            self._start(f, t)

    def _schedule_end(self, f: ScriptedFault) -> None:
        if f.duration_s is None:
            return
        self._ends.append((f.t_s + f.duration_s, self._order, f))
        self._order += 1
        self._ends.sort()

    def _start(self, f: ScriptedFault, t: float) -> None:
        detail = f.detail()
        detail["phase"] = "start"
        i = f.vehicle
        if f.kind == "silent":
            assert i is not None
            self._silent[i] += 1
            self._schedule_end(f)
        elif f.kind == "motor":
            assert i is not None and f.motor is not None and f.thrust_factor is not None
            health = self._health(i)
            health[f.motor] = f.thrust_factor
            self.fleet.set_motor_health(i, health)
            self._schedule_end(f)
        elif f.kind == "mode":
            assert i is not None and f.mode is not None
            ap = self.autopilots[i]
            old = ap.mode_name(ap.mode)
            why = ap.pilot_set_mode(f.mode)
            detail["from"] = old
            detail["result"] = "applied" if why is None else f"refused: {why}"
        elif f.kind == "gust":
            self._gusts.append(f)
            self._apply_gusts()
            self._schedule_end(f)
        self.applied.append({"t_s": round(t, 3), "id": i, **detail})
        self.emit(i, "fault", detail)

    def _end(self, f: ScriptedFault) -> None:
        i = f.vehicle
        if f.kind == "silent":
            assert i is not None
            self._silent[i] -= 1
        elif f.kind == "motor":
            assert i is not None and f.motor is not None
            health = self._health(i)
            health[f.motor] = 1.0
            self.fleet.set_motor_health(i, health)
        elif f.kind == "gust":
            self._gusts.remove(f)
            self._apply_gusts()
        detail = f.detail()
        detail["phase"] = "end"
        self.emit(i, "fault", detail)

    def _health(self, i: int) -> list[float]:
        return [float(v) for v in self.fleet.motor_health[i]]

    def _apply_gusts(self) -> None:
        n = self.fleet.n
        off = np.zeros((n, 3))
        for g in self._gusts:
            e, nn, u = g.velocity_enu_m_s  # type: ignore[misc]
            ned = np.array([nn, e, -u])
            if g.vehicle is None:
                off += ned
            else:
                off[g.vehicle] += ned
        for i in range(n):
            self.fleet.set_wind_offset(i, off[i])
