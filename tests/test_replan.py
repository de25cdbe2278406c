"""control.replan: fly on after a vehicle is lost (issue 15), on known frameworks, with numbers."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from control.checks import CheckSpec, check_all
from control.graphs import henneberg_formation
from control.replan import NEAR_DEGENERATE, replan, restart_check
from control.rigidity import edge_lengths, is_infinitesimally_rigid, is_minimally_rigid, rigid_rank
from scenario import load_scenario
from scenario.adapt import check_spec

ROOT = Path(__file__).resolve().parents[1]
D0 = 5 * math.sqrt(6) / 4  # scenario 1: leader (centroid) to follower of the regular tetrahedron of edge 5
UP = np.array([0.0, 0.0, 20.0])  # the formation hovers 20 m up (positions are mission ENU)


@pytest.fixture(scope="module")
def s1() -> CheckSpec:
    return check_spec(load_scenario(ROOT / "configs" / "scenario1.yaml"))


def framework(base: CheckSpec, p: np.ndarray, edges: np.ndarray | list[tuple[int, int]]) -> CheckSpec:
    """A formation on the framework (p, edges), d* its edge lengths, flown in an empty sphere world.

    Bounds chosen so every edge of 1.5..7.5 m is admissible (d_low + rho_inf = 1.5, d_up - rho_inf = 7.5),
    r_c = 8 m, exact positions (sigma 0), no obstacles, the floor 30 m down: only the formation decides the
    findings.
    """
    p = np.asarray(p, dtype=float)
    p = p - p[0]
    e = np.asarray(edges, dtype=int).reshape(-1, 2)
    return replace(base, n=len(p), edges=e, d_star=edge_lengths(p, e), offsets=p, sigma=0.0, d_low=1.0,
                   rho_inf=0.5, d_up=8.0, r_c=8.0, floor_z=-30.0, obs_centers=np.zeros((0, 3)),
                   obs_radii=np.zeros(0))


@pytest.fixture(scope="module")
def h9(s1: CheckSpec) -> CheckSpec:
    """The 9-vertex Henneberg graph of control.graphs (21 = 3 x 9 - 6 edges), leader 0 at the lattice centre."""
    p, e = henneberg_formation(9)
    return framework(s1, p, e)


def degree(spec: CheckSpec, v: int) -> int:
    return int(np.sum(spec.edges == v))


def test_henneberg_fixture_is_minimally_rigid_and_flyable(h9: CheckSpec) -> None:
    assert len(h9.edges) == 21 and is_minimally_rigid(h9.offsets, h9.edges)
    assert [degree(h9, v) for v in range(9)] == [8, 7, 6, 6, 3, 3, 3, 3, 3]
    assert [f.name for f in check_all(h9) if not f.ok] == []


def test_losing_a_degree_3_vertex_keeps_the_graph(h9: CheckSpec) -> None:
    assert degree(h9, 5) == 3
    r = replan(h9, [5], h9.offsets + UP, leader=0)
    assert r.ok and r.outcome == "kept" and r.graph == "kept"
    assert r.vertices == (0, 1, 2, 3, 4, 6, 7, 8) and r.leader == 0
    # 21 - 3 = 18 = 3 x 8 - 6 edges, rank 18: minimally and infinitesimally rigid
    assert (r.induced.edges, r.induced.rank, r.induced.required_rank, r.induced.rank_deficit) == (18, 18, 18, 0)
    assert r.induced.minimal
    sp = r.spec
    assert sp.n == 8 and len(sp.edges) == 18 and is_minimally_rigid(sp.offsets, sp.edges)
    # the same d* on every surviving edge, under the old vertex numbers
    old = {tuple(sorted(map(int, e))): d for e, d in zip(h9.edges, h9.d_star, strict=True)}
    for (a, b), d in zip(sp.edges, sp.d_star, strict=True):
        assert old[tuple(sorted((r.vertices[a], r.vertices[b])))] == d
    np.testing.assert_allclose(sp.offsets, h9.offsets[list(r.vertices)] - h9.offsets[0], atol=1e-12)
    assert r.failed == () and r.reasons == () and len(r.findings) == 19


def test_losing_a_high_degree_vertex_is_detected_and_resolved(h9: CheckSpec) -> None:
    assert degree(h9, 1) == 7
    r = replan(h9, [1], h9.offsets + UP, leader=0)
    # 21 - 7 = 14 edges on 8 vertices: rank 14 of 3 x 8 - 6 = 18, four first-order motions
    assert (r.induced.edges, r.induced.rank, r.induced.required_rank) == (14, 14, 18)
    assert r.induced.rank_deficit == 4 and not r.induced.rigid
    assert r.ok and r.outcome == "resolved" and r.graph == "resolved"
    sp = r.spec
    assert sp.n == 8 and len(sp.edges) == rigid_rank(8) == 18
    assert is_minimally_rigid(sp.offsets, sp.edges)
    desired = h9.offsets[list(r.vertices)] - h9.offsets[0]
    np.testing.assert_allclose(sp.offsets, desired, atol=1e-12)
    np.testing.assert_allclose(sp.d_star, edge_lengths(desired, sp.edges), atol=1e-9)
    # Henneberg type-1 from the leader: 1 edge, a triangle, then 3 per vertex, each one non-degenerate,
    # and every vertex joined to the leader (a flip then keeps every leader distance)
    assert [len(s.neighbours) for s in r.steps] == [1, 2, 3, 3, 3, 3, 3]
    assert min(s.sigma for s in r.steps) >= NEAR_DEGENERATE
    assert degree(sp, 0) == 7
    assert np.all((sp.d_star > sp.d_low + sp.rho_inf) & (sp.d_star < sp.d_up - sp.rho_inf))
    assert r.failed == ()
    flips = next(f for f in r.findings if f.name == "flip_ambiguity")
    assert all(a["leader_shift_m"] < 1e-6 for a in flips.values["ambiguities"])


def test_collinear_rest_cannot_be_resolved_and_lands(s1: CheckSpec) -> None:
    # leader 0 and followers 1, 2 on the x axis, 3 and 4 off it: K5 is rigid, the three left are collinear
    p = np.array([[0, 0, 0], [3, 0, 0], [-3, 0, 0], [0.5, 3, 0.8], [-0.4, 0.9, 3.1]], dtype=float)
    sp = framework(s1, p, [(i, j) for i in range(5) for j in range(i)])
    assert is_infinitesimally_rigid(sp.offsets, sp.edges)[0]
    r = replan(sp, [3, 4], p + UP, leader=0)
    assert not r.ok and r.outcome == "land" and r.graph == "resolved" and r.spec is None
    # the triangle 0-1-2 on a line has rank 2 of 3
    assert (r.induced.edges, r.induced.rank, r.induced.required_rank) == (3, 2, 3)
    (reason,) = r.reasons
    assert "not rigid (rank 2 of 3)" in reason and "sigma = 0 < 0.05 (collinear / coplanar)" in reason


def test_rigid_rest_that_flips_is_resolved(s1: CheckSpec) -> None:
    """The paper's 9-edge graph (ERRATA: minimally rigid, but the leader flips through face 1-3-4) left
    over when vertex 5 is lost: kept as it is it fails flip_ambiguity, so it is re-solved."""
    c = 3 / math.sqrt(8)  # regular tetrahedron of edge 3 on alternate cube corners, leader at its centroid
    p = np.array([[0, 0, 0], [c, c, c], [c, -c, -c], [-c, c, -c], [-c, -c, c], [0, 0, 2.6]])
    paper = [(1, 0), (1, 2), (1, 3), (1, 4), (2, 3), (2, 4), (3, 0), (3, 4), (4, 0)]
    sp = framework(s1, p, [*paper, (5, 0), (5, 1), (5, 2)])
    r = replan(sp, [5], p + UP, leader=0)
    assert r.induced.minimal and r.kept_failed == ("flip_ambiguity",)
    assert r.ok and r.outcome == "resolved" and r.failed == ()
    assert len(r.spec.edges) == 9 and degree(r.spec, 0) == 4  # the leader is joined to every vehicle
    flips = next(f for f in r.findings if f.name == "flip_ambiguity")
    assert flips.severity in ("pass", "warn")
    assert all(a["leader_shift_m"] < 1e-6 for a in flips.values["ambiguities"])


def test_scenario1_losing_each_vehicle(s1: CheckSpec) -> None:
    """K5 (tetrahedron of followers, leader at the centroid) loses each vehicle in turn."""
    pos = s1.offsets + UP
    out = {v: replan(s1, [v], pos, leader=0) for v in range(5)}
    for v, r in out.items():
        print(f"scenario1 loses {v}: {r.outcome} ({r.graph}), leader {r.leader}, max offset "
              f"{r.max_offset_m:.3f} m; {r.leader_rule}; failed {[f.name for f in r.failed]}")
    assert {v: (r.outcome, r.leader, len(r.spec.edges)) for v, r in out.items()} == {
        0: ("kept", 1, 6), 1: ("kept", 0, 6), 2: ("kept", 0, 6), 3: ("kept", 0, 6), 4: ("kept", 0, 6)}
    # losing the leader keeps the followers' tetrahedron (3.062 m from its centroid, inside r_c) and flies
    # its centroid: test_scenario1_leader_loss_navigates_the_centroid
    assert out[0].nav_point == "centroid" and all(out[v].nav_point == "leader" for v in range(1, 5))
    for v in range(1, 5):
        # K4 = 6 = 3 x 4 - 6 edges: minimally rigid, d* unchanged, every check passes
        r = out[v]
        assert r.ok and r.failed == () and r.induced.minimal and r.spec.n == 4 and r.reshape is None
        assert r.vertices == tuple(u for u in range(5) if u != v)
        np.testing.assert_allclose(np.sort(r.spec.d_star), [D0] * 3 + [5.0] * 3, atol=1e-6)
    # without centroid navigation, losing the leader re-shapes: test_scenario1_leader_loss_is_reshaped_and_flies


def test_scenario1_leader_loss_is_reshaped_and_flies(s1: CheckSpec) -> None:
    """The four followers left are a regular tetrahedron of edge 5 m: whichever leads, the other three are
    5 m away, beyond r_c = 4.6 m. The offsets are scaled about the new leader by s = 0.62 instead of landing:
    every distance 3.1 m = r_c - (rho_inf + radius), inside L = 3.089 m (blind-flight spacing 3.039 + 0.05)."""
    pos = s1.offsets + UP
    r = replan(s1, [0], pos, leader=0, centroid_nav=False)
    rs = r.reshape
    print(f"scenario1 loses its leader: {r.outcome} ({r.graph}), leader {r.leader}; {rs.detail}")
    assert r.ok and r.outcome == "reshaped" and r.graph == "kept" and r.reasons == ()
    # the leader rule is unchanged: every follower is D0 = 3.062 m from the lost leader's last position,
    # a tie, so the lowest index leads; no other vehicle would hold the rest within r_c either
    assert r.leader == 1 and r.vertices == (1, 2, 3, 4)
    assert "follower 1 is closest to the lost leader's last known position" in r.leader_rule
    assert "3.062 m" in r.leader_rule
    assert r.leader_alternative is None and r.leader_note.startswith("no remaining vehicle holds every other")
    assert r.max_offset_m == pytest.approx(5.0, abs=1e-6) and r.farthest == 2  # before the reshape
    # the limits: R = 4.6 - (1.1 + 0.4) = 3.1; L = max(1.6 + 1.1, 1.1 + 0.8 + 0.679 + 0.46) + 0.05; H = 5.35
    u = 3 * math.sqrt(2) * 0.16
    assert rs.trigger == ("leader_enclosure",) and rs.method == "scale"
    assert rs.reach_limit_m == pytest.approx(3.1, abs=1e-12)
    assert rs.distance_limits_m == pytest.approx((1.1 + 0.8 + u + 0.46 + 0.05, 6.5 - 1.1 - 0.05), abs=1e-9)
    assert rs.scale_range == pytest.approx((rs.distance_limits_m[0] / 5.0, 0.62), abs=1e-6)
    assert rs.scale == pytest.approx(0.62, abs=1e-6)  # the largest admissible scale
    assert rs.max_offset_m == pytest.approx(3.1, abs=1e-9)
    np.testing.assert_allclose(rs.offset_change_m, [0.0, 1.9, 1.9, 1.9], atol=1e-6)
    assert rs.max_offset_change_m == pytest.approx(1.9, abs=1e-6) and rs.moved_most == 2
    sp = r.spec
    np.testing.assert_allclose(sp.offsets, 0.62 * (s1.offsets[[1, 2, 3, 4]] - s1.offsets[1]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sp.offsets, axis=1), [0.0, 3.1, 3.1, 3.1], atol=1e-6)
    # d* from the new shape, every one admissible with the margin: eq. 16 slack 0.4 m, eq. 17 slack 2.3 m
    np.testing.assert_allclose(sp.d_star, edge_lengths(sp.offsets, sp.edges), atol=1e-12)
    np.testing.assert_allclose(sp.d_star, [3.1] * 6, atol=1e-6)
    assert np.all((sp.d_star > sp.d_low + sp.rho_inf + 0.05) & (sp.d_star < sp.d_up - sp.rho_inf - 0.05))
    assert sp.n == 4 and len(sp.edges) == 6 and is_minimally_rigid(sp.offsets, sp.edges)
    assert r.induced.minimal and r.failed == () and len(r.findings) == 19
    values = {f.name: f.values for f in r.findings}
    assert values["leader_enclosure"]["max_leader_distance_m"] == pytest.approx(3.1, abs=1e-6)
    assert values["blind_flight_gcs_lost"]["margin_m"] == pytest.approx(3.1 - 1.1 - 0.8 - u - 0.46, abs=1e-6)
    # the vehicles are still at the old shape (every edge 1.9 m long): the restarted bounds hold them,
    # rho_up(0) - e = (6.5 - 3.1) - 1.9 = 1.5 m, with the controller's uncertainty u as margin
    rc = restart_check(sp, r.take(pos), margin_m=u)
    assert rc.ok and rc.worst_side == "up" and rc.worst_margin_m == pytest.approx(1.5, abs=1e-6)


def test_reshape_optimises_when_no_uniform_scale_fits(s1: CheckSpec) -> None:
    """A close pair (2.0 m) and a far vehicle (8.106 m from the new leader, r_c = 8): shrinking enough for
    R = 8 - 0.9 = 7.1 m would put the pair below L = 1.81 m (s <= 0.876 < 0.905), so the offsets are
    optimised: vehicle 3 moves 1.006 m straight towards the new leader, the others stay."""
    p = np.array([[0, 0, 0], [1.9, 0, 0], [-2, 3, 0], [-6.2, 0, 0.3], [-2, 3, 2]], dtype=float)
    sp0 = framework(s1, p, [(1, 0), (2, 0), (3, 0), (4, 0), (1, 2), (1, 4), (2, 4), (2, 3), (3, 4)])
    assert is_minimally_rigid(sp0.offsets, sp0.edges) and [f.name for f in check_all(sp0) if not f.ok] == []
    r = replan(sp0, [0], p + UP, leader=0)
    rs = r.reshape
    print(f"optimised reshape: {rs.detail}")
    assert r.ok and r.outcome == "reshaped" and r.graph == "resolved" and r.failed == ()
    assert r.leader == 1 and r.vertices == (1, 2, 3, 4) and "1.900 m" in r.leader_rule
    # the five surviving follower edges are not rigid on 4 vertices and (1,3) is 8.106 m > d_up - rho_inf
    assert (r.induced.edges, r.induced.rank, r.induced.required_rank) == (5, 5, 6)
    assert rs.method == "optimise" and rs.scale is None
    assert rs.trigger == ("leader_enclosure", "re-solve stuck on inadmissible pair distances")
    assert rs.scale_range == pytest.approx((1.81 / 2.0, 7.1 / np.linalg.norm(p[3] - p[1])), abs=1e-9)
    far = float(np.linalg.norm(p[3] - p[1]))
    assert far == pytest.approx(8.106, abs=1e-3)
    np.testing.assert_allclose(rs.offset_change_m, [0.0, 0.0, far - 7.1, 0.0], atol=1e-4)
    assert rs.max_offset_change_m == pytest.approx(1.006, abs=1e-3) and rs.moved_most == 3
    sp = r.spec
    reach = np.linalg.norm(sp.offsets, axis=1)
    assert reach.max() <= 7.1 and reach.max() == pytest.approx(7.1, abs=1e-5)
    i, j = np.triu_indices(4, 1)
    pair = np.linalg.norm(sp.offsets[i] - sp.offsets[j], axis=1)
    assert pair.min() >= 1.81 and pair.max() <= 7.45
    assert len(sp.edges) == 6 and is_minimally_rigid(sp.offsets, sp.edges) and degree(sp, 0) == 3
    np.testing.assert_allclose(sp.d_star, edge_lengths(sp.offsets, sp.edges), atol=1e-12)
    # the rule's leader is kept, but vehicle 2 would hold the others within 5.170 m < r_c: said so
    assert r.leader_alternative == 2 and "vehicle 2 as leader would hold every other within 5.170 m" in r.leader_note
    assert "whoever leads" in r.leader_note  # (1,3) is too long for an edge anyway
    # taking that advice: vehicle 2 leads, and a uniform scale fits (s = 7.45 / 8.106, the longest pair to H)
    r2 = replan(sp0, [0], p + UP, leader=0, successors=[2])
    assert r2.ok and r2.leader == 2 and r2.leader_alternative is None and r2.outcome == "reshaped"
    assert r2.reshape.method == "scale" and r2.reshape.scale == pytest.approx(7.45 / far, abs=1e-9)


def test_flip_beyond_r_c_alone_is_a_shape_problem(h9: CheckSpec) -> None:
    """h9 with r_c = 5 m loses its leader: new leader 2 has vehicle 5 at 6.182 m. The re-solved graph joins
    the leader to everyone, so its flips keep every leader distance and fail flip_ambiguity only by putting
    vehicle 5 beyond r_c: that is the shape's fault too, so the offsets are scaled to R = 5 - 0.9 = 4.1 m."""
    sp0 = replace(h9, r_c=5.0)
    r = replan(sp0, [0], h9.offsets + UP, leader=0)
    rs = r.reshape
    assert r.leader == 2 and r.farthest == 5 and r.max_offset_m == pytest.approx(6.182, abs=1e-3)
    assert r.ok and r.outcome == "reshaped" and r.graph == "resolved" and r.failed == ()
    assert rs.trigger == ("flip_ambiguity", "leader_enclosure") and rs.method == "scale"
    assert rs.scale == pytest.approx(4.1 / r.max_offset_m, abs=1e-12) and rs.max_offset_m == pytest.approx(4.1)
    assert rs.max_offset_change_m == pytest.approx(r.max_offset_m - 4.1, abs=1e-9) and rs.moved_most == 5
    sp = r.spec
    assert sp.n == 8 and len(sp.edges) == 18 and is_minimally_rigid(sp.offsets, sp.edges) and degree(sp, 0) == 7
    flips = next(f for f in r.findings if f.name == "flip_ambiguity")
    assert flips.severity == "warn"
    assert all(a["leader_shift_m"] < 1e-6 and a["max_leader_distance_m"] < 5.0 for a in flips.values["ambiguities"])


def test_no_admissible_shape_lands_and_says_why(s1: CheckSpec) -> None:
    pos = s1.offsets + UP
    # d_low 2.2 m: every follower must be >= L = 2.2 + 1.1 + 0.05 = 3.35 m from the new leader, but within
    # R = 3.1 m of it
    r = replan(replace(s1, d_low=2.2), [0], pos, leader=0)
    assert r.outcome == "land" and not r.ok and r.reshape is None and r.leader == 1
    assert r.reasons[0].startswith("the desired shape of the 4 remaining vehicles fails (leader_enclosure) and no "
                                   "admissible shape exists: every follower must be at least L = 3.350 m from the "
                                   "new leader and at most R = 3.100 m from it: L > R")
    assert [f.name for f in r.failed] == ["leader_enclosure"]
    # a tighter enclosure margin than the default rho_inf + radius = 1.5 m lets it fit again: R = 3.6 m
    r = replan(replace(s1, d_low=2.2), [0], pos, leader=0, enclosure_margin_m=1.0)
    assert r.outcome == "reshaped" and r.reshape.scale == pytest.approx(0.72, abs=1e-6) and r.failed == ()
    # d_low 1.2 m fails contact_distance, which no shape fixes: no reshape is tried
    r = replan(replace(s1, d_low=1.2), [0], pos, leader=0)
    assert r.outcome == "land" and r.reshape is None
    assert [f.name for f in r.failed] == ["leader_enclosure", "contact_distance"]
    assert r.reasons[-1] == ("no new shape tried: contact_distance fail(s), which the reshape limits do not "
                             "address (besides leader_enclosure)")
    with pytest.raises(ValueError, match="limit_margin_m must be finite and >= 0"):
        replan(s1, [0], pos, leader=0, limit_margin_m=-0.1)


def test_leader_rule_unknown_position_ties_go_to_the_lowest_index(s1: CheckSpec) -> None:
    # every follower is D0 = 3.062 m from the centroid of the followers' desired offsets too
    pos = s1.offsets + UP
    pos[0] = np.nan
    r = replan(s1, [0], pos, leader=0)
    assert r.leader == 1 and "centroid of the remaining vehicles' desired offsets" in r.leader_rule
    assert "3.062 m" in r.leader_rule


def test_leader_loss_successors_then_closest_follower(h9: CheckSpec) -> None:
    pos = h9.offsets + UP
    # the successor list is honoured: 5 is lost too, so the next one, 3, leads
    r = replan(h9, [0, 5], pos, leader=0, successors=[5, 3, 2])
    assert r.leader == 3 and r.vertices == (3, 1, 2, 4, 6, 7, 8) and r.ok, r.reasons
    assert "first remaining successor 3" in r.leader_rule
    # the text names the caller's vehicles when given (after an earlier re-plan vertex k is another vehicle)
    named = replan(h9, [0, 5], pos, leader=0, successors=[5, 3, 2], names=[10 + k for k in range(h9.n)])
    assert named.leader == 3
    assert named.leader_rule == "leader 10 lost: first remaining successor 13 (successors [15, 13, 12])"
    with pytest.raises(ValueError, match="names must name the 9 vertices"):
        replan(h9, [0], pos, leader=0, names=[1, 2])
    np.testing.assert_allclose(r.spec.offsets[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(r.spec.offsets, h9.offsets[list(r.vertices)] - h9.offsets[3], atol=1e-12)
    # no successor: the follower closest to where the leader was last seen. Vehicle 7 is pushed to 1.0 m
    # from it; the nearest otherwise would be 2 at 2.522 m
    assert np.linalg.norm(h9.offsets[2]) == pytest.approx(2.522, abs=1e-3)
    pos7 = pos.copy()
    pos7[7] = pos[0] + h9.offsets[7] / np.linalg.norm(h9.offsets[7])
    r = replan(h9, [0], pos7, leader=0)
    assert r.leader == 7 and "follower 7 is closest" in r.leader_rule and "1.000 m" in r.leader_rule
    r = replan(h9, [0], pos, leader=0)
    assert r.leader == 2 and "2.522 m" in r.leader_rule
    # the lost leader's position unknown: closest to the centroid of the remaining desired offsets
    pos[0] = np.nan
    rest = h9.offsets[1:]
    d = np.linalg.norm(rest - rest.mean(axis=0), axis=1)
    r = replan(h9, [0], pos, leader=0)
    assert r.leader == 1 + int(np.argmin(d)) == 2 and f"{d.min():.3f} m" in r.leader_rule
    assert r.ok, r.reasons


def test_repeated_losses_down_to_two_then_one(h9: CheckSpec) -> None:
    spec, pos, names = h9, h9.offsets + UP, list(range(9))  # names: the original vehicle of each vertex
    path = []
    for gone in [(1, 4), (8,), (2, 6), (3,), (5,)]:
        r = replan(spec, [names.index(g) for g in gone], pos, leader=0)
        assert r.ok, r.reasons
        names, pos, spec = [names[v] for v in r.vertices], r.take(pos), r.spec
        assert is_minimally_rigid(spec.offsets, spec.edges)
        path.append((r.outcome, spec.n, len(spec.edges)))
    # 8 had 4 edges in the first re-solved graph (7 was joined to it): its loss leaves rank 11 of 12
    assert path == [("resolved", 7, 15), ("resolved", 6, 12), ("kept", 4, 6), ("kept", 3, 3), ("kept", 2, 1)]
    assert names == [0, 7] and spec.edges.tolist() == [[1, 0]]
    assert spec.d_star[0] == pytest.approx(np.linalg.norm(h9.offsets[7]), abs=1e-12)
    r = replan(spec, [1], pos, leader=0)
    assert r.outcome == "land" and not r.ok and r.spec is None and r.leader == 0
    assert r.reasons == ("1 vehicle(s) left: no formation to fly",)
    r = replan(spec, [0, 1], pos, leader=0)
    assert r.outcome == "land" and r.leader is None and r.reasons == ("0 vehicle(s) left: no formation to fly",)


def test_bad_input_is_refused(h9: CheckSpec) -> None:
    pos = h9.offsets + UP
    with pytest.raises(ValueError, match="lost names vertices"):
        replan(h9, [9], pos, leader=0)
    with pytest.raises(ValueError, match="shape"):
        replan(h9, [1], pos[:8], leader=0)
    pos[3] = np.nan
    with pytest.raises(ValueError, match=r"remaining vehicles \[3\] have no finite position"):
        replan(h9, [1], pos, leader=0)


def test_restart_bounds_at_new_t0(s1: CheckSpec) -> None:
    r = replan(s1, [4], s1.offsets + UP, leader=0)
    assert r.outcome == "kept"
    sp, pos = r.spec, r.take(s1.offsets + UP)
    # at the desired shape: e = 0, the tightest is rho_low(0) = d* - d_low = 3.062 - 1.6 on a leader edge
    # (rho_up(0) = d_up - d* is 6.5 - 5 = 1.5 on the follower edges)
    rc = restart_check(sp, pos, margin_m=0.05)
    assert rc.ok and rc.worst_pair == (1, 0) and rc.worst_side == "low"
    assert rc.worst_margin_m == pytest.approx(D0 - 1.6, abs=1e-6)
    # current errors of up to 0.3 m: still inside with margin
    noisy = pos + np.random.default_rng(0).uniform(-0.15, 0.15, pos.shape)
    rc = restart_check(sp, noisy, margin_m=0.05)
    assert rc.ok and np.max(np.abs(rc.error_m)) < 0.6 and rc.worst_margin_m > 0.05
    # vehicle 2 pulled in to d_low + 0.01 = 1.61 m from the leader: inside, but by 0.01 < 0.05
    near = pos.copy()
    near[2] = pos[0] + 1.61 * (pos[2] - pos[0]) / np.linalg.norm(pos[2] - pos[0])
    rc = restart_check(sp, near, margin_m=0.05)
    k = rc.worst_edge
    assert not rc.ok and rc.worst_pair == (2, 0) and tuple(sp.edges[k]) == (2, 0) and rc.worst_side == "low"
    assert rc.worst_margin_m == pytest.approx(0.01, abs=1e-9)
    assert rc.error_m[k] == pytest.approx(1.61 - D0, abs=1e-6)
    assert "worst edge (2,0): distance 1.610 m" in rc.detail
    assert restart_check(sp, near, margin_m=0.005).ok
    with pytest.raises(ValueError, match="finite"):
        restart_check(sp, np.full((4, 3), np.nan), margin_m=0.05)


def test_replanned_spec_plugs_into_the_law() -> None:
    """The new numbering is what control.law flies: leader at vertex 0, edges i, j, d* of the new spec.

    Scenario 1 loses vehicle 2; the rest (K4) start up to 0.1 m per axis off their desired positions
    (max |e| 0.063 m) and fly the law (single integrators, 20 Hz, 30 s): the errors shrink (to < 1 mm)
    and never leave the bounds (max bound ratio 0.07)."""
    sc = load_scenario(ROOT / "configs" / "scenario1.yaml")
    s1 = check_spec(sc)
    start = s1.offsets + np.asarray(sc.navigation.start_m)
    r = replan(s1, [2], start, leader=0)
    assert r.outcome == "kept" and r.vertices == (0, 1, 3, 4)
    p = r.take(start) + np.random.default_rng(3).uniform(-0.1, 0.1, (4, 3))
    rc = restart_check(r.spec, p, margin_m=0.05)
    assert rc.ok
    first, last, worst, p = _fly_law(sc, r, p, 600)
    print(f"max |e| {first:.3f} -> {last:.3f} m after 30 s, max bound ratio {worst:.3f}")
    assert first > 0.03 and last < 0.1 * first and worst < 0.5
    assert np.linalg.norm(p[0] - start[0]) > 5.0  # the leader flew towards waypoint 1


def test_reshaped_leader_loss_flies_the_law() -> None:
    """Scenario 1 without its leader, reshaped (s = 0.62), flown by control.law from where the vehicles are
    (the old shape: every edge error +1.9 m). Single integrators, 20 Hz, 40 s: the pairs close at most at
    max_relative_speed 0.2 m/s, yet stay inside the restarted, shrinking bounds (max bound ratio 0.872,
    no violation) and reach the new shape (|e| < 1 mm)."""
    sc = load_scenario(ROOT / "configs" / "scenario1.yaml")
    start = check_spec(sc).offsets + np.asarray(sc.navigation.start_m)
    r = replan(check_spec(sc), [0], start, leader=0, centroid_nav=False)
    assert r.outcome == "reshaped" and r.vertices == (1, 2, 3, 4)
    p = r.take(start)
    first, last, worst, p = _fly_law(sc, r, p, 800)
    print(f"reshaped scenario 1: max |e| {first:.3f} -> {last:.2e} m after 40 s, max bound ratio {worst:.3f}")
    assert first == pytest.approx(1.9, abs=1e-5) and last < 1e-3 and worst < 0.95
    np.testing.assert_allclose(np.linalg.norm(p[1:] - p[0], axis=1), [3.1] * 3, atol=1e-3)


def test_scenario1_leader_loss_navigates_the_centroid(s1: CheckSpec) -> None:
    """The four followers keep their tetrahedron (K4, d* unchanged): every one is 3.062 m from its centroid,
    inside r_c - (rho_inf + radius) = 3.1 m, so the navigation function flies the centroid, which is where
    the lost leader was: no re-shape, no move. The checks judge the tetrahedron with a virtual vertex at
    the centroid (the scenario's own formation), every one passing; flown from there, the law keeps every
    edge error where it is (0) and the bound ratio 0."""
    pos = s1.offsets + UP
    r = replan(s1, [0], pos, leader=0)
    assert r.ok and r.outcome == "kept" and r.nav_point == "centroid" and r.reshape is None
    assert r.leader == 1 and r.vertices == (1, 2, 3, 4) and "centroid" in r.leader_rule
    assert r.spec.n == 4 and len(r.spec.edges) == 6 and r.induced.minimal
    np.testing.assert_allclose(r.spec.d_star, [5.0] * 6, atol=1e-6)
    assert r.failed == () and {f.name for f in r.findings} >= {"leader_enclosure", "flip_ambiguity"}
    enc = next(f for f in r.findings if f.name == "leader_enclosure")
    assert enc.ok and "3.06" in enc.detail
    p = r.take(pos)
    np.testing.assert_allclose(p.mean(axis=0), pos[0], atol=1e-9)  # the centroid is the lost leader's place
    assert restart_check(r.spec, p, 0.779).ok
    first, last, worst, _ = _fly_law(load_scenario(ROOT / "configs" / "scenario1.yaml"), r, p, 200,
                                     nav_point="centroid")
    assert first < 1e-6 and worst < 0.2
    # a successor named by the scenario leads and navigates: no centroid navigation
    named = replan(s1, [0], pos, leader=0, successors=[2])
    assert named.nav_point == "leader" and named.leader == 2 and named.outcome == "reshaped"


def _fly_law(sc, r, p: np.ndarray, steps: int, dt: float = 0.05, nav_point: str = "leader"
             ) -> tuple[float, float, float, np.ndarray]:
    """The re-planned formation ``r`` of scenario ``sc`` flown by control.law as single integrators from ``p``
    for ``steps`` ticks, no bound ever broken: the first and last largest |edge error|, the largest bound
    ratio, and the final positions."""
    from control.law import FormationController
    from scenario.adapt import control_spec

    base = control_spec(sc)
    cs = replace(base, n=r.spec.n, edge_i=r.spec.edges[:, 0].copy(), edge_j=r.spec.edges[:, 1].copy(),
                 bounds=replace(base.bounds, d_star=r.spec.d_star), leader=0, nav_point=nav_point)
    ctl = FormationController(cs)
    ctl.engage(0.0)
    first = worst = None
    for k in range(steps):
        out = ctl.step(k * dt, p, None, dt)
        first = float(np.max(np.abs(out.error_m))) if first is None else first
        worst = max(worst or 0.0, out.max_bound_ratio)
        assert out.violations == 0
        p = p + dt * out.velocity_enu
    assert first is not None and worst is not None
    return first, float(np.max(np.abs(out.error_m))), worst, p
