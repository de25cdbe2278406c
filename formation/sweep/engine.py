"""The sweep engine: whole runs as Dask tasks, rows streaming back into one Parquet table.

``--scheduler local`` starts a :class:`distributed.LocalCluster` (one single-threaded worker process per
core by default, dashboard on 127.0.0.1); an address (``tcp://HOST:8786``) connects to a running
scheduler. Nothing else differs. A task that raises, or whose worker dies (Dask's ``KilledWorker``), is a
failed row with its error; the sweep goes on. The table is rewritten (atomically) every few seconds while
rows arrive, so an interrupted sweep keeps what it flew; ``--resume`` skips the runs already in it with
status ok (failed ones fly again).
"""

from __future__ import annotations

import dataclasses
import json
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from formation.sweep.runs import failed_row, run_task
from formation.sweep.spec import Plan, RunSpec

RUNS_PARQUET = "runs.parquet"
SWEEP_JSON = "sweep.json"
WRITE_EVERY_S = 2.0


def read_rows(out: Path) -> list[dict[str, Any]]:
    path = out / RUNS_PARQUET
    if not path.exists():
        return []
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def write_rows(out: Path, rows: list[dict[str, Any]]) -> Path:
    """All rows as one Parquet table (columns: the union of every row's keys), written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    cols = {}
    for k in keys:
        vals = [r.get(k) for r in rows]
        try:
            cols[k] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed types in one column: keep them as text
            cols[k] = pa.array([None if v is None else json.dumps(v) for v in vals])
    table = pa.table(cols)
    path = out / RUNS_PARQUET
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)
    return path


def _task(plan: Plan, run: RunSpec) -> dict[str, Any]:
    """What a worker runs: the row, or a failed row carrying the traceback's last lines."""
    from formation.sweep.runs import worker_name

    t0 = time.perf_counter()
    try:
        return run_task(plan, run)
    except Exception as exc:  # a run that raises is a result of the sweep, not the end of it
        tb = traceback.format_exc(limit=3).strip().splitlines()
        return failed_row(plan, run, f"{type(exc).__name__}: {exc} | {' / '.join(tb[-3:])}"[:2000],
                          time.perf_counter() - t0, worker_name())


def start_client(scheduler: str, workers: int | None, *, processes: bool = True, dashboard: bool = True) -> Any:
    """A distributed Client: a new LocalCluster ('local') or the scheduler at an address."""
    from distributed import Client, LocalCluster

    if scheduler == "local":
        import os

        n = workers or os.cpu_count() or 1
        where = {"host": "127.0.0.1"} if processes else {}  # threads talk in-process (no sockets)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes, silence_logs=40,
                               dashboard_address="127.0.0.1:0" if dashboard else None, **where)
        return Client(cluster)
    return Client(scheduler, timeout="20s")


def dashboard_link(client: Any) -> str | None:
    try:
        return str(client.dashboard_link) if client.dashboard_link else None
    except Exception:  # no dashboard (bokeh missing or disabled)
        return None


def run_sweep(plan: Plan, out: Path, *, client: Any | None = None, resume: bool = False,
              task: Callable[[Plan, RunSpec], dict[str, Any]] = _task,
              on_row: Callable[[dict[str, Any], int, int, int], None] | None = None) -> list[dict[str, Any]]:
    """Fly every run of ``plan`` not yet done in ``out`` (client None: one after another in this process).
    Returns every row (old and new). ``on_row(row, done, failures, total)`` is called as each one arrives."""
    out.mkdir(parents=True, exist_ok=True)
    manifest = plan.manifest()
    mpath = out / SWEEP_JSON
    old = read_rows(out)
    if old and not resume:
        raise FileExistsError(f"{out / RUNS_PARQUET} already has {len(old)} rows: give --resume to continue it, "
                              "or another --run-dir")
    if resume and mpath.exists():
        prev = json.loads(mpath.read_text())
        if prev.get("config_hash") != plan.config_hash or prev.get("sets") != manifest["sets"] \
                or prev.get("perturb") != manifest["perturb"] or prev.get("mode") != manifest["mode"]:
            raise ValueError(f"--resume: {mpath} describes another sweep (config, --set, --perturb or --mode differ)")
    mpath.write_text(json.dumps(manifest, indent=1))
    done_ids = {r["run_id"] for r in old if r.get("status") == "ok"}
    rows = [r for r in old if r["run_id"] in done_ids]
    todo = [r for r in plan.runs if r.run_id not in done_ids]
    total = len(plan.runs)
    failures = 0
    last_write = time.monotonic()

    def take(row: dict[str, Any]) -> None:
        nonlocal failures, last_write
        rows.append(row)
        failures += row.get("status") != "ok"
        if on_row is not None:
            on_row(row, len(rows), failures, total)
        if time.monotonic() - last_write >= WRITE_EVERY_S:
            write_rows(out, rows)
            last_write = time.monotonic()

    try:
        if client is None:
            for r in todo:
                take(task(plan, r))
        else:
            _run_dask(client, plan, todo, task, take)
    finally:
        if rows:
            write_rows(out, rows)
    return rows


# A task lost with its worker flies again once: a result lost before it was fetched, or KilledWorker (Dask gave up
# after distributed.scheduler.allowed-failures crashes, which counts every task on the dying worker, innocent or
# not). A run that kills its worker again is then a failed row.
RESUBMITS = 1


def _run_dask(client: Any, plan: Plan, todo: Iterable[RunSpec], task: Callable, take: Callable) -> None:
    from distributed import as_completed

    # Each task carries the plan without its run list (a few kB): scattered data would die with a worker and take
    # every task still waiting for it along, while a task's own arguments let the scheduler re-run it elsewhere.
    slim = dataclasses.replace(plan, runs=[])

    def submit(r: RunSpec, attempt: int) -> Any:
        key = f"run-{r.run_id}-{plan.config_hash}" + (f"-again{attempt}" if attempt else "")
        return client.submit(task, slim, r, key=key, pure=False)

    futures = {}
    for r in todo:
        futures[submit(r, 0)] = (r, 0)
    ac = as_completed(list(futures))
    for fut in ac:
        r, attempt = futures.pop(fut)
        try:
            row = fut.result()
        except Exception as exc:  # the worker died, or the result was lost with it: not the run's own error
            if attempt < RESUBMITS:  # (a run that raises returns a failed row from _task, not an exception)
                again = submit(r, attempt + 1)
                futures[again] = (r, attempt + 1)
                ac.add(again)
                fut.release()
                continue
            row = failed_row(plan, r, f"{type(exc).__name__}: {exc}"[:2000], float("nan"), "")
        take(row)
        fut.release()
