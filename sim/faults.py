"""Scripted faults applied by the simulator at their simulated time (``faults:`` in a scenario).

Each fault is a :class:`scenario.model.Fault` (``t_s``, ``kind``,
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

Deferred (``FaultRunner(deferred=True)``, ``formation sim --faults-on-sigusr1``): the timeline's ``t_s``
count from the simulated time of :meth:`FaultRunner.arm` instead of the start, and nothing fires before
it; arming is an event of kind ``faults_armed`` (``detail.t_ref_s``). A harness that knows when a fault
should come (``formation bench faults``: 20 s after the ground station engaged the formation, an event
the simulator never sees) arms it then.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from scenario.model import Fault


def fault_detail(f: Fault) -> dict[str, Any]:
    """The fault as the detail of its truth-log event."""
    d: dict[str, Any] = {"fault": f.kind, "t_s": f.t_s}
    if f.duration_s is not None:
        d["duration_s"] = f.duration_s
    if f.kind == "motor":
        d["motor"], d["thrust_factor"] = f.motor, f.thrust_factor
    elif f.kind == "mode":
        d["mode"] = f.mode
    elif f.kind == "gust":
        d["velocity_enu_m_s"] = list(f.velocity_m_s or ())
    return d


def scripted_faults(items: Sequence[Fault], count: int) -> tuple[Fault, ...]:
    """The faults (each checked on construction, :class:`scenario.model.Fault`) for ``count`` vehicles,
    sorted by time (stable)."""
    for k, f in enumerate(items):
        if not isinstance(f, Fault):
            raise ValueError(f"fault {k}: must be a scenario.model.Fault, got {type(f).__name__}")
        if f.vehicle is not None and not f.vehicle < count:
            raise ValueError(f"fault {k}: vehicle must be an index 0..{count - 1}, got {f.vehicle!r}")
    return tuple(sorted(items, key=lambda f: f.t_s))


class FaultRunner:
    """Applies a fault timeline to a fleet and its autopilots as simulated time passes.

    ``silent(i)`` tells the server whether vehicle i's radio is dead now. ``tick(t)`` is called
    once per physics chunk; a fault starts in the first chunk that ends at or after its ``t_s``
    (so within ``chunk_s``, 10 ms by default, of the scripted time).
    """

    def __init__(self, faults: Sequence[Fault], fleet: Any, autopilots: Sequence[Any],
                 emit: Callable[[int | None, str, Any], None], deferred: bool = False) -> None:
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
        self._ends: list[tuple[float, int, Fault]] = []  # (t_end, order, fault)
        self._order = 0
        self._silent = [0] * n  # active silent faults per vehicle (float('inf') ends never)
        self._gusts: list[Fault] = []
        self.applied: list[dict[str, Any]] = []
        # the simulated time the timeline counts from: 0 (the start), or None until arm() when deferred
        self.t_ref_s: float | None = None if deferred else 0.0

    @property
    def active(self) -> bool:
        return bool(self.pending or self._ends)

    def silent(self, i: int) -> bool:
        return self._silent[i] > 0

    def arm(self, t: float) -> bool:
        """Start a deferred timeline at simulated time ``t``: every fault's t_s now counts from ``t``.
        Returns False (and does nothing) when the timeline is not deferred or is already armed."""
        if self.t_ref_s is not None:
            return False
        self.t_ref_s = float(t)
        self.pending = [replace(f, t_s=round(f.t_s + self.t_ref_s, 6)) for f in self.pending]
        self.emit(None, "faults_armed", {"t_ref_s": round(self.t_ref_s, 3), "faults": len(self.pending)})
        return True

    def tick(self, t: float) -> None:
        if self.t_ref_s is None:  # deferred and not armed yet: nothing fires
            return
        eps = 1e-9
        while self._ends and self._ends[0][0] <= t + eps:
            _, _, f = self._ends.pop(0)
            self._end(f)
        while self.pending and self.pending[0].t_s <= t + eps:
            f = self.pending.pop(0)
            self._start(f, t)

    def _schedule_end(self, f: Fault) -> None:
        if f.duration_s is None:
            return
        self._ends.append((f.t_s + f.duration_s, self._order, f))
        self._order += 1
        self._ends.sort()

    def _start(self, f: Fault, t: float) -> None:
        detail = fault_detail(f)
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

    def _end(self, f: Fault) -> None:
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
        detail = fault_detail(f)
        detail["phase"] = "end"
        self.emit(i, "fault", detail)

    def _health(self, i: int) -> list[float]:
        return [float(v) for v in self.fleet.motor_health[i]]

    def _apply_gusts(self) -> None:
        n = self.fleet.n
        off = np.zeros((n, 3))
        for g in self._gusts:
            e, nn, u = g.velocity_m_s  # type: ignore[misc]
            ned = np.array([nn, e, -u])
            if g.vehicle is None:
                off += ned
            else:
                off[g.vehicle] += ned
        for i in range(n):
            self.fleet.set_wind_offset(i, off[i])
