"""Smoke test of ``formation bench``: the code paths of ``--quick`` run and print figures, and the JSON has
the keys. No timing thresholds (the machine is shared and noisy)."""

from __future__ import annotations

import json

import pytest

from formation import bench

# the benchmarks are the formation.benchmarks package
bench_gcs_io = bench._bench("bench_gcs_io")
bench_mission = bench._bench("bench_mission")
bench_rotorpy = bench._bench("bench_rotorpy")


def test_control_area_prints_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--quick", "--only", "control", "--json-file", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Control law" in text and "Targets (issue 7)" in text
    doc = json.loads(out.read_text())
    assert doc["quick"] is True and "total" in doc["wall_s"]
    control = [r for r in doc["rows"] if r.get("area") == "control"]
    assert [r["vehicles"] for r in control] == [5, 50, 500, 5000]
    for r in control:
        assert {"step_ms", "step_ms_min", "step_ms_max", "dense_ms", "speedup"} <= set(r)
    targets = [r for r in doc["rows"] if r.get("area") == "target"]
    assert any(t["target"].startswith("control: 5000") for t in targets)
    assert all({"met", "figure"} <= set(t) for t in targets)


def test_unknown_area_is_a_usage_error(capsys):
    assert bench.main(["--only", "nonsense"]) == 2
    assert "unknown area" in capsys.readouterr().err


def test_simulator_area_without_rotorpy_or_mavlink_bench_says_skipped(monkeypatch, capsys):
    physics = bench._bench("bench_sim_physics")

    monkeypatch.setattr(physics, "SIZES", (1, 5))
    monkeypatch.setattr(bench_rotorpy, "available", lambda: False)
    real = bench._bench
    monkeypatch.setattr(bench, "_bench", lambda name: None if name == "bench_sim_mavlink" else real(name))
    rows = bench.simulator(quick=True)
    text = capsys.readouterr().out
    assert "skipped: rotorpy not installed" in text
    assert "bench_sim_mavlink.py not available" in text
    phys = [r for r in rows if r.get("kind") == "physics"]
    assert [r["vehicles"] for r in phys] == [1, 5]
    assert all(r["realtime_factor"] > 0 and r["ratio_vs_rotorpy"] is None for r in phys)


def test_rotorpy_baseline_row():
    if not bench_rotorpy.available():
        assert bench_rotorpy.run(quick=True) == []
        pytest.skip("rotorpy not installed")
    (row,) = bench_rotorpy.run(quick=True, sim_s=0.02)
    assert row["impl"] == "rotorpy" and row["vehicle_steps_per_s"] > 0
    assert row["vehicle_steps_per_s_min"] <= row["vehicle_steps_per_s"] <= row["vehicle_steps_per_s_max"]


def test_gcs_io_both_ground_stations_receive_and_answer(capsys):
    rows = []
    for impl in ("mavutil", "ours"):
        r = bench_gcs_io.nominal(5, impl, repeats=1, seconds=0.5)
        assert r["sent"] > 0 and r["ticks"] > 0
        assert r["latency_p50_ms"] is not None and r["latency_p99_ms"] >= r["latency_p50_ms"]
        rows.append(r)
    rows.append(bench_gcs_io.ramp(5, "ours", seconds=0.5, start_rate=2000.0, max_rate=2000.0))
    rows.append(bench_gcs_io.breakdown(5, frames=10))
    bench_gcs_io.print_table(rows)
    text = capsys.readouterr().out
    assert "Ground station I/O" in text and "Where our ground station's time goes" in text
    assert "highest total message rate" in text
    assert {"max_rate_no_loss", "levels", "first_lossy_rate"} <= set(rows[2])
    assert rows[3]["parse_buffer_us"] > 0 and rows[3]["tick_controller_ms"] > 0


def test_mission_match_rule():
    ref = {"mission_complete": True, "waypoints_reached_s": [10.0, 20.0], "contacts": 0, "bound_violations": 0,
           "max_bound_ratio": 0.2, "min_pair_distance_m": 2.0, "min_obstacle_clearance_m": 3.0}
    assert bench_mission.matches(ref, dict(ref)) == []
    late = {**ref, "waypoints_reached_s": [10.0, 21.5]}
    assert any("waypoint 2" in w for w in bench_mission.matches(ref, late))
    close = {**ref, "min_pair_distance_m": 1.5, "contacts": 1}
    why = bench_mission.matches(ref, close)
    assert any("contacts" in w for w in why) and any("min_pair_distance_m" in w for w in why)


def test_mission_demo_unavailable_is_skipped(monkeypatch):
    monkeypatch.setattr(bench_mission, "demo_available", lambda: "no demo here")
    row = bench_mission.demo_ramp((1.0, 2.0), timeout_s=1.0)
    assert row["skipped"] == "no demo here"


def test_mission_simulate_row(capsys):
    row = bench_mission.simulate(1)
    assert "error" not in row, row
    assert row["wall_s"] > 0 and row["mission_complete"] is True
    bench_mission.print_table([row, {"kind": "demo", "skipped": "x"}])
    assert "demo skipped" in capsys.readouterr().out
