"""Closed loop in process (issue 2's must-hold figures) for the shipped scenarios."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formation.cli import main
from formation.simulate import run_simulation
from rundir import load_trajectory
from scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    out = {}
    for name in ("scenario1", "scenario2", "obstacle_push"):
        d = tmp_path_factory.mktemp(name)
        scenario = load_scenario(ROOT / "configs" / f"{name}.yaml")
        out[name] = (scenario, run_simulation(scenario, d, plots=False, progress=False))
    return out


@pytest.mark.parametrize("name", ["scenario1", "scenario2", "obstacle_push"])
def test_safety_and_mission_figures(runs, name: str) -> None:
    scenario, result = runs[name]
    s = result.summary
    f = scenario.formation
    assert s["mission_complete"] is True
    assert all(t is not None for t in s["waypoints_reached_s"])
    assert s["max_bound_ratio"] < 1.0 and s["bound_violations"] == 0
    assert s["min_pair_distance_m"] > f.d_low_m
    assert s["max_leader_distance_m"] <= f.enclosing_radius_m
    assert s["min_obstacle_clearance_m"] > 0
    assert s["min_altitude_m"] >= scenario.workspace.floor_z_m
    assert s["final_edge_error_max_m"] <= 0.05
    assert s["feedforward"] == f.feedforward and s["source"] == "truth"


def test_scenario1_is_fast_enough(runs) -> None:
    scenario, result = runs["scenario1"]
    assert scenario.navigation.max_speed_m_s <= 2.0
    assert result.summary["waypoints_reached_s"][-1] <= 120.0
    assert result.summary["max_speed_m_s"] <= scenario.navigation.vehicle_max_speed_m_s + 1e-6


def test_scenario2_route_differs_by_three_metres(runs) -> None:
    a = load_trajectory(runs["scenario1"][1].out_dir / "trajectory.csv").positions_m[:, 0]
    b = load_trajectory(runs["scenario2"][1].out_dir / "trajectory.csv").positions_m[:, 0]
    deviation = np.linalg.norm(b[:, None, :] - a[None, :, :], axis=-1).min(axis=1)
    assert deviation.max() >= 3.0
    assert runs["scenario2"][1].summary["human_input_s"] > 10


def test_obstacle_push_is_faded_out(runs) -> None:
    _, result = runs["obstacle_push"]
    log = result.log
    assert min(log.human_r) == 0.0  # the human was faded out completely at some point
    assert result.summary["human_input_s"] >= 29.9


def test_run_directory_files(runs) -> None:
    scenario, result = runs["scenario1"]
    d = result.out_dir
    assert (d / "trajectory.csv").read_text().splitlines()[0] == "t_s,id,x_m,y_m,z_m"
    assert (d / "edges.csv").read_text().splitlines()[0] == "t_s,i,j,distance_m,error_m,rho_low_m,rho_up_m,segment"
    assert (d / "commands.csv").read_text().splitlines()[0].startswith("t_s,id,vx_m_s,vy_m_s,vz_m_s,human_x_m_s")
    summary = json.loads((d / "summary.json").read_text())
    for key in ("mission_complete", "waypoints_reached_s", "duration_s", "max_bound_ratio", "final_edge_error_max_m",
                "min_pair_distance_m", "max_leader_distance_m", "min_obstacle_clearance_m", "min_altitude_m",
                "max_speed_m_s", "human_input_s", "feedforward", "source"):
        assert key in summary
    traj = load_trajectory(d / "trajectory.csv")
    assert traj.positions_m.shape[1] == 5
    assert np.median(np.diff(traj.t_s)) <= 1 / 20 + 1e-9


def test_leader_only_feedforward_flies_but_slowly(tmp_path: Path) -> None:
    """Eq. 18 as printed: the centroid moves at ~1/(N+1) of the command (ERRATA); bounds still hold."""
    import yaml

    from scenario import parse_scenario

    raw = yaml.safe_load((ROOT / "configs" / "scenario1.yaml").read_text())
    raw["formation"]["feedforward"] = "leader"
    raw["simulation"]["max_duration_s"] = 30
    scenario = parse_scenario(raw, str(ROOT / "configs" / "scenario1.yaml"))
    s = run_simulation(scenario, tmp_path, plots=False, progress=False).summary
    assert s["feedforward"] == "leader"
    assert s["max_bound_ratio"] < 1.0 and s["min_pair_distance_m"] > 0.5
    assert s["waypoints_reached_s"][0] is None  # 30 s is not enough at a fifth of the speed


def test_cli_exit_codes(tmp_path: Path) -> None:
    assert main(["simulate", str(ROOT / "configs" / "scenario1.yaml"), "--run-dir", str(tmp_path / "a"),
                 "--no-plots", "--quiet"]) == 0
    assert main(["simulate", str(tmp_path / "missing.yaml"), "--quiet"]) == 2


def test_quadrotor_model_meets_the_kinematic_figures(tmp_path: Path) -> None:
    """Issue 3: the same closed loop on the rigid-body model with its cascaded low-level control."""
    scenario = load_scenario(ROOT / "configs" / "scenario1.yaml")
    s = run_simulation(scenario, tmp_path, model="quadrotor", plots=False, progress=False).summary
    f = scenario.formation
    assert s["model"] == "quadrotor" and s["mission_complete"] is True
    assert s["waypoints_reached_s"][-1] <= 120.0
    assert s["max_bound_ratio"] < 1.0
    assert s["min_pair_distance_m"] > f.d_low_m
    assert s["max_leader_distance_m"] <= f.enclosing_radius_m
    assert s["min_obstacle_clearance_m"] > 0
    assert s["min_altitude_m"] >= scenario.workspace.floor_z_m
    assert s["final_edge_error_max_m"] <= 0.10


def test_relative_speed_limit_holds_from_a_large_initial_error() -> None:
    """Any two commands differ by at most safety.max_relative_speed_m_s (what bounds blind-flight drift),
    at every step of a kinematic run that starts with follower 1 0.75 m out of place."""
    import yaml

    from formation.simulate import KinematicFleet
    from scenario import parse_scenario
    from scenario.adapt import controller_from_scenario

    raw = yaml.safe_load((ROOT / "configs" / "scenario1.yaml").read_text())
    # e10(0) = +0.75 m, e1j(0) = +0.63 m: inside the flown rho_up(0) = d_up - u - d* = 0.821 m of the 5 m edges
    raw["formation"]["offsets_m"][1] = [2.2, 2.2, 2.2]
    raw["navigation"]["waypoints_m"] = [[6.0, 3.0, 7.0]]
    scenario = parse_scenario(raw, str(ROOT / "configs" / "scenario1.yaml"))
    v_rel = scenario.safety.max_relative_speed_m_s
    ctrl = controller_from_scenario(scenario)
    assert ctrl.spec.max_relative_speed == v_rel
    fleet = KinematicFleet(scenario.start_positions())
    assert ctrl.check_initial(fleet.positions()) == []
    ctrl.engage(0.0)
    dt, worst_pair, worst_ratio, cut = 0.01, 0.0, 0.0, 0
    for k in range(3000):
        out = ctrl.step(k * dt, fleet.positions(), None, dt)
        v = out.velocity_enu
        worst_pair = max(worst_pair, float(np.linalg.norm(v[:, None] - v[None], axis=-1).max()))
        worst_ratio = max(worst_ratio, out.max_bound_ratio)
        cut += out.relative_limited
        fleet.apply(v, dt)
    assert cut > 100  # the limit was active for more than a second
    assert worst_pair <= v_rel + 1e-9
    assert worst_pair > 0.9 * v_rel  # and actually reached, not a symmetric case
    assert worst_ratio < 1.0 and out.violations == 0
    assert np.abs(out.error_m).max() < 0.05  # and the formation still converged


def test_controller_flies_the_bounds_tightened_by_the_position_uncertainty() -> None:
    import yaml

    from scenario import parse_scenario
    from scenario.adapt import controller_from_scenario

    raw = yaml.safe_load((ROOT / "configs" / "scenario1.yaml").read_text())
    assert raw["vehicles"]["position_sigma_m"] == 0.16  # the default GPS-grade estimate, stated
    u = 3 * np.sqrt(2) * 0.16
    b = controller_from_scenario(parse_scenario(raw)).spec.bounds
    assert (b.d_low, b.d_up, b.rho_inf) == pytest.approx((1.6 + u, 6.5 - u, 1.1 - u))
    raw["vehicles"]["position_sigma_m"] = 0.0
    b = controller_from_scenario(parse_scenario(raw)).spec.bounds
    assert (b.d_low, b.d_up, b.rho_inf) == (1.6, 6.5, 1.1)  # sigma = 0: the scenario's own
