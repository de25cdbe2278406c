"""formation sweep figures (issue 16): the in-process scenario-1 run's real-time factor on one core, runs per
minute with a plain sequential loop beside a LocalCluster of 1 and 2 workers (same runs, same invocation), and
(opt-in, ``--full-sweep``) the 1000-run sweep: 10 values of formation.k_e x 100 seeds, wind 0-5 m/s, 0-10 % loss.

    python -m formation.benchmarks.bench_sweep [--quick] [--full-sweep]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenario1.yaml"
K_E_VALUES = "0.01,0.02,0.03,0.05,0.07,0.1,0.15,0.2,0.3,0.5"
PERTURB = ["wind:speed=0:5", "link:loss=0:0.1"]


def realtime_factor(repeats: int) -> dict:
    """``formation simulate configs/scenario1.yaml --model quadrotor --no-plots`` in this process (CSV and
    summary written; and the sweep's path, nothing written): simulated mission seconds per wall second."""
    from formation.simulate import run_simulation
    from scenario import load_scenario

    sc = load_scenario(SCENARIO)
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        run_simulation(sc, Path(tmp) / "warm", model="quadrotor", plots=False, progress=False)  # numba cache
        for write in (True, False):
            walls, cpus, sim_s = [], [], 0.0
            for k in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                r = run_simulation(sc, Path(tmp) / f"r{k}" if write else None, model="quadrotor", plots=False,
                                   progress=False, write=write)
                walls.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
                sim_s = r.summary["duration_s"]
            med = statistics.median(walls)
            # CPU seconds of this process too: on a shared machine the wall clock also counts time spent waiting
            rows["write" if write else "nowrite"] = {"wall_s": med, "wall_s_min": min(walls), "wall_s_max": max(walls),
                                                     "sim_s": sim_s, "rtf": sim_s / med, "rtf_min": sim_s / max(walls),
                                                     "rtf_max": sim_s / min(walls),
                                                     "rtf_cpu": sim_s / statistics.median(cpus)}
    return {"area": "sweep", "kind": "realtime", "repeats": repeats, **{f"{k}_{f}": v for k, d in rows.items()
                                                                        for f, v in d.items()}}


def _plan(seeds: int, k_e: str):
    from formation.sweep.spec import make_plan

    return make_plan(SCENARIO, [f"formation.k_e={k_e}"], PERTURB, seeds, "inprocess")


def throughput(n_runs: int) -> list[dict]:
    """The same runs (scenario 1, wind 0-5 m/s, 0-10 % loss) three ways; runs per minute of wall time
    once the cluster is up (its start-up is its own column)."""
    from formation.sweep.engine import run_sweep, start_client

    plan = _plan(n_runs, "0.05")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        t0 = time.perf_counter()
        got = run_sweep(plan, Path(tmp) / "seq")
        wall = time.perf_counter() - t0
        rows.append({"area": "sweep", "kind": "throughput", "engine": "sequential loop", "workers": 1,
                     "runs": len(got), "failed": sum(r["status"] != "ok" for r in got), "wall_s": wall,
                     "runs_per_min": 60 * len(got) / wall, "startup_s": 0.0})
        for w in (1, 2):
            t0 = time.perf_counter()
            client = start_client("local", w)
            client.wait_for_workers(w)
            up = time.perf_counter() - t0
            try:
                # one warm-up run per worker, as the sequential loop's process had (the realtime rows)
                client.run(_warm)
                t1 = time.perf_counter()
                got = run_sweep(plan, Path(tmp) / f"w{w}", client=client)
                wall = time.perf_counter() - t1
            finally:
                cluster = client.cluster
                client.close()
                cluster.close()
            rows.append({"area": "sweep", "kind": "throughput", "engine": f"LocalCluster {w} worker(s)", "workers": w,
                         "runs": len(got), "failed": sum(r["status"] != "ok" for r in got), "wall_s": wall,
                         "runs_per_min": 60 * len(got) / wall, "startup_s": up})
    return rows


def _warm() -> None:
    """One whole in-process run of scenario 1 in this worker, nothing written: numba's cached kernels, the
    imports and the first-run caches are loaded as in the process that flies the sequential loop (12 runs
    on 1 worker: 0.67x the loop with only the kernels warmed, 0.76x with this; the rest is the worker's
    own per-task cost)."""
    from formation.simulate import run_simulation
    from scenario import load_scenario

    run_simulation(load_scenario(SCENARIO), None, model="quadrotor", plots=False, progress=False, write=False)


def full_sweep(out: Path | None = None, workers: int = 2) -> dict:
    """The 1000-run sweep on a LocalCluster (``workers``); wall time includes the cluster's start."""
    from formation.sweep.engine import run_sweep, start_client
    from formation.sweep.report import write_sweep_report

    plan = _plan(100, K_E_VALUES)
    keep = out is not None
    tmp = tempfile.TemporaryDirectory(prefix="bench-sweep-full-")
    target = out if out is not None else Path(tmp.name)
    t0 = time.perf_counter()
    client = start_client("local", workers)
    try:
        rows = run_sweep(plan, target, client=client)
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    wall = time.perf_counter() - t0
    report = write_sweep_report(target) if keep else None
    tmp.cleanup()
    return {"area": "sweep", "kind": "full", "runs": len(rows), "workers": workers, "wall_s": wall,
            "failed": sum(r["status"] != "ok" for r in rows), "successes": sum(bool(r["success"]) for r in rows),
            "report": str(report) if report else None}


def run(quick: bool = False, full: bool = False) -> list[dict]:
    rows = [realtime_factor(2 if quick else 5)]
    rows += throughput(4 if quick else 12)
    if full:
        rows.append(full_sweep())
    else:
        rows.append({"area": "sweep", "kind": "full", "skipped": "opt-in: formation bench --only sweep --full-sweep "
                     "(1000 runs, minutes)"})
    return rows


def print_table(rows: list[dict]) -> None:
    print("Sweep: in-process scenario 1 (quadrotor model, no plots), one core; median [min..max]")
    for r in rows:
        if r["kind"] == "realtime":
            for k, what in (("write", "CSV + summary written"), ("nowrite", "nothing written (a sweep run)")):
                print(f"  {what:<32} {r[f'{k}_wall_s']:.2f} s for {r[f'{k}_sim_s']:.1f} s simulated: "
                      f"{r[f'{k}_rtf']:.0f}x real time [{r[f'{k}_rtf_min']:.0f}..{r[f'{k}_rtf_max']:.0f}] "
                      f"(per CPU second: {r[f'{k}_rtf_cpu']:.0f}x)")
    print("Sweep throughput: scenario 1, wind 0-5 m/s, 0-10 % loss, the same runs each way")
    base = next((r["runs_per_min"] for r in rows if r.get("engine") == "sequential loop"), None)
    for r in rows:
        if r["kind"] == "throughput":
            ratio = f"{r['runs_per_min'] / base:.2f}x" if base else "-"
            print(f"  {r['engine']:<26} {r['runs']:>4} runs in {r['wall_s']:6.1f} s: {r['runs_per_min']:6.1f} runs/min "
                  f"({ratio} the loop; cluster start-up {r['startup_s']:.1f} s), failed {r['failed']}")
    for r in rows:
        if r["kind"] == "full":
            if "skipped" in r:
                print(f"  1000-run sweep skipped: {r['skipped']}")
            else:
                print(f"  1000-run sweep (10 k_e x 100 seeds, wind 0-5 m/s, 0-10 % loss, {r['workers']} workers): "
                      f"{r['wall_s']:.0f} s ({r['wall_s'] / 60:.1f} min), {r['failed']} failed, "
                      f"{r['successes']} successes")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--full-sweep", action="store_true")
    ap.add_argument("--out", type=Path, default=None, help="keep the 1000-run sweep's directory and report here")
    a = ap.parse_args()
    if a.out is not None:
        r = full_sweep(a.out)
        print_table([r])
        return 0
    print_table(run(a.quick, a.full_sweep))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
