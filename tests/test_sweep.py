"""formation sweep: the grid and perturbation grammar, the Dask engine (a 2-worker LocalCluster), failed rows,
--resume, an exact replay of a row, and a mavlink-mode sweep on distinct ports."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from formation.cli import main
from formation.sweep import engine
from formation.sweep.engine import read_rows, run_sweep, start_client
from formation.sweep.spec import SweepSpecError, make_plan, parse_perturb, parse_set

ROOT = Path(__file__).resolve().parents[1]
S1 = str(ROOT / "configs" / "scenario1.yaml")
# a short mission: one waypoint 5 m away, 1 s hold (about 6 s simulated)
SHORT = ["navigation.waypoints_m=[[5, 2, 8]]", "navigation.hold_after_last_s=1"]
WINDY = ["wind:speed=0:3,gust=0:0.3", "link:loss=0:0.1", "noise:sigma=0:0.05"]


@pytest.fixture(scope="module")
def client():
    c = start_client("local", 2, processes=False, dashboard=False)  # threads: fast start, test tasks need no pickling
    yield c
    cluster = c.cluster
    c.close()
    cluster.close()


def test_set_and_perturb_grammar() -> None:
    assert parse_set("formation.k_e=0.02,0.05,0.1") == ("formation.k_e", [0.02, 0.05, 0.1])
    assert parse_set("navigation.max_speed_m_s=1:3:5") == ("navigation.max_speed_m_s", [1.0, 1.5, 2.0, 2.5, 3.0])
    assert parse_set("navigation.waypoints_m=[[1, 2, 3]],[[4, 5, 6]]")[1] == [[[1, 2, 3]], [[4, 5, 6]]]
    p = parse_perturb("wind:speed=0:5,dir=90")
    assert p.fields["speed"] == (0.0, 5.0) and p.fields["dir"] == (90.0, 90.0) and p.fields["gust"] == (0.0, 0.0)
    assert parse_perturb("fault:kind=motor|leader-silent,t=10:20").fields["kind"] == ("motor", "leader-silent")


@pytest.mark.parametrize(("args", "named"), [
    (["--set", "formation.k_ee=0.1"], "k_ee"),
    (["--set", "formation.k_e=abc"], "formation.k_e"),
    (["--set", "formation.k_e=1:2"], "formation.k_e"),
    (["--set", "formation.k_e"], "KEY=V1"),
    (["--perturb", "wind:sped=0:5"], "sped"),
    (["--perturb", "gale:speed=1"], "gale"),
    (["--perturb", "link:loss=0:1.5"], "link.loss"),
    (["--perturb", "wind:speed=5:1"], "wind.speed"),
    (["--perturb", "fault:kind=wing"], "wing"),
    (["--seeds", "0"], "--seeds"),
    (["--scheduler", "nonsense"], "--scheduler"),
    (["--workers", "0"], "--workers"),
])
def test_bad_set_and_perturb_exit_2_naming_the_key(tmp_path, capsys, args: list[str], named: str) -> None:
    code = main(["sweep", S1, "--run-dir", str(tmp_path / "x"), *args])
    assert code == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing started


def test_mavlink_mode_refuses_what_it_cannot_fly() -> None:
    with pytest.raises(SweepSpecError, match="start"):
        make_plan(S1, [], ["start:error=0.1"], 1, "mavlink")
    with pytest.raises(SweepSpecError, match="gust"):
        make_plan(S1, [], ["wind:speed=1,gust=0.5"], 1, "mavlink")


def test_two_worker_cluster_sweep_of_eight_runs(client, tmp_path) -> None:
    plan = make_plan(S1, [*SHORT, "formation.k_e=0.04,0.08"], WINDY, 4, "inprocess")
    assert len(plan.runs) == 8
    seen: list[int] = []
    rows = run_sweep(plan, tmp_path, client=client, on_row=lambda r, done, failed, total: seen.append(done))
    assert seen == list(range(1, 9))  # streamed one by one
    table = read_rows(tmp_path)
    assert len(table) == 8 and {r["run_id"] for r in table} == {r.run_id for r in plan.runs}
    assert all(r["status"] == "ok" and r["outcome"] == "complete" for r in rows), [r["error"] for r in rows]
    assert len({r["worker"] for r in table}) == 2  # both workers flew
    # common random numbers: a seed draws the same disturbances at each k_e, and the k_e changes the flight
    by = {(r["set.formation.k_e"], r["seed"]): r for r in table}
    for s in range(4):
        a, b = by[(0.04, s)], by[(0.08, s)]
        assert a["p.wind_speed_m_s"] == b["p.wind_speed_m_s"] and a["p.link_loss"] == b["p.link_loss"]
        assert a["max_bound_ratio"] != b["max_bound_ratio"]
    assert len({r["p.wind_speed_m_s"] for r in table}) == 4
    for r in table:
        assert 0.0 <= r["p.wind_speed_m_s"] <= 3.0 and 0.0 <= r["p.link_loss"] <= 0.1
        assert r["min_pair_distance_m"] > 1.6 and r["contacts"] == 0 and r["wall_s"] > 0
        assert r["config_hash"] == plan.config_hash


def test_a_raising_run_is_a_failed_row_and_the_others_complete(client, tmp_path) -> None:
    plan = make_plan(S1, SHORT, [], 4, "inprocess")
    bad = plan.runs[2].run_id

    def task(p, r):
        if r.run_id == bad:
            raise RuntimeError("boom in the run")
        return engine._task(p, r)

    rows = {r["run_id"]: r for r in run_sweep(plan, tmp_path, client=client, task=task)}
    assert rows[bad]["status"] == "failed" and "boom in the run" in rows[bad]["error"]
    assert rows[bad]["success"] is False
    assert [rows[r.run_id]["status"] for r in plan.runs if r.run_id != bad] == ["ok"] * 3
    # a run that raises inside the task wrapper (its start fails formation check) is recorded the same way
    plan2 = make_plan(S1, SHORT, ["start:error=3"], 1, "inprocess")
    (row,) = run_sweep(plan2, tmp_path / "start", client=client)
    assert row["status"] == "failed" and "ScenarioRefused" in row["error"] and "initial_bounds" in row["error"]


def test_resume_skips_done_rows(client, tmp_path) -> None:
    plan2 = make_plan(S1, SHORT, WINDY, 2, "inprocess")
    first = run_sweep(plan2, tmp_path, client=client)
    with pytest.raises(FileExistsError):
        run_sweep(plan2, tmp_path, client=client)
    plan4 = make_plan(S1, SHORT, WINDY, 4, "inprocess")
    flown: list[str] = []
    rows = run_sweep(plan4, tmp_path, client=client, resume=True, on_row=lambda r, *a: flown.append(r["run_id"]))
    assert sorted(flown) == ["g000-s0002", "g000-s0003"]
    assert len(rows) == 4 and len(read_rows(tmp_path)) == 4
    old = {r["run_id"]: r["wall_s"] for r in first}
    assert {r["run_id"]: r["wall_s"] for r in read_rows(tmp_path) if r["run_id"] in old} == old
    with pytest.raises(ValueError, match="another sweep"):
        run_sweep(make_plan(S1, SHORT, [], 4, "inprocess"), tmp_path, resume=True)


def test_replay_reproduces_a_row_exactly(client, tmp_path, capsys) -> None:
    plan = make_plan(S1, SHORT, WINDY, 2, "inprocess")
    rows = run_sweep(plan, tmp_path, client=client)
    assert rows[0]["max_bound_ratio"] != rows[1]["max_bound_ratio"]  # the seed matters
    target = max(rows, key=lambda r: r["p.wind_speed_m_s"])
    assert main(["sweep", "--replay", str(tmp_path), target["run_id"]]) == 0
    assert "every figure equals the row's" in capsys.readouterr().out
    d = tmp_path / "replay" / target["run_id"]
    summary = json.loads((d / "summary.json").read_text())
    for key in ("max_bound_ratio", "min_pair_distance_m", "min_obstacle_clearance_m", "duration_s",
                "final_edge_error_max_m", "max_speed_m_s"):
        assert summary[key] == target[key], key  # bit for bit
    assert (d / "trajectory.csv").exists() and (d / "paths_3d.png").exists() and (d / "scenario.yaml").exists()
    assert main(["sweep", "--replay", str(tmp_path), "g999-s0000"]) == 2


def test_report_opens_a_sweep_directory(client, tmp_path) -> None:
    plan = make_plan(S1, [*SHORT, "formation.k_e=0.04,0.08"], [], 1, "inprocess")
    run_sweep(plan, tmp_path, client=client)
    assert main(["report", str(tmp_path)]) == 0
    text = (tmp_path / "sweep.html").read_text()
    assert "success rate" in text and "formation sweep --replay" in text
    assert (tmp_path / "sweep_formation_k_e.png").stat().st_size > 1000


@pytest.mark.slow
def test_mavlink_sweep_of_two_runs_on_distinct_ports(tmp_path, capsys) -> None:
    out = tmp_path / "m"
    code = main(["sweep", S1, "--run-dir", str(out), "--mode", "mavlink", "--seeds", "2", "--workers", "2", "--quiet",
                 "--no-report", "--perturb", "link:loss=0:0.05", *[a for s in SHORT for a in ("--set", s)]])
    assert code == 0, capsys.readouterr().err
    rows = read_rows(out)
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows), [r.get("error") for r in rows]
    assert rows[0]["base_port"] != rows[1]["base_port"]
    assert all(r["outcome"] == "complete" and r["contacts"] == 0 for r in rows)
    assert all(r["min_pair_distance_m"] > 1.6 for r in rows)


def _die_on_s0001(plan, run):
    import os

    if run.run_id.endswith("s0001"):
        os._exit(3)  # the worker process dies mid-run
    return engine._task(plan, run)


@pytest.mark.slow
def test_a_worker_crash_is_a_failed_row(tmp_path) -> None:
    import sys

    import cloudpickle
    import dask

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the worker processes cannot import this file
    # no retry on a new worker, and one task at a time on a worker (a crash takes no queued task along)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.worker-saturation": 1.0}):
        c = start_client("local", 1, dashboard=False)
        try:
            rows = {r["run_id"]: r for r in run_sweep(make_plan(S1, SHORT, [], 3, "inprocess"), tmp_path, client=c,
                                                      task=_die_on_s0001)}
        finally:
            cluster = c.cluster
            c.close()
            cluster.close()
    assert rows["g000-s0001"]["status"] == "failed" and "KilledWorker" in rows["g000-s0001"]["error"]
    assert rows["g000-s0000"]["status"] == "ok" and rows["g000-s0002"]["status"] == "ok"
