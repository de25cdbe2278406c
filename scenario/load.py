"""YAML read once at the edge into the frozen dataclasses of :mod:`scenario.model`.

Every problem names the file, the key and what is wrong; unknown keys are errors. Only shape and
type are checked here. Whether the scenario can be flown (rigidity, realizability, performance
bounds, free space, physical consistency) is the job of :mod:`control.checks`, on the arrays
:func:`scenario.adapt.check_spec` builds.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from mavio.errors import UrlError
from mavio.urls import parse_url
from scenario.model import (
    FAULT_KINDS,
    ConfigError,
    Edge,
    Fault,
    FaultError,
    FormationSpec,
    GroundControl,
    Human,
    HumanSegment,
    Navigation,
    Obstacle,
    Origin,
    Safety,
    Scenario,
    Simulation,
    Vehicles,
    Workspace,
)
from scenario.yamlfile import read_yaml

# ---------------------------------------------------------------------------------------------
# Parsing helpers: each one names the key it reads.


class _Reader:
    def __init__(self, path: str | Path) -> None:
        self.path = path

    def fail(self, key: str, problem: str) -> ConfigError:
        return ConfigError(self.path, key, problem)

    def section(self, data: Any, key: str, allowed: set[str], required: set[str]) -> dict[str, Any]:
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise self.fail(key, f"must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise self.fail(f"{key}.{unknown[0]}" if key else unknown[0],
                            f"unknown key (allowed: {', '.join(sorted(allowed))})")
        missing = sorted(required - set(data))
        if missing:
            raise self.fail(f"{key}.{missing[0]}" if key else missing[0], "required key is missing")
        return data

    def number(self, data: dict, key: str, where: str, default: float | None = None,
               positive: bool = False, nonneg: bool = False) -> float:
        full = f"{where}.{key}" if where else key
        if key not in data:
            if default is None:
                raise self.fail(full, "required key is missing")
            return float(default)
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(full, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(full, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.fail(full, f"must be > 0, got {v}")
        if nonneg and v < 0:
            raise self.fail(full, f"must be >= 0, got {v}")
        return v

    def integer(self, data: dict, key: str, where: str, default: int | None = None,
                minimum: int | None = None) -> int:
        full = f"{where}.{key}" if where else key
        if key not in data:
            if default is None:
                raise self.fail(full, "required key is missing")
            return default
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(full, f"must be an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.fail(full, f"must be >= {minimum}, got {v}")
        return v

    def choice(self, data: dict, key: str, where: str, options: tuple[str, ...], default: str) -> str:
        full = f"{where}.{key}"
        v = data.get(key, default)
        if v not in options:
            raise self.fail(full, f"must be one of {', '.join(options)}, got {v!r}")
        return v

    def boolean(self, data: dict, key: str, where: str, default: bool) -> bool:
        v = data.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(f"{where}.{key}", f"must be true or false, got {v!r}")
        return v

    def vector(self, v: Any, full: str) -> tuple[float, float, float]:
        """An [x, y, z] point or vector."""
        x, y, z = self.numbers(v, full, 3)
        return x, y, z

    def pair(self, v: Any, full: str) -> tuple[float, float]:
        a, b = self.numbers(v, full, 2)
        return a, b

    def numbers(self, v: Any, full: str, length: int) -> tuple[float, ...]:
        if not isinstance(v, (list, tuple)) or len(v) != length:
            raise self.fail(full, f"must be a list of {length} numbers, got {v!r}")
        out = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                raise self.fail(full, f"must be a list of {length} finite numbers, got {v!r}")
            out.append(float(x))
        return tuple(out)

    def vectors(self, v: Any, full: str, count: int | None = None) -> tuple[tuple[float, float, float], ...]:
        if not isinstance(v, (list, tuple)) or (count is not None and len(v) != count):
            n = f"{count} " if count is not None else ""
            raise self.fail(full, f"must be a list of {n}[x, y, z] points")
        return tuple(self.vector(p, f"{full}[{k}]") for k, p in enumerate(v))


def _parse(raw: Any, path: str | Path) -> Scenario:
    r = _Reader(path)
    top = r.section(raw, "", {"name", "description", "origin", "workspace", "formation", "navigation",
                               "human", "simulation", "vehicles", "safety", "gcs", "faults"},
                    {"name", "origin", "workspace", "formation", "navigation"})
    name = top["name"]
    if not isinstance(name, str) or not name:
        raise r.fail("name", "must be a non-empty string")
    description = top.get("description", "")
    if not isinstance(description, str):
        raise r.fail("description", "must be a string")

    o = r.section(top["origin"], "origin", {"latitude_deg", "longitude_deg", "altitude_m"},
                  {"latitude_deg", "longitude_deg", "altitude_m"})
    origin = Origin(r.number(o, "latitude_deg", "origin"), r.number(o, "longitude_deg", "origin"),
                    r.number(o, "altitude_m", "origin"))
    if not -90 <= origin.latitude_deg <= 90:
        raise r.fail("origin.latitude_deg", f"must be within [-90, 90], got {origin.latitude_deg}")
    if not -180 <= origin.longitude_deg <= 180:
        raise r.fail("origin.longitude_deg", f"must be within [-180, 180], got {origin.longitude_deg}")

    w = r.section(top["workspace"], "workspace", {"center_m", "radius_m", "floor_z_m", "obstacles"},
                  {"center_m", "radius_m", "floor_z_m"})
    obstacles = []
    obs_raw = w.get("obstacles", [])
    if not isinstance(obs_raw, list):
        raise r.fail("workspace.obstacles", "must be a list")
    for k, ob in enumerate(obs_raw):
        where = f"workspace.obstacles[{k}]"
        ob = r.section(ob, where, {"center_m", "radius_m"}, {"center_m", "radius_m"})
        obstacles.append(Obstacle(r.vector(ob["center_m"], f"{where}.center_m"),
                                  r.number(ob, "radius_m", where, positive=True)))
    workspace = Workspace(r.vector(w["center_m"], "workspace.center_m"),
                          r.number(w, "radius_m", "workspace", positive=True),
                          r.number(w, "floor_z_m", "workspace"), tuple(obstacles))

    f = r.section(top["formation"], "formation",
                  {"edges", "enclosing_radius_m", "d_low_m", "d_up_m", "rho_inf_m", "lambda_per_s", "k_e",
                   "feedforward", "upper_bound", "offsets_m", "successors"},
                  {"edges", "enclosing_radius_m", "d_low_m", "d_up_m", "rho_inf_m", "lambda_per_s", "k_e"})
    edges_raw = f["edges"]
    if not isinstance(edges_raw, list) or not edges_raw:
        raise r.fail("formation.edges", "must be a non-empty list of [i, j, distance_m]")
    edges = []
    seen: set[tuple[int, int]] = set()
    for k, e in enumerate(edges_raw):
        full = f"formation.edges[{k}]"
        if (not isinstance(e, (list, tuple)) or len(e) != 3 or any(isinstance(x, bool) for x in e)
                or not isinstance(e[0], int) or not isinstance(e[1], int)
                or not isinstance(e[2], (int, float))):
            raise r.fail(full, f"must be [i, j, distance_m] with integer vehicle indices, got {e!r}")
        i, j, d = int(e[0]), int(e[1]), float(e[2])
        if i == j or i < 0 or j < 0:
            raise r.fail(full, f"needs two different non-negative vehicle indices, got {i}, {j}")
        if not (math.isfinite(d) and d > 0):
            raise r.fail(full, f"distance must be a positive number, got {e[2]!r}")
        key = (min(i, j), max(i, j))
        if key in seen:
            raise r.fail(full, f"edge ({i}, {j}) is listed twice")
        seen.add(key)
        edges.append(Edge(i, j, d))
    n_from_edges = 1 + max(max(e.i, e.j) for e in edges)
    offsets = None
    if "offsets_m" in f:
        offsets = r.vectors(f["offsets_m"], "formation.offsets_m", n_from_edges)
    succ_raw = f.get("successors", [])
    if (not isinstance(succ_raw, list) or any(isinstance(x, bool) or not isinstance(x, int) for x in succ_raw)):
        raise r.fail("formation.successors", f"must be a list of vehicle indices, got {succ_raw!r}")
    bad = [x for x in succ_raw if not 1 <= x < n_from_edges]
    if bad:
        raise r.fail("formation.successors", f"names {bad}: successors are follower indices 1..{n_from_edges - 1} "
                                             "(vehicle 0 is the leader)")
    if len(set(succ_raw)) != len(succ_raw):
        raise r.fail("formation.successors", f"lists a vehicle twice: {succ_raw}")
    formation = FormationSpec(
        edges=tuple(edges),
        enclosing_radius_m=r.number(f, "enclosing_radius_m", "formation", positive=True),
        d_low_m=r.number(f, "d_low_m", "formation", nonneg=True),
        d_up_m=r.number(f, "d_up_m", "formation", positive=True),
        rho_inf_m=r.number(f, "rho_inf_m", "formation", positive=True),
        lambda_per_s=r.number(f, "lambda_per_s", "formation", positive=True),
        k_e=r.number(f, "k_e", "formation", positive=True),
        feedforward=r.choice(f, "feedforward", "formation", ("leader", "all"), "all"),
        upper_bound=r.choice(f, "upper_bound", "formation", ("corrected", "as_printed"), "corrected"),
        offsets_m=offsets,
        successors=tuple(int(x) for x in succ_raw),
    )

    nv = r.section(top["navigation"], "navigation",
                   {"k", "k_nf", "normalize", "max_speed_m_s", "vehicle_max_speed_m_s", "slow_radius_m",
                    "max_accel_m_s2", "waypoint_tolerance_m", "waypoints_m", "start_m", "hold_after_last_s"},
                   {"k", "waypoints_m", "start_m"})
    waypoints = r.vectors(nv["waypoints_m"], "navigation.waypoints_m")
    if not waypoints:
        raise r.fail("navigation.waypoints_m", "needs at least one waypoint")
    navigation = Navigation(
        k=r.number(nv, "k", "navigation", positive=True),
        k_nf=r.number(nv, "k_nf", "navigation", default=0.75, positive=True),
        normalize=r.boolean(nv, "normalize", "navigation", True),
        max_speed_m_s=r.number(nv, "max_speed_m_s", "navigation", default=2.0, positive=True),
        vehicle_max_speed_m_s=r.number(nv, "vehicle_max_speed_m_s", "navigation",
                                       default=1.5 * r.number(nv, "max_speed_m_s", "navigation", default=2.0),
                                       positive=True),
        slow_radius_m=r.number(nv, "slow_radius_m", "navigation", default=3.0, positive=True),
        max_accel_m_s2=r.number(nv, "max_accel_m_s2", "navigation", default=1.0, positive=True),
        waypoint_tolerance_m=r.number(nv, "waypoint_tolerance_m", "navigation", default=1.0, positive=True),
        waypoints_m=waypoints,
        start_m=r.vector(nv["start_m"], "navigation.start_m"),
        hold_after_last_s=r.number(nv, "hold_after_last_s", "navigation", default=15.0, nonneg=True),
    )
    if navigation.vehicle_max_speed_m_s < navigation.max_speed_m_s:
        raise r.fail("navigation.vehicle_max_speed_m_s", "must be >= navigation.max_speed_m_s")
    if navigation.k <= 1:
        raise r.fail("navigation.k", f"must be > 1 (eq. 8), got {navigation.k}")

    h = r.section(top.get("human"), "human",
                  {"max_speed_m_s", "frame", "timeout_s", "deadband", "clearance_band_m", "profile"}, set())
    band = r.pair(h.get("clearance_band_m", [0.5, 2.5]), "human.clearance_band_m")
    if not 0 <= band[0] < band[1]:
        raise r.fail("human.clearance_band_m", f"must be [low, high] with 0 <= low < high, got {list(band)}")
    profile = []
    prof_raw = h.get("profile", [])
    if not isinstance(prof_raw, list):
        raise r.fail("human.profile", "must be a list of {t_s, duration_s, velocity_m_s}")
    for k, seg in enumerate(prof_raw):
        where = f"human.profile[{k}]"
        seg = r.section(seg, where, {"t_s", "duration_s", "velocity_m_s"}, {"t_s", "duration_s", "velocity_m_s"})
        profile.append(HumanSegment(r.number(seg, "t_s", where, nonneg=True),
                                    r.number(seg, "duration_s", where, positive=True),
                                    r.vector(seg["velocity_m_s"], f"{where}.velocity_m_s")))
    profile.sort(key=lambda s: s.t_s)
    for a, b in zip(profile, profile[1:], strict=False):
        if b.t_s < a.t_s + a.duration_s - 1e-9:
            raise r.fail("human.profile", f"segments overlap: one starts at {b.t_s} s before the one at "
                                          f"{a.t_s} s ends")
    deadband = r.number(h, "deadband", "human", default=0.05, nonneg=True)
    if deadband >= 1:
        raise r.fail("human.deadband", f"must be < 1 (a fraction of full stick), got {deadband}")
    human = Human(
        max_speed_m_s=r.number(h, "max_speed_m_s", "human", default=1.5, positive=True),
        frame=r.choice(h, "frame", "human", ("world", "heading"), "world"),
        timeout_s=r.number(h, "timeout_s", "human", default=0.5, positive=True),
        deadband=deadband,
        clearance_band_m=band,
        profile=tuple(profile),
    )
    for k, seg in enumerate(human.profile):
        if float(np.linalg.norm(seg.velocity_m_s)) > human.max_speed_m_s + 1e-9:
            raise r.fail(f"human.profile[{k}].velocity_m_s",
                         f"speed exceeds human.max_speed_m_s = {human.max_speed_m_s}")

    s = r.section(top.get("simulation"), "simulation", {"rate_hz", "max_duration_s", "log_rate_hz"}, set())
    simulation = Simulation(r.number(s, "rate_hz", "simulation", default=100.0, positive=True),
                            r.number(s, "max_duration_s", "simulation", default=300.0, positive=True),
                            r.number(s, "log_rate_hz", "simulation", default=20.0, positive=True))

    v = r.section(top.get("vehicles"), "vehicles",
                  {"count", "system_ids", "links", "position_source", "local_offsets_m", "radius_m",
                   "position_sigma_m", "brake_accel_m_s2"}, set())
    count = r.integer(v, "count", "vehicles", default=n_from_edges, minimum=2)
    if count != n_from_edges:
        raise r.fail("vehicles.count", f"is {count} but formation.edges name {n_from_edges} vehicles")
    ids_raw = v.get("system_ids", list(range(1, count + 1)))
    if (not isinstance(ids_raw, list) or len(ids_raw) != count
            or any(isinstance(x, bool) or not isinstance(x, int) or not 1 <= x <= 254 for x in ids_raw)):
        raise r.fail("vehicles.system_ids", f"must be a list of {count} integers in 1..254")
    if len(set(ids_raw)) != count:
        raise r.fail("vehicles.system_ids", "system ids must be unique")
    links_raw = v.get("links", [])
    if not isinstance(links_raw, list) or any(not isinstance(x, str) for x in links_raw):
        raise r.fail("vehicles.links", "must be a list of link URLs (udpout:HOST:PORT, tcp://HOST:PORT, ...)")
    if links_raw and len(links_raw) != count:
        raise r.fail("vehicles.links", f"has {len(links_raw)} URLs for {count} vehicles")
    for k, url in enumerate(links_raw):
        try:
            parse_url(url)  # the ground station's vehicle links: any kind, pymavlink or MAVSDK spelling
        except UrlError as exc:
            raise r.fail(f"vehicles.links[{k}]", str(exc)) from None
    position_source = r.choice(v, "position_source", "vehicles", ("global", "local"), "global")
    local_offsets = None
    if "local_offsets_m" in v:
        local_offsets = r.vectors(v["local_offsets_m"], "vehicles.local_offsets_m", count)
    if position_source == "local" and local_offsets is None:
        raise r.fail("vehicles.local_offsets_m", "is required when position_source is local")
    vehicles = Vehicles(count, tuple(ids_raw), tuple(links_raw), position_source, local_offsets,
                        r.number(v, "radius_m", "vehicles", default=0.4, positive=True),
                        r.number(v, "position_sigma_m", "vehicles", default=0.0, nonneg=True),
                        r.number(v, "brake_accel_m_s2", "vehicles", default=2.5, positive=True))

    sf = r.section(top.get("safety"), "safety",
                   {"warn_bound_ratio", "hold_bound_ratio", "land_bound_ratio", "min_pair_distance_m",
                    "stale_telemetry_s", "geofence_margin_m", "max_tilt_deg", "tracking_error_xy_m_s",
                    "tracking_error_z_m_s", "max_yaw_rate_rad_s", "tracking_time_s", "max_link_loss",
                    "setpoint_timeout_s", "contact_margin_m", "max_relative_speed_m_s", "max_late_ticks",
                    "max_tick_late_s", "land_clearance_m", "on_vehicle_loss", "restart_margin_m"}, set())
    safety = Safety(r.number(sf, "warn_bound_ratio", "safety", default=0.8, positive=True),
                    r.number(sf, "hold_bound_ratio", "safety", default=0.9, positive=True),
                    r.number(sf, "land_bound_ratio", "safety", default=0.97, positive=True),
                    r.number(sf, "min_pair_distance_m", "safety", default=formation.d_low_m, nonneg=True),
                    r.number(sf, "stale_telemetry_s", "safety", default=1.0, positive=True),
                    r.number(sf, "geofence_margin_m", "safety", default=0.0, nonneg=True),
                    r.number(sf, "max_tilt_deg", "safety", default=45.0, positive=True),
                    r.number(sf, "tracking_error_xy_m_s", "safety", default=2.0, positive=True),
                    r.number(sf, "tracking_error_z_m_s", "safety", default=1.0, positive=True),
                    r.number(sf, "max_yaw_rate_rad_s", "safety", default=0.5, positive=True),
                    r.number(sf, "tracking_time_s", "safety", default=1.0, positive=True),
                    r.number(sf, "max_link_loss", "safety", default=0.2, positive=True),
                    r.number(sf, "setpoint_timeout_s", "safety", default=1.1, positive=True),
                    r.number(sf, "contact_margin_m", "safety", default=0.1, nonneg=True),
                    r.number(sf, "max_relative_speed_m_s", "safety", default=0.2, positive=True),
                    r.integer(sf, "max_late_ticks", "safety", default=3, minimum=1),
                    r.number(sf, "max_tick_late_s", "safety", default=0.25, positive=True),
                    r.number(sf, "land_clearance_m", "safety", default=3.0, positive=True),
                    r.choice(sf, "on_vehicle_loss", "safety", ("land_all", "continue"), "continue"),
                    r.number(sf, "restart_margin_m", "safety", default=0.1, nonneg=True))
    if not safety.max_tilt_deg < 90:
        raise r.fail("safety.max_tilt_deg", f"must be < 90, got {safety.max_tilt_deg}")
    if not safety.max_link_loss < 1:
        raise r.fail("safety.max_link_loss", f"must be a fraction < 1, got {safety.max_link_loss}")
    if not safety.warn_bound_ratio <= safety.hold_bound_ratio <= safety.land_bound_ratio:
        raise r.fail("safety", "needs warn_bound_ratio <= hold_bound_ratio <= land_bound_ratio")

    g = r.section(top.get("gcs"), "gcs", {"rate_hz", "takeoff_altitude_m", "ready_timeout_s",
                                          "command_timeout_s", "command_retries", "hover_tolerance_m"}, set())
    gcs = GroundControl(r.number(g, "rate_hz", "gcs", default=20.0, positive=True),
                        r.number(g, "takeoff_altitude_m", "gcs", default=3.0, positive=True),
                        r.number(g, "ready_timeout_s", "gcs", default=60.0, positive=True),
                        r.number(g, "command_timeout_s", "gcs", default=1.0, positive=True),
                        r.integer(g, "command_retries", "gcs", default=3, minimum=0),
                        r.number(g, "hover_tolerance_m", "gcs", default=0.3, positive=True))
    if not 1 <= gcs.rate_hz <= 50:
        raise r.fail("gcs.rate_hz", f"must be within 1..50 Hz, got {gcs.rate_hz}")

    faults = _parse_faults(r, top.get("faults", []), count)
    return Scenario(name=name, path=str(path), origin=origin, workspace=workspace, formation=formation,
                    navigation=navigation, human=human, simulation=simulation, vehicles=vehicles,
                    safety=safety, gcs=gcs, description=description, faults=faults)


def _parse_faults(r: _Reader, raw: Any, count: int) -> tuple[Fault, ...]:
    if not isinstance(raw, list):
        raise r.fail("faults", "must be a list of {t_s, kind, vehicle, ...}")
    out = []
    for k, item in enumerate(raw):
        where = f"faults[{k}]"
        item = r.section(item, where, {"t_s", "kind", "vehicle", "duration_s", "motor", "thrust_factor", "mode",
                                       "velocity_m_s"}, {"t_s", "kind"})
        kind = r.choice(item, "kind", where, FAULT_KINDS, "")
        vehicle = item.get("vehicle")
        if vehicle is not None and (isinstance(vehicle, bool) or not isinstance(vehicle, int)
                                    or not 0 <= vehicle < count):
            raise r.fail(f"{where}.vehicle", f"must be a vehicle index 0..{count - 1}, got {vehicle!r}")
        try:
            out.append(Fault(
                t_s=r.number(item, "t_s", where, nonneg=True), kind=kind, vehicle=vehicle,
                duration_s=r.number(item, "duration_s", where, positive=True) if "duration_s" in item else None,
                motor=r.integer(item, "motor", where, minimum=0) if kind == "motor" else None,
                thrust_factor=(r.number(item, "thrust_factor", where, default=0.0, nonneg=True)
                               if kind == "motor" else None),
                mode=item.get("mode") if kind == "mode" else None,
                velocity_m_s=(r.vector(item["velocity_m_s"], f"{where}.velocity_m_s")
                              if kind == "gust" and "velocity_m_s" in item else None)))
        except FaultError as exc:  # the model's own rule, named by the key it came from
            raise r.fail(f"{where}.{exc.field}", exc.problem) from None
    return tuple(sorted(out, key=lambda f: f.t_s))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file. Raises ConfigError naming file, key and problem."""
    p = Path(path)
    raw = read_yaml(p, ConfigError)
    if not isinstance(raw, dict):
        raise ConfigError(p, "", "must be a YAML mapping at top level")
    return _parse(raw, p)


def parse_scenario(data: dict[str, Any], path: str = "<memory>") -> Scenario:
    """Validate an already-loaded mapping (for tests and generated scenarios)."""
    return _parse(data, path)
