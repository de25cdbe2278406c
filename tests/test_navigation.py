"""Navigation function (eq. 8-10): gradient, boundary values, minima, overflow-free log form."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.navigation import (
    SphereWorld,
    beta_factors,
    clearance,
    descent_direction,
    in_free_space,
    leader_velocity,
    log_navigation_function,
    navigation_function,
    navigation_gradient,
    raw_leader_velocity,
)
from scenario.adapt import sphere_world

WORLD = SphereWorld.inflated(center=[15, 10, 12], wall_radius=40, obstacle_centers=[[10, 0, 10], [20, 20, 12]],
                             obstacle_radii=[2, 2], floor_z=0.0, r_c=3.5)
GOAL = np.array([20.0, 4.0, 10.0])


def _free_points(rng: np.random.Generator, count: int, world: SphereWorld = WORLD) -> np.ndarray:
    pts = world.center + rng.uniform(-world.wall_radius, world.wall_radius, size=(count * 4, 3))
    return pts[in_free_space(pts, world)][:count]


def _central_difference(f, pts: np.ndarray, h: float = 1e-6) -> np.ndarray:
    fd = np.zeros_like(pts)
    for a in range(3):
        dp = np.zeros(3)
        dp[a] = h
        fd[:, a] = (f(pts + dp) - f(pts - dp)) / (2 * h)
    return fd


@pytest.mark.parametrize("k", [2.0, 5.0, 8.0, 20.0])
def test_gradient_matches_finite_differences(k: float) -> None:
    rng = np.random.default_rng(1)
    near_goal = GOAL + rng.uniform(-3, 3, size=(30, 3))  # where phi is not yet 1 - 1e-14
    pts = np.concatenate([_free_points(rng, 60), near_goal])
    pts = pts[clearance(pts, WORLD) > 0.05]
    phi, grad = navigation_gradient(pts, GOAL, WORLD, k)
    # where phi is resolvable in float64, against phi itself
    fd = _central_difference(lambda q: navigation_function(q, GOAL, WORLD, k), pts)
    big = np.linalg.norm(fd, axis=1) > 1e-6
    assert big.sum() >= 5
    rel = np.linalg.norm(grad[big] - fd[big], axis=1) / np.linalg.norm(fd[big], axis=1)
    assert rel.max() < 1e-4
    # everywhere (phi = 1 - 1e-14 far from the goal), against log phi: grad log phi = grad phi / phi
    fd_log = _central_difference(lambda q: log_navigation_function(q, GOAL, WORLD, k), pts)
    g_log = grad / phi[:, None]
    rel = np.linalg.norm(g_log - fd_log, axis=1) / np.linalg.norm(fd_log, axis=1)
    assert rel.max() < 1e-3


def test_descent_direction_is_minus_gradient_direction() -> None:
    pts = _free_points(np.random.default_rng(2), 40)
    _, grad = navigation_gradient(pts, GOAL, WORLD, 8.0)
    d = descent_direction(pts, GOAL, WORLD, 8.0)
    g = -grad / np.linalg.norm(grad, axis=1, keepdims=True)
    np.testing.assert_allclose(d, g, atol=1e-9)


def test_phi_is_zero_at_goal_and_positive_elsewhere() -> None:
    assert navigation_function(GOAL, GOAL, WORLD, 8.0) == 0.0
    pts = _free_points(np.random.default_rng(3), 200)
    phi = navigation_function(pts, GOAL, WORLD, 8.0)
    assert np.all((phi > 0) & (phi < 1))


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(0.05, np.pi - 0.05), st.integers(0, 2))
def test_phi_equals_one_on_every_boundary(theta: float, elev: float, which: int) -> None:
    direction = np.array([np.sin(elev) * np.cos(theta), np.sin(elev) * np.sin(theta), np.cos(elev)])
    if which == 2:  # the wall
        p = WORLD.center + WORLD.wall_radius * direction
        if p[2] <= WORLD.floor_z:
            p[2] = WORLD.floor_z
    else:
        p = WORLD.obstacle_centers[which] + WORLD.obstacle_radii[which] * direction
    assert navigation_function(p, GOAL, WORLD, 8.0) == pytest.approx(1.0, abs=1e-9)


def test_phi_equals_one_on_the_floor_and_beyond_every_boundary() -> None:
    xy = np.random.default_rng(4).uniform(-10, 30, size=(50, 2))
    floor = np.column_stack([xy, np.full(50, WORLD.floor_z)])
    assert np.all(navigation_function(floor, GOAL, WORLD, 8.0) == 1.0)
    below = floor - [0, 0, 1.0]
    assert np.all(navigation_function(below, GOAL, WORLD, 8.0) == 1.0)


def test_factors_are_checked_one_by_one() -> None:
    # a point inside two obstacles would have a positive product: it must still be outside free space
    w = SphereWorld.inflated([0, 0, 0], 100, [[0, 0, 50], [1, 0, 50]], [3, 3], -100, 0.0)
    p = np.array([0.5, 0, 50])
    values, _ = beta_factors(p, w)
    assert np.prod(values) > 0 and not in_free_space(p, w)
    assert navigation_function(p, np.array([20.0, 0, 50]), w, 5.0) == 1.0


def test_no_overflow_for_large_k() -> None:
    # gamma ~ 1600 overflows near k = 96 when gamma^k is formed directly (ERRATA)
    p = np.array([[0.0, 0.0, 6.0]])
    for k in (50.0, 100.0, 400.0):
        phi, grad = navigation_gradient(p, GOAL, WORLD, k)
        assert np.all(np.isfinite(phi)) and np.all(np.isfinite(grad))
        assert np.all(np.isfinite(descent_direction(p, GOAL, WORLD, k)))


def test_descent_reaches_goal_from_random_starts_only_minimum_is_goal() -> None:
    """Gradient flow from random free points ends at the goal: no other local minimum on the way."""
    rng = np.random.default_rng(5)
    pts = _free_points(rng, 40)
    pts = pts[clearance(pts, WORLD) > 0.5]
    p = pts.copy()
    for _ in range(1500):
        p = p + 0.1 * leader_velocity(p, GOAL, WORLD, 8.0, 1.0, 1.0)
    dist = np.linalg.norm(p - GOAL, axis=1)
    assert np.mean(dist < 0.05) > 0.95  # set-of-measure-zero exceptions aside
    assert np.all(clearance(p, WORLD) > 0)


def test_raw_law_stalls_in_the_papers_workspace(scenario1) -> None:
    """ERRATA: K_NF * grad phi is ~1e-5..0.1 m/s far from the goal; the normalized law is not."""
    world = sphere_world(scenario1)
    p = np.array(scenario1.navigation.start_m)
    raw = np.linalg.norm(raw_leader_velocity(p, GOAL, world, 5.0, 0.75))
    norm = np.linalg.norm(leader_velocity(p, GOAL, world, 5.0, 2.0, 3.0))
    assert raw < 0.1 and norm == pytest.approx(2.0)


def test_recovery_direction_points_out_of_a_violated_obstacle() -> None:
    c = WORLD.obstacle_centers[0]
    p = c + np.array([0.5, 0.0, 0.0])  # inside the inflated obstacle
    d = descent_direction(p, GOAL, WORLD, 8.0)
    assert d @ (p - c) > 0.99 * np.linalg.norm(p - c)
