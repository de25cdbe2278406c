"""How the in-process loop (``formation simulate``, ``formation sweep --mode inprocess``) reacts to a lost
or faulty vehicle: the models of the ground station's two ``safety.on_vehicle_loss`` reactions
(:mod:`gcs.mission`), ``land_all`` (:class:`LandAll`) and ``continue`` (:class:`Continue`: isolate,
re-plan over the rest, restart the bounds, fly on; issue 15), on the law's view of the vehicles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scenario.model import Scenario

# The in-process model of the ground station's hold-and-land reaction to a lost or faulty vehicle (gcs.mission,
# ``land_all`` of safety.on_vehicle_loss, and any abort of ``continue``): a vehicle we no longer hear may still
# fly its last setpoint until its own setpoint timeout, so the others fly with it (the escort); then everyone
# reachable holds for HOLD_BEFORE_LAND_S (gcs.mission.MissionOptions.hold_before_land_s), moves at CLEAR_SPEED_M_S
# to at least safety.land_clearance_m horizontally from where each lost vehicle stopped (predicted: last seen
# position + its last command until the timeout + braking at vehicles.brake_accel_m_s2), and lands vertically at
# LAND_SPEED_M_S. A faulty vehicle we still hear (motor, mode) is landed first. A breach without a lost vehicle:
# hold, then land.
HOLD_BEFORE_LAND_S = 3.0
CLEAR_SPEED_M_S = 1.0  # gcs.mission.MissionOptions.hover_speed_m_s
CLEAR_TIMEOUT_S = 20.0  # land anyway after this long clearing
LAND_SPEED_M_S = 0.5
LAND_TIMEOUT_S = 90.0  # after an abort the run goes on at most this long for the landing


@dataclass
class ReactionView:
    """What the ground station knows when it reacts (the law's view, not the truth)."""

    t: float
    seen: np.ndarray  # (n, 3) ENU, newest position of each vehicle the law has
    last_seen_t: np.ndarray  # (n,) when each was last heard
    last_command: np.ndarray  # (n, 3) ENU, the last command sent to each vehicle
    last_setpoint_t: np.ndarray  # (n,) when each last received a setpoint
    heard: np.ndarray  # (n,) bool: telemetry arrives
    landed: np.ndarray | None = None  # (n,) bool: on the ground (None: the kinematic model, never)
    goal: int = 0  # the formation's current waypoint index (ControlOutput.waypoint_index)
    reached: list[float | None] | None = None  # mission time each waypoint was reached (None: not yet)


class LandAll:
    """``land_all``: escort, hold, clear, land (see above). The seam for other reactions (``continue``: re-plan
    and fly on): an object with ``start(t, lost, why)``, ``active``, ``lost``, ``reason``, ``name``,
    ``commands(view) -> (n, 3) ENU velocity commands`` and ``done(landed) -> bool``."""

    name = "land_all"
    gone: frozenset[int] = frozenset()  # vehicles no longer in the formation (a continue reaction's)

    def __init__(self, n: int, setpoint_timeout_s: float, land_clearance_m: float, brake_accel_m_s2: float,
                 min_pair_distance_m: float = 0.0) -> None:
        self.n = n
        self.timeout_s = setpoint_timeout_s
        self.clearance_m = land_clearance_m
        self.brake = brake_accel_m_s2
        self.min_pair_m = min_pair_distance_m
        self._targets: np.ndarray | None = None
        self.t0: float | None = None
        self.lost: set[int] = set()
        self.reason = ""
        self._escort: tuple[int, np.ndarray, float] | None = None  # (lost vehicle, its velocity, until)
        self._stops: dict[int, np.ndarray] = {}  # predicted rest position of each unheard lost vehicle
        self._hold_until: float | None = None
        self._clear_since: float | None = None
        self._landing = False

    def start(self, t: float, lost: set[int], reason: str, about: set[int] | None = None) -> None:
        if self.t0 is None:
            self.t0, self.reason = t, reason
        self.lost |= lost

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> LandAll:
        sf = scenario.safety
        return cls(scenario.n_vehicles, sf.setpoint_timeout_s, sf.land_clearance_m, scenario.vehicles.brake_accel_m_s2,
                   sf.min_pair_distance_m)

    @property
    def active(self) -> bool:
        """The reaction commands the vehicles (from the first start on)."""
        return self.t0 is not None

    @property
    def aborted(self) -> bool:
        """The fleet is landing for good."""
        return self.t0 is not None

    def commands(self, view: ReactionView) -> np.ndarray:
        t, v = view.t, np.zeros((self.n, 3))
        unheard = [i for i in sorted(self.lost) if not view.heard[i]]
        for i in unheard:  # where an unheard vehicle comes to rest: its last command until its timeout, then brakes
            if i not in self._stops:
                self._stops[i], t_stop = predicted_stop(view, i, self.timeout_s, self.brake)
                if self._escort is None and t < t_stop:
                    self._escort = (i, view.last_command[i].copy(), t_stop)
        if self._escort is not None and t < self._escort[2]:  # fly with it until its own timeout stops it
            v[:] = self._escort[1]
            return v
        if self._hold_until is None:
            self._hold_until = t + HOLD_BEFORE_LAND_S
        faulty_heard = [i for i in self.lost if view.heard[i]]
        for i in faulty_heard:  # a vehicle that cannot fly is landed first
            v[i, 2] = -LAND_SPEED_M_S
        if t < self._hold_until:
            return v
        if not self._landing:
            movable = np.array([k not in self.lost for k in range(self.n)])
            if self._targets is None:  # as the ground station's hold targets: clear of the stops, pairs apart
                self._clear_since = t
                self._targets = clear_targets(view.seen, list(self._stops.values()), self.clearance_m,
                                              self.min_pair_m, movable)
            assert self._clear_since is not None
            vxy, arrived = move_horizontally(view.seen, self._targets, movable)
            if arrived or t - self._clear_since > CLEAR_TIMEOUT_S:
                self._landing = True
            else:
                v[:, :2] += vxy
                return v
        for k in range(self.n):
            if k not in self.lost or view.heard[k]:
                v[k] = (0.0, 0.0, -LAND_SPEED_M_S)
        return v

    def done(self, landed: np.ndarray) -> bool:
        reachable = [i for i in range(self.n) if i not in self.lost]
        return self._landing and bool(np.all(landed[reachable]))


def predicted_stop(view: ReactionView, i: int, setpoint_timeout_s: float, brake_accel_m_s2: float
                   ) -> tuple[np.ndarray, float]:
    """(where unheard vehicle ``i`` comes to rest, when its own setpoint timeout stops it): its last command
    from its last report until the timeout, then braking at ``brake_accel_m_s2``."""
    vel = view.last_command[i]
    t_stop = float(view.last_setpoint_t[i]) + setpoint_timeout_s
    speed = float(np.linalg.norm(vel))
    brake = vel * (speed / (2.0 * brake_accel_m_s2)) if speed > 0 else np.zeros(3)
    return view.seen[i] + vel * max(t_stop - float(view.last_seen_t[i]), 0.0) + brake, t_stop


TARGET_TOLERANCE_M = 0.2  # a vehicle this close (horizontally) to its clearing target has arrived


def clear_targets(seen: np.ndarray, avoid: list[np.ndarray], clearance_m: float, min_pair_m: float,
                  movable: np.ndarray) -> np.ndarray:
    """Hold targets before a vertical landing, as the ground station's (gcs.mission hold targets, gcs.loop.
    separate): each movable vehicle pushed horizontally to ``clearance_m`` from every point of ``avoid``, then
    every pair pushed horizontally at least ``min_pair_m`` apart (two vehicles landing in one column touch:
    seen in process, a vehicle cleared from a lost one's stop into a column 0.5 m beside another's, 1.75 m
    above it, landed on it)."""
    from gcs.loop import separate

    t = np.array(seen, dtype=float)
    for k in np.flatnonzero(movable):
        for a in avoid:
            d = t[k, :2] - np.asarray(a, dtype=float)[:2]
            dist = float(np.hypot(d[0], d[1]))
            if dist < clearance_m:
                away = d / dist if dist > 1e-6 else np.array([1.0, 0.0])
                t[k, :2] = np.asarray(a, dtype=float)[:2] + clearance_m * away
    return separate(t, min_pair_m, movable, horizontal=True) if min_pair_m > 0 else t


def move_horizontally(seen: np.ndarray, targets: np.ndarray, movable: np.ndarray) -> tuple[np.ndarray, bool]:
    """(n, 2) horizontal velocities towards ``targets`` (gain MOVE_GAIN_PER_S, at most CLEAR_SPEED_M_S), and
    whether every movable vehicle is within TARGET_TOLERANCE_M of its target."""
    d = (targets[:, :2] - seen[:, :2]) * movable[:, None]
    dist = np.hypot(d[:, 0], d[:, 1])
    v = d * np.minimum(MOVE_GAIN_PER_S, CLEAR_SPEED_M_S / np.maximum(dist, 1e-9))[:, None]
    return v, bool(np.all(dist <= TARGET_TOLERANCE_M))



# ``continue`` (issue 15): the steps of gcs.mission.Mission._fly_on_steps, on the law's view
MOVE_GAIN_PER_S = 1.0  # a move to a target: velocity = gain x distance, at most CLEAR_SPEED_M_S
MOVE_TIMEOUT_EXTRA_S = 10.0  # a move may take twice its distance at CLEAR_SPEED_M_S plus this
LOST_LAND_EXTRA_S = 20.0  # a lost vehicle still heard is waited for: its altitude / LAND_SPEED_M_S plus this


@dataclass
class Resume:
    """The re-planned formation, ready to fly from the step it is handed over."""

    controller: Any  # control.law.FormationController on the new graph, resumed (new t = 0)
    vertices: list[int]  # original indices of its vertices, the new leader first
    segment: dict[str, Any]  # its segments.json record (gcs.replanning.segment_record)


class Continue:
    """``continue``: fly on without the lost vehicles, as the ground station does (gcs.mission._fly_on_steps):

    1. the escort of a silent vehicle (as :class:`LandAll`), then everyone holds for HOLD_BEFORE_LAND_S
       while a lost vehicle that still hears us descends (LAND);
    2. lost after the hold: the formation vehicles declared lost by the supervisor or unheard; if that
       is every vehicle, or fewer than 2 remain, everyone lands (:class:`LandAll`);
    3. a lost vehicle that still hears us is waited for until it is down (its altitude / LAND_SPEED_M_S
       + LOST_LAND_EXTRA_S; not down by then: it stays an obstacle where it is);
    4. :func:`control.replan.replan` over the rest, every check on the new graph; a lost vehicle not
       down is an obstacle of the navigation point's configuration space
       (:func:`gcs.replanning.lost_vehicle_spheres`); the formation moves clear of it
       (:func:`gcs.replanning.isolation_offset`);
    5. the restart check (u + ``safety.restart_margin_m``); if it fails, a straight move to the desired
       shape (paths checked against min_pair_distance_m and the keep-out radius), then the check again;
    6. a new controller (:func:`scenario.adapt.replanned_control_spec`) resumes the mission from the
       current waypoint with a new t = 0 of its bounds (:class:`Resume`, taken by the loop).

    Any step that fails, a breach without a lost vehicle, or a loss during a landing: everyone lands
    (:class:`LandAll`, which takes the vehicles already lost as lost). Moves fly at most
    CLEAR_SPEED_M_S (the ground station's hover speed) and time out into a landing."""

    name = "continue"

    def __init__(self, scenario: Scenario) -> None:
        from gcs.replanning import segment_record
        from scenario.adapt import check_spec

        self.sc = scenario
        self.n = n = scenario.n_vehicles
        self.spec = check_spec(scenario)  # the formation flown, in its own numbering (vertex k = vertices[k])
        self.vertices = list(range(n))
        self.segments: list[dict[str, Any]] = [segment_record(0, 0.0, self.vertices, self.spec.edges,
                                                              self.spec.d_star, scenario, "initial", [],
                                                              "the scenario's formation")]
        self.losses: list[dict[str, Any]] = []
        self.events: list[str] = []  # what a ground station's events.log would say, with mission times
        self.lost: set[int] = set()  # every vehicle lost so far (original indices)
        self.down: set[int] = set()  # lost and confirmed on the ground
        self.stops: dict[int, np.ndarray] = {}  # where each unheard lost vehicle is predicted to come to rest
        self._land: LandAll | None = None
        self.reason = ""
        self._resume: Resume | None = None
        self._recovery: _Recovery | None = None

    # -- the loop's interface (see LandAll) -----------------------------------------------------
    @property
    def gone(self) -> frozenset[int]:
        return frozenset(self.lost)

    @property
    def active(self) -> bool:
        return self._land is not None or self._recovery is not None

    @property
    def aborted(self) -> bool:
        return self._land is not None

    @property
    def landing(self) -> frozenset[int]:
        """The vehicles commanded to LAND: the lost ones still heard (and not yet down)."""
        out = self.lost - self.down
        if self._recovery is not None:
            out |= self._recovery.heard_lost
        return frozenset(out)

    def start(self, t: float, lost: set[int], reason: str, about: set[int] | None = None) -> None:
        """``lost``: vehicles declared lost or faulty; ``about``: with no ``lost``, the vehicles a reason
        concerns (the edges of a bound breach): it must be explained by a vehicle found lost after the
        hold (a breach of a silent vehicle's edges, seen on its stale position), else everyone lands."""
        if self._land is not None:
            self._land.start(t, lost, reason)
            return
        new = {int(i) for i in lost} - self.lost
        if not lost and not about:  # about no vehicle: land, as the ground station does
            self._abort(t, reason)
            return
        if lost and not new:
            return
        r = self._recovery
        if r is None:
            r = self._recovery = _Recovery(t, reason)
            self.events.append(f"{t:.2f} vehicle loss: {reason}; safety.on_vehicle_loss continue: hold, isolate, "
                               "re-plan")
        elif r.step not in ("escort", "hold"):  # a loss while landing, re-planning or moving: land
            self._abort(t, f"{reason}, during the recovery from the previous loss")
            return
        if new:
            r.declared |= new
        elif about and not any(set(about) <= a for a in r.about):
            r.about.append({int(i) for i in about})
            r.reason = f"{r.reason}; {reason}"

    def commands(self, view: ReactionView) -> np.ndarray:
        if self._land is None:
            assert self._recovery is not None
            v = self._recover(view)
            if v is not None:
                return v
        assert self._land is not None
        return self._land.commands(view)

    def done(self, landed: np.ndarray) -> bool:
        return self._land is not None and self._land.done(landed)

    def take_resume(self) -> Resume | None:
        """The re-planned formation once the recovery is over (then once: None after)."""
        r, self._resume = self._resume, None
        return r

    _flown: Any = None  # gcs.replanning.Recovery of the re-planned formation flown (None: the scenario's)

    def follow_lost(self, seen: np.ndarray, heard: np.ndarray) -> None:
        """Before a step of the re-planned formation: the spheres of each lost vehicle still heard and not
        down follow its newest position (gcs.replanning.Recovery.follow, as the ground station)."""
        if self._flown is not None:
            self._flown.follow({k: seen[k] for k in self._flown.lost_ids if k not in self.down and heard[k]})

    def formation_commands(self, v_formation: np.ndarray) -> np.ndarray:
        """(n, 3): the formation's commands (rows of ``vertices``) and LAND for the lost vehicles."""
        v = np.zeros((self.n, 3))
        v[self.vertices] = v_formation
        for i in self.lost:
            v[i, 2] = -LAND_SPEED_M_S
        return v

    def segments_doc(self, final: str) -> dict[str, Any]:
        """segments.json of the run (:func:`rundir.write_segments`)."""
        return {"n": self.n, "segments": self.segments, "losses": self.losses, "final": final}

    # -- the steps ------------------------------------------------------------------------------
    def _abort(self, t: float, reason: str) -> None:
        self.events.append(f"{t:.2f} landing every vehicle: {reason}")
        # the formation flown last ends where it was held (the recovery's loss), or now
        self.segments[-1]["t_end_s"] = self._recovery.t_loss if self._recovery is not None else t
        self._land = LandAll.for_scenario(self.sc)
        self._land.start(t, set(self.lost) | (self._recovery.declared if self._recovery else set()), reason)
        self.reason = reason
        self._recovery = None

    def _move(self, view: ReactionView, targets: np.ndarray, rows: list[int]) -> tuple[np.ndarray, bool]:
        v = self._hold_commands(view)
        d = targets - view.seen[rows]
        dist = np.linalg.norm(d, axis=1)
        v[rows] = d * np.minimum(MOVE_GAIN_PER_S, CLEAR_SPEED_M_S / np.maximum(dist, 1e-9))[:, None]
        return v, bool(np.all(dist <= self.sc.gcs.hover_tolerance_m))

    def _hold_commands(self, view: ReactionView) -> np.ndarray:
        """The others hold, out of the keep-out radius (horizontally) of every lost or suspect vehicle not
        down, pairs min_pair_distance_m apart (as the ground station's hold targets during a recovery);
        the lost ones still heard descend (LAND)."""
        from gcs.replanning import keep_out_radius

        v = np.zeros((self.n, 3))
        r = self._recovery
        assert r is not None
        for i in self.lost | r.heard_lost:
            v[i, 2] = -LAND_SPEED_M_S
        out = (self.lost | r.declared) - self.down
        avoid = [view.seen[i] if view.heard[i] else self.stops.get(i, view.seen[i]) for i in sorted(out)]
        if avoid:
            sf = self.sc.safety
            movable = np.array([k in self.vertices and k not in out for k in range(self.n)])
            targets = clear_targets(view.seen, avoid, max(keep_out_radius(self.sc), sf.min_pair_distance_m),
                                    sf.min_pair_distance_m, movable)
            vxy, _ = move_horizontally(view.seen, targets, movable)
            v[:, :2] += vxy
        return v

    def _recover(self, view: ReactionView) -> np.ndarray | None:
        """This step's commands, or None after an abort (then LandAll's)."""
        r = self._recovery
        assert r is not None
        t = view.t
        if r.step in ("escort", "hold"):
            # a formation vehicle we no longer hear flies its last command until its own setpoint timeout:
            # the others fly with it (the escort), then hold (found unheard during the hold too)
            for i in self.vertices:
                if not view.heard[i] and i not in self.stops:
                    t_stop = self._predict_stop(view, i)
                    if r.escort is None and t < t_stop:
                        r.escort = (view.last_command[i].copy(), t_stop)
                        r.step = "escort"
            if r.escort is not None and t < r.escort[1]:
                v = np.zeros((self.n, 3))
                v[self.vertices] = r.escort[0]
                return v
            if r.step == "escort":
                r.step, r.until = "hold", t + HOLD_BEFORE_LAND_S
        if r.step == "hold":
            r.heard_lost = {i for i in r.declared if view.heard[i]}
            if t < r.until:
                return self._hold_commands(view)
            return self._after_hold(view)
        if r.step == "land_lost":
            landed = view.landed if view.landed is not None else np.zeros(self.n, dtype=bool)
            if all(landed[i] for i in r.heard_lost) or t >= r.until:
                for i in r.heard_lost:
                    if landed[i]:
                        self.down.add(i)
                        for rec in self.losses:
                            if rec["id"] == i and rec["landed_t_s"] is None:
                                rec["landed_t_s"] = t
                self.events.append(f"{t:.2f} lost vehicle(s) down: {sorted(self.down & r.heard_lost)}; not "
                                   f"confirmed down (obstacles): {sorted(r.heard_lost - self.down)}")
                return self._replan(view)
            return self._hold_commands(view)
        if r.step == "move":
            assert r.targets is not None
            v, arrived = self._move(view, r.targets, r.rec.vertices)
            if arrived:
                return self._after_move(view)
            if t >= r.until:
                self._abort(t, f"re-plan: the {r.move_what} did not arrive within {r.until - r.move_t0:.0f} s")
                return None
            return v
        raise AssertionError(r.step)

    def _predict_stop(self, view: ReactionView, i: int) -> float:
        """Where unheard vehicle ``i`` comes to rest, into ``stops`` (:func:`predicted_stop`); returns the
        time of its timeout."""
        self.stops[i], t_stop = predicted_stop(view, i, self.sc.safety.setpoint_timeout_s,
                                               self.sc.vehicles.brake_accel_m_s2)
        return t_stop

    def _after_hold(self, view: ReactionView) -> np.ndarray | None:
        r = self._recovery
        assert r is not None
        t = view.t
        lost = {i for i in self.vertices if i in r.declared or not view.heard[i]}
        remaining = [i for i in self.vertices if i not in lost]
        if lost and all(not view.heard[i] for i in lost) and not remaining:
            self._abort(t, f"{r.reason}; every vehicle is silent: landing")
            return None
        if not lost:
            self._abort(t, f"{r.reason}; no vehicle found lost after the {HOLD_BEFORE_LAND_S:g} s hold")
            return None
        unexplained = [sorted(a) for a in r.about if not a & lost]
        if unexplained:
            self._abort(t, f"{r.reason}; the vehicles lost after the hold ({sorted(lost)}) do not explain the "
                           f"reasons about {unexplained}")
            return None
        for i in sorted(lost):
            if not view.heard[i] and i not in self.stops:
                self._predict_stop(view, i)
            why = "silent" if not view.heard[i] else "declared lost by the supervisor"
            self.losses.append({"id": i, "sysid": i + 1, "t_s": r.t_loss, "reason": why, "landed_t_s": None})
        self.events.append(f"{t:.2f} lost: {sorted(lost)}; {len(remaining)} remain {remaining}")
        self.lost |= lost
        r.lost_now = lost
        if len(remaining) < 2:
            self._abort(t, f"{len(remaining)} vehicle(s) left after losing {sorted(lost)}: no formation to fly")
            return None
        r.heard_lost = {i for i in lost if view.heard[i]}
        if r.heard_lost:
            alt = max(float(view.seen[i, 2]) - self.sc.workspace.floor_z_m for i in r.heard_lost)
            r.step, r.until = "land_lost", t + max(alt, 0.0) / LAND_SPEED_M_S + LOST_LAND_EXTRA_S
            return self._hold_commands(view)
        return self._replan(view)

    def _replan(self, view: ReactionView) -> np.ndarray | None:
        from control.replan import replan
        from gcs.replanning import isolation, recovery

        r = self._recovery
        assert r is not None
        sc, t = self.sc, view.t
        act = self.vertices
        local_lost = [act.index(k) for k in r.lost_now]
        successors = [act.index(k) for k in sc.formation.successors if k in act]
        plan = replan(self.spec, local_lost, view.seen[act], 0, successors, names=act)
        if not plan.ok or plan.spec is None:
            self._abort(t, "re-plan: cannot fly on: " + "; ".join(
                list(plan.reasons) + [f"{f.name}: {f.detail}" for f in plan.failed]))
            return None
        vertices = [act[v] for v in plan.vertices]
        self.events.append(f"{t:.2f} re-plan: {plan.outcome}, graph {plan.graph} over vehicles {vertices}, leader "
                           f"{vertices[0]} ({plan.leader_rule}); checks "
                           + ", ".join(f"{f.name} {f.severity}" for f in plan.findings))
        # the lost vehicles not down: a heard one where it is, an unheard one where it is predicted to stop
        avoid = {i: view.seen[i] if view.heard[i] else self.stops.get(i, view.seen[i])
                 for i in sorted(self.lost - self.down)}
        rec = recovery(sc, plan, vertices, view.seen, avoid)
        r.plan, r.rec = plan, rec
        if len(rec.lost_points):
            iso = isolation(rec, sc, view.seen, min(view.goal, len(sc.navigation.waypoints_m) - 1))
            if iso is None:
                self._abort(t, "re-plan: no straight move takes the remaining formation clear of the lost "
                               "vehicle(s) inside the workspace")
                return None
            if float(np.linalg.norm(iso.delta_m)) > 0:
                self.events.append(f"{t:.2f} isolation: {iso.detail}")
                return self._start_move(view, view.seen[vertices] + iso.delta_m, "isolation move", "isolate")
        return self._restart(view)

    def _start_move(self, view: ReactionView, targets: np.ndarray, what: str, then: str) -> np.ndarray | None:
        r = self._recovery
        assert r is not None
        dist = float(np.linalg.norm(targets - view.seen[r.rec.vertices], axis=1).max())
        r.step, r.targets, r.move_what, r.move_then = "move", targets, what, then
        r.move_t0, r.until = view.t, view.t + 2.0 * dist / CLEAR_SPEED_M_S + MOVE_TIMEOUT_EXTRA_S
        v, _ = self._move(view, targets, r.rec.vertices)
        return v

    def _after_move(self, view: ReactionView) -> np.ndarray | None:
        r = self._recovery
        assert r is not None
        if r.move_then == "isolate":
            return self._restart(view)
        return self._restart(view, moved=True)

    def _restart(self, view: ReactionView, moved: bool = False) -> np.ndarray | None:
        from control.law import FormationController
        from control.replan import restart_check
        from gcs.replanning import resume_goal, segment_record, shape_goal, straight_move_clearance

        r = self._recovery
        assert r is not None and r.plan is not None and r.plan.spec is not None and r.rec is not None
        t, sf, plan, rec = view.t, self.sc.safety, r.plan, r.rec
        vertices = rec.vertices
        rc = restart_check(plan.spec, view.seen[vertices], rec.restart_margin_m)
        if not rc.ok and not moved:
            goal_p = shape_goal(rec, plan, view.seen)
            pair, near = straight_move_clearance(view.seen[vertices], goal_p, rec.lost_points)
            if pair < sf.min_pair_distance_m or near < rec.keep_out_m:
                self._abort(t, f"re-plan: the straight move to the new shape would bring vehicles {pair:.2f} m "
                               f"from each other or {near:.2f} m from a lost one")
                return None
            self.events.append(f"{t:.2f} restart check where they hold: {rc.detail}; flying to the shape first")
            return self._start_move(view, goal_p, "re-shape move", "restart")
        self.events.append(f"{t:.2f} restart check: {rc.detail}")
        if not rc.ok:
            self._abort(t, f"re-plan: the restarted bounds do not contain the current errors: {rc.detail}")
            return None
        ctrl = FormationController(rec.spec)
        reached: list[float | None] = (list(view.reached) if view.reached is not None
                                       else [None] * len(rec.spec.waypoints))
        # from the current waypoint, or one reached while the lost vehicle was failing (gcs.replanning.resume_goal)
        goal = resume_goal(reached, r.t_loss, sf.stale_telemetry_s + sf.tracking_time_s)
        if goal < min(view.goal, len(reached)):
            self.events.append(f"{t:.2f} waypoint {goal + 1} was reached {r.t_loss - float(reached[goal] or 0):.2f} s "
                               "before the loss was held: the remaining vehicles fly to it again")
        ctrl.resume(t, goal, [x if k < goal else None for k, x in enumerate(reached)])
        # the segment flown ends where the loss was held, or at a silent vehicle's last report
        last = [float(view.last_seen_t[i]) for i in r.lost_now if not view.heard[i]]
        prev = self.segments[-1]
        prev["t_end_s"] = max(min([r.t_loss, *last]), float(prev["t0_s"]))
        seg = segment_record(len(self.segments), t, vertices, plan.spec.edges, plan.spec.d_star, self.sc,
                             str(plan.outcome), sorted(set(prev["lost"]) | r.lost_now),
                             f"lost {sorted(r.lost_now)}: {plan.leader_rule}", plan.nav_point)
        self.segments.append(seg)
        self.events.append(f"{t:.2f} flying on with {vertices} (segment {seg['index']}, t = 0 of its bounds now)")
        self.spec, self.vertices = plan.spec, vertices
        self._resume = Resume(ctrl, vertices, seg)
        self._flown = rec  # a lost vehicle still heard and not down is a moving obstacle (follow_lost)
        self.resumed_after_s = t - r.t_loss
        self._recovery = None
        return self.formation_commands(np.zeros((len(vertices), 3)))

    resumed_after_s = 0.0  # how long the last recovery took (the loop extends its time limit by it)


@dataclass
class _Recovery:
    """The state of one :class:`Continue` recovery."""

    t_loss: float
    reason: str
    step: str = "escort"  # escort, hold, land_lost, move
    until: float = math.inf
    declared: set[int] = field(default_factory=set)  # formation vehicles the supervisor found lost or faulty
    about: list[set[int]] = field(default_factory=list)  # the vehicles of each other reason (a breach's edges)
    heard_lost: set[int] = field(default_factory=set)  # of those, the ones that hear us (they are landed)
    lost_now: set[int] = field(default_factory=set)  # lost in this recovery, after the hold
    escort: tuple[np.ndarray, float] | None = None  # (velocity, until)
    plan: Any = None  # control.replan.Replan
    rec: Any = None  # gcs.replanning.Recovery: the spec, spheres and margins to fly on with
    targets: np.ndarray | None = None
    move_what: str = ""
    move_then: str = ""
    move_t0: float = 0.0


REACTIONS: dict[str, Any] = {"land_all": LandAll.for_scenario, "continue": Continue}
