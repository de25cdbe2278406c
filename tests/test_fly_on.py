"""The ground station's side of flying on after a loss (issue 15), without a network: the supervisor's
reasons name their vehicles, the configuration-space spheres of a lost vehicle, the isolation move,
the law's goal offset and resumed waypoints, the new leader's human input, horizontal separation of
landing targets, and the scenario keys."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from control.law import FormationController
from control.navigation import SphereWorld, clearance
from control.replan import replan, restart_check
from gcs.human import HumanInput
from gcs.loop import separate
from gcs.replanning import ISOLATION_MARGIN_M, isolation_offset, keep_out_radius, lost_vehicle_spheres
from gcs.supervisor import Level, Supervisor, VehicleHealth
from scenario import ConfigError, load_scenario
from scenario.adapt import check_spec, control_spec, replanned_control_spec

SC = load_scenario("configs/scenario1.yaml")


def _health(n: int, **bad: dict) -> list[VehicleHealth]:
    out = []
    for k in range(n):
        kw = {"position_age_s": 0.05, "in_offboard": True, "mode_name": "GUIDED"} | bad.get(str(k), {})
        out.append(VehicleHealth(k + 1, **kw))
    return out


def _tetra() -> np.ndarray:
    return np.array([[10.0, 0.0, 8.0]]) + np.asarray(SC.formation.offsets_m)


def test_supervisor_reasons_name_their_vehicles_and_what_a_loss_explains():
    sup = Supervisor(SC.safety, SC.workspace)
    p = _tetra()
    # vehicle index 2 silent (beyond stale/2) and a bound on its edge: both about vehicle 2
    d = sup.check(p, _health(5, **{"2": {"position_age_s": 0.8}}), max_bound_ratio=0.95, worst_edge=(2, 4))
    assert d.level == Level.HOLD
    assert d.lost() == {2}
    assert d.about_vehicles() and d.explained_by({2}) and not d.explained_by({4}) and not d.explained_by(set())
    # a bound ratio alone on edge (1, 3): about vehicles, but only their loss explains it
    d = sup.check(p, _health(5), max_bound_ratio=0.95, worst_edge=(1, 3))
    assert d.lost() == set() and d.about_vehicles() and d.explained_by({3}) and not d.explained_by({2})
    # a pair too close among healthy vehicles: named, not lost
    q = p.copy()
    q[1] = q[2] + [0.5, 0.0, 0.0]
    d = sup.check(q, _health(5))
    assert d.level == Level.HOLD and d.culprits == [frozenset({1, 2})] and d.loss == [False]
    # no reason without a vehicle: a bound ratio with no edge named
    d = sup.check(p, _health(5), max_bound_ratio=0.95, worst_edge=None)
    assert not d.about_vehicles()


def test_lost_vehicle_spheres_are_where_the_leader_must_not_be():
    s = np.array([5.0, 1.0, 7.0])
    q = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 1.0]])
    centres, radii = lost_vehicle_spheres(s[None], [q], 1.6, 0.4)
    assert centres.shape == (3, 3) and radii.tolist() == [1.6, 2.0, 2.0]
    np.testing.assert_allclose(centres, [s, s - q[1], s - q[2]])
    # the leader on a sphere's surface puts that follower exactly at keep-out + slack from the lost vehicle
    rng = np.random.default_rng(4)
    for k in (1, 2):
        u = rng.normal(size=3)
        leader = centres[k] + radii[k] * u / np.linalg.norm(u)
        assert np.linalg.norm(leader + q[k] - s) == pytest.approx(2.0)
    # navigating the centroid (no vehicle there): a sphere for every vehicle row, none for the point itself
    cc, cr = lost_vehicle_spheres(s[None], [q - q.mean(axis=0)], 1.6, 0.4, nav_is_vehicle=False)
    assert len(cc) == 3 and np.allclose(cr, 2.0) and np.allclose(cc, s - (q - q.mean(axis=0)))
    # two shapes (now and the re-shaped target): both sets of spheres
    c2, r2 = lost_vehicle_spheres(s[None], [q, 0.5 * q], 1.6, 0.4)
    assert len(c2) == 5 and np.allclose(c2[3:], s - 0.5 * q[1:])


def test_isolation_offset_clears_every_sphere_without_passing_the_lost_vehicle():
    world = control_spec(SC).world
    p = _tetra() + [10.0, 0.0, 0.0]
    lost = 2
    s = p[lost] + 0.6 * (p[3] - p[lost])  # it drifted towards vehicle 3 before it stopped: 2 m from it
    remaining = [k for k in range(5) if k != lost]
    shape = p[remaining] - p[remaining][0]
    keep_out = max(keep_out_radius(SC), SC.safety.min_pair_distance_m)
    spheres = lost_vehicle_spheres(s[None], [shape], keep_out, 0.4)
    wworld = SphereWorld(world.center, world.wall_radius, np.vstack([world.obstacle_centers, spheres[0]]),
                         np.concatenate([world.obstacle_radii, spheres[1]]), world.floor_z)
    fence = (np.asarray(SC.workspace.center_m), SC.workspace.radius_m, SC.workspace.floor_z_m)
    iso = isolation_offset(p[remaining], 0, s[None], spheres, np.array([30.0, -8.0, 10.0]), wworld, keep_out, fence)
    assert iso is not None and np.linalg.norm(iso.delta_m) > 0.5
    target = p[remaining] + iso.delta_m
    gaps = np.linalg.norm(spheres[0] - target[0], axis=1) - spheres[1]
    assert gaps.min() >= ISOLATION_MARGIN_M - 1e-9  # the leader is outside every sphere with the margin
    assert float(clearance(target[0], wworld)) > 0
    for a in np.linspace(0.0, 1.0, 101):  # nobody passes the lost vehicle on the way
        assert np.linalg.norm(p[remaining] + a * iso.delta_m - s, axis=1).min() >= keep_out - 1e-9
    # already clear: no move
    far = isolation_offset(p[remaining] + [0.0, 0.0, 0.0], 0, s[None] + [0.0, 30.0, 0.0],
                           (spheres[0] + [0.0, 30.0, 0.0], spheres[1]), np.zeros(3), wworld, keep_out, fence)
    assert far is not None and np.allclose(far.delta_m, 0.0)
    # boxed in by the geofence: no move works, None (the mission then lands everyone)
    tight = (p[remaining][0], 4.0, -100.0)
    assert isolation_offset(p[remaining], 0, s[None], spheres, np.zeros(3), wworld, keep_out, tight) is None


def test_law_goal_offset_brings_the_centroid_to_the_waypoint():
    from control.navigation import leader_velocity

    spec = control_spec(SC)
    wp = np.asarray(SC.navigation.waypoints_m[0])
    offset = np.array([1.0, -0.5, 0.3])  # the centroid's offset from the leader
    shifted = FormationController(replanned_control_spec(SC, check_spec(SC), goal_offset=offset))
    plain = FormationController(spec)
    p = _tetra()
    for c in (shifted, plain):
        c.engage(0.0)
    b = shifted.step(0.1, p, None, 0.1)
    a = plain.step(0.1, p, None, 0.1)
    s = spec
    np.testing.assert_allclose(b.leader_nav_enu, leader_velocity(p[0], wp - offset, s.world, s.k, s.max_speed,
                                                                 s.slow_radius), atol=1e-12)
    np.testing.assert_allclose(a.leader_nav_enu, leader_velocity(p[0], wp, s.world, s.k, s.max_speed,
                                                                 s.slow_radius), atol=1e-12)
    # at rest where the centroid is on the waypoint, and only there
    at = wp - offset
    q = p - p[0] + at
    c = FormationController(replanned_control_spec(SC, check_spec(SC), goal_offset=offset))
    c.engage(0.0)
    assert np.linalg.norm(c.step(0.1, q, None, 0.1).leader_nav_enu) < 1e-9


def test_resume_keeps_waypoint_progress_and_restarts_the_bounds():
    ctl = FormationController(control_spec(SC))
    reached = [12.5, None, None]
    ctl.resume(30.0, 1, reached)
    p = _tetra()
    out = ctl.step(30.0, p, None, 0.05)
    assert out.waypoint_index == 1 and out.waypoints_reached_s[0] == 12.5
    b = ctl.spec.bounds
    np.testing.assert_allclose(out.rho_low_m, b.rho_low(0.0))  # t = 0 of eq. 16 at the resume time
    with pytest.raises(ValueError, match="waypoints"):
        ctl.resume(1.0, 5, reached)


def test_new_leader_takes_the_joystick_and_the_old_address_still_steers():
    class Msg:
        def __init__(self, target):
            self.target, self.x, self.y, self.z, self.r = target, 500, 0, 500, 0

        def get_srcSystem(self):
            return 255

    h = HumanInput(1, 1.5, "world", 0.5, 0.05)
    assert not h.handle(Msg(3), wall_s=0.0) and h.rejected_target == 1
    h.new_leader(3)
    assert h.leader_sysid == 3
    assert all(h.handle(Msg(t), wall_s=0.0) for t in (0, 1, 3))
    assert not h.handle(Msg(4), wall_s=0.0)


def test_landing_targets_separate_horizontally():
    # two vehicles stacked 2 m apart in height: far enough in 3D, but they collide coming down vertically
    t = np.array([[0.0, 0.0, 10.0], [0.3, 0.0, 8.0], [5.0, 5.0, 9.0]])
    same = separate(t, 1.6, np.array([True, True, True]))
    assert np.allclose(same, t)  # 3D: nothing to do
    out = separate(t, 1.6, np.array([True, True, True]), horizontal=True)
    for a, b in itertools.combinations(range(3), 2):
        assert np.linalg.norm(out[a, :2] - out[b, :2]) >= 1.6 - 1e-6
    assert np.allclose(out[:, 2], t[:, 2])  # pushes are horizontal only


def test_scenario1_leader_loss_replans_and_restarts_after_the_reshape_move():
    spec = check_spec(SC)
    p = _tetra()
    plan = replan(spec, [0], p, 0, centroid_nav=False)
    assert plan.ok and plan.outcome == "reshaped" and plan.reshape is not None
    now = plan.take(p)
    margin = 0.679 + SC.safety.restart_margin_m
    assert restart_check(plan.spec, now, margin).ok  # the old shape itself: the errors fit (e = +1.9 m)
    # held 20 % wider (the others pushed clear of the lost one): outside the restarted upper bounds with the
    # margin, so the ground station first flies to the re-shaped offsets about the new leader
    wide = now[0] + 1.2 * (now - now[0])
    assert not restart_check(plan.spec, wide, margin).ok
    target = wide[0] + plan.reshape.scale * (now - now[0])
    assert restart_check(plan.spec, target, margin).ok


def test_scenario_keys_for_flying_on_are_validated(tmp_path):
    text = open("configs/scenario1.yaml").read()
    assert SC.safety.on_vehicle_loss == "continue" and SC.formation.successors == ()  # the defaults
    ok = text.replace("  land_clearance_m: 3.0", "  land_clearance_m: 3.0\n  on_vehicle_loss: land_all\n"
                      "  restart_margin_m: 0.2").replace("  k_e: 0.05", "  k_e: 0.05\n  successors: [2, 1]")
    (tmp_path / "ok.yaml").write_text(ok)
    sc = load_scenario(tmp_path / "ok.yaml")
    assert sc.safety.on_vehicle_loss == "land_all" and sc.safety.restart_margin_m == 0.2
    assert sc.formation.successors == (2, 1)
    for bad, match in [("  on_vehicle_loss: keep_going", "safety.on_vehicle_loss"),
                       ("  restart_margin_m: -1", "safety.restart_margin_m")]:
        (tmp_path / "bad.yaml").write_text(text.replace("  land_clearance_m: 3.0", "  land_clearance_m: 3.0\n" + bad))
        with pytest.raises(ConfigError, match=match):
            load_scenario(tmp_path / "bad.yaml")
    for bad, match in [("[0, 1]", "follower indices"), ("[1, 1]", "twice"), ("[9]", "follower indices"),
                       ("3", "list of vehicle indices")]:
        (tmp_path / "bad.yaml").write_text(text.replace("  k_e: 0.05", f"  k_e: 0.05\n  successors: {bad}"))
        with pytest.raises(ConfigError, match=f"formation.successors.*{match}"):
            load_scenario(tmp_path / "bad.yaml")


def test_hold_targets_leave_every_obstacle_footprint_before_the_vertical_landing():
    """A vehicle held above an obstacle would land on it: its hold target moves horizontally to the
    obstacle's radius + contact distance + u (+ slack) from its centre; one wholly above the obstacle's
    reach or beside it stays; a vehicle the ground station no longer commands is not moved."""
    from types import SimpleNamespace

    from gcs.mission import HOVER_SLACK_M, Mission

    m = SimpleNamespace(scenario=SC, commanded={0, 1, 2})
    c = np.array(SC.workspace.obstacles[1].center_m)  # [20, 20, 12], radius 2
    r = SC.workspace.obstacles[1].radius_m
    reach = 2 * SC.vehicles.radius_m + 3 * np.sqrt(2) * SC.vehicles.position_sigma_m
    t = np.array([c + [0.5, 0.3, 8.0], c + [r + reach + 0.5, 0.0, 9.0], c + [0.0, 0.0, -r - reach - 0.5],
                  c + [0.2, 0.0, 9.0]])
    out = Mission._obstacle_columns(m, t, np.array([True, True, True, False]))
    assert np.linalg.norm(out[0, :2] - c[:2]) == pytest.approx(r + reach + HOVER_SLACK_M)
    assert out[0, 2] == t[0, 2]  # horizontal only
    np.testing.assert_allclose(out[1:], t[1:])  # beside it, wholly below it, not commanded


def test_the_view_maps_a_replanned_graph_onto_the_scenario_edges():
    """After a re-plan the law's edges are in its own numbering: the view's frame carries them in the
    scenario's edge order through Mission.active, an edge no longer flown as NaN."""
    from types import SimpleNamespace

    from gcs.view_feed import ViewFeed

    # vehicle 2 lost: the K4 over [0, 1, 3, 4], numbered 0..3
    active = [0, 1, 3, 4]
    ei, ej = np.array([1, 2, 3, 1, 1, 2]), np.array([0, 0, 0, 2, 3, 3])
    err = np.arange(6, dtype=float) / 10
    out = SimpleNamespace(edge_i=ei, edge_j=ej, error_m=err, rho_low_m=err + 1, rho_up_m=err + 2)
    m = SimpleNamespace(active=active, vehicles=[0] * 5, scenario=SC)
    e, lo, up = ViewFeed._scene_edges(m, out)
    scene = [(x.i, x.j) for x in SC.formation.edges]
    assert len(e) == len(scene) == 10
    for k, (i, j) in enumerate(scene):
        if 2 in (i, j):
            assert np.isnan(e[k]) and np.isnan(up[k])
        else:
            f = next(q for q in range(6) if {active[ei[q]], active[ej[q]]} == {i, j})
            assert e[k] == err[f] and lo[k] == err[f] + 1 and up[k] == err[f] + 2


def test_a_heard_lost_vehicles_spheres_follow_it_and_a_landed_ones_stay():
    """The spheres of a lost vehicle we still hear move with its newest position (it is a moving obstacle
    for the navigation function); those of one that is down or silent stay where they were planned."""
    from gcs.replanning import follow_lost_vehicles, sphere_blocks

    q = _tetra()[1:] - _tetra()[0]  # 4 followers about the leader
    shape = np.vstack([np.zeros(3), q])
    lost = {2: np.array([30.0, 0.0, 8.0]), 4: np.array([0.0, 30.0, 8.0])}
    centres, radii = lost_vehicle_spheres(np.array([lost[2], lost[4]]), [shape], 1.6, 0.4)
    world = replanned_control_spec(SC, check_spec(SC), centres, radii).world
    first = len(SC.workspace.obstacles)
    blocks = sphere_blocks([2, 4], [shape], True, first)
    assert blocks[2] == slice(first, first + 5) and blocks[4] == slice(first + 5, first + 10)
    np.testing.assert_allclose(world.obstacle_centers[blocks[2]][0], lost[2])  # the vehicle leader's own sphere
    base = world.obstacle_centers.copy()
    moved = lost[2] + np.array([1.5, -2.0, 0.5])
    follow_lost_vehicles(world.obstacle_centers, base, blocks, lost, {2: moved})  # 4 is down: not in now
    np.testing.assert_allclose(world.obstacle_centers[blocks[2]], base[blocks[2]] + [1.5, -2.0, 0.5])
    np.testing.assert_allclose(world.obstacle_centers[blocks[4]], base[blocks[4]])
    np.testing.assert_allclose(world.obstacle_centers[:first], base[:first])  # the scenario's obstacles stay
    assert clearance(moved, world) < 0  # where the heard lost vehicle is now is no place for the leader
