"""``formation sweep``: seeded Monte Carlo campaigns of a scenario on Dask (see :mod:`formation.sweep`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from formation.sweep import spec as spec_mod
from formation.sweep.spec import SweepSpecError

DESCRIPTION = """\
Fly a scenario many times: a grid of scenario keys (--set) times seeds, each run with seeded random
perturbations (--perturb), as Dask tasks on a local cluster or on a running scheduler. One row per run
goes to DIR/runs.parquet as runs finish (parameters, seed, perturbations, every summary.json figure,
contacts, breaches, wall time, worker); a failed run is a row with its error. DIR/sweep.html reports
the success rate and the distributions per parameter value and names the worst runs with the command
that replays each one (--replay re-flies it with its run directory and plots, the same numbers).

--set KEY=V1,V2,... | KEY=A:B:N (N values from A to B)   e.g. formation.k_e=0.02,0.05,0.1
--perturb KIND:FIELD=A:B,...  (A:B uniform per run, or one number)
  wind:speed=0:5,dir=0:360,gust=0:1     m/s; dir it blows from, deg clockwise from north
  link:loss=0:0.1,delay=0:50,jitter=0:20   loss probability per packet; ms
  start:error=0:0.3     initial hover position error, m (inprocess only)
  noise:sigma=0:0.2     position noise, m per axis
  fault:kind=follower-silent|leader-silent|motor,t=20:40,thrust=0.3   t in s (see --help of the grammar
                        in formation/sweep/spec.py); a random follower, rotor
  human:speed=0:1.5,t=10:30,duration=5     one scripted human segment (inprocess only)
A run is a success when its outcome is 'complete': every waypoint reached, no abort, no contact.
A lost or faulty vehicle gets the scenario's safety.on_vehicle_loss, in-process as in the ground station:
continue (the default) re-plans over the rest and flies on (complete when the rest reach every waypoint);
land_all (--set safety.on_vehicle_loss=land_all) holds and lands: 'aborted_safely' unless something
touched ('contact')."""

EXAMPLES = (
    ("formation sweep configs/scenario1.yaml --run-dir runs/kE --set formation.k_e=0.02:0.2:10 --seeds 100 "
     "--perturb wind:speed=0:5 --perturb link:loss=0:0.1", "1000 runs on a local cluster (one worker per core)"),
    ("formation sweep configs/scenario1.yaml --run-dir runs/kE --scheduler tcp://HOST:8786 "
     "--set formation.k_e=0.05,0.1",
     "the same on a cluster (dask scheduler / dask worker tcp://HOST:8786 on the machines)"),
    ("formation sweep --replay runs/kE g003-s0042", "re-fly one row with its run directory and plots"),
)

EXIT_CODES = (
    (0, "every run flew (failed runs are rows, see the report), or a replay reproduced its row"),
    (1, "the sweep could not run (scheduler unreachable, output not writable), or a replay differs from its row"),
    (2, "bad arguments: a malformed --set / --perturb, an unknown scenario key, an unreadable scenario"),
    (130, "Ctrl-C (the rows so far are kept: --resume continues)"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", default=None, help="scenario YAML file (CONFIG)")
    p.add_argument("--run-dir", metavar="DIR", default=None,
                   help="the sweep directory (runs.parquet, sweep.json, sweep.html; the CLI's --run-dir)")
    p.add_argument("--seeds", type=int, default=1, metavar="N", help="seeds 0..N-1 per grid point (default 1)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUES",
                   help="sweep a scenario key: KEY=V1,V2,... or KEY=A:B:N (repeatable: a grid)")
    p.add_argument("--perturb", action="append", default=[], metavar="SPEC",
                   help="seeded random perturbation per run (repeatable; grammar above)")
    p.add_argument("--mode", choices=("inprocess", "mavlink"), default="inprocess",
                   help="inprocess (default): the closed loop on the quadrotor model; mavlink: formation sim + "
                        "formation gcs as processes per run")
    p.add_argument("--scheduler", default="local", metavar="local|ADDRESS",
                   help="'local' (default): a LocalCluster on this machine; or a Dask scheduler address")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="LocalCluster workers (default: cores)")
    p.add_argument("--resume", action="store_true", help="skip the runs already in DIR/runs.parquet (status ok)")
    p.add_argument("--replay", nargs=2, metavar=("DIR", "RUN_ID"), default=None,
                   help="re-fly one run of a sweep with its full run directory and plots")
    p.add_argument("--no-report", action="store_true", help="do not write sweep.html at the end")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _err(msg: str) -> int:
    print(f"formation sweep: error: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from scenario import ConfigError

    if args.replay is not None:
        return replay(Path(args.replay[0]), args.replay[1])
    if args.scenario is None or args.run_dir is None:
        return _err("give SCENARIO and --run-dir DIR (or --replay DIR RUN_ID)")
    if args.workers is not None and args.workers < 1:
        return _err(f"--workers must be >= 1, got {args.workers}")
    try:
        plan = spec_mod.make_plan(args.scenario, args.sets, args.perturb, args.seeds, args.mode)
    except (SweepSpecError, ConfigError) as exc:
        return _err(str(exc))
    from formation.sweep.engine import dashboard_link, run_sweep, start_client

    out = Path(args.run_dir)
    if args.scheduler != "local":
        from distributed.comm.addressing import parse_address

        try:
            _, loc = parse_address(args.scheduler)
            if not loc.rpartition(":")[2].isdigit():
                raise ValueError("missing port number")
        except ValueError as exc:
            return _err(f"--scheduler {args.scheduler!r}: not 'local' nor a scheduler address like "
                        f"tcp://HOST:8786 ({exc})")
    try:
        client = start_client(args.scheduler, args.workers)
    except (OSError, TimeoutError) as exc:
        print(f"formation sweep: cannot reach the scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 1
    try:
        link = dashboard_link(client)
        n_workers = len(client.scheduler_info().get("workers", {}))
        print(f"formation sweep: {len(plan.runs)} runs ({args.mode}) on {n_workers} worker(s)"
              + (f"; dashboard {link}" if link else ""), file=sys.stderr)
        bar = None
        if not args.quiet:
            from formation.progress import Progress

            bar = Progress(len(plan.runs), "sweep")
        t0 = time.monotonic()

        def on_row(row: dict[str, Any], done: int, failures: int, total: int) -> None:
            if bar is not None:
                bar.update(done, failed=failures)

        try:
            rows = run_sweep(plan, out, client=client, resume=args.resume, on_row=on_row)
        except (FileExistsError, ValueError) as exc:
            print(f"formation sweep: {exc}", file=sys.stderr)
            return 1
        finally:
            if bar is not None:
                bar.close()
    finally:
        cluster = getattr(client, "cluster", None)
        client.close()
        if cluster is not None:
            cluster.close()
    ok = sum(r.get("status") == "ok" for r in rows)
    succ = sum(bool(r.get("success")) for r in rows)
    print(f"{len(rows)} rows ({ok} flew, {len(rows) - ok} failed), {succ} successes, "
          f"{time.monotonic() - t0:.1f} s -> {out / 'runs.parquet'}")
    if not args.no_report:
        from formation.sweep.report import write_sweep_report

        print(write_sweep_report(out))
    return 0


FIGURES = ("mission_complete", "waypoints_reached_s", "duration_s", "max_bound_ratio", "min_pair_distance_m",
           "min_obstacle_clearance_m", "contacts", "outcome")


def replay(out: Path, run_id: str) -> int:
    """Re-fly one row into DIR/replay/RUN_ID (run directory + plots); exit 0 when its figures equal the row's."""
    from formation.sweep.engine import SWEEP_JSON, read_rows
    from formation.sweep.runs import base_row, fly_inprocess, summary_row
    from scenario import ConfigError

    mpath = out / SWEEP_JSON
    if not mpath.exists():
        return _err(f"{out} is not a sweep directory (no {SWEEP_JSON})")
    m = json.loads(mpath.read_text())
    rows = [r for r in read_rows(out) if r["run_id"] == run_id]
    if not rows:
        return _err(f"no run {run_id!r} in {out}")
    row = rows[0]
    sets = [f"{k}=" + ",".join(json.dumps(v) for v in vals) for k, vals in m["sets"]]
    try:
        plan = spec_mod.make_plan(m["config_path"], sets, m["perturb"], m["seeds"], m["mode"], text=m["config_text"])
    except (SweepSpecError, ConfigError) as exc:
        return _err(str(exc))
    if row.get("config_hash") != plan.config_hash:
        return _err(f"row {run_id} was flown on config {row.get('config_hash')}, the sweep saved {plan.config_hash}")
    run_spec = next(r for r in plan.runs if r.run_id == run_id)
    again = base_row(plan, run_spec)
    drift = [k for k in again if k.startswith(("set.", "p.")) and again[k] != row.get(k)]
    if drift:
        return _err(f"the row's parameters no longer derive from its seed: {drift}")
    target = out / "replay" / run_id
    if run_spec.mode == "inprocess":
        summary = fly_inprocess(plan, run_spec, target)
    else:
        from formation.sweep.mavlink import fly_mavlink

        summary = fly_mavlink(plan, run_spec, None, keep_dir=target)
    new = summary_row(summary)
    diff = {k: (row.get(k), new.get(k)) for k in FIGURES if row.get(k) != new.get(k)}
    print(f"replayed {run_id} -> {target}")
    if diff:
        for k, (a, b) in diff.items():
            print(f"  differs: {k}: row {a!r}, replay {b!r}")
        return 1
    print("  every figure equals the row's (" + ", ".join(f"{k}={new.get(k)}" for k in FIGURES[3:6]) + ")")
    return 0
