"""The compiled small-team step (control.fastlaw) against the reference law (control.law), on random states."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from control.fastlaw import CompiledFormationController, fast_controller
from control.law import FormationController
from scenario import load_scenario
from scenario.adapt import control_spec

ATOL = 1e-12
ARRAYS = ("velocity_enu", "leader_nav_enu", "human_enu", "leader_command_enu", "distance_m", "error_m",
          "rho_low_m", "rho_up_m", "bound_ratio")
SCALARS = ("human_weight", "waypoint_index", "mission_complete", "violations", "leader_clearance_m", "saturated",
           "relative_limited")


def _same(ref, fast) -> None:
    for name in ARRAYS:
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=ATOL, err_msg=name)
    for name in SCALARS:
        a, b = getattr(ref, name), getattr(fast, name)
        if isinstance(a, float):
            assert b == pytest.approx(a, abs=ATOL), name
        else:
            assert a == b, name
    assert ref.waypoints_reached_s == pytest.approx(fast.waypoints_reached_s, abs=ATOL)


def _specs():
    base = control_spec(load_scenario("configs/scenario1.yaml"))
    two = control_spec(load_scenario("configs/scenario2.yaml"))
    return [base, two, dataclasses.replace(base, feedforward="leader", max_relative_speed=None),
            dataclasses.replace(base, vehicle_max_speed=0.5, max_relative_speed=0.05)]


@pytest.mark.parametrize("which", range(4))
def test_compiled_step_equals_reference_on_random_states(which: int) -> None:
    spec = _specs()[which]
    rng = np.random.default_rng(which)
    ref, fast = FormationController(spec), CompiledFormationController(spec)
    ref.engage(0.0)
    fast.engage(0.0)
    start = np.asarray(spec.waypoints[0]) - [15.0, 0.0, 0.0]
    offsets = rng.normal(0.0, 2.0, (spec.n, 3))
    t = 0.0
    for k in range(400):
        # random walks through and around the formation, now and then far off (outside the free space)
        scale = 60.0 if k % 50 == 49 else 1.0
        p = start + offsets + rng.normal(0.0, 0.3 * scale, (spec.n, 3))
        if k % 7 == 0:  # walk the formation onto the waypoints so the goal sequencing is exercised
            p = spec.waypoints[min(k // 100, len(spec.waypoints) - 1)] + rng.normal(0.0, 0.3, (spec.n, 3))
        u = rng.normal(0.0, 1.0, 3) if k % 3 else None
        dt = float(rng.uniform(0.0, 0.1))
        t += dt
        _same(ref.step(t, p, u, dt), fast.step(t, p, u, dt))
    assert ref._goal == fast._goal


def test_compiled_route_refuses_the_unnormalized_law() -> None:
    spec = dataclasses.replace(_specs()[0], normalize=False)
    with pytest.raises(ValueError, match="normalize"):
        CompiledFormationController(spec)
    assert type(fast_controller(spec)) is FormationController
    assert type(fast_controller(_specs()[0])) is CompiledFormationController


def test_a_replanned_spec_takes_the_reference_route_and_resume_keeps_progress():
    spec = control_spec(load_scenario("configs/scenario1.yaml"))
    for other in (dataclasses.replace(spec, nav_point="centroid"),
                  dataclasses.replace(spec, goal_offset=np.array([0.5, 0.0, 0.0]))):
        assert type(fast_controller(other)) is FormationController
        with pytest.raises(ValueError, match="FormationController"):
            CompiledFormationController(other)
    fast, ref = CompiledFormationController(spec), FormationController(spec)
    p = np.array([[20.0, 4.0, 10.0]]) + np.asarray(load_scenario("configs/scenario1.yaml").formation.offsets_m)
    for c in (fast, ref):
        c.resume(30.0, 1, [12.0, None, None])
    a, b = fast.step(30.1, p, None, 0.05), ref.step(30.1, p, None, 0.05)
    assert a.waypoint_index == b.waypoint_index == 1 and a.waypoints_reached_s == b.waypoints_reached_s
    np.testing.assert_allclose(a.velocity_enu, b.velocity_enu, atol=1e-12)
