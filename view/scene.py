"""The static part of the page, from a scenario: obstacles (true and inflated by the enclosing radius
r_c, the leader's free space of eq. 8), the workspace sphere, the floor, the waypoints and the graph."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenario.adapt import figure_spec
from scenario.model import Scenario


@dataclass(frozen=True)
class Scene:
    name: str
    sysids: tuple[int, ...]  # leader first
    obstacle_centers_m: np.ndarray  # (k, 3)
    obstacle_radii_m: np.ndarray  # (k,)
    inflation_m: float  # r_c: the leader's centre stays this far outside every obstacle
    workspace_center_m: np.ndarray  # (3,)
    workspace_radius_m: float
    floor_z_m: float
    waypoints_m: np.ndarray  # (w, 3)
    waypoint_tolerance_m: float
    edge_i: np.ndarray  # (m,)
    edge_j: np.ndarray  # (m,)
    vehicle_radius_m: float

    @property
    def n_vehicles(self) -> int:
        return len(self.sysids)


def scene_from_scenario(scenario: Scenario) -> Scene:
    spec = figure_spec(scenario)
    ws = scenario.workspace
    return Scene(name=scenario.name, sysids=tuple(scenario.vehicles.system_ids),
                 obstacle_centers_m=np.asarray(spec.obstacle_centers_m, dtype=float).reshape(-1, 3),
                 obstacle_radii_m=np.asarray(spec.obstacle_radii_m, dtype=float).reshape(-1),
                 inflation_m=float(scenario.formation.enclosing_radius_m),
                 workspace_center_m=np.asarray(ws.center_m, dtype=float), workspace_radius_m=float(ws.radius_m),
                 floor_z_m=float(ws.floor_z_m), waypoints_m=np.asarray(spec.waypoints_m, dtype=float).reshape(-1, 3),
                 waypoint_tolerance_m=float(spec.waypoint_tolerance_m),
                 edge_i=np.asarray(spec.edge_i, dtype=int), edge_j=np.asarray(spec.edge_j, dtype=int),
                 vehicle_radius_m=float(scenario.vehicles.radius_m))
