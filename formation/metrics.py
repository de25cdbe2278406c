"""The summary.json figures of a flight for a scenario: :mod:`rundir.figures` fed from a Scenario.

The figures themselves (pure arrays) and the trajectory reader are in :mod:`rundir`; this module
only turns a :class:`scenario.Scenario` into the :class:`rundir.FigureSpec` they need.
May import: anything below the app layer (``rundir``, ``scenario``).
"""

from __future__ import annotations

from typing import Any

from rundir import Trajectory
from rundir import summarize as summarize_spec
from scenario import Scenario
from scenario.adapt import figure_spec


def summarize(traj: Trajectory, scenario: Scenario, *, t_engage_s: float, t_end_s: float | None = None,
              source: str, human_input_s: float = 0.0) -> dict[str, Any]:
    """summary.json figures of issue 2, over the engaged window (:func:`rundir.figures.summarize`)."""
    return summarize_spec(traj, figure_spec(scenario), t_engage_s=t_engage_s, t_end_s=t_end_s, source=source,
                          human_input_s=human_input_s)
