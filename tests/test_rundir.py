"""rundir: the schema is what the writers write and the readers read; the package imports nothing of ours."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest

import rundir
from rundir import (
    COMMANDS,
    EDGES,
    EVENTS_JSONL,
    EVENTS_LOG,
    SCENARIO_YAML,
    SUMMARY_JSON,
    TELEMETRY_TLOG,
    TRAJECTORY,
    FigureSpec,
    RunDataError,
    RunDirWriter,
    Trajectory,
    TruthLogWriter,
)

ROOT = Path(__file__).resolve().parents[1]


def test_rundir_imports_only_stdlib_numpy_and_itself() -> None:
    ours = {"control", "scenario", "mavio", "sim", "gcs", "formation"}
    for path in (ROOT / "rundir").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                assert name.split(".")[0] not in ours, f"{path.name} imports {name}"


def test_every_file_name_is_distinct() -> None:
    names = [TRAJECTORY.name, EDGES.name, COMMANDS.name, SUMMARY_JSON, EVENTS_LOG, EVENTS_JSONL, TELEMETRY_TLOG,
             SCENARIO_YAML, rundir.REPORT_HTML, *rundir.COMMANDS_PNGS]
    assert len(set(names)) == len(names)
    assert TRAJECTORY.header == "t_s,id,x_m,y_m,z_m"


def test_ground_station_writer_round_trip(tmp_path: Path) -> None:
    scenario = tmp_path / "in.yaml"
    scenario.write_text("name: x\n")
    w = RunDirWriter(tmp_path / "run", scenario)
    p = np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]])
    for k in range(3):
        w.trajectory(k * 0.1, p + k)
        w.edges(k * 0.1, np.array([1]), np.array([0]), np.array([5.2]), np.array([0.2]), np.array([1.0]),
                np.array([2.0]))
        w.commands(k * 0.1, np.zeros((2, 3)), np.array([0.0, 1.0, 0.0]), 0.5)
    w.event("engaged")
    w.close()
    d = tmp_path / "run"
    assert (d / SCENARIO_YAML).read_text() == "name: x\n" and (d / TELEMETRY_TLOG).exists()
    assert (d / EVENTS_LOG).read_text() == "engaged\n"
    traj = rundir.load_trajectory(d / TRAJECTORY.name)
    np.testing.assert_allclose(traj.positions_m[2], p + 2)
    for table in (TRAJECTORY, EDGES, COMMANDS):
        assert (d / table.name).read_text().splitlines()[0] == table.header
        cols = rundir.read_csv(d / table.name, table.columns)
        assert len(cols["t_s"]) == (3 if table is EDGES else 6)


def test_truth_log_whole_lines_and_events(tmp_path: Path) -> None:
    log = TruthLogWriter(tmp_path / "truth")
    log.positions(0.0, [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    log.event({"t_s": 0.0, "id": 1, "kind": "contact", "detail": Path("x")})
    assert (tmp_path / "truth" / TRAJECTORY.name).read_text() == TRAJECTORY.header + "\n"  # rows wait for flush
    log.positions(0.02, [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    log.close()
    rows = (tmp_path / "truth" / TRAJECTORY.name).read_text().splitlines()
    assert rows[1:] == ["0.000,0,0.0000,0.0000,0.0000", "0.000,1,1.0000,2.0000,3.0000",
                        "0.020,0,0.0000,0.0000,0.0000", "0.020,1,1.0000,2.0000,3.0000"]
    assert rundir.read_events(tmp_path / "truth" / EVENTS_JSONL) == [
        {"t_s": 0.0, "id": 1, "kind": "contact", "detail": "x"}]


def test_table_writers_and_summary(tmp_path: Path) -> None:
    t = np.array([0.0, 0.05])
    pos = np.arange(12, dtype=float).reshape(2, 2, 3)
    rundir.write_trajectory_csv(tmp_path / TRAJECTORY.name, t, pos)
    assert (tmp_path / TRAJECTORY.name).read_text().splitlines()[1:3] == ["0.000,0,0.0000,1.0000,2.0000",
                                                                          "0.000,1,3.0000,4.0000,5.0000"]
    rundir.write_edges_csv(tmp_path / EDGES.name, t, np.array([1]), np.array([0]), np.ones((2, 1)),
                           np.zeros((2, 1)), np.ones((2, 1)), np.ones((2, 1)))
    assert (tmp_path / EDGES.name).read_text().splitlines()[2] == "0.050,1,0,1.00000,0.00000,1.00000,1.00000,0"
    rundir.write_commands_csv(tmp_path / COMMANDS.name, t, np.zeros((2, 2, 3)), np.ones((2, 3)), np.ones(2))
    assert rundir.has_data_row(tmp_path / COMMANDS.name)
    rundir.write_summary(tmp_path / SUMMARY_JSON, {"a": None})
    assert rundir.read_summary(tmp_path / SUMMARY_JSON) == {"a": None}
    with pytest.raises(ValueError):
        rundir.write_summary(tmp_path / SUMMARY_JSON, {"a": float("nan")})
    (tmp_path / SUMMARY_JSON).write_text("[1]")
    with pytest.raises(RunDataError, match="JSON object"):
        rundir.read_summary(tmp_path / SUMMARY_JSON)


def test_figures_from_arrays() -> None:
    spec = FigureSpec(edge_i=np.array([1]), edge_j=np.array([0]), d_star_m=np.array([2.0]), d_low_m=1.0,
                      d_up_m=4.0, rho_inf_m=0.5, lambda_per_s=0.1, obstacle_centers_m=np.zeros((0, 3)),
                      obstacle_radii_m=np.zeros(0), waypoints_m=np.array([[10.0, 0.0, 5.0]]),
                      waypoint_tolerance_m=0.5, feedforward="all")
    t = np.linspace(0, 10, 11)
    p = np.zeros((11, 2, 3))
    p[:, 0, 0] = t
    p[:, 1, 0] = t + 2.5
    p[..., 2] = 5.0
    s = rundir.summarize(Trajectory(t, p), spec, t_engage_s=0.0, source="truth")
    assert s["mission_complete"] and s["waypoints_reached_s"] == [9.0]  # centroid x = t + 1.25
    assert s["min_obstacle_clearance_m"] is None and s["min_pair_distance_m"] == pytest.approx(2.5)
    _, e, rl, ru = rundir.edge_series(t, p, spec)
    assert s["max_bound_ratio"] == pytest.approx(float((e / ru).max()))
    assert rl[0, 0] == pytest.approx(2.0 - 1.0) and ru[0, 0] == pytest.approx(4.0 - 2.0)
    json.dumps(s, allow_nan=False)
