"""Control-law step time for 5 .. 5000 vehicles against a dense-rigidity-matrix baseline (issue 7).

One step = navigation function for the leader + human blend + PPC feedback over a minimally rigid
(Henneberg) graph of 3n - 6 edges + feed-forward + speed limit: ``FormationController.step``.
Baseline: eq. 18 written literally, ``-k_E R^T Xi E`` with the dense R (l x 3n) and dense Xi (l x l),
plus the same navigation. Figures are medians over repeats with their spread (min..max), measured in
the same process. Run: ``python -m formation.benchmarks.bench_control [--quick]``.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from control.graphs import henneberg_formation
from control.law import ControlSpec, FormationController
from control.navigation import SphereWorld, leader_velocity
from control.ppc import Bounds, ppc_velocity_dense


def benchmark_spec(n: int, lift_m: float = 0.0) -> tuple[ControlSpec, np.ndarray]:
    """A control spec over a Henneberg graph of n vehicles (raised by lift_m) and slightly perturbed positions."""
    p, e = henneberg_formation(n)
    p = p + np.array([0.0, 0.0, lift_m])
    d = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    centre = p.mean(axis=0)
    radius = float(np.linalg.norm(p - centre, axis=1).max())
    world = SphereWorld.inflated(centre, 10 * radius + 100, [centre + [radius + 50, 0, 0]], [5.0],
                                 floor_z=centre[2] - 10 * radius - 50, r_c=radius + 1)
    spec = ControlSpec(n=n, edge_i=e[:, 0], edge_j=e[:, 1],
                       bounds=Bounds(d_star=d, d_low=0.5, d_up=float(d.max()) + 1.5, rho_inf=0.3, lam=0.2),
                       k_e=0.2, feedforward="all", world=world, k=8.0, k_nf=0.75, normalize=True, max_speed=2.0,
                       vehicle_max_speed=3.0, slow_radius=3.0, max_accel=1.0,
                       waypoints=np.array([centre + [0, 40.0, 0]]), waypoint_tolerance=1.0, human_band=(0.5, 2.5))
    rng = np.random.default_rng(1)
    return spec, p + rng.normal(0, 0.05, p.shape)


def _time(fn, repeats: int, min_s: float) -> list[float]:
    out = []
    for _ in range(repeats):
        count, t0 = 0, time.perf_counter()
        while True:
            fn()
            count += 1
            el = time.perf_counter() - t0
            if el >= min_s:
                break
        out.append(el / count)
    return out


def _measure(n: int, quick: bool, repeats: int, min_s: float, memory: bool) -> dict:
    spec, p = benchmark_spec(n)
    ctrl = FormationController(spec)
    ctrl.engage(0.0)
    u = np.array([0.3, 0.0, 0.0])
    ours = _time(lambda: ctrl.step(1.0, p, u, 0.05), repeats, min_s)
    row = {"area": "control", "vehicles": n, "edges": len(spec.edge_i), "step_ms": 1e3 * float(np.median(ours)),
           "step_ms_min": 1e3 * min(ours), "step_ms_max": 1e3 * max(ours)}
    dense_bytes = 8 * len(spec.edge_i) * (3 * n + len(spec.edge_i))
    if dense_bytes < 2e9 and not (quick and n >= 5000):
        def dense() -> None:
            leader_velocity(p[0], spec.waypoints[0], spec.world, spec.k, spec.max_speed, spec.slow_radius)
            ppc_velocity_dense(p, 1.0, spec.edge_i, spec.edge_j, spec.bounds, spec.k_e)

        base = _time(dense, max(1, repeats // 2) if n >= 500 else repeats, min_s)
        row["dense_ms"] = 1e3 * float(np.median(base))
        row["speedup"] = row["dense_ms"] / row["step_ms"]
    else:
        row["dense_ms"] = None
        row["speedup"] = None
        row["note"] = f"dense baseline skipped: R and Xi need {dense_bytes / 1e9:.1f} GB"
    if memory:
        tracemalloc.start()
        ctrl.step(1.0, p, u, 0.05)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        row["peak_step_memory_mb"] = peak / 1e6
    return row


def run(quick: bool = False) -> list[dict]:
    sizes = (5, 50, 500, 5000)
    repeats, min_s = (3, 0.05) if quick else (7, 0.3)
    return [_measure(n, quick, repeats, min_s, memory=n == sizes[-1]) for n in sizes]


def print_table(rows: list[dict]) -> None:
    print("Control law: one step (navigation + blend + PPC + feed-forward), median [min..max]")
    print(f"{'vehicles':>8} {'edges':>6} {'step ms':>22} {'dense ms':>10} {'speedup':>8}")
    for r in rows:
        dense = "-" if r["dense_ms"] is None else f"{r['dense_ms']:.3f}"
        sp = "-" if r["speedup"] is None else f"{r['speedup']:.1f}x"
        extra = f"  peak {r['peak_step_memory_mb']:.1f} MB" if "peak_step_memory_mb" in r else ""
        extra += f"  ({r['note']})" if "note" in r else ""
        spread = f"[{r['step_ms_min']:.3f}..{r['step_ms_max']:.3f}]"
        print(f"{r['vehicles']:>8} {r['edges']:>6} {r['step_ms']:>8.3f} {spread} {dense:>10} {sp:>8}{extra}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    print_table(run(ap.parse_args().quick))
