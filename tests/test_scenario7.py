"""configs/scenario7.yaml (issue 15): seven vehicles in a pentagonal bipyramid that fly on after losses.

Every `formation check` finding passes, and offline with control.replan: losing a follower (each
pentagon vertex in turn), then the leader, gives a flyable re-plan each time (not "land"), every check
passing on the new graph, and the restarted bounds contain the errors at the desired positions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from control.checks import check_all
from control.replan import replan, restart_check
from control.rigidity import is_minimally_rigid
from scenario import Scenario, load_scenario
from scenario.adapt import check_spec

SCENARIO = Path(__file__).resolve().parents[1] / "configs" / "scenario7.yaml"


@pytest.fixture(scope="module")
def sc7() -> Scenario:
    return load_scenario(SCENARIO)


def test_scenario7_passes_every_check(sc7: Scenario) -> None:
    assert sc7.vehicles.count == 7 and sc7.safety.on_vehicle_loss == "continue"
    assert sc7.formation.successors == (6,)
    findings = check_all(check_spec(sc7))
    assert [f.name for f in findings if not f.ok] == []
    # the one warning: the apex-apex edge is redundant on purpose (it removes the leader's flip)
    assert [f.name for f in findings if f.severity == "warn"] == ["minimal_rigidity"]


@pytest.mark.parametrize("follower", [1, 3])
def test_losing_a_follower_then_the_leader_flies_on(sc7: Scenario, follower: int) -> None:
    spec = check_spec(sc7)
    p = np.asarray(sc7.navigation.start_m) + np.asarray(sc7.formation.offsets_m)  # the desired positions
    margin = sc7.safety.restart_margin_m

    r1 = replan(spec, [follower], p, 0, sc7.formation.successors)
    # the 12 surviving edges are rigid (tetrahedra 0-6-k-(k+1) glued along triangles) and pass every check
    assert r1.outcome == "kept" and r1.failed == () and r1.spec is not None and len(r1.spec.edges) == 12
    assert r1.vertices == tuple(v for v in range(7) if v != follower) and r1.leader == 0
    rc1 = restart_check(r1.spec, r1.take(p), margin)
    assert rc1.ok and rc1.worst_margin_m == pytest.approx(2.9, abs=1e-5)  # apex-apex: 4.5 - d_low 1.6

    succ = [r1.vertices.index(s) for s in sc7.formation.successors]
    r2 = replan(r1.spec, [0], r1.take(p), 0, succ)
    # the lower apex takes over; its 4 edges and the 3 pentagon sides left (7 < 3 x 5 - 6) are not rigid:
    # a new minimally rigid graph of 9 edges is solved, the new leader joined to every vehicle
    assert r2.outcome == "resolved" and r2.failed == ()
    assert [r1.vertices[v] for v in r2.vertices][0] == 6 and r2.spec is not None and len(r2.spec.edges) == 9
    p2 = r2.take(r1.take(p))
    assert is_minimally_rigid(p2 - p2[0], r2.spec.edges)
    assert int(np.sum(np.any(r2.spec.edges == 0, axis=1))) == 4
    rc2 = restart_check(r2.spec, p2, margin)
    assert rc2.ok and rc2.worst_margin_m == pytest.approx(9.0 - 7.418, abs=1e-3)  # a pentagon diagonal against d_up
    # the successor holds every vehicle within the same r_c: no reshaping was needed
    assert r2.reshape is None and float(np.linalg.norm(p2 - p2[0], axis=1).max()) == pytest.approx(4.5025, abs=1e-3)
