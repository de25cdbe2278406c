"""Speed of the simulator core: physics + low-level control only (no MAVLink, no I/O).

Prints, for fleets of 1, 5, 50, 200 and 1000 vehicles at 1 kHz, the real-time factor
(simulated seconds per wall second) and vehicle-steps per second: median of several repeats
and their spread (min..max). Every vehicle flies a POSITION hold in gusty wind, so the whole
cascade runs. Target (issue 3): 5 vehicles >= 100x real time on one core.

    .venv/bin/python benchmarks/bench_sim_physics.py [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

SIZES = (1, 5, 50, 200, 1000)


def _fleet(n: int):
    from sim.fleet import Fleet, Mode
    from sim.params import load_vehicle_params
    from sim.wind import WindModel

    start = np.zeros((n, 3))
    start[:, 0] = 2.0 * np.arange(n)
    f = Fleet(load_vehicle_params(), start, wind=WindModel((2.0, 1.0, 0.0), gust_std_m_s=1.0), seed=1)
    for i in range(n):
        f.set_target(i, pos_ned=[2.0 * i, 0.0, -5.0], yaw_rate_rad_s=0.2)
        f.set_mode(i, Mode.POSITION)
    f.step(2000)  # compile (or load the cache) and take off
    return f


def run(quick: bool = False) -> list[dict]:
    """Measure every fleet size; returns one dict per size (figures as printed)."""
    repeats = 3 if quick else 7
    target_vehicle_steps = 300_000 if quick else 2_000_000
    rows = []
    for n in SIZES:
        f = _fleet(n)
        steps = max(200, target_vehicle_steps // n)
        rates = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f.step(steps)
            wall = time.perf_counter() - t0
            rates.append(n * steps / wall)
        med = statistics.median(rates)
        rows.append({
            "vehicles": n,
            "physics_hz": f.physics_hz,
            "steps_per_repeat": steps,
            "repeats": repeats,
            "vehicle_steps_per_s": med,
            "vehicle_steps_per_s_min": min(rates),
            "vehicle_steps_per_s_max": max(rates),
            "realtime_factor": med / n / f.physics_hz,
            "realtime_factor_min": min(rates) / n / f.physics_hz,
            "realtime_factor_max": max(rates) / n / f.physics_hz,
        })
    return rows


def call_overhead_us(n: int = 5, calls: int = 20000) -> float:
    """Wall time of one ``Fleet.step(1)`` call for n vehicles [us] (Python -> kernel round trip)."""
    f = _fleet(n)
    t0 = time.perf_counter()
    for _ in range(calls):
        f.step(1)
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer, shorter repeats")
    args = ap.parse_args()
    rows = run(args.quick)
    print("physics + low-level control, 1 kHz, one core (median of repeats, min..max)")
    print(f"{'vehicles':>8} {'real-time factor':>26} {'vehicle-steps/s':>30}")
    for r in rows:
        rtf = f"{r['realtime_factor']:.1f}x ({r['realtime_factor_min']:.1f}..{r['realtime_factor_max']:.1f})"
        vs = (f"{r['vehicle_steps_per_s'] / 1e6:.2f}M ({r['vehicle_steps_per_s_min'] / 1e6:.2f}.."
              f"{r['vehicle_steps_per_s_max'] / 1e6:.2f}M)")
        print(f"{r['vehicles']:>8} {rtf:>26} {vs:>30}")
    print(f"one Fleet.step(1) call, 5 vehicles: {call_overhead_us(5, 5000 if args.quick else 20000):.1f} us "
          "(step in chunks: the per-call cost is mostly Python overhead)")
    five = next(r for r in rows if r["vehicles"] == 5)
    ok = five["realtime_factor"] >= 100.0
    print(f"target 5 vehicles >= 100x real time: {'met' if ok else 'NOT met'} ({five['realtime_factor']:.0f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
