"""control.checks: every check passes on a consistent scenario and fails on a crafted bad one."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import numpy as np
import pytest

from control.checks import Finding, rho_up0
from control.checks import physical_findings as _physical_findings
from control.checks import raw_time_to_goal as _raw_time_to_goal
from scenario import check_scenario, check_spec, parse_scenario


def physical_findings(sc, **kw):
    return _physical_findings(check_spec(sc), **kw)


def raw_time_to_goal(sc, *args):
    return _raw_time_to_goal(check_spec(sc), *args)

D0 = 3 * math.sqrt(6) / 4  # leader (centroid) to follower of the regular tetrahedron of edge 3
C = 3 / math.sqrt(8)  # tetrahedron on alternate cube corners of half-side C
K5_EDGES = [[i, j, D0 if j == 0 or i == 0 else 3.0] for i, j in
            [(1, 0), (2, 0), (3, 0), (4, 0), (1, 2), (1, 3), (1, 4), (2, 3), (2, 4), (3, 4)]]
OFFSETS = [[0, 0, 0], [C, C, C], [C, -C, -C], [-C, C, -C], [-C, -C, C]]

# A consistent scenario, self-contained (scenario 1 of the paper made consistent, ERRATA)
BASE: dict[str, Any] = {
    "name": "good",
    "origin": {"latitude_deg": 47.4, "longitude_deg": 8.5, "altitude_m": 488.0},
    "workspace": {"center_m": [15.0, 10.0, 12.0], "radius_m": 40.0, "floor_z_m": 0.0,
                  "obstacles": [{"center_m": [10.0, 0.0, 10.0], "radius_m": 2.0},
                                {"center_m": [20.0, 20.0, 12.0], "radius_m": 2.0},
                                {"center_m": [30.0, 0.0, 12.0], "radius_m": 2.0}]},
    "formation": {"edges": K5_EDGES, "offsets_m": OFFSETS, "enclosing_radius_m": 3.5, "d_low_m": 1.0,
                  "d_up_m": 4.5, "rho_inf_m": 0.55, "lambda_per_s": 0.2, "k_e": 1.0},
    "navigation": {"k": 8, "normalize": True, "start_m": [0.0, 0.0, 6.0],
                   "waypoints_m": [[20.0, 4.0, 10.0], [30.0, -8.0, 10.0], [20.0, 28.0, 10.0]]},
    # stated, not the defaults: the tests below quote the inequalities with these numbers
    "safety": {"stale_telemetry_s": 0.5, "setpoint_timeout_s": 1.0},
}
PAPER_GRAPH = [(1, 0), (1, 2), (1, 3), (1, 4), (2, 3), (2, 4), (3, 0), (3, 4), (4, 0)]


def scenario(**changes: Any):
    """BASE with ``section__key=value`` changes (a value of None removes the key)."""
    data = copy.deepcopy(BASE)
    for name, value in changes.items():
        section, key = name.split("__")
        if value is None:
            data[section].pop(key)
        else:
            data.setdefault(section, {})[key] = value
    return parse_scenario(data)


def findings(sc) -> dict[str, Finding]:
    out = {f.name: f for f in check_scenario(sc)}
    assert len(out) == 19
    return out


@pytest.fixture(scope="module")
def good() -> dict[str, Finding]:
    return findings(scenario())


def test_consistent_scenario_passes_everything(good: dict[str, Finding]) -> None:
    assert {n: f.severity for n, f in good.items() if f.severity != "pass"} == {"minimal_rigidity": "warn"}
    assert all(f.ok for f in good.values())
    assert good["infinitesimal_rigidity"].values["rank"] == 9
    assert good["realizability"].values["max_residual_m"] < 1e-6
    assert good["initial_bounds"].values["min_margin_low_m"] == pytest.approx(D0 - 1.0, abs=1e-5)
    assert good["leader_enclosure"].values["max_leader_distance_m"] == pytest.approx(D0, abs=1e-5)
    json.dumps([f.to_dict() for f in good.values()], allow_nan=False)  # JSON-ready


def test_redundant_complete_graph_is_a_warning_that_explains(good: dict[str, Finding]) -> None:
    f = good["minimal_rigidity"]
    assert f.severity == "warn" and f.ok
    assert "|E| = 10 > 3n-6 = 9" in f.detail and "no flip" in f.detail


def test_finding_severity_is_validated() -> None:
    with pytest.raises(ValueError, match="severity"):
        Finding("x", "maybe", "")
    assert not Finding("x", "fail", "").ok and Finding("x", "warn", "").ok


def test_paper_graph_minimal_but_flips_the_leader() -> None:
    edges = [e for e in K5_EDGES if (e[0], e[1]) in PAPER_GRAPH]
    f = findings(scenario(formation__edges=edges))
    assert f["minimal_rigidity"].severity == "pass"
    assert f["infinitesimal_rigidity"].severity == "pass"
    flip = f["flip_ambiguity"]
    assert flip.severity == "fail"
    amb = flip.values["ambiguities"][0]
    assert amb["vertex"] == 0 and amb["neighbours"] == [1, 3, 4]
    assert amb["plane_distance_m"] == pytest.approx(0.612, abs=1e-3)
    assert "vertex 0 mirrored through the plane of 1-3-4, 0.612 m" in flip.detail


def test_degenerate_desired_realization_is_not_infinitesimally_rigid() -> None:
    # leader joined to 1, 3, 4 only, at their circumradius a/sqrt(3): forced into their plane
    r = 3.0 / math.sqrt(3)
    edges = [[i, j, r if j == 0 else 3.0] for i, j in PAPER_GRAPH]
    f = findings(scenario(formation__edges=edges, formation__offsets_m=None))
    assert f["realizability"].severity == "pass"
    assert f["infinitesimal_rigidity"].severity == "fail"
    assert f["infinitesimal_rigidity"].values["rank"] == 8
    assert f["minimal_rigidity"].severity == "fail"


def test_too_few_edges_fails_minimal_rigidity() -> None:
    edges = [e for e in K5_EDGES if (e[0], e[1]) in PAPER_GRAPH][:-1]
    f = findings(scenario(formation__edges=edges))
    assert f["minimal_rigidity"].severity == "fail" and "|E| = 8 < 3n-6 = 9" in f["minimal_rigidity"].detail
    assert f["infinitesimal_rigidity"].severity == "fail"


def test_paper_distances_are_unrealizable_with_residuals() -> None:
    h = 2.45
    d = {(1, 0): h / 3, (3, 0): 2 * h / 3, (4, 0): 2 * h / 3}
    edges = [[i, j, d.get((i, j), 3.0)] for i, j in PAPER_GRAPH]
    f = findings(scenario(formation__edges=edges, formation__offsets_m=None))
    real = f["realizability"]
    assert real.severity == "fail"
    assert real.values["max_residual_m"] == pytest.approx(0.346, abs=0.005)
    assert "(1,0) d*=0.817 residual +0.346 m" in real.detail
    assert "triangle inequality broken in (0, 1, 3) by 0.550 m" in real.detail
    # and eq. 16 cannot decrease on (1,0): d* - d_low = 0.317 < rho_inf
    assert f["eq16_lower_bound"].severity == "fail" and "(1,0)" in f["eq16_lower_bound"].detail


def test_initial_configuration_outside_bounds() -> None:
    offsets = copy.deepcopy(OFFSETS)
    offsets[1] = [0.2 * C] * 3  # e10(0) = 0.2 d* - d* = -1.47 < -rho_low(0) = -(d* - d_low) = -0.837
    f = findings(scenario(formation__offsets_m=offsets))["initial_bounds"]
    assert f.severity == "fail"
    assert "(1,0) e(0)=-1.470" in f.detail
    assert f.values["min_margin_low_m"] == pytest.approx(-1.470 + D0 - 1.0, abs=1e-3)


def test_eq16_needs_rho_inf_below_d_star_minus_d_low() -> None:
    f = findings(scenario(formation__d_low_m=1.4))
    assert f["eq16_lower_bound"].severity == "fail"
    assert f["eq16_lower_bound"].values["min_slack_m"] == pytest.approx(D0 - 1.4 - 0.55, abs=1e-6)
    assert f["distance_limits"].severity == "pass"


def test_desired_distance_outside_limits() -> None:
    f = findings(scenario(formation__d_up_m=2.9))
    assert f["distance_limits"].severity == "fail" and "d*=3.000" in f["distance_limits"].detail
    assert f["eq17_upper_bound"].severity == "fail"  # and d_up - d* - rho_inf < 0


def test_eq17_as_printed_is_negative() -> None:
    f = findings(scenario(formation__upper_bound="as_printed"))
    e17 = f["eq17_upper_bound"]
    assert e17.severity == "fail" and "(1,2) -2.000 m" in e17.detail and "(1,0) -0.837 m" in e17.detail
    assert f["initial_bounds"].severity == "fail"  # e(0) = 0 is not below a negative bound
    np.testing.assert_allclose(rho_up0(np.array([3.0]), 0.5, 4.5, 0.55, "as_printed"), [-2.5])
    np.testing.assert_allclose(rho_up0(np.array([3.0]), 0.5, 4.5, 0.55, "corrected"), [1.5])


def test_eq17_corrected_passes_with_numbers(good: dict[str, Finding]) -> None:
    e17 = good["eq17_upper_bound"]
    assert e17.severity == "pass"
    assert "[1.500, 2.663]" in e17.detail and "[-2.000, -0.837]" in e17.detail


def test_eq17_corrected_must_decrease() -> None:
    f = findings(scenario(formation__d_up_m=3.5))["eq17_upper_bound"]  # 3.5 - 3 - 0.55 < 0
    assert f.severity == "fail" and "(1,2) -0.050 m" in f.detail


def test_leader_outside_enclosing_radius() -> None:
    f = findings(scenario(formation__enclosing_radius_m=1.8))["leader_enclosure"]
    assert f.severity == "fail" and "1.837 m" in f.detail


def _obstacles(*centers: list[float]) -> list[dict[str, Any]]:
    return [{"center_m": c, "radius_m": 2.0} for c in centers]


def test_eq7_obstacles_too_close() -> None:
    f = findings(scenario(workspace__obstacles=_obstacles([10.0, 0.0, 10.0], [18.0, 0.0, 10.0])))
    e7 = f["eq7_obstacle_spacing"]
    assert e7.severity == "fail" and "obstacle 1-2: 8.000 <= 11.000 m" in e7.detail


def test_inflated_obstacle_crossing_shrunk_wall() -> None:
    # the paper's obstacle 3 in the paper's workspace: 32.31 + 2 + 3.5 = 37.81 > 40 - 3.5
    ws = {"center_m": [0.0, 0.0, 0.0], "radius_m": 40.0, "floor_z_m": 0.0,
          "obstacles": _obstacles([10.0, 0.0, 10.0], [20.0, 20.0, 12.0], [30.0, 0.0, 12.0])}
    data = copy.deepcopy(BASE)
    data["workspace"] = ws
    f = findings(parse_scenario(data))["obstacle_wall"]
    assert f.severity == "fail"
    assert "obstacle 3 at [30, 0, 12] reaches 37.811 m >= 36.500 m" in f.detail
    assert "obstacle 1" not in f.detail


def test_inflated_obstacle_touching_floor() -> None:
    f = findings(scenario(workspace__obstacles=_obstacles([10.0, 0.0, 4.0], [20.0, 20.0, 12.0])))
    fl = f["obstacle_floor"]
    assert fl.severity == "fail" and "obstacle 1 bottom z = -1.500 m" in fl.detail
    assert f["obstacle_wall"].severity == "pass"


def test_waypoint_inside_inflated_obstacle_and_start_too_low() -> None:
    wps = [[20.0, 4.0, 10.0], [30.0, 0.0, 16.0], [20.0, 28.0, 10.0]]  # 4 m above obstacle 3's centre
    f = findings(scenario(navigation__waypoints_m=wps))["free_space"]
    assert f.severity == "fail" and "waypoint 2 [30, 0, 16]: obstacle 3 clearance -1.500 m" in f.detail
    f = findings(scenario(navigation__start_m=[0.0, 0.0, 2.0]))
    assert f["free_space"].severity == "fail" and "start [0, 0, 2]: floor clearance -1.500 m" in \
        f["free_space"].detail
    assert f["navigation_speed"].severity == "fail"  # phi undefined at the start


def test_raw_navigation_stalls() -> None:
    f = findings(scenario(navigation__normalize=False, navigation__k=5))["navigation_speed"]
    assert f.severity == "fail" and "stalls" in f.detail
    assert f.values["raw_time_to_waypoint1_s"] is None
    assert f.values["distance_left_m"] > 1.0


def test_raw_navigation_with_large_gain_flies() -> None:
    sc = scenario(navigation__normalize=False, navigation__k=5, navigation__k_nf=40.0)
    f = findings(sc)["navigation_speed"]
    assert f.severity == "pass", f.detail
    t, left = raw_time_to_goal(sc, 300.0)
    assert t is not None and t < 300.0 and left <= 1.0
    f = findings(scenario(navigation__normalize=False, navigation__k=5, navigation__k_nf=400.0))
    assert f["navigation_speed"].severity == "warn" and "exceeds max_speed" in f["navigation_speed"].detail




# ---------------------------------------------------------------------------------------------
# physical consistency: contact, position uncertainty, detection, blind flight

S_BASE = D0 - 0.55 - 0.8  # min d* - rho_inf - d_c - u with radius 0.4 and sigma 0 (0.487 m)
PHYSICAL = ["contact_distance", "position_uncertainty", "detection_before_timeout", "blind_flight_gcs_lost",
            "blind_flight_vehicle_lost"]


def test_physical_checks_pass_with_their_numbers(good: dict[str, Finding]) -> None:
    assert [f.name for f in physical_findings(scenario())] == PHYSICAL
    c = good["contact_distance"]
    assert c.severity == "pass" and c.values["contact_distance_m"] == 0.8
    assert c.values["margin_m"] == pytest.approx(0.1)
    assert "d_low - u = 1 - 0.000 = 1.000 m >= d_c + m = 0.8 + 0.1 = 0.900 m" in c.detail
    u = good["position_uncertainty"]
    assert u.severity == "pass" and u.values["position_uncertainty_m"] == 0.0
    assert u.values["rho_inf_flown_m"] == 0.55 and u.values["d_low_flown_m"] == 1.0
    d = good["detection_before_timeout"]
    assert d.severity == "pass" and d.values["detection_s"] == pytest.approx(0.55)
    assert "T_det + 1/f = 0.5 + 1/20 = 0.550 s <= T_sp = 1 s" in d.detail
    g = good["blind_flight_gcs_lost"]
    assert g.severity == "pass" and g.values["drift_m"] == pytest.approx(0.2 * (1.0 + 3.0 / 2.5))
    assert g.values["spacing_m"] == pytest.approx(S_BASE)
    assert "= 0.440 m <= S = 0.487 m" in g.detail and "edge (1,0)" in g.detail
    v = good["blind_flight_vehicle_lost"]
    assert v.severity == "pass" and v.values["drift_m"] == pytest.approx(0.2 * 0.55 + 3.0 / 40)
    assert "= 0.185 m <= S = 0.487 m" in v.detail


def test_d_low_below_contact_distance_fails() -> None:
    f = findings(scenario(formation__d_low_m=0.5))["contact_distance"]
    assert f.severity == "fail"
    assert "d_low - u = 0.5 - 0.000 = 0.500 m < d_c + m = 0.8 + 0.1 = 0.900 m" in f.detail
    assert "raise formation.d_low_m to >= 0.900 m" in f.detail
    f = findings(scenario(vehicles__radius_m=0.5))["contact_distance"]  # d_c = 1.0: 1.0 < 1.1
    assert f.severity == "fail" and "d_c + m = 1 + 0.1 = 1.100 m" in f.detail


def test_land_clearance_below_contact_distance_plus_uncertainty_fails() -> None:
    """The others come down vertically land_clearance_m (horizontally) from a lost vehicle: minus u it must
    keep the contact distance and the margin, like d_low."""
    f = findings(scenario(safety__land_clearance_m=0.85))["contact_distance"]
    assert f.severity == "fail"
    assert "safety.land_clearance_m - u = 0.85 - 0.000 = 0.850 m < 0.900 m" in f.detail
    assert "raise safety.land_clearance_m to >= 0.900 m" in f.detail
    f = findings(scenario(safety__land_clearance_m=0.9))["contact_distance"]
    assert f.severity == "pass" and f.values["land_clearance_margin_m"] == pytest.approx(0.0, abs=1e-9)


def test_position_uncertainty_tightens_the_bounds() -> None:
    u = 3 * math.sqrt(2) * 0.05
    f = findings(scenario(vehicles__position_sigma_m=0.05))
    assert f["contact_distance"].severity == "fail"  # 1.0 - 0.212 < 0.9
    assert f["contact_distance"].values["position_uncertainty_m"] == pytest.approx(u)
    pu = f["position_uncertainty"]
    assert pu.severity == "pass" and pu.values["rho_inf_flown_m"] == pytest.approx(0.55 - u)
    assert pu.values["d_low_flown_m"] == pytest.approx(1.0 + u) and pu.values["d_up_flown_m"] == pytest.approx(4.5 - u)
    assert f["blind_flight_gcs_lost"].values["spacing_m"] == pytest.approx(S_BASE - u)
    f = findings(scenario(vehicles__position_sigma_m=0.15))["position_uncertainty"]  # u = 0.636 > rho_inf
    assert f.severity == "fail" and "rho_inf - u = 0.55 - 0.636 <= 0" in f.detail


def test_late_detection_fails() -> None:
    f = findings(scenario(safety__stale_telemetry_s=0.98))["detection_before_timeout"]
    assert f.severity == "fail" and "T_det + 1/f = 0.98 + 1/20 = 1.030 s > T_sp = 1 s" in f.detail


def test_long_setpoint_timeout_fails_blind_flight() -> None:
    f = findings(scenario(safety__setpoint_timeout_s=3.0))
    g = f["blind_flight_gcs_lost"]
    assert g.severity == "fail" and g.values["drift_m"] == pytest.approx(0.84)
    assert "0.2 x (3 + 3/2.5) = 0.840 m > S = 0.487 m" in g.detail
    assert f["detection_before_timeout"].severity == "pass"
    assert f["blind_flight_vehicle_lost"].severity == "pass"  # does not depend on T_sp


def test_fast_relative_speed_fails_both_blind_flights() -> None:
    f = findings(scenario(safety__max_relative_speed_m_s=1.0))
    assert f["blind_flight_gcs_lost"].severity == "fail"
    v = f["blind_flight_vehicle_lost"]
    assert v.severity == "fail" and "1 x 0.550 + 3/40 = 0.625 m > S = 0.487 m" in v.detail


def test_physical_findings_judge_a_vehicle_timeout() -> None:
    sc = scenario()
    by = {f.name: f for f in physical_findings(sc, setpoint_timeout_s=3.0)}
    assert not by["blind_flight_gcs_lost"].ok and by["blind_flight_gcs_lost"].values["setpoint_timeout_s"] == 3.0
    by = {f.name: f for f in physical_findings(sc, setpoint_timeout_s=0.5)}
    assert not by["detection_before_timeout"].ok and by["blind_flight_gcs_lost"].ok
    assert all(f.ok for f in physical_findings(sc))
