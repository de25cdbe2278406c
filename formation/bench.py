"""``formation bench [--quick] [--json-file FILE]``: performance against the tools users would pick instead.

One table per area, every figure a median over repeats with its spread [min..max], and a ratio
against a baseline measured in the same invocation (issue 7):

- simulator: ``formation.benchmarks.bench_sim_physics`` (physics + low-level control, 1 kHz) and
  ``formation.benchmarks.bench_sim_mavlink`` (with MAVLink telemetry over UDP) against RotorPy
  (``formation.benchmarks.bench_rotorpy``, skipped with a line when ``rotorpy`` is not installed);
- control law: ``formation.benchmarks.bench_control`` against a dense eq. 18;
- ground station I/O: ``formation.benchmarks.bench_gcs_io`` against one mavutil connection per vehicle;
- mission: ``formation.benchmarks.bench_mission`` (``formation simulate`` and ``formation demo``);
- sweep: ``formation.benchmarks.bench_sweep`` (in-process real-time factor; runs/min with a sequential loop
  beside a LocalCluster of 1 and 2 workers; the 1000-run sweep with ``--full-sweep``).

Then the issue's targets, each met or not with the figure. ``--quick`` (the CI smoke run) takes
fewer sizes and repeats and stays under 3 minutes.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

AREAS = ("simulator", "control", "gcs", "mission", "sweep")
SIM_MAVLINK_PORT = 31000  # vehicles on 31000.., the telemetry receiver on SIM_MAVLINK_RECV_PORT
SIM_MAVLINK_RECV_PORT = 31980


DESCRIPTION = """\
One table per area (simulator, control law, ground station I/O, mission, sweep), every figure a median over
repeats with its spread and a ratio against a baseline measured in the same run (RotorPy, a dense
eq. 18, one mavutil connection per vehicle), then the targets met or not. `formation bench faults`
flies short fault scenarios instead (its own --help)."""

EXAMPLES = (
    ("formation bench --quick", "the CI smoke run, under 3 minutes"),
    ("formation bench --only gcs,control --json-file bench.json", "two areas, every row also as JSON"),
    ("formation bench faults --cases motor,loss10 --runs 2", "fault runs (see formation bench faults --help)"),
    ("formation bench --only sweep --full-sweep", "sweep figures, with the 1000-run sweep (several minutes)"),
)

EXIT_CODES = (
    (0, "every benchmark ran (the targets are reported, not enforced)"),
    (2, "bad arguments (an unknown area)"),
    (130, "Ctrl-C"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="fewer sizes and repeats (smoke run, < 3 minutes)")
    p.add_argument("--json-file", metavar="FILE", default=None, help="write every row to FILE as JSON")
    p.add_argument("--full-sweep", action="store_true",
                   help="sweep area: also the 1000-run sweep (10 k_e x 100 seeds, several minutes; not in --quick)")
    p.add_argument("--only", metavar="AREAS", default=None,
                   help=f"comma-separated subset of {','.join(AREAS)} (default: all)")


def _bench(name: str) -> Any | None:
    """Import ``formation.benchmarks.<name>``; None when that module is absent (a trimmed install)."""
    try:
        return importlib.import_module(f"formation.benchmarks.{name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"formation.benchmarks.{name}":
            return None
        raise


def _fmt(x: float | None, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def _si(x: float) -> str:
    for div, unit in ((1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.2f}{unit}"
    return f"{x:.0f}"


# -- simulator --------------------------------------------------------------------------------
def _sim_mavlink_rows(mod: Any, quick: bool) -> list[dict]:
    """bench_sim_mavlink: repeated ``measure`` when it has one (spread), else its ``run``."""
    sizes = (5, 50) if quick else (5, 50, 200)
    repeats = 1 if quick else 3
    sim_s = 3.0 if quick else 10.0
    if not hasattr(mod, "measure"):
        return [{**r, "repeats": 1} for r in mod.run(quick)]
    rows = []
    for n in sizes:
        reps = [mod.measure(n, sim_s, port=SIM_MAVLINK_PORT, recv_port=SIM_MAVLINK_RECV_PORT) for _ in range(repeats)]
        vals = sorted(r["rtf_mavlink"] for r in reps)
        row = dict(reps[len(reps) // 2])
        row.update({"repeats": repeats, "rtf_mavlink": vals[len(vals) // 2], "rtf_mavlink_min": vals[0],
                    "rtf_mavlink_max": vals[-1]})
        rows.append(row)
    return rows


def simulator(quick: bool) -> list[dict]:
    rows: list[dict] = []
    rotor = _bench("bench_rotorpy")
    base = rotor.run(quick) if rotor is not None else []
    base_vs = base[0]["vehicle_steps_per_s"] if base else None
    physics = _bench("bench_sim_physics")
    print("Simulator: physics + low-level control at 1 kHz (no I/O), one core; median [min..max] over repeats")
    print(f"{'vehicles':>8} {'real-time factor':>28} {'vehicle-steps/s':>28} {'vs RotorPy':>11}")
    for r in physics.run(quick):
        ratio = r["vehicle_steps_per_s"] / base_vs if base_vs else None
        rows.append({"area": "simulator", "kind": "physics", "impl": "ours", **r, "ratio_vs_rotorpy": ratio})
        rtf = f"{r['realtime_factor']:.1f}x [{r['realtime_factor_min']:.1f}..{r['realtime_factor_max']:.1f}]"
        vs = (f"{_si(r['vehicle_steps_per_s'])} [{_si(r['vehicle_steps_per_s_min'])}.."
              f"{_si(r['vehicle_steps_per_s_max'])}]")
        print(f"{r['vehicles']:>8} {rtf:>28} {vs:>28} {_fmt(ratio, '.0f') + 'x' if ratio else '-':>11}")
    if base:
        b = base[0]
        rows.append({**b, "kind": "baseline"})
        print(f"{'RotorPy':>8} {b['realtime_factor']:.2f}x [{b['realtime_factor_min']:.2f}.."
              f"{b['realtime_factor_max']:.2f}]{'':>5} {_si(b['vehicle_steps_per_s'])} "
              f"[{_si(b['vehicle_steps_per_s_min'])}..{_si(b['vehicle_steps_per_s_max'])}]{'':>9} 1x"
              f"   (1 quadrotor, SE3Control + Multirotor.step at 1 kHz, {b['sim_s']:g} s simulated)")
    else:
        print("RotorPy baseline skipped: rotorpy not installed (pip install rotorpy, or the 'bench' extra)")
        rows.append({"area": "simulator", "kind": "baseline", "impl": "rotorpy", "skipped": "rotorpy not installed"})
    mav = _bench("bench_sim_mavlink")
    if mav is None:
        print("Simulator with MAVLink telemetry: skipped: formation/benchmarks/bench_sim_mavlink.py not available")
        rows.append({"area": "simulator", "kind": "mavlink", "skipped": "bench_sim_mavlink not available"})
        return rows
    print("Simulator with full MAVLink telemetry over UDP (SimServer flat out, a receiver process counts packets)")
    print(f"{'vehicles':>8} {'real-time factor':>28} {'vehicle-steps/s':>16} {'vs RotorPy':>11} "
          f"{'physics only':>13} {'msgs received':>14} {'msgs/wall s':>12}")
    for r in _sim_mavlink_rows(mav, quick):
        vsteps = r["rtf_mavlink"] * r["vehicles"] * 1000.0  # 1 kHz physics
        ratio = vsteps / base_vs if base_vs else None
        row = {"area": "simulator", "kind": "mavlink", "impl": "ours", **r, "vehicle_steps_per_s": vsteps,
               "ratio_vs_rotorpy": ratio}
        rows.append(row)
        spread = (f" [{r['rtf_mavlink_min']:.2f}..{r['rtf_mavlink_max']:.2f}]" if r.get("repeats", 1) > 1
                  else " (1 run)")
        print(f"{r['vehicles']:>8} {str(r['rtf_mavlink']) + 'x' + spread:>28} {_si(vsteps):>16} "
              f"{_fmt(ratio, '.0f') + 'x' if ratio else '-':>11} "
              f"{_fmt(r.get('rtf_physics_only')) + 'x':>13} {r.get('msgs_received', '-'):>14} "
              f"{r.get('msgs_per_wall_s', '-'):>12}")
    return rows


# -- control ----------------------------------------------------------------------------------
def control(quick: bool) -> list[dict]:
    rows = _bench("bench_control").run(quick)
    print("Control law: one step (navigation + blend + PPC + feed-forward over a Henneberg rigid graph), "
          "median [min..max]")
    print(f"{'vehicles':>8} {'edges':>6} {'step ms':>26} {'dense eq. 18 ms':>16} {'speed-up':>9}")
    for r in rows:
        r.setdefault("area", "control")
        spread = f"{r['step_ms']:.3f} [{r['step_ms_min']:.3f}..{r['step_ms_max']:.3f}]"
        extra = f"  peak step memory {r['peak_step_memory_mb']:.1f} MB" if "peak_step_memory_mb" in r else ""
        extra += f"  ({r['note']})" if "note" in r else ""
        print(f"{r['vehicles']:>8} {r['edges']:>6} {spread:>26} {_fmt(r.get('dense_ms'), '.3f'):>16} "
              f"{_fmt(r.get('speedup')) + 'x' if r.get('speedup') else '-':>9}{extra}")
    return rows


# -- ground station ---------------------------------------------------------------------------
def gcs(quick: bool) -> list[dict]:
    mod = _bench("bench_gcs_io")
    rows = mod.run(quick)
    mod.print_table(rows)
    return rows


# -- mission ----------------------------------------------------------------------------------
def mission(quick: bool) -> list[dict]:
    mod = _bench("bench_mission")
    rows = mod.run(quick)
    mod.print_table(rows)
    return rows


# -- sweep ------------------------------------------------------------------------------------
def sweep(quick: bool, full: bool = False) -> list[dict]:
    mod = _bench("bench_sweep")
    rows = mod.run(quick, full)
    mod.print_table(rows)
    return rows


# -- targets ----------------------------------------------------------------------------------
def targets(rows: list[dict]) -> list[dict]:
    """The issue's targets, each with the figure it is judged on (met: True / False / None = no data)."""
    def find(**kw: Any) -> list[dict]:
        return [r for r in rows if all(r.get(k) == v for k, v in kw.items())]

    out = []

    def add(name: str, met: bool | str | None, figure: str) -> None:
        out.append({"area": "target", "target": name, "met": met, "figure": figure})

    five = find(area="simulator", kind="physics", vehicles=5)
    if five:
        r = five[0]
        add("simulator: 5 vehicles >= 100x real time", r["realtime_factor"] >= 100, f"{r['realtime_factor']:.0f}x")
        ratio = r.get("ratio_vs_rotorpy")
        add("simulator: 5 vehicles >= 100x RotorPy vehicle-steps/s", None if ratio is None else ratio >= 100,
            "RotorPy not installed" if ratio is None else f"{ratio:.0f}x")
    m200 = find(area="simulator", kind="mavlink", vehicles=200)
    add("simulator: 200 vehicles with telemetry >= 1x real time",
        m200[0]["rtf_mavlink"] >= 1 if m200 else None, f"{m200[0]['rtf_mavlink']}x" if m200 else "not measured")
    c5000 = find(area="control", vehicles=5000)
    if c5000:
        add("control: 5000 vehicles < 5 ms per step", c5000[0]["step_ms"] < 5, f"{c5000[0]['step_ms']:.2f} ms")
    c500 = find(area="control", vehicles=500)
    if c500 and c500[0].get("speedup"):
        add("control: >= 20x the dense baseline at 500", c500[0]["speedup"] >= 20, f"{c500[0]['speedup']:.0f}x")
    g = find(area="gcs_io", kind="nominal", impl="ours", vehicles=200)
    if g:
        r = g[0]
        add("ground station: 200 vehicles at 50 Hz, zero loss", r["lost"] == 0, f"lost {r['lost']} of {r['sent']}")
        add("ground station: 200 vehicles at 50 Hz, p99 < 5 ms", r["latency_p99_ms"] is not None
            and r["latency_p99_ms"] < 5, f"p99 {_fmt(r['latency_p99_ms'], '.2f')} ms")
    gv = find(area="gcs_io", kind="view", impl="ours+view", vehicles=200)
    if gv:
        r = gv[0]
        ratio = r.get("ratio_step_p99_ms")
        browser = "" if r.get("browser") else " (no browser found: the page ran without one)"
        add("ground station: 200 vehicles, tick p99 with --view and one browser within 10 % of without",
            None if ratio is None else ratio <= 1.10,
            f"tick p99 {_fmt(r['step_p99_ms'], '.2f')} ms, {_fmt(ratio, '.2f')}x of without{browser}")
    gm = find(area="gcs_io", kind="max_rate", impl="ours", vehicles=200)
    if gm and gm[0].get("ratio_rate") is not None:
        r = gm[0]
        add("ground station: >= 5x the mavutil message rate without loss (200 vehicles)", r["ratio_rate"] >= 5,
            f"{r['max_rate_no_loss']:.0f} msg/s, {r['ratio_rate']:.1f}x")
    rt = find(area="sweep", kind="realtime")
    if rt:
        add("sweep: in-process scenario 1 without plots >= 100x real time", rt[0]["write_rtf"] >= 100,
            f"{rt[0]['write_rtf']:.0f}x (nothing written: {rt[0]['nowrite_rtf']:.0f}x)")
    full = [r for r in find(area="sweep", kind="full") if "wall_s" in r]
    if full:
        add("sweep: 1000 runs of scenario 1 in < 10 minutes (local cluster)", full[0]["wall_s"] < 600,
            f"{full[0]['wall_s']:.0f} s on {full[0]['workers']} workers")
    demo = find(area="mission", kind="demo")
    if demo and "best_speedup" in demo[0]:
        r = demo[0]
        add("mission: demo scenario 1 at the highest speed-up whose outcome matches speed-up 1", "info",
            f"speed-up {r['best_speedup']:g} in {r['best_wall_s']:.1f} s (speed-up 1: {r['reference_wall_s']:.1f} s)")
    return out


def _print_targets(tg: list[dict]) -> None:
    print("Targets (issue 7)")
    for t in tg:
        state = {True: "met", False: "NOT met", None: "no data", "info": "info"}[t["met"]]
        print(f"  {state:>8}  {t['target']}: {t['figure']}")


def cpu_pressure_us() -> int | None:
    """Linux PSI: total microseconds some runnable task waited for a CPU (None when unavailable)."""
    try:
        with open("/proc/pressure/cpu") as f:
            return int(f.readline().split("total=")[1])
    except (OSError, IndexError, ValueError):
        return None


def _machine() -> dict:
    return {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine()}


def run(args: argparse.Namespace) -> int:
    areas = AREAS if not args.only else tuple(a.strip() for a in args.only.split(",") if a.strip())
    bad = [a for a in areas if a not in AREAS]
    if bad:
        print(f"formation bench: unknown area(s) {bad}; choose from {', '.join(AREAS)}", file=sys.stderr)
        return 2
    fns = {"simulator": simulator, "control": control, "gcs": gcs, "mission": mission,
           "sweep": lambda quick: sweep(quick, args.full_sweep)}
    rows: list[dict] = []
    wall: dict[str, float] = {}
    t_all = time.perf_counter()
    print(f"formation bench{' --quick' if args.quick else ''}: {_machine()['cpus']} CPUs, "
          f"Python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M:%S')}")
    pressure: dict[str, float] = {}
    for area in areas:
        print()
        t0, p0 = time.perf_counter(), cpu_pressure_us()
        rows += fns[area](args.quick)
        wall[area] = time.perf_counter() - t0
        p1 = cpu_pressure_us()
        if p0 is not None and p1 is not None:
            pressure[area] = (p1 - p0) / 1e6 / wall[area]
        sys.stdout.flush()
    tg = targets(rows)
    print()
    _print_targets(tg)
    total = time.perf_counter() - t_all
    print(f"bench took {total:.0f} s (" + ", ".join(f"{a} {s:.0f} s" for a, s in wall.items()) + ")")
    if pressure:
        print("CPU pressure (share of time some task waited for a CPU; other work on the machine shows here): "
              + ", ".join(f"{a} {p:.0%}" for a, p in pressure.items()))
    if args.json_file:
        doc = {"quick": args.quick, "machine": _machine(), "wall_s": {**wall, "total": total},
               "cpu_pressure": pressure,
               "rows": rows + tg}
        Path(args.json_file).write_text(json.dumps(doc, indent=1, default=_json_default))
        print(f"rows written to {args.json_file}")
    return 0


def _json_default(x: Any) -> Any:
    try:
        import numpy as np

        if isinstance(x, np.generic):
            return x.item()
        if isinstance(x, np.ndarray):
            return x.tolist()
    except ImportError:
        pass
    return str(x)


def main(argv: list[str] | None = None) -> int:
    """``formation bench ARGS`` in-process; returns the exit code."""
    from formation.cli import main as formation_main

    return formation_main(["bench", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
