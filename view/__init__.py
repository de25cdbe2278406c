"""The live 3D view in the browser (``--view`` of ``formation gcs``, ``demo`` and ``sim``; ``formation report
RUN --view``): what one moment of a flight looks like (:class:`Frame`), the scene a scenario draws, the
address rule, and the server that shows it.

A shared vocabulary below the parts that show a flight, like :mod:`rundir`: the ground station and the
simulator each hand :class:`Frame` objects to a callable they are given and never know what is behind it;
:class:`view.server.ViewServer` (viser, in a thread of its own) is that callable's owner.

- :mod:`view.frame`    Frame, VehicleRow: one moment (plain numpy, no reference to the flight's objects)
- :mod:`view.scene`    Scene: the static part a scenario draws (obstacles, inflation, workspace, waypoints, edges)
- :mod:`view.address`  ``[HOST:]PORT``, loopback by default, another interface only with an explicit flag
- :mod:`view.server`   ViewServer: the page, live (offer a frame, never block) or replaying a run directory
- :mod:`view.replay`   a run directory as frames at any time

May import: ``control``, ``scenario``, ``rundir``, the standard library, numpy, viser (only in
:mod:`view.server`, loaded when a view starts). Never imports ``gcs``, ``sim``, ``mavio`` or ``formation``:
it holds no link, so the page cannot reach a vehicle.
"""

from view.address import DEFAULT_VIEW, ViewAddressError, check_view_binding, parse_view_address
from view.frame import Frame, VehicleRow
from view.scene import Scene, scene_from_scenario

__all__ = ["DEFAULT_VIEW", "Frame", "Scene", "VehicleRow", "ViewAddressError", "check_view_binding",
           "parse_view_address", "scene_from_scenario"]
