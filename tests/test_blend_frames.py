"""Mixed-initiative blend (eq. 11-13) and the frame conventions of eq. 21."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.blend import human_weight, mixed_initiative_velocity, smooth_step, v_step
from control.frames import enu_to_ned, heading_frd_to_world, ned_to_enu, world_to_heading_frd
from control.navigation import SphereWorld, leader_velocity

WORLD = SphereWorld.inflated([0, 0, 0], 40, [[10, 0, 10]], [2], -30.0, 3.5)


def test_smooth_step_corrected_eq12() -> None:
    s = np.linspace(-1, 2, 301)
    r = smooth_step(s)
    assert np.all(r[s <= 0] == 0) and np.all(r[s >= 1] == 1)
    assert np.all(np.diff(r) >= 0)
    assert smooth_step(0.5) == pytest.approx(0.5)
    # eq. 12 as printed, v(beta - r_s) / (v(beta - r_s) + (eps + r_s - beta)), is ~1e-9 and turns negative
    beta, r_s, eps = 5e9, 1e9, 1.0
    printed = v_step(beta - r_s) / (v_step(beta - r_s) + (eps + r_s - beta))
    assert printed < 0


def test_human_weight_fades_out_near_obstacles_and_is_one_far_away() -> None:
    c, R = WORLD.obstacle_centers[0], WORLD.obstacle_radii[0]
    near = c + np.array([R + 0.3, 0, 0])
    mid = c + np.array([R + 1.5, 0, 0])
    far = c + np.array([R + 3.0, 0, 0])
    band = (0.5, 2.5)
    assert human_weight(near, WORLD, band) == 0.0
    assert 0 < human_weight(mid, WORLD, band) < 1
    assert human_weight(far, WORLD, band) == 1.0
    assert mixed_initiative_velocity(np.zeros(3), np.ones(3), 0.5) == pytest.approx([0.5, 0.5, 0.5])


def test_human_push_at_an_obstacle_never_enters_it() -> None:
    """Leader kinematics under v_nav + r u with u at full speed straight at the obstacle."""
    c, R = WORLD.obstacle_centers[0], WORLD.obstacle_radii[0]
    goal = np.array([30.0, 0.0, 10.0])  # behind the obstacle: navigation itself wants to pass it
    p = np.array([-5.0, 0.3, 10.0])
    closest = np.inf
    for _ in range(6000):
        u = 1.5 * (c - p) / np.linalg.norm(c - p)
        v = leader_velocity(p, goal, WORLD, 8.0, 2.0, 3.0) + human_weight(p, WORLD, (0.5, 2.5)) * u
        p = p + 0.01 * v
        closest = min(closest, np.linalg.norm(p - c) - R)
    assert closest > 0.0


@settings(max_examples=100, deadline=None)
@given(st.floats(-np.pi, np.pi), st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_heading_frame_round_trip_and_yaw_only(yaw: float, v: list[float]) -> None:
    v_enu = np.array([v])
    frd = world_to_heading_frd(v_enu, np.array([yaw]))
    np.testing.assert_allclose(heading_frd_to_world(frd, np.array([yaw])), v_enu, atol=1e-9)
    assert frd[0, 2] == pytest.approx(-v[2])  # down is up negated, unrotated
    assert np.linalg.norm(frd) == pytest.approx(np.linalg.norm(v_enu))


def test_heading_frame_known_cases() -> None:
    east = np.array([[1.0, 0, 0]])
    # nose north: east is to the right
    np.testing.assert_allclose(world_to_heading_frd(east, np.array([0.0])), [[0, 1, 0]], atol=1e-12)
    # nose east (yaw 90 deg): east is forward
    np.testing.assert_allclose(world_to_heading_frd(east, np.array([np.pi / 2])), [[1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(enu_to_ned([1, 2, 3]), [2, 1, -3])
    np.testing.assert_allclose(ned_to_enu(enu_to_ned([1, 2, 3])), [1, 2, 3])
