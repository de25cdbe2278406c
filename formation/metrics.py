"""The summary.json figures of a flight for a scenario: :mod:`rundir.figures` fed from a Scenario.

The figures themselves (pure arrays) and the trajectory reader are in :mod:`rundir`; this module
only turns a :class:`scenario.Scenario` into the :class:`rundir.FigureSpec` they need.
May import: anything below the app layer (``rundir``, ``scenario``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rundir import FigureSpec, Trajectory
from rundir import summarize as summarize_spec
from scenario import Scenario
from scenario.adapt import edge_arrays, obstacle_arrays


def figure_spec(scenario: Scenario) -> FigureSpec:
    """The formation graph, bounds, obstacles and waypoints of ``scenario`` as arrays."""
    f, nav = scenario.formation, scenario.navigation
    i, j, d_star = edge_arrays(scenario)
    centers, radii = obstacle_arrays(scenario)
    return FigureSpec(
        edge_i=i, edge_j=j, d_star_m=d_star, d_low_m=f.d_low_m, d_up_m=f.d_up_m, rho_inf_m=f.rho_inf_m,
        lambda_per_s=f.lambda_per_s,
        obstacle_centers_m=centers, obstacle_radii_m=radii,
        waypoints_m=np.array(nav.waypoints_m), waypoint_tolerance_m=nav.waypoint_tolerance_m,
        feedforward=f.feedforward)


def summarize(traj: Trajectory, scenario: Scenario, *, t_engage_s: float, t_end_s: float | None = None,
              source: str, human_input_s: float = 0.0) -> dict[str, Any]:
    """summary.json figures of issue 2, over the engaged window (:func:`rundir.figures.summarize`)."""
    return summarize_spec(traj, figure_spec(scenario), t_engage_s=t_engage_s, t_end_s=t_end_s, source=source,
                          human_input_s=human_input_s)
