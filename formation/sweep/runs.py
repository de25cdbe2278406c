"""One sweep run as one task: fly it (in process or over MAVLink) and return its row (a flat dict).

A task never raises for a run that fails: the engine records whatever a task raises as a failed row, and
this module turns what it knows (a scenario refused by ``formation check``, a start outside the bounds)
into the same error column. Rows hold the run's parameters (``set.*``), seed, perturbations (``p.*``),
every summary.json figure, contacts, breaches, wall time and the worker.
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from formation.sweep.spec import Plan, RunSpec, wind_enu

# the summary figures kept as columns (lists and dicts go in as JSON text)
SUMMARY_KEYS = ("mission_complete", "waypoints_reached_s", "duration_s", "max_bound_ratio", "final_edge_error_max_m",
                "min_pair_distance_m", "max_leader_distance_m", "min_obstacle_clearance_m", "min_altitude_m",
                "max_speed_m_s", "human_input_s", "bound_violations", "contacts", "ground_impacts", "abort_t_s",
                "abort_reason", "outcome")


def worker_name() -> str:
    """The Dask worker running this task (its address), or this host and process outside Dask."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def base_row(plan: Plan, run: RunSpec) -> dict[str, Any]:
    row: dict[str, Any] = {"run_id": run.run_id, "grid_index": run.grid_index, "seed": run.seed,
                           "mode": run.mode, "config_hash": plan.config_hash}
    for k, v in run.params.items():
        row[f"set.{k}"] = json.dumps(v) if isinstance(v, list | dict) else v
    for k, v in run.drawn.items():
        row[f"p.{k}"] = json.dumps(v) if isinstance(v, list) else v
    return row


def summary_row(summary: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in SUMMARY_KEYS:
        v = summary.get(k)
        out[k] = json.dumps(v) if isinstance(v, list | dict) else v
    out["breaches"] = int(summary.get("bound_violations") or 0)
    out["replans"] = int(summary.get("replans") or 0)  # re-plans after lost vehicles (on_vehicle_loss continue)
    out["success"] = summary.get("outcome") == "complete"
    return out


def disturbances_for(drawn: dict[str, Any]) -> Any:
    from formation.simulate import Disturbances
    from sim.impair import ImpairmentSpec

    link = ImpairmentSpec(loss=drawn.get("link_loss", 0.0), delay_ms=drawn.get("link_delay_ms", 0.0),
                          jitter_ms=drawn.get("link_jitter_ms", 0.0))
    return Disturbances(wind_enu_m_s=wind_enu(drawn), gust_std_m_s=drawn.get("gust_std_m_s", 0.0), link=link,
                        position_noise_m=drawn.get("noise_sigma_m", 0.0))


def fly_inprocess(plan: Plan, run: RunSpec, out_dir: Path | None = None) -> dict[str, Any]:
    """The in-process run (quadrotor model); ``out_dir``: also write its run directory and plots (replay)."""
    from formation.simulate import run_simulation
    from scenario import require_flyable

    scenario, text = plan.scenario_for(run)
    require_flyable(scenario)
    res = run_simulation(scenario, out_dir, model="quadrotor", plots=out_dir is not None, progress=False,
                         seed=run.seed, disturbances=disturbances_for(run.drawn), write=out_dir is not None,
                         scenario_text=text)
    return res.summary


def run_task(plan: Plan, run: RunSpec, ports: Any = None) -> dict[str, Any]:
    """One whole run -> its row. Raises what the run raises (the engine records it as a failed row)."""
    t0, c0 = time.perf_counter(), time.process_time()
    row = base_row(plan, run)
    if run.mode == "inprocess":
        summary = fly_inprocess(plan, run)
    else:
        from formation.sweep.mavlink import fly_mavlink

        summary = fly_mavlink(plan, run, ports)
        row.update(base_port=summary.get("base_port"), gcs_exit=summary.get("gcs_exit"),
                   exit_reason=summary.get("exit_reason"))
    row.update(summary_row(summary))
    # cpu_s: this process's CPU seconds (a worker runs one task at a time); with wall_s it shows how much of the
    # run was spent waiting for a CPU on a shared machine (in mavlink mode the work is in the child processes)
    row.update(status="ok", error="", wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0,
               worker=worker_name())
    return row


def failed_row(plan: Plan, run: RunSpec, error: str, wall_s: float, worker: str) -> dict[str, Any]:
    row = base_row(plan, run)
    row.update(status="failed", error=error, wall_s=wall_s, worker=worker, success=False, outcome="failed")
    return row
