"""Same flight at any simulator speed-up: ``formation sim`` + ``formation gcs`` on scenario 1 at several
``--speedup`` values; prints the waypoint times (mission clock, from the simulator's truth) and the
spread between runs. The ground station paces its loop by the vehicles' clock, so the times should
agree within a few percent.

    .venv/bin/python -m formation.benchmarks.bench_gcs_speedup [configs/scenario1.yaml] [--speedups 1 5]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def main() -> None:
    from formation.demo import run_demo

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedups", type=float, nargs="+", default=[1.0, 5.0])
    ap.add_argument("scenario", nargs="?", metavar="SCENARIO", default="configs/scenario1.yaml")
    ap.add_argument("--autopilot", default="ardupilot", choices=("ardupilot", "px4"))
    ap.add_argument("--base-port", type=int, default=26800)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, sp in enumerate(a.speedups):
            t0 = time.monotonic()
            r = run_demo(Path(a.scenario), Path(tmp) / f"x{sp:g}", autopilot=a.autopilot, speedup=sp,
                         ports="base", base_port=a.base_port + 20 * k, joystick_port=a.base_port + 20 * k + 15,
                         progress=False)
            wall = time.monotonic() - t0
            s = r.summary
            rows.append((sp, s["waypoints_reached_s"]))
            print(f"speedup {sp:g}: exit {r.gcs_exit}, waypoints {s['waypoints_reached_s']}, "
                  f"max_bound_ratio {s['max_bound_ratio']:.3f}, final_edge_error {s['final_edge_error_max_m']:.3f} m, "
                  f"wall {wall:.0f} s", flush=True)
    ref = rows[0][1]
    for sp, wp in rows[1:]:
        dev = [abs(b - a_) / a_ * 100 for a_, b in zip(ref, wp, strict=True) if a_ is not None and b is not None]
        print(f"speedup {sp:g} vs {rows[0][0]:g}: waypoint time deviation max {max(dev):.2f} %")


if __name__ == "__main__":
    main()
