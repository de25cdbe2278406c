"""The only Scenario-to-arrays adapter: the pure-math objects of ``control`` from a validated scenario.

- :func:`control_spec` / :func:`controller_from_scenario`: what the ground station and the in-process
  loop fly (:class:`control.law.ControlSpec`, bounds tightened by the position uncertainty);
- :func:`check_spec` / :func:`check_scenario`: what ``formation check`` judges
  (:class:`control.checks.CheckSpec`, the scenario's own bounds);
- :func:`require_flyable`: the same verdict for the commands that fly (:class:`ScenarioRefused`);
- :func:`world_from_scenario`: the vehicle world the simulator flies in (:class:`scenario.world.World`);
- :func:`figure_spec`: what the run figures of :mod:`rundir` need (the same for truth and estimates);
- :func:`human_velocity_at`: the scripted human input u(t).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from control.checks import CheckSpec, Finding, check_all
from control.law import ControlSpec, FormationController
from control.navigation import SphereWorld
from control.ppc import Bounds, distance_uncertainty
from rundir.figures import FigureSpec
from scenario.model import ConfigError, Scenario
from scenario.world import World


def sphere_world(scenario: Scenario) -> SphereWorld:
    """The leader's free space: the workspace inflated by the enclosing radius r_c (eq. 8 domain)."""
    w = scenario.workspace
    centers, radii = obstacle_arrays(scenario)
    return SphereWorld.inflated(center=w.center_m, wall_radius=w.radius_m, obstacle_centers=centers,
                                obstacle_radii=radii, floor_z=w.floor_z_m, r_c=scenario.formation.enclosing_radius_m)


def edge_arrays(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edge_i, edge_j, d*) as arrays, in the order of ``formation.edges``."""
    edges = scenario.formation.edges
    return (np.array([e.i for e in edges], dtype=np.intp), np.array([e.j for e in edges], dtype=np.intp),
            np.array([e.distance_m for e in edges], dtype=float))


def flown_bounds(scenario: Scenario) -> Bounds:
    """The PPC bounds the controller flies: the scenario's, tightened by the pair-distance uncertainty
    u = 3 sqrt(2) vehicles.position_sigma_m (d_low + u, d_up - u, rho_inf - u; identical when sigma = 0),
    so that true edge errors stay inside the scenario's bounds while estimates are off by up to u
    (``position_uncertainty`` in :mod:`control.checks`)."""
    f = scenario.formation
    _, _, d = edge_arrays(scenario)
    return Bounds(d_star=d, d_low=f.d_low_m, d_up=f.d_up_m, rho_inf=f.rho_inf_m, lam=f.lambda_per_s).tightened(
        distance_uncertainty(scenario.vehicles.position_sigma_m))


def obstacle_arrays(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(centres (M, 3), radii (M,)) of the true obstacles, mission ENU metres."""
    obs = scenario.workspace.obstacles
    return (np.array([o.center_m for o in obs], dtype=float).reshape(-1, 3),
            np.array([o.radius_m for o in obs], dtype=float))


def control_spec(scenario: Scenario) -> ControlSpec:
    """What the formation controller flies (eq. 8-21) for this scenario."""
    f, nav = scenario.formation, scenario.navigation
    i, j, _ = edge_arrays(scenario)
    return ControlSpec(
        n=scenario.n_vehicles, edge_i=i, edge_j=j, bounds=flown_bounds(scenario),
        k_e=f.k_e, feedforward=f.feedforward, world=sphere_world(scenario), k=nav.k, k_nf=nav.k_nf,
        normalize=nav.normalize, max_speed=nav.max_speed_m_s, vehicle_max_speed=nav.vehicle_max_speed_m_s,
        slow_radius=nav.slow_radius_m, max_accel=nav.max_accel_m_s2,
        waypoints=np.array(nav.waypoints_m, dtype=float), waypoint_tolerance=nav.waypoint_tolerance_m,
        human_band=scenario.human.clearance_band_m,
        max_relative_speed=scenario.safety.max_relative_speed_m_s)


def replanned_control_spec(scenario: Scenario, spec: CheckSpec, extra_centers: np.ndarray | None = None,
                           extra_radii: np.ndarray | None = None, goal_offset: np.ndarray | None = None,
                           nav_point: str = "leader") -> ControlSpec:
    """What the controller flies after a re-plan (issue 15): the re-planned formation ``spec`` (its
    numbering, new leader = vertex 0; edges and d* from :func:`control.replan.replan`) with the
    scenario's bounds (tightened by u, as :func:`flown_bounds`), gains and waypoints, in a world that
    also holds the spheres ``extra_centers`` / ``extra_radii`` exactly as given (NOT inflated by r_c):
    obstacles of the leader's configuration space, such as where the leader must not be for a
    follower to stay clear of a lost vehicle (:func:`gcs.replanning.lost_vehicle_spheres`).
    ``goal_offset``: the centroid's offset from the new leader (``ControlSpec.goal_offset``); ``nav_point``:
    where the navigation function is evaluated (``ControlSpec.nav_point``)."""
    base = control_spec(scenario)
    f = scenario.formation
    edges = np.asarray(spec.edges, dtype=np.intp).reshape(-1, 2)
    bounds = Bounds(d_star=np.asarray(spec.d_star, dtype=float), d_low=f.d_low_m, d_up=f.d_up_m,
                    rho_inf=f.rho_inf_m, lam=f.lambda_per_s).tightened(
        distance_uncertainty(scenario.vehicles.position_sigma_m))
    world = base.world
    if extra_centers is not None and len(extra_centers):
        world = replace(world, obstacle_centers=np.vstack([world.obstacle_centers,
                                                           np.asarray(extra_centers, dtype=float).reshape(-1, 3)]),
                        obstacle_radii=np.concatenate([world.obstacle_radii,
                                                       np.asarray(extra_radii, dtype=float).reshape(-1)]))
    return replace(base, n=int(spec.n), edge_i=edges[:, 0].copy(), edge_j=edges[:, 1].copy(), bounds=bounds,
                   world=world, leader=0, nav_point=nav_point,
                   goal_offset=None if goal_offset is None else np.asarray(goal_offset, dtype=float).reshape(3))


def controller_from_scenario(scenario: Scenario) -> FormationController:
    """A fresh :class:`control.law.FormationController` on :func:`control_spec`."""
    return FormationController(control_spec(scenario))


def human_velocity_at(scenario: Scenario, t_s: float) -> np.ndarray:
    """The scripted human velocity u(t) (mission ENU) at mission time t_s; zero outside every segment."""
    for seg in scenario.human.profile:
        if seg.t_s <= t_s < seg.t_s + seg.duration_s:
            return np.array(seg.velocity_m_s, dtype=float)
    return np.zeros(3)


def check_spec(scenario: Scenario) -> CheckSpec:
    """The scenario as the numbers :mod:`control.checks` judges (its own bounds, not the flown ones)."""
    f, w, nv, v, sf = scenario.formation, scenario.workspace, scenario.navigation, scenario.vehicles, scenario.safety
    i, j, d = edge_arrays(scenario)
    centers, radii = obstacle_arrays(scenario)
    return CheckSpec(
        n=int(scenario.n_vehicles), edges=np.stack([i, j], axis=1).astype(int).reshape(-1, 2), d_star=d,
        d_low=float(f.d_low_m), d_up=float(f.d_up_m), rho_inf=float(f.rho_inf_m), r_c=float(f.enclosing_radius_m),
        upper_bound=str(f.upper_bound),
        offsets=None if f.offsets_m is None else np.asarray(f.offsets_m, dtype=float),
        wall_center=np.asarray(w.center_m, dtype=float), wall_radius=float(w.radius_m), floor_z=float(w.floor_z_m),
        obs_centers=centers, obs_radii=radii,
        start=np.asarray(nv.start_m, dtype=float), waypoints=np.asarray(nv.waypoints_m, dtype=float).reshape(-1, 3),
        k=float(nv.k), k_nf=float(nv.k_nf), normalize=bool(nv.normalize), max_speed=float(nv.max_speed_m_s),
        waypoint_tolerance=float(nv.waypoint_tolerance_m), horizon_s=float(scenario.simulation.max_duration_s),
        radius=float(v.radius_m), sigma=float(v.position_sigma_m), brake_accel=float(v.brake_accel_m_s2),
        vehicle_max_speed=float(nv.vehicle_max_speed_m_s), contact_margin=float(sf.contact_margin_m),
        setpoint_timeout_s=float(sf.setpoint_timeout_s), stale_telemetry_s=float(sf.stale_telemetry_s),
        max_relative_speed=float(sf.max_relative_speed_m_s), rate_hz=float(scenario.gcs.rate_hz),
        land_clearance=float(sf.land_clearance_m))


def check_scenario(scenario: Scenario) -> list[Finding]:
    """Every finding of :func:`control.checks.check_all` for this scenario (``formation check``)."""
    return check_all(check_spec(scenario))


class ScenarioRefused(ConfigError):
    """A scenario that fails ``formation check``: refused like a bad file; ``failed`` names the checks."""

    def __init__(self, path: str, failed: list[Finding]) -> None:
        self.failed = failed
        names = ", ".join(f.name for f in failed)
        details = "; ".join(f"FAIL {f.name}: {f.detail}" for f in failed)
        super().__init__(path, "", f"refused: fails formation check ({names}); nothing was started. {details}")


def require_flyable(scenario: Scenario) -> None:
    """Raise :class:`ScenarioRefused` (a ConfigError) when any check of ``formation check`` fails."""
    failed = [f for f in check_scenario(scenario) if not f.ok]
    if failed:
        raise ScenarioRefused(scenario.path, failed)


def world_from_scenario(scenario: Scenario) -> World:
    """The vehicle world of a scenario, with its scripted fault timeline (``scenario.faults``) for the
    simulator to apply."""
    o = scenario.origin
    ws = scenario.workspace
    ground = np.asarray(scenario.ground_positions(), dtype=float)
    obstacles, radii = obstacle_arrays(scenario)
    return World(float(o.latitude_deg), float(o.longitude_deg), float(o.altitude_m), ground, obstacles,
                 radii, float(ws.floor_z_m), tuple(scenario.faults))


def figure_spec(scenario: Scenario) -> FigureSpec:
    """The formation graph, bounds, obstacles and waypoints of ``scenario`` as the arrays the summary.json
    figures need (:func:`rundir.summarize`), for the simulator's truth and the ground station's estimates alike."""
    f, nav = scenario.formation, scenario.navigation
    i, j, d_star = edge_arrays(scenario)
    centers, radii = obstacle_arrays(scenario)
    return FigureSpec(
        edge_i=i, edge_j=j, d_star_m=d_star, d_low_m=f.d_low_m, d_up_m=f.d_up_m, rho_inf_m=f.rho_inf_m,
        lambda_per_s=f.lambda_per_s, obstacle_centers_m=centers, obstacle_radii_m=radii,
        waypoints_m=np.array(nav.waypoints_m), waypoint_tolerance_m=nav.waypoint_tolerance_m,
        feedforward=f.feedforward)
