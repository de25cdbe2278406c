"""Rigidity, realizability and flip ambiguity on known frameworks (eq. 3-6, ERRATA)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.rigidity import (
    best_realization,
    congruent,
    edge_lengths,
    flip_ambiguities,
    is_infinitesimally_rigid,
    is_minimally_rigid,
    rigid_rank,
    rigidity_matrix,
    rigidity_rank,
    triangle_violations,
)

A = 3.0  # follower edge of the regular tetrahedron
H = 2.45  # the paper's pyramid height
# regular tetrahedron of edge A on alternate cube corners; its centroid at the origin
TETRA = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) * A / math.sqrt(8)
P_IDEAL = np.vstack([np.zeros(3), TETRA])  # leader (vertex 0) at the centroid
PAPER_EDGES = np.array([(1, 0), (1, 2), (1, 3), (1, 4), (2, 3), (2, 4), (3, 0), (3, 4), (4, 0)])
PAPER_D = np.array([H / 3, A, A, A, A, A, 2 * H / 3, A, 2 * H / 3])  # section 4.2 as printed
K4 = np.array(list(itertools.combinations(range(4), 2)))
K5 = np.array(list(itertools.combinations(range(5), 2)))


def test_rigid_rank_small_n() -> None:
    # 3n - 6 for n >= 3; every pair independent below (one edge has rank 1, not 3*2 - 6 = 0)
    assert [rigid_rank(n) for n in range(1, 8)] == [0, 1, 3, 6, 9, 12, 15]


def test_rigidity_matrix_is_jacobian_of_edge_lengths() -> None:
    rng = np.random.default_rng(3)
    p = rng.normal(size=(5, 3))
    r = rigidity_matrix(p, K5)
    assert r.shape == (10, 15)
    h = 1e-6
    fd = np.empty_like(r)
    for c in range(15):
        dp = np.zeros(15)
        dp[c] = h
        fd[:, c] = (edge_lengths(p + dp.reshape(5, 3), K5) - edge_lengths(p - dp.reshape(5, 3), K5)) / (2 * h)
    np.testing.assert_allclose(r, fd, atol=1e-8)
    # rigid translations are in the kernel (eq. 5: the two blocks of a row cancel)
    assert np.allclose(r @ np.tile([0.3, -1.0, 2.0], 5), 0.0)


def test_k4_tetrahedron_is_minimally_rigid_without_flip() -> None:
    assert is_infinitesimally_rigid(TETRA, K4) == (True, 6)
    assert is_minimally_rigid(TETRA, K4)
    # reflecting a vertex through the opposite face gives the mirror image: congruent, no ambiguity
    assert flip_ambiguities(TETRA, K4) == []


def test_k5_on_tetrahedron_and_centroid_is_rigid_redundant_and_flip_free() -> None:
    assert is_infinitesimally_rigid(P_IDEAL, K5) == (True, 9)
    assert not is_minimally_rigid(P_IDEAL, K5)  # 10 edges > 3n - 6 = 9
    assert flip_ambiguities(P_IDEAL, K5) == []


def test_paper_graph_on_ideal_realization_flips_the_leader() -> None:
    np.testing.assert_allclose(edge_lengths(P_IDEAL, PAPER_EDGES)[[0, 6, 8]], 3 * math.sqrt(6) / 4, atol=1e-12)
    assert is_minimally_rigid(P_IDEAL, PAPER_EDGES)
    flips = flip_ambiguities(P_IDEAL, PAPER_EDGES)
    assert len(flips) == 1  # vertex 2's flip through the same face is its mirror image
    f = flips[0]
    assert f.vertex == 0 and f.neighbours == (1, 3, 4)
    assert f.plane_distance_m == pytest.approx(math.sqrt(6) / 4, abs=1e-9)  # 0.612 m from face 1-3-4
    assert f.moved_m == pytest.approx(2 * math.sqrt(6) / 4, abs=1e-9)
    assert f.edge_error_m < 1e-12
    # vehicle 2 is then h + 0.612 = 3.062 m from the leader; the leader moved relative to it
    assert f.max_leader_distance_m == pytest.approx(math.sqrt(6) * 1.25, abs=1e-9)
    assert f.leader_shift_m == pytest.approx(f.max_leader_distance_m - 3 * math.sqrt(6) / 4, abs=1e-9)
    assert not congruent(f.positions, P_IDEAL)


def test_collinear_and_coplanar_points_are_not_rigid() -> None:
    line = np.array([[0.0, 0, 0], [1, 0, 0], [2.5, 0, 0]])
    ok, rank = is_infinitesimally_rigid(line, np.array([(0, 1), (1, 2), (0, 2)]))
    assert not ok and rank == 2
    square = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    ok, rank = is_infinitesimally_rigid(square, K4)
    assert not ok and rank == 5
    assert not is_minimally_rigid(square, K4)
    # nearly coplanar: rank is full but the smallest singular value tells how close it is
    bent = square + np.array([0, 0, 0, 1e-3])[:, None] * np.array([0, 0, 1])
    rank, s_min = rigidity_rank(bent, K4)
    assert rank == 6 and s_min < 1e-2


def test_too_few_edges_is_not_rigid() -> None:
    ok, rank = is_infinitesimally_rigid(P_IDEAL, PAPER_EDGES[:-1])
    assert not ok and rank == 8


def test_best_realization_fits_feasible_distances() -> None:
    d = edge_lengths(P_IDEAL, PAPER_EDGES)
    p, res = best_realization(5, PAPER_EDGES, d)
    assert np.allclose(p[0], 0.0)  # leader at the origin
    assert np.max(np.abs(res)) < 1e-6
    np.testing.assert_allclose(edge_lengths(p, PAPER_EDGES) - d, res)


def test_paper_distances_are_not_realizable() -> None:
    # d10 + d30 = 2.45 < d13 = 3 (ERRATA): least squares leaves residuals up to ~0.35 m
    assert [t for t, _ in triangle_violations(PAPER_EDGES, PAPER_D)] == [(0, 1, 3), (0, 1, 4)]
    assert triangle_violations(PAPER_EDGES, PAPER_D)[0][1] == pytest.approx(0.55)
    p, res = best_realization(5, PAPER_EDGES, PAPER_D)
    assert np.max(np.abs(res)) == pytest.approx(0.346, abs=0.005)
    assert res[0] == pytest.approx(0.346, abs=0.005)  # edge (1,0) stretched the most
    # ... and the fit puts the leader in the plane of 1, 3, 4: rank drops to 8 (Lemma 1 fails)
    normal = np.cross(p[3] - p[1], p[4] - p[1])
    assert abs(np.dot(p[0] - p[1], normal / np.linalg.norm(normal))) < 1e-6
    assert is_infinitesimally_rigid(p, PAPER_EDGES) == (False, 8)


def test_extra_vertex_with_three_neighbours_flips() -> None:
    p = np.vstack([P_IDEAL, [0.5, 0.2, 2.8]])  # vehicle 5 above the formation
    edges = np.vstack([K5, [(5, 1), (5, 2), (5, 4)]])
    flips = flip_ambiguities(p, edges)
    assert [f.vertex for f in flips] == [5]
    assert flips[0].leader_shift_m > 0.1  # vehicle 5's distance to the leader changes


def test_least_squares_search_finds_a_hinge() -> None:
    # vertex 4 joined to 0 and 1 only: it swings about the axis 0-1 (no reflection shortcut applies)
    p = np.vstack([TETRA, [0.3, 2.0, 1.0]])
    edges = np.vstack([K4, [(4, 0), (4, 1)]])
    assert not is_infinitesimally_rigid(p, edges)[0]
    flips = flip_ambiguities(p, edges)
    hinge = [f for f in flips if not f.neighbours]  # found by least squares, not by a reflection
    assert hinge and all(f.vertex == 4 for f in hinge)
    assert all(f.edge_error_m < 1e-4 and f.moved_m > 1e-3 for f in hinge)


@settings(max_examples=10, deadline=None)
@given(n=st.integers(min_value=4, max_value=7), seed=st.integers(min_value=0, max_value=2**31 - 1))
def test_complete_graph_on_generic_points_is_rigid_and_recovered(n: int, seed: int) -> None:
    p = np.random.default_rng(seed).uniform(-3.0, 3.0, size=(n, 3))
    edges = np.array(list(itertools.combinations(range(n), 2)))
    assert is_infinitesimally_rigid(p, edges) == (True, 3 * n - 6)
    q, res = best_realization(n, edges, edge_lengths(p, edges), starts=4)
    assert np.max(np.abs(res)) < 1e-6
    assert congruent(q, p, tol=1e-5)  # the complete graph is globally rigid: same shape
