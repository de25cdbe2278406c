"""formation bench faults, the lost-vehicle rows (issue 15), without flying: the run's scenario copy with
safety.on_vehicle_loss set, a continue run judged from a synthetic truth trajectory and segments.json, and
the table rows (a run without segments.json is never counted as judged)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import rundir
from formation.bench_faults import CASES, Result, _judge_segments, format_loss_table, loss_label, write_scenario
from rundir import SEGMENTS_JSON, Trajectory
from scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
S1, S7 = ROOT / "configs" / "scenario1.yaml", ROOT / "configs" / "scenario7.yaml"
TE = 23.0  # the truth clock at engagement


def test_scenario_copy_sets_the_loss_mode_and_appends_faults(tmp_path: Path) -> None:
    faults = ({"t_s": 43.0, "kind": "silent", "vehicle": 2},)
    sc = load_scenario(write_scenario(tmp_path / "a.yaml", faults, S1, "continue"))  # scenario 1 has no such line
    assert sc.safety.on_vehicle_loss == "continue" and [f.t_s for f in sc.faults] == [43.0]
    assert sc.safety.land_clearance_m == 3.0  # the rest of the block is untouched
    sc7 = load_scenario(write_scenario(tmp_path / "b.yaml", (), S7, "land_all"))  # scenario 7's line replaced
    assert sc7.safety.on_vehicle_loss == "land_all" and sc7.vehicles.count == 7
    with pytest.raises(ValueError, match="already scripts faults"):
        write_scenario(tmp_path / "c.yaml", faults, tmp_path / "a.yaml")
    with pytest.raises(ValueError, match="loss_mode must be one of"):
        write_scenario(tmp_path / "d.yaml", (), S1, "hover")
    assert loss_label("continue-motor", "land_all") == "land_all-motor"
    assert all(CASES[n].loss for n in CASES if n.startswith("continue-"))


def truth_flight() -> tuple[Trajectory, dict]:
    """Scenario 1's tetrahedron flown exactly along start -> waypoints at 1 m/s (truth clock = mission + TE);
    vehicle 2 lost at 20 s drifts off and lands; the other four re-planned at 21 s on their K4."""
    sc = load_scenario(S1)
    knots = np.array([sc.navigation.start_m, *sc.navigation.waypoints_m])
    seg_len = np.linalg.norm(np.diff(knots, axis=0), axis=1)
    s_knots = np.concatenate([[0.0], np.cumsum(seg_len)])
    t_m = np.round(np.arange(-TE, s_knots[-1] + 5.0, 0.05), 6)
    s = np.clip(t_m, 0.0, s_knots[-1])
    lead = np.stack([np.interp(s, s_knots, knots[:, a]) for a in range(3)], axis=1)
    pos = lead[:, None, :] + np.asarray(sc.formation.offsets_m)[None]
    off = t_m > 20.0
    pos[off, 2] = pos[np.flatnonzero(off)[0] - 1, 2] + np.stack(
        [np.zeros(off.sum()), -np.clip(t_m[off] - 20.0, 0, 6.0), -np.clip(t_m[off] - 20.0, 0, 8.0)], axis=1)
    f = sc.formation
    edges = [(e.i, e.j, e.distance_m) for e in f.edges]
    kept = [e for e in edges if 2 not in e[:2]]
    b = {"d_low_m": f.d_low_m, "d_up_m": f.d_up_m, "rho_inf_m": f.rho_inf_m, "lambda_per_s": f.lambda_per_s,
         "upper_bound": "corrected"}
    doc = {"n": 5, "segments": [
        {"index": 0, "t0_s": 0.0, "t_end_s": 20.0, "vehicles": [0, 1, 2, 3, 4], "leader": 0,
         "edges": [[i, j] for i, j, _ in edges], "d_star_m": [d for *_, d in edges], **b, "outcome": "initial",
         "lost": [], "reason": "engaged"},
        {"index": 1, "t0_s": 21.0, "t_end_s": None, "vehicles": [0, 1, 3, 4], "leader": 0,
         "edges": [[i, j] for i, j, _ in kept], "d_star_m": [d for *_, d in kept], **b, "outcome": "kept",
         "lost": [2], "reason": "K4 of the rest"}],
        "losses": [{"id": 2, "sysid": 3, "t_s": 20.0, "reason": "vehicle 3 lost", "landed_t_s": 29.0}],
        "final": "completed"}
    return Trajectory(t_m + TE, pos), doc


def test_a_continue_run_is_judged_segment_by_segment(tmp_path: Path) -> None:
    traj, doc = truth_flight()
    rundir.write_segments(tmp_path / SEGMENTS_JSON, doc)
    sc = load_scenario(S1)
    res = Result("continue-follower-silent", loss_mode="continue", contacts=0,
                 min_pair_distance_m=3.061862, fault_after_engage_s=19.6)
    _judge_segments(res, tmp_path, traj, sc, TE, {"t_land_s": float(traj.t_s[-1] - TE - 1.0)})
    assert res.judge_error == "" and res.completed
    assert res.segment_breaches == 0 and res.replans == 1 and res.vehicles_final == 4
    assert res.max_bound_ratio == pytest.approx(0.0, abs=1e-6)  # the shape is exact in both segments
    fig = res.details["segments_truth"]
    # the remaining centroid sits |offset_2| / 4 = 0.765 m from the leader: inside the 1 m tolerance
    assert all(x is not None for x in fig["waypoints_reached_s"]) and fig["lost"] == [2]
    assert fig["min_pair_distance_m"] == pytest.approx(3.061862, abs=1e-5)  # leader edges; 2 drifts away
    assert fig["contact_margin_m"] == pytest.approx(3.061862 - 0.8, abs=1e-5)

    missing = Result("continue-follower-silent", loss_mode="continue", completed=True)
    _judge_segments(missing, tmp_path / "nowhere", traj, sc, TE, {})
    assert not missing.completed and missing.judge_error.startswith("no segments.json")
    table = format_loss_table([("continue-follower-silent", "continue", 8.0, [res, missing])], 0.8)
    row = table.splitlines()[2]
    assert row.split()[:7] == ["continue-follower-silent", "8", "2", "1", "0", "0", "3.06/3.06"]
    assert "NOT JUDGED (1): no segments.json" in row and math.isfinite(res.max_bound_ratio)


def test_demo_truth_edges_follow_the_segments(tmp_path: Path) -> None:
    from formation.demo import _write_truth_run

    traj, doc = truth_flight()
    _write_truth_run(load_scenario(S1), traj, TE, TE + 40.0, tmp_path, doc)
    e = rundir.read_edges(tmp_path / rundir.EDGES.name)
    after = e["t_s"] > 20.0 + 1e-9
    assert set(e["segment"][~after]) == {0} and set(e["segment"][after]) == {1}
    assert not np.isin(e["i"][after], [2]).any() and not np.isin(e["j"][after], [2]).any()
    assert float(np.abs(e["error_m"]).max()) < 1e-4  # the exact shape, every segment on its own graph
