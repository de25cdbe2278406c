"""`formation demo` end to end: simulator, ground station and scripted joystick as separate processes
over loopback UDP; every figure of the ground-control issue asserted from the simulator's truth."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from formation.config import load_scenario
from formation.demo import run_demo
from formation.metrics import load_trajectory

ROOT = Path(__file__).resolve().parents[1]
SPEEDUP = 5.0


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> dict:
    out: dict = {}
    errors: list[BaseException] = []

    def slow_run() -> None:
        # scenario 1 at speed-up 1 flies in real time (~100 s) and needs little CPU: it runs beside the others
        try:
            out["scenario1@1"] = run_demo(ROOT / "configs" / "scenario1.yaml", tmp_path_factory.mktemp("x1"),
                                          speedup=1.0, base_port=33400, joystick_port=33500, progress=False)
        except BaseException as exc:  # re-raised in the test that needs it
            errors.append(exc)

    slow = threading.Thread(target=slow_run, daemon=True)
    slow.start()
    for name, port in [("scenario1", 33000), ("scenario2", 33200)]:
        d = tmp_path_factory.mktemp(name)
        out[name] = run_demo(ROOT / "configs" / f"{name}.yaml", d, speedup=SPEEDUP, base_port=port,
                             joystick_port=port + 100, progress=False)
    out["_slow"] = (slow, errors)
    return out


@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_demo_figures_from_truth(demos, name: str) -> None:
    result = demos[name]
    s = result.summary
    sc = load_scenario(ROOT / "configs" / f"{name}.yaml")
    f = sc.formation
    assert s["source"] == "truth"
    assert result.gcs_exit == 0
    assert s["mission_complete"] is True and None not in s["waypoints_reached_s"]
    assert s["max_bound_ratio"] < 1.0
    assert s["min_pair_distance_m"] > f.d_low_m
    assert s["max_leader_distance_m"] <= f.enclosing_radius_m
    assert s["min_obstacle_clearance_m"] > 0.0
    assert s["min_altitude_m"] >= sc.workspace.floor_z_m
    assert s["final_edge_error_max_m"] <= 0.15
    assert result.contacts == [] and s["contacts"] == 0
    for f_name in ("report.html", "paths_3d.png", "edge_errors.png", "summary.json", "gcs/telemetry.tlog"):
        assert (result.out_dir / f_name).exists(), f_name
    assert json.loads((result.out_dir / "summary.json").read_text())["source"] == "truth"


def test_scenario2_route_differs_from_scenario1(demos) -> None:
    a = load_trajectory(demos["scenario1"].out_dir / "trajectory.csv").positions_m[:, 0]
    b = load_trajectory(demos["scenario2"].out_dir / "trajectory.csv").positions_m[:, 0]
    deviation = np.linalg.norm(b[:, None, :] - a[None, :, :], axis=-1).min(axis=1)
    assert deviation.max() >= 3.0
    assert demos["scenario2"].summary["human_input_s"] > 10


def test_waypoint_times_match_at_speedup_1(demos) -> None:
    """Issue 4: paced by the vehicles' clock, the flight at --speedup 1 matches the one at 5 within 5 %."""
    thread, errors = demos["_slow"]
    thread.join(timeout=400)
    assert not thread.is_alive(), "the speed-up 1 flight did not finish"
    if errors:
        raise errors[0]
    slow = demos["scenario1@1"]
    assert slow.summary["mission_complete"] and slow.contacts == []
    fast = demos["scenario1"].summary["waypoints_reached_s"]
    for t1, t5 in zip(slow.summary["waypoints_reached_s"], fast, strict=True):
        assert abs(t5 - t1) <= 0.05 * t1


def test_demo_refuses_a_used_output_directory(tmp_path: Path) -> None:
    (tmp_path / "old.txt").write_text("an earlier run")
    with pytest.raises(ValueError, match="already holds files"):
        run_demo(ROOT / "configs" / "scenario1.yaml", tmp_path, progress=False)


def test_demo_cli_bad_speedup() -> None:
    from formation.cli import main

    assert main(["demo", "--speedup", "0", "--quiet"]) == 2
