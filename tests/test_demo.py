"""`formation demo` end to end: simulator, ground station and scripted joystick as separate processes
over loopback UDP; every figure of the ground-control issue asserted from the simulator's truth."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from side_by_side import Runs, wanted

from control.ppc import distance_uncertainty
from formation.demo import DemoResult, _contacts, run_demo
from rundir import load_trajectory
from scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
FORMATION = str(Path(sys.executable).with_name("formation"))
SPEEDUP = 5.0
FAST = {"scenario1": 33000, "scenario2": 33200}  # speed-up 5 flights: base port (joystick port + 100)


def demo(name: str, out: Path, speedup: float, base_port: int) -> DemoResult:
    """``formation demo`` (that is, :func:`run_demo`) in its own process, so that flights can run side by
    side: two reports drawn at once in one interpreter break matplotlib's mathtext parser. The result
    is rebuilt from what run_demo wrote: its summary.json and the truth log it reads the contacts from."""
    cmd = [FORMATION, "demo", str(ROOT / "configs" / f"{name}.yaml"), "--speedup", str(speedup),
           "--run-dir", str(out), "--ports", "base", "--base-port", str(base_port), "--joystick-port",
           str(base_port + 100), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120 + 2 * 240 / speedup)
    if not (out / "summary.json").exists():
        raise RuntimeError(f"formation demo exited {r.returncode} without a report: {r.stderr[-3000:]}")
    summary = json.loads((out / "summary.json").read_text())
    return DemoResult(out, summary, summary["gcs_exit_code"], _contacts(out / "truth"))


def speedup1_flight(out: Path) -> DemoResult:
    """Scenario 1 at speed-up 1: ~100 s in real time on ~15 % of a core, so it flies in the background
    from the start of the session (tests/conftest.py) and its test runs last."""
    return demo("scenario1", out, 1.0, 33400)


def _flights_of(item) -> list[str]:
    callspec = getattr(item, "callspec", None)
    if callspec is not None and "name" in callspec.params:
        return [callspec.params["name"]]
    return {"test_scenario2_route_differs_from_scenario1": ["scenario1", "scenario2"],
            "test_waypoint_times_match_at_speedup_1": ["scenario1"]}.get(item.originalname, [])


@pytest.fixture(scope="session")  # session: the speed-up 1 comparison, run last, reads scenario 1 too
def demos(request, tmp_path_factory) -> Runs:
    """The speed-up 5 flights, side by side, each on a core of its own (each uses ~35 % of a core: it
    mostly waits on the simulator's clock)."""
    names = wanted(request, __file__, _flights_of)
    jobs = {name: functools.partial(demo, name, tmp_path_factory.mktemp(name), SPEEDUP, port)
            for name, port in FAST.items() if name in names}
    with Runs(jobs, workers=len(jobs), pin=True) as runs:
        yield runs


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
    # the law holds the estimated edges (to 0.15 m, as without position noise); the true edge is off from
    # the estimated one by the estimates' own error, up to u = 3 sqrt(2) vehicles.position_sigma_m
    assert s["final_edge_error_max_m"] <= distance_uncertainty(sc.vehicles.position_sigma_m) + 0.15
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


@pytest.mark.background("speedup1_flight")
def test_waypoint_times_match_at_speedup_1(demos, background) -> None:
    """Issue 4: paced by the vehicles' clock, the flight at --speedup 1 matches the one at 5 within 5 %."""
    slow = background  # (raises if the flight did not end within run_demo's timeout)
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


def test_a_mission_held_before_engaging_is_reported_with_its_reason(tmp_path):
    """--free-run at a speed-up the machine cannot keep: the ground station holds and lands while hovering;
    the demo says why and how many contacts the truth log has, instead of failing on a missing t = 0."""
    import formation.demo as demo

    gcs_dir, truth = tmp_path / "gcs", tmp_path / "truth"
    gcs_dir.mkdir()
    truth.mkdir()
    (gcs_dir / "summary.json").write_text(json.dumps({"t_engage_vehicle_s": None,
                                                      "exit_reason": "ground station late: a control tick came "
                                                                     "0.430 s late"}))
    (truth / "events.jsonl").write_text(json.dumps({"kind": "landed", "id": 0}) + "\n")
    sc = load_scenario(ROOT / "configs" / "scenario1.yaml")
    with pytest.raises(RuntimeError, match=r"ended before the formation engaged: ground station late: .*"
                                           r"\(ground station exit 1; 0 contact\(s\) in the truth log\)"):
        demo._report(sc, ROOT / "configs" / "scenario1.yaml", tmp_path, truth, gcs_dir, 1)
