"""segments.json (issue 15): its writer and checked reader, the segment column of edges.csv, and the
per-segment figures of rundir.figures.summarize_segments on synthetic trajectories with known numbers."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import rundir
from rundir import EDGES, SEGMENTS_JSON, FigureSpec, RunDataError, Trajectory

# Four vehicles: the leader 0 and followers on the axes 3 m away (a right-angled corner, K4 graph).
OFFSETS = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 3.0]])
K4 = [[1, 0], [2, 0], [3, 0], [1, 2], [1, 3], [2, 3]]
D_LEADER, D_FOLLOWER = 3.0, 3.0 * math.sqrt(2.0)
BOUNDS = {"d_low_m": 1.0, "d_up_m": 6.0, "rho_inf_m": 0.5, "lambda_per_s": 0.2, "upper_bound": "corrected"}
T_ENGAGE = 5.0  # the trajectory's clock (the simulator's) at mission time 0
SPEED = 0.5  # m/s along x
DT = 0.1


def d_star(edges: list[list[int]]) -> list[float]:
    return [float(np.linalg.norm(OFFSETS[i] - OFFSETS[j])) for i, j in edges]


def doc() -> dict[str, Any]:
    """Segment 0 flies all four until vehicle 3 is lost at 20 s; segment 1 the three others from 21 s."""
    tri = [[1, 0], [2, 0], [1, 2]]
    return {
        "n": 4,
        "segments": [
            {"index": 0, "t0_s": 0.0, "t_end_s": 20.0, "vehicles": [0, 1, 2, 3], "leader": 0, "edges": K4,
             "d_star_m": d_star(K4), **BOUNDS, "outcome": "initial", "lost": [], "reason": "engaged"},
            {"index": 1, "t0_s": 21.0, "t_end_s": None, "vehicles": [0, 1, 2], "leader": 0, "edges": tri,
             "d_star_m": d_star(tri), **BOUNDS, "outcome": "kept", "lost": [3],
             "reason": "vehicle 4 lost: the surviving triangle is rigid"},
        ],
        "losses": [{"id": 3, "sysid": 4, "t_s": 20.0, "reason": "vehicle 4 lost: no position for 0.52 s",
                    "landed_t_s": None}],
        "final": "completed",
    }


def base_traj() -> tuple[np.ndarray, np.ndarray]:
    """Truth clock -5..60 s of mission time + 5: the formation in its shape moving at 0.5 m/s along x at
    z = 10; vehicle 3, lost at 20 s, drifts 6 m out in -y over 1.5 s, then comes down to the ground from 22 s
    to 27 s and stays there."""
    t_m = np.round(np.arange(-5.0, 60.0 + 1e-9, DT), 6)
    lead = np.stack([SPEED * np.clip(t_m, 0, None), np.zeros_like(t_m), np.full_like(t_m, 10.0)], axis=1)
    p = lead[:, None, :] + OFFSETS[None]
    after = t_m > 20.0
    ta = t_m[after] - 20.0
    p[after, 3, 0] = SPEED * 20.0
    p[after, 3, 1] = -np.clip(4.0 * ta, 0.0, 6.0)
    p[after, 3, 2] = np.clip(13.0 - 13.0 * (ta - 2.0) / 5.0, 0.0, 13.0)
    return t_m, p


def fig_spec(waypoints: np.ndarray, tol: float = 0.32) -> FigureSpec:
    # the graph and bounds here are the scenario's; summarize_segments replaces them by each segment's
    return FigureSpec(edge_i=np.array([1]), edge_j=np.array([0]), d_star_m=np.array([3.0]), d_low_m=1.0, d_up_m=6.0,
                      rho_inf_m=0.5, lambda_per_s=0.2, obstacle_centers_m=np.zeros((0, 3)),
                      obstacle_radii_m=np.zeros(0), waypoints_m=waypoints, waypoint_tolerance_m=tol,
                      feedforward="all")


WAYPOINTS = np.array([[5.75, 0.75, 10.75],  # the 4-vehicle centroid at 10 s: leader (5, 0, 10) + (0.75, 0.75, 0.75)
                      [21.0, 1.0, 10.0]])  # the 3-vehicle centroid at 40 s: leader (20, 0, 10) + (1, 1, 0)


def figures(t_m: np.ndarray, p: np.ndarray, d: dict[str, Any] | None = None) -> dict[str, Any]:
    return rundir.summarize_segments(Trajectory(t_m + T_ENGAGE, p), fig_spec(WAYPOINTS), d or doc(),
                                     t_engage_s=T_ENGAGE, t_end_s=None, source="truth", contact_distance_m=0.8)


def test_error_at_a_restart_is_judged_against_the_restarted_bounds() -> None:
    t_m, p = base_traj()
    tau = t_m - 21.0
    # from the re-plan on, follower 1 stands 1.5 m further out along x, the excess decaying at 1/s
    extra = np.where(tau >= 0, 1.5 * np.exp(-np.clip(tau, 0, None)), 0.0)
    p[:, 1, 0] += extra
    s = figures(t_m, p)
    assert s["replans"] == 1 and s["bound_breaches"] == 0
    seg0, seg1 = s["segments"]
    assert seg0["max_bound_ratio"] == pytest.approx(0.0, abs=1e-12)  # the shape is exact up to the loss
    # worst at t0: edge (1, 2) grows to sqrt(4.5^2 + 3^2) against rho_up(0) = d_up - d* = 6 - 3 sqrt 2 (eq. 17)
    e12 = math.hypot(4.5, 3.0) - D_FOLLOWER
    assert seg1["max_bound_ratio"] == pytest.approx(e12 / (6.0 - D_FOLLOWER), abs=1e-9)  # 0.663
    assert seg1["worst_edge"] == [1, 2] and seg1["worst_t_s"] == pytest.approx(21.0)
    # the same error judged on the bounds NOT restarted (t counted from engagement) would be a breach
    _, e, _, ru = rundir.edge_series(np.array([21.0]), p[t_m == 21.0], fig_spec(WAYPOINTS))
    assert e[0, 0] / ru[0, 0] > 2.5  # edge (1, 0): 1.5 / (2.5 e^-4.2 + 0.5) = 2.79


def test_a_breach_inside_a_segment_is_counted_and_lost_vehicles_count_for_min_pair() -> None:
    t_m, p = base_traj()
    spike = (t_m >= 40.0) & (t_m < 41.0)
    p[spike, 1, 0] += 1.0  # edge (1, 0) 1 m long for 1 s, 19 s into segment 1: rho_up = 2.5 e^-0.2 tau + 0.5
    at = np.flatnonzero(np.isclose(t_m, 30.0))[0]
    p[at, 3] = p[at, 2] + [0.0, 0.0, -0.5]  # a lost vehicle may come close: it is an obstacle, not a vertex
    s = figures(t_m, p)
    seg0, seg1 = s["segments"]
    assert s["bound_breaches"] == 1 and seg0["max_bound_ratio"] == pytest.approx(0.0, abs=1e-12)
    # worst at the spike's last sample, tau = 19.9 s, where the bound has shrunk most: 1 / 0.547 = 1.83
    assert seg1["max_bound_ratio"] == pytest.approx(1.0 / (2.5 * math.exp(-0.2 * 19.9) + 0.5), rel=1e-9)
    assert seg1["worst_edge"] == [1, 0] and seg1["worst_t_s"] == pytest.approx(40.9)
    assert s["min_pair_distance_m"] == pytest.approx(0.5) and s["contact_margin_m"] == pytest.approx(-0.3)
    assert s["lost"] == [3] and s["vehicles_final"] == 3


def test_waypoints_by_the_centroid_of_the_vehicles_still_flying() -> None:
    t_m, p = base_traj()
    s = figures(t_m, p)
    # within 0.32 m of the waypoint 0.6 s before the centroid passes it at 0.5 m/s (time steps of 0.1 s)
    assert s["waypoints_reached_s"] == pytest.approx([9.4, 39.4], abs=1e-6)
    assert s["mission_complete"] and s["min_pair_distance_m"] == pytest.approx(D_LEADER)
    assert s["contact_margin_m"] == pytest.approx(D_LEADER - 0.8)
    # the centroid of all four never reaches the second: the grounded vehicle 3 pulls it 2.5 m back in x
    sel = t_m >= 0
    all4 = rundir.waypoint_times(t_m[sel], p[sel].mean(axis=1), WAYPOINTS, 0.32)
    assert all4[0] == pytest.approx(9.4) and all4[1] is None
    # a mission whose remaining vehicles stop short is incomplete
    short = figures(t_m[t_m <= 35.0], p[t_m <= 35.0])
    assert short["waypoints_reached_s"][1] is None and not short["mission_complete"]


def test_flying_mask_follows_segments_and_losses() -> None:
    t = np.array([-1.0, 0.0, 19.9, 20.0, 20.5, 21.0, 50.0])
    m = rundir.flying_mask(t, doc())
    assert m.astype(int).tolist() == [[0, 0, 0, 0], [1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 0], [1, 1, 1, 0],
                                      [1, 1, 1, 0], [1, 1, 1, 0]]


def test_segments_round_trip_and_strict_json(tmp_path: Path) -> None:
    path = tmp_path / SEGMENTS_JSON
    rundir.write_segments(path, doc())
    assert rundir.read_segments(path) == doc()
    path.write_text(path.read_text().replace("20.0,", "NaN,", 1))
    with pytest.raises(RunDataError, match="not strict JSON: NaN"):
        rundir.read_segments(path)
    path.write_text("{")
    with pytest.raises(RunDataError, match="line 1"):
        rundir.read_segments(path)
    with pytest.raises(RunDataError, match="file not found"):
        rundir.read_segments(tmp_path / "none.json")


def _broken(change: Any) -> dict[str, Any]:
    d = copy.deepcopy(doc())
    change(d)
    return d


@pytest.mark.parametrize(("change", "message"), [
    (lambda d: d.pop("final"), r"final: missing"),
    (lambda d: d.update(final="landed"), r"final: must be 'completed' or 'land_all"),
    (lambda d: d["segments"][1].update(leader=1), r"segments\[1\]\.leader: 1 must be the first of vehicles"),
    (lambda d: d["segments"][1]["edges"].append([3, 0]), r"segments\[1\]\.edges: \[3, 0\] is not a pair"),
    (lambda d: d["segments"][1]["d_star_m"].pop(), r"segments\[1\]\.d_star_m: must hold one positive distance"),
    (lambda d: d["segments"][1].update(t0_s=0.0), r"segments\[1\]\.t0_s: must be after"),
    (lambda d: d["segments"][1].update(index=5), r"segments\[1\]\.index: must be 1"),
    (lambda d: d["segments"][1].update(outcome="land"), r"segments\[1\]\.outcome: must be one of"),
    (lambda d: d["segments"][1].update(outcome="initial"), r"'initial' is the first segment's outcome"),
    (lambda d: d["segments"][1].update(lost=[2]), r"both lost and flying"),
    (lambda d: d["segments"][0].update(vehicles=[0, 1, 2, 7]), r"vehicle index 0\.\.3, got 7"),
    (lambda d: d["segments"][0].update(t_end_s=-1.0), r"is before t0_s"),
    (lambda d: d["segments"][0].update(t_end_s=None), r"segments\[0\]\.t_end_s: must end by the next segment's"),
    (lambda d: d["segments"][0].update(t_end_s=22.0), r"segments\[0\]\.t_end_s: must end by the next segment's"),
    (lambda d: d["losses"][0].update(landed_t_s="soon"), r"losses\[0\]\.landed_t_s: must be a finite number or null"),
    (lambda d: d["losses"][0].update(sysid=0), r"losses\[0\]\.sysid: must be a MAVLink system id"),
])
def test_bad_segments_are_refused_naming_the_key(tmp_path: Path, change: Any, message: str) -> None:
    path = tmp_path / SEGMENTS_JSON
    path.write_text(json.dumps(_broken(change)))
    with pytest.raises(RunDataError, match=message):
        rundir.read_segments(path)
    with pytest.raises(RunDataError, match=message):  # the writer refuses what the reader would
        rundir.write_segments(tmp_path / "out.json", _broken(change))
    assert not (tmp_path / "out.json").exists()


def test_edges_segment_column_written_and_read(tmp_path: Path) -> None:
    t = np.array([0.0, 0.1, 0.2])
    rundir.write_edges_csv(tmp_path / EDGES.name, t, np.array([1, 2]), np.array([0, 0]), np.ones((3, 2)),
                           np.zeros((3, 2)), np.ones((3, 2)), np.ones((3, 2)), segment=np.array([0, 0, 1]))
    cols = rundir.read_edges(tmp_path / EDGES.name)
    assert cols["segment"].tolist() == [0, 0, 0, 0, 1, 1]
    with pytest.raises(ValueError, match="segment must be non-negative integers"):
        rundir.write_edges_csv(tmp_path / "x.csv", t, np.array([1]), np.array([0]), np.ones((3, 1)),
                               np.zeros((3, 1)), np.ones((3, 1)), np.ones((3, 1)), segment=np.array([0.5, 0, 1]))
    # a file from before the segment column reads as segment 0
    old = tmp_path / "old.csv"
    old.write_text(",".join(EDGES.columns[:-1]) + "\n0.0,1,0,3.0,0.0,1.0,1.0\n")
    assert rundir.read_edges(old)["segment"].tolist() == [0.0]
    bad = tmp_path / "bad.csv"
    bad.write_text(EDGES.header + "\n0.0,1,0,3.0,0.0,1.0,1.0,0.5\n")
    with pytest.raises(RunDataError, match="'segment' must hold non-negative integers"):
        rundir.read_edges(bad)


def test_segment_edge_rows_restart_the_bounds_and_skip_the_hold(tmp_path: Path) -> None:
    t_m, p = base_traj()
    sel = t_m >= 0
    rows = rundir.segment_edge_rows(t_m[sel], p[sel], fig_spec(WAYPOINTS), doc())
    t, seg = rows[:, 0], rows[:, 7]
    assert set(seg[t <= 20.0]) == {0} and set(seg[t >= 21.0]) == {1}
    assert not ((t > 20.0 + 1e-9) & (t < 21.0 - 1e-9)).any()  # the hold between the loss and the re-plan
    assert (seg == 0).sum() == 6 * 201 and (seg == 1).sum() == 3 * 391  # 0..20 s and 21..60 s at 0.1 s
    at21 = rows[np.isclose(t, 21.0) & (rows[:, 1] == 1) & (rows[:, 2] == 0)][0]
    assert at21[5] == pytest.approx(D_LEADER - 1.0) and at21[6] == pytest.approx(6.0 - D_LEADER)  # rho(0) again
    rundir.write_edge_rows_csv(tmp_path / EDGES.name, rows)
    back = rundir.read_edges(tmp_path / EDGES.name)
    assert back["segment"].tolist() == seg.tolist()
    np.testing.assert_allclose(back["rho_up_m"], rows[:, 6], atol=1e-5)
