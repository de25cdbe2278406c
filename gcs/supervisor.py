"""Safety supervisor: turns what the ground station sees into warn / hold / land decisions.

Checked every control tick (thresholds from ``scenario.safety``):

- per-edge bound ratio (|e|/rho on the violated side): warn, hold all, land all;
- minimum pair distance below ``min_pair_distance_m``: hold all (then land);
- geofence: outside the workspace sphere shrunk by ``geofence_margin_m`` or below the floor plus
  the margin: hold all (then land);
- stale telemetry: a vehicle whose newest position is older than ``stale_telemetry_s / 2`` (vehicle
  seconds) is *silent* and one older than ``stale_telemetry_s`` is *lost*: either way hold all, then
  land (with the default 1 s, the others hold within 0.5 s + one control tick of the last position);
- a vehicle that has left GUIDED/OFFBOARD (a pilot took over, a failsafe fired): lost; hold, land;
- a vehicle that cannot fly (motor loss, loss of control): tilted beyond ``max_tilt_deg`` (45 deg,
  more than any velocity controller commands), or not following its command for ``tracking_time_s``
  vehicle seconds: horizontal velocity error > ``tracking_error_xy_m_s``, vertical >
  ``tracking_error_z_m_s`` (against every command of the last second), or turning faster than
  ``max_yaw_rate_rad_s`` while commanded a yaw rate of 0 (a weak rotor leaves a yaw torque the others
  cannot cancel: the vehicle spins): lost; hold all, then land;
- a degraded downlink: more than ``max_link_loss`` of a vehicle's packets missing (MAVLink sequence
  numbers over the last 200 arrivals): hold all, then land, before late positions can break a bound.

The supervisor only decides; the mission acts and logs. Warnings are reported once per crossing.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from scenario.model import Safety, Workspace


class Level(enum.IntEnum):
    OK = 0
    WARN = 1
    HOLD = 2
    LAND = 3


@dataclass
class Decision:
    level: Level = Level.OK
    reasons: list[str] = field(default_factory=list)
    # per reason: the vehicles (indices into the health list) it is about, and whether it says that
    # vehicle is lost (silent, tilted, off its command, degraded link, out of the offboard mode): what
    # safety.on_vehicle_loss continue needs to tell a lost vehicle from a formation in trouble
    culprits: list[frozenset[int]] = field(default_factory=list)
    loss: list[bool] = field(default_factory=list)

    def raise_to(self, level: Level, reason: str, culprits: frozenset[int] = frozenset(), loss: bool = False) -> None:
        self.level = max(self.level, level)
        self.reasons.append(reason)
        self.culprits.append(culprits)
        self.loss.append(loss)

    def lost(self) -> set[int]:
        """The vehicles some reason declares lost."""
        return {k for c, lo in zip(self.culprits, self.loss, strict=True) if lo for k in c}

    def about_vehicles(self) -> bool:
        """Every reason names the vehicles it is about (a loss, a bound ratio on an edge, a pair distance,
        a vehicle outside the geofence): one of them may be a vehicle being lost (a weak motor breaks a
        bound before it counts as not following its command), which a hold tells."""
        return bool(self.reasons) and all(bool(c) for c in self.culprits)

    def explained_by(self, lost: set[int]) -> bool:
        """Every reason is a loss of a vehicle in ``lost`` or is about one (a bound ratio on its edge, a pair
        distance with it, it outside the geofence): the rest of the formation is fine."""
        return bool(lost) and all(bool(c & lost) for c in self.culprits)


@dataclass(frozen=True)
class VehicleHealth:
    """What the supervisor needs per vehicle."""

    sysid: int
    position_age_s: float  # vehicle seconds since the last position sample
    in_offboard: bool  # GUIDED / OFFBOARD
    mode_name: str
    tilt_rad: float = 0.0  # from ATTITUDE
    not_following_s: float = 0.0  # vehicle seconds it has been off its velocity command
    tracking_error: str = ""  # what is off (for the reason)
    link_loss: float = 0.0  # fraction of its recent packets missing


LATE_POSITION_S = 0.25  # a position this old (vehicle seconds) is named in every reason: likely the cause


class Supervisor:
    def __init__(self, safety: Safety, workspace: Workspace) -> None:
        self.safety = safety
        self.workspace = workspace
        self._warned: set[str] = set()
        self.last = Decision()  # the newest decision, for the view (``--view``)

    def check(self, positions_enu: np.ndarray, health: list[VehicleHealth],
              max_bound_ratio: float | None = None, worst_edge: tuple[int, int] | None = None,
              check_modes: bool = True) -> Decision:
        s = self.safety
        d = Decision()
        for k, h in enumerate(health):
            me = frozenset({k})
            if h.position_age_s > s.stale_telemetry_s:
                d.raise_to(Level.HOLD, f"vehicle {h.sysid} lost: no position for {h.position_age_s:.1f} s "
                                       f"(> stale_telemetry_s {s.stale_telemetry_s:g})", me, True)
            elif h.position_age_s > s.stale_telemetry_s / 2:
                d.raise_to(Level.HOLD, f"vehicle {h.sysid} lost: no position for {h.position_age_s:.2f} s "
                                       f"(> stale_telemetry_s/2 = {s.stale_telemetry_s / 2:g})", me, True)
            if h.tilt_rad > np.radians(s.max_tilt_deg):
                d.raise_to(Level.HOLD, f"vehicle {h.sysid} lost: tilted {np.degrees(h.tilt_rad):.0f} deg "
                                       f"(> {s.max_tilt_deg:g}: loss of control, motor failure?)", me, True)
            if h.not_following_s >= s.tracking_time_s:
                d.raise_to(Level.HOLD, f"vehicle {h.sysid} lost: not following its velocity command for "
                                       f"{h.not_following_s:.1f} s ({h.tracking_error}; motor failure?)", me, True)
            if h.link_loss > s.max_link_loss:
                d.raise_to(Level.HOLD, f"vehicle {h.sysid} link degraded: {100 * h.link_loss:.0f} % of its "
                                       f"packets lost (> {100 * s.max_link_loss:.0f} %)", me, True)
            if check_modes and not h.in_offboard:
                d.raise_to(Level.HOLD, f"vehicle {h.sysid} lost: left the offboard mode (now {h.mode_name})", me, True)
        p = np.asarray(positions_enu, dtype=float)
        n = len(p)
        if n >= 2:
            diff = p[:, None, :] - p[None, :, :]
            dist = np.linalg.norm(diff, axis=-1)
            dist[np.arange(n), np.arange(n)] = np.inf
            k = int(np.argmin(dist))
            i, j = divmod(k, n)
            if dist[i, j] < s.min_pair_distance_m:
                d.raise_to(Level.HOLD, f"pair distance {health[i].sysid if i < len(health) else i}-"
                                       f"{health[j].sysid if j < len(health) else j} = {dist[i, j]:.2f} m "
                                       f"< min_pair_distance_m {s.min_pair_distance_m:g}", frozenset({i, j}))
        late = [h for h in health if LATE_POSITION_S < h.position_age_s <= s.stale_telemetry_s]
        ws = self.workspace
        r = np.linalg.norm(p - np.asarray(ws.center_m), axis=1)
        limit = ws.radius_m - s.geofence_margin_m
        for i in np.nonzero(r > limit)[0].tolist():
            d.raise_to(Level.HOLD, f"geofence: vehicle {health[i].sysid} is {r[i]:.1f} m from the workspace "
                                   f"centre (> {limit:g})", frozenset({i}))
        floor = ws.floor_z_m + s.geofence_margin_m
        for i in np.nonzero(p[:, 2] < floor)[0].tolist():
            d.raise_to(Level.HOLD, f"geofence: vehicle {health[i].sysid} at z = {p[i, 2]:.2f} m below the floor "
                                   f"{floor:g}", frozenset({i}))
        if max_bound_ratio is not None:
            edge = f" on edge {worst_edge}" if worst_edge is not None else ""
            on = frozenset(worst_edge) if worst_edge is not None else frozenset()
            stale_edge = worst_edge is not None and any(
                0 <= k < len(health) and health[k].position_age_s > LATE_POSITION_S for k in worst_edge)
            if max_bound_ratio >= s.land_bound_ratio and stale_edge:
                # the ratio rests on an old position: hold (then land) rather than land at once
                d.raise_to(Level.HOLD, f"bound ratio {max_bound_ratio:.3f}{edge} >= land_bound_ratio "
                                       f"{s.land_bound_ratio:g} on a late position: hold first", on)
            elif max_bound_ratio >= s.land_bound_ratio:
                d.raise_to(Level.LAND, f"bound ratio {max_bound_ratio:.3f}{edge} >= land_bound_ratio "
                                       f"{s.land_bound_ratio:g}", on)
            elif max_bound_ratio >= s.hold_bound_ratio:
                d.raise_to(Level.HOLD, f"bound ratio {max_bound_ratio:.3f}{edge} >= hold_bound_ratio "
                                       f"{s.hold_bound_ratio:g}", on)
            elif max_bound_ratio >= s.warn_bound_ratio:
                if "bound" not in self._warned:
                    self._warned.add("bound")
                    d.raise_to(Level.WARN, f"bound ratio {max_bound_ratio:.3f}{edge} >= warn_bound_ratio "
                                           f"{s.warn_bound_ratio:g}", on)
            else:
                self._warned.discard("bound")
        if late and d.level >= Level.WARN:
            note = ", ".join(f"vehicle {h.sysid} {h.position_age_s:.2f} s" for h in late)
            d.reasons = [r + f" (late positions: {note})" for r in d.reasons]
        self.last = d
        return d
