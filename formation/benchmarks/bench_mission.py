"""Mission wall time: the paper's scenario 1 in-process and over MAVLink (issue 7).

1. ``formation simulate configs/scenario1.yaml --model quadrotor`` (in-process: the control law
   driving the quadrotor simulator, no network), wall time median [min..max] over repeats.
2. ``formation demo 1`` (simulator, ground station and joystick as separate processes on
   loopback UDP) at speed-up 1 (the reference), then at increasing ``--speedup`` until the outcome
   no longer matches the reference. "Matches" means: the same mission_complete, every waypoint time
   within 5 % of the reference, the same contact and bound-violation counts, max_bound_ratio on the
   same side of 1, and min pair distance / min obstacle clearance within 5 %. The row reports the
   wall time at the highest matching speed-up. When the demo cannot run (command missing or failing)
   the row says so and why.

    .venv/bin/python -m benchmarks.bench_mission [--quick]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rundir import SUMMARY_JSON

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenario1.yaml"
DEMO_BASE_PORT = 31000  # vehicles 31000.., joystick port below
DEMO_JOYSTICK_PORT = 31950
TOLERANCE = 0.05


def _formation_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("formation")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "formation.cli"]


def _run(cmd: list[str], timeout_s: float) -> tuple[int, float, str]:
    """Run a command (own process group, stopped by PID on timeout); (exit code, wall s, output tail)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            out, _ = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        return -9, time.perf_counter() - t0, (out or "")[-600:] + f"\n(timed out after {timeout_s:.0f} s)"
    return proc.returncode, time.perf_counter() - t0, (out or "")[-600:]


def simulate(repeats: int) -> dict:
    walls, summary = [], None
    with tempfile.TemporaryDirectory(prefix="bench-mission-") as tmp:
        for k in range(repeats):
            out = Path(tmp) / f"sim{k}"
            code, wall, tail = _run(_formation_cmd() + ["simulate", str(SCENARIO), "--model", "quadrotor",
                                                        "--run-dir", str(out), "--no-plots", "--quiet"], 600)
            if code != 0:
                return {"area": "mission", "kind": "simulate", "error": f"exit {code}: {tail.strip()}"}
            walls.append(wall)
            summary = json.loads((out / SUMMARY_JSON).read_text())
    sim_s = summary.get("duration_s")
    med = statistics.median(walls)
    return {"area": "mission", "kind": "simulate", "command": "formation simulate configs/scenario1.yaml "
            "--model quadrotor", "repeats": repeats, "wall_s": med, "wall_s_min": min(walls),
            "wall_s_max": max(walls), "sim_s": sim_s, "speedup_vs_realtime": sim_s / med if sim_s else None,
            "mission_complete": summary.get("mission_complete"),
            "waypoints_reached_s": summary.get("waypoints_reached_s")}


def demo_once(speedup: float, timeout_s: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-demo-") as tmp:
        out = Path(tmp) / "demo"
        cmd = _formation_cmd() + ["demo", "1", "--speedup", f"{speedup:g}", "--run-dir", str(out),
                                  "--ports", "base", "--base-port", str(DEMO_BASE_PORT),
                                  "--joystick-port", str(DEMO_JOYSTICK_PORT),
                                  "--quiet"]
        code, wall, tail = _run(cmd, timeout_s)
        path = out / SUMMARY_JSON
        summary = json.loads(path.read_text()) if path.exists() else None
    return {"speedup": speedup, "exit": code, "wall_s": wall, "summary": summary, "tail": tail.strip()}


def matches(ref: dict, s: dict) -> list[str]:
    """Why ``s`` does not match the reference summary (empty: it matches)."""
    why = []
    if s.get("mission_complete") != ref.get("mission_complete"):
        why.append(f"mission_complete {s.get('mission_complete')} vs {ref.get('mission_complete')}")
    wr, ws = ref.get("waypoints_reached_s") or [], s.get("waypoints_reached_s") or []
    if len(wr) != len(ws):
        why.append("waypoint count differs")
    for k, (a, b) in enumerate(zip(wr, ws, strict=False)):
        if (a is None) != (b is None) or (a is not None and abs(b - a) > TOLERANCE * abs(a)):
            why.append(f"waypoint {k + 1} at {_s(b)} s vs {_s(a)} s")
    for key in ("contacts", "bound_violations"):
        if s.get(key) != ref.get(key):
            why.append(f"{key} {s.get(key)} vs {ref.get(key)}")
    if (s.get("max_bound_ratio", 0) < 1) != (ref.get("max_bound_ratio", 0) < 1):
        why.append(f"max_bound_ratio {s.get('max_bound_ratio')} vs {ref.get('max_bound_ratio')}")
    for key in ("min_pair_distance_m", "min_obstacle_clearance_m"):
        a, b = ref.get(key), s.get(key)
        if a is not None and b is not None and abs(b - a) > TOLERANCE * abs(a):
            why.append(f"{key} {b:.3f} vs {a:.3f}")
    return why


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def demo_available() -> str | None:
    """None when ``formation demo`` can be tried, else the reason it cannot."""
    if shutil.which("formation") is None and not Path(sys.executable).with_name("formation").exists():
        return "the formation console script is not installed"
    try:
        import formation.demo  # noqa: F401
    except Exception as exc:  # any import failure means the demo cannot run
        return f"formation.demo does not import: {type(exc).__name__}: {exc}"
    return None


def demo_ramp(speedups: tuple[float, ...], timeout_s: float) -> dict:
    row = {"area": "mission", "kind": "demo", "command": "formation demo 1 --speedup K"}
    reason = demo_available()
    if reason is not None:
        row["skipped"] = reason
        return row
    ref = demo_once(speedups[0], timeout_s)
    runs = [ref]
    if ref["summary"] is None or ref["exit"] != 0:
        row["skipped"] = (f"demo at speed-up {speedups[0]:g} did not complete (exit {ref['exit']}): "
                          f"{ref['tail'][-300:]}")
        row["runs"] = [_brief(r, None) for r in runs]
        return row
    best = ref
    for k in speedups[1:]:
        r = demo_once(k, timeout_s / k * speedups[0] + 60)
        runs.append(r)
        why = ["no summary"] if r["summary"] is None else matches(ref["summary"], r["summary"])
        r["mismatch"] = why
        if why:
            break
        best = r
    row.update({"reference_speedup": speedups[0], "reference_wall_s": ref["wall_s"],
                "best_speedup": best["speedup"], "best_wall_s": best["wall_s"],
                "first_mismatch": next(({"speedup": r["speedup"], "why": r["mismatch"]} for r in runs[1:]
                                        if r.get("mismatch")), None),
                "runs": [_brief(r, ref["summary"]) for r in runs]})
    return row


def _brief(r: dict, ref: dict | None) -> dict:
    s = r["summary"] or {}
    return {"speedup": r["speedup"], "exit": r["exit"], "wall_s": r["wall_s"],
            "waypoints_reached_s": s.get("waypoints_reached_s"), "mission_complete": s.get("mission_complete"),
            "mismatch": r.get("mismatch", [])}


def run(quick: bool = False) -> list[dict]:
    rows = [simulate(1 if quick else 3)]
    if quick:
        rows.append({"area": "mission", "kind": "demo", "command": "formation demo 1 --speedup K",
                     "skipped": "not in --quick (the speed-up 1 reference alone is a full mission in real time)"})
    else:
        rows.append(demo_ramp((1.0, 2.0, 5.0, 10.0, 20.0, 50.0), timeout_s=400.0))
    return rows


def print_table(rows: list[dict]) -> None:
    print("Mission: scenario 1, wall time")
    for r in rows:
        if r["kind"] == "simulate":
            if "error" in r:
                print(f"  simulate: failed: {r['error']}")
                continue
            wps = ", ".join(_s(w) for w in r["waypoints_reached_s"] or [])
            print(f"  {r['command']}: {r['wall_s']:.2f} s [{r['wall_s_min']:.2f}..{r['wall_s_max']:.2f}] "
                  f"for {r['sim_s']:.0f} s simulated ({r['speedup_vs_realtime']:.0f}x real time), "
                  f"waypoints at [{wps}] s")
        elif "skipped" in r:
            print(f"  demo skipped: {r['skipped']}")
        else:
            print(f"  {r['command']}: speed-up 1 took {r['reference_wall_s']:.1f} s; highest matching speed-up "
                  f"{r['best_speedup']:g} took {r['best_wall_s']:.1f} s "
                  f"({r['reference_wall_s'] / r['best_wall_s']:.1f}x faster)")
            for run_ in r["runs"]:
                wps = ", ".join("-" if w is None else f"{w:.2f}" for w in run_["waypoints_reached_s"] or [])
                print(f"    speed-up {run_['speedup']:>4g}: {run_['wall_s']:6.1f} s, exit {run_['exit']}, waypoints "
                      f"[{wps}] s" + (f"  MISMATCH: {'; '.join(run_['mismatch'])}" if run_["mismatch"] else ""))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    print_table(run(ap.parse_args().quick))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
