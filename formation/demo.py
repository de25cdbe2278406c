"""``formation demo``: the scenario's simulated vehicles, the ground station and (scenario 2) the scripted
joystick as separate processes on loopback; waits for the mission, stops everything it started,
and writes a report computed from the simulator's truth.

The vehicles sit on their autopilot's real SITL ports (``--ports``, default the autopilot's own:
PX4 UDP 14580+i sending to 14540+i, the ground station listening there; ArduPilot TCP 5760+10i, the
ground station connecting), so the demo flies what a real SITL would see; ``--ports base`` (with
``--base-port``) is the simulator's own UDP layout, for flights side by side.

Run directory layout (default ``runs/<timestamp>``):

    truth/       the simulator's log: trajectory.csv (true state), events.jsonl
    gcs/         the ground station's run directory (telemetry.tlog, estimates, events.log, summary.json)
    joystick.log the joystick tool's output (scenario 2)
    trajectory.csv, edges.csv, commands.csv, summary.json (source "truth"), *.png, report.html
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mavio.ports import DEFAULT_BASE_PORT, LAYOUTS, client_urls, default_layout
from rundir import (
    COMMANDS,
    DEMO_GCS_DIR,
    DEMO_GCS_LOG,
    DEMO_JOYSTICK_LOG,
    DEMO_SIM_LOG,
    DEMO_TRUTH_DIR,
    EDGES,
    EVENTS_JSONL,
    REPORT_HTML,
    SCENARIO_YAML,
    SEGMENTS_JSON,
    SUMMARY_JSON,
    TRAJECTORY,
    VIEW_PNG,
)
from view.address import DEFAULT_VIEW

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"1": "scenario1.yaml", "2": "scenario2.yaml"}
DEFAULT_SPEEDUP = 5.0


DESCRIPTION = """\
Starts formation sim (the scenario's vehicles.count vehicles), formation gcs and, when the scenario has a human
profile, formation joystick replaying it, as separate processes on loopback UDP; waits for the
mission, stops everything it started, and writes a report computed from the simulator's truth."""

EXAMPLES = (
    ("formation demo", "scenario 2 at speed-up 5, the run in runs/<timestamp>"),
    ("formation demo 1 --autopilot px4 --speedup 10 --run-dir runs/px4", "scenario 1 against emulated PX4"),
    ("formation demo configs/my_scenario.yaml --timeout-s 300", "a scenario file of your own"),
)

EXIT_CODES = (
    (0, "mission complete: every waypoint, no contact, bounds kept, the ground station exited 0"),
    (1, "the mission did not complete cleanly, a process failed, or --timeout-s passed"),
    (2, "bad arguments, or a scenario that is unreadable or fails formation check"),
    (130, "Ctrl-C (every process it started is stopped)"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default="2", metavar="SCENARIO",
                   help="a scenario YAML, or 1 / 2 for the paper's scenarios (default 2)")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                   help="which autopilot the simulator emulates (default ardupilot)")
    p.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP, metavar="K",
                   help=f"simulated time per wall second (default {DEFAULT_SPEEDUP})")
    p.add_argument("--run-dir", default=None, metavar="DIR", help="report directory (default runs/<timestamp>)")
    p.add_argument("--ports", choices=LAYOUTS, default=None,
                   help="the vehicles' port layout (default: the --autopilot's SITL layout: px4 = UDP 14580+i -> "
                        "14540+i, ardupilot = TCP 5760+10i; base = UDP --base-port+i)")
    p.add_argument("--base-port", type=int, default=None,
                   help=f"with --ports base: UDP port of vehicle 0 (default {DEFAULT_BASE_PORT})")
    p.add_argument("--joystick-port", type=int, default=14600, help="UDP port the ground station reads (14600)")
    p.add_argument("--timeout-s", type=float, default=None, metavar="S",
                   help="wall seconds before giving up (default: 60 + twice the scenario's duration / K)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--view", nargs="?", const=DEFAULT_VIEW, default=None, metavar="[HOST:]PORT",
                   help=f"the ground station serves a live 3D view of the flight (default {DEFAULT_VIEW} when "
                        "given without a value; loopback only: formation gcs --view-expose for more); a "
                        f"screenshot saved as {VIEW_PNG} in the run directory goes into report.html")
    p.add_argument("--free-run", action="store_true",
                   help="the simulator keeps --speedup even when the ground station falls behind (it then holds "
                        "and lands: safety.max_tick_late_s); default: lockstep, the simulator waits for it")


@dataclass
class DemoResult:
    out_dir: Path
    summary: dict
    gcs_exit: int
    contacts: list[dict]


def _formation_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("formation")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "formation.cli"]


def _stop(proc: subprocess.Popen, name: str, grace_s: float = 10.0) -> int:
    """SIGTERM, then SIGKILL after a grace period; returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            print(f"formation demo: {name} did not stop on SIGTERM; killing pid {proc.pid}", file=sys.stderr)
            proc.kill()
            proc.wait(5)
    return proc.returncode


def run_demo(config: Path, out: Path, *, autopilot: str = "ardupilot", speedup: float = DEFAULT_SPEEDUP,
             base_port: int | None = None, joystick_port: int = 14600, timeout_s: float | None = None,
             progress: bool = True, lockstep: bool = True, ports: str | None = None,
             view: str | None = None) -> DemoResult:
    from scenario import load_scenario, require_flyable

    layout = ports or default_layout(autopilot)
    if layout not in LAYOUTS:
        raise ValueError(f"--ports must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if base_port is not None and layout != "base":
        raise ValueError(f"--base-port applies to --ports base only (the {layout} layout has the SITL's own ports)")
    port_args = ["--ports", layout] + (["--base-port", str(base_port)] if base_port is not None else [])
    scenario = load_scenario(config)
    require_flyable(scenario)  # ScenarioRefused (a ConfigError) before any process starts
    from view.address import allowed_view_address

    view_at = None if view is None else allowed_view_address(view, expose=False)  # a ViewAddressError: ValueError
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} already holds files: give a new or empty --run-dir directory (nothing is overwritten)")
    out.mkdir(parents=True, exist_ok=True)
    truth, gcs_dir = out / DEMO_TRUTH_DIR, out / DEMO_GCS_DIR
    cmd = _formation_cmd()
    n = scenario.n_vehicles
    links = client_urls(layout, n, DEFAULT_BASE_PORT if base_port is None else base_port)
    if timeout_s is None:
        timeout_s = 60.0 + 2.0 * scenario.simulation.max_duration_s / speedup
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs: list[tuple[str, subprocess.Popen]] = []
    logs = []
    try:
        sim_log = open(out / DEMO_SIM_LOG, "w")  # noqa: SIM115 - closed in finally
        logs.append(sim_log)
        sim = subprocess.Popen(cmd + ["sim", str(config), "--count", str(n), "--autopilot", autopilot,
                                      "--speedup", str(speedup), *port_args, "--run-dir", str(truth),
                                      *(["--lockstep"] if lockstep else [])],
                               stdout=sim_log, stderr=subprocess.STDOUT, env=env)
        procs.append(("simulator", sim))
        if scenario.human.profile:
            js_log = open(out / DEMO_JOYSTICK_LOG, "w")  # noqa: SIM115
            logs.append(js_log)
            js = subprocess.Popen(cmd + ["joystick", str(config), "--clock", "gcs",
                                         "--to", f"udpout:127.0.0.1:{joystick_port}"],
                                  stdout=js_log, stderr=subprocess.STDOUT, env=env)
            procs.append(("joystick", js))
        gcs_log = open(out / DEMO_GCS_LOG, "w")  # noqa: SIM115
        logs.append(gcs_log)
        gcs_args = cmd + ["gcs", str(config), "--autopilot", autopilot, "--run-dir", str(gcs_dir),
                          "--joystick", f"udpin:127.0.0.1:{joystick_port}", *(["--lockstep"] if lockstep else []),
                          *(["--view", view] if view is not None else [])]
        for url in links:
            gcs_args += ["--vehicle", url]
        gcs = subprocess.Popen(gcs_args, stdout=gcs_log, stderr=subprocess.STDOUT, env=env)
        procs.append(("ground station", gcs))
        if view_at is not None and progress:
            host, port = view_at
            print(f"formation demo: the ground station serves the live view on http://{host}:{port}/ (read-only)",
                  file=sys.stderr, flush=True)
        t0 = time.monotonic()
        last_line = ""
        while gcs.poll() is None:
            el = time.monotonic() - t0
            if el > timeout_s:
                raise TimeoutError(f"the mission did not end within {timeout_s:.0f} s (wall); see {out / DEMO_GCS_LOG}")
            for name, p in procs:
                if name == "simulator" and p.poll() is not None:
                    raise RuntimeError(f"the simulator exited with code {p.returncode}; see {out / DEMO_SIM_LOG}")
            if progress:
                line = _last_line(out / DEMO_GCS_LOG)
                if line != last_line:
                    print(f"[{el:5.0f} s] {line}", file=sys.stderr, flush=True)
                    last_line = line
            time.sleep(0.5)
        gcs_exit = gcs.returncode
    finally:
        for name, p in reversed(procs):
            _stop(p, name)
        for fh in logs:
            fh.close()
    return _report(scenario, config, out, truth, gcs_dir, gcs_exit)


def _last_line(path: Path) -> str:
    try:
        with path.open("rb") as fh:
            fh.seek(max(0, path.stat().st_size - 400))
            lines = fh.read().decode(errors="replace").replace("\r", "\n").strip().splitlines()
        return lines[-1] if lines else ""
    except OSError:
        return ""


def _report(scenario, config: Path, out: Path, truth: Path, gcs_dir: Path, gcs_exit: int) -> DemoResult:
    from formation.metrics import summarize
    from formation.report import write_plots, write_report_html
    from rundir import load_trajectory, write_summary

    gcs_summary_path = gcs_dir / SUMMARY_JSON
    if not gcs_summary_path.exists():
        raise RuntimeError(f"the ground station wrote no summary (exit {gcs_exit}); see {out / DEMO_GCS_LOG}")
    gcs_summary = json.loads(gcs_summary_path.read_text())
    # engagement in the vehicles' clock: the simulator's truth log uses the same time base
    t_engage = gcs_summary.get("t_engage_vehicle_s")
    if t_engage is None:  # held and landed before engaging (a late ground station, a refused vehicle, ...)
        n = len(_contacts(truth))
        raise RuntimeError(f"the mission ended before the formation engaged: {gcs_summary.get('exit_reason')} "
                           f"(ground station exit {gcs_exit}; {n} contact(s) in the truth log); "
                           f"see {gcs_dir / 'events.log'}")
    traj = load_trajectory(truth / TRAJECTORY.name, scenario.n_vehicles)
    t_end = t_engage + float(gcs_summary["duration_s"])
    summary = summarize(traj, scenario, t_engage_s=t_engage, t_end_s=t_end, source="truth",
                        human_input_s=float(gcs_summary.get("human_input_s", 0.0)))
    contacts = _contacts(truth)
    summary["contacts"] = len(contacts)
    summary["gcs_exit_code"] = gcs_exit
    summary["autopilot"] = gcs_summary.get("autopilot")
    segments = _segments(gcs_dir)
    if segments is not None and len(segments["segments"]) > 1:
        # re-planned after a lost vehicle (safety.on_vehicle_loss continue): the formation figures are the
        # segments' (each on its own restarted bounds; waypoints by the centroid of the vehicles still flying),
        # not the first graph's over vehicles that left it
        from rundir import summarize_segments
        from scenario.adapt import figure_spec

        by_seg = summarize_segments(traj, figure_spec(scenario), segments, t_engage_s=t_engage, t_end_s=t_end,
                                    source="truth", contact_distance_m=2 * scenario.vehicles.radius_m)
        summary.update({k: by_seg[k] for k in ("mission_complete", "waypoints_reached_s", "max_bound_ratio")})
        summary["segments"] = by_seg
    write_summary(out / SUMMARY_JSON, summary)
    _write_truth_run(scenario, traj, t_engage, t_end, out, segments)
    if segments is not None:
        shutil.copyfile(gcs_dir / SEGMENTS_JSON, out / SEGMENTS_JSON)
    if (gcs_dir / COMMANDS.name).exists():
        shutil.copyfile(gcs_dir / COMMANDS.name, out / COMMANDS.name)
    shutil.copyfile(config, out / SCENARIO_YAML)
    write_plots(out)
    write_report_html(out, title=f"formation demo: {scenario.name}")
    return DemoResult(out, summary, gcs_exit, contacts)


def _contacts(truth: Path) -> list[dict]:
    from rundir import read_events

    path = truth / EVENTS_JSONL
    if not path.exists():
        return []
    return [ev for ev in read_events(path)
            if "contact" in str(ev.get("kind", "")) or "crash" in str(ev.get("kind", ""))]


def _segments(gcs_dir: Path) -> dict | None:
    """The ground station's segments.json (checked), or None when it wrote none."""
    from rundir import read_segments

    path = gcs_dir / SEGMENTS_JSON
    return read_segments(path) if path.exists() else None


def _write_truth_run(scenario, traj, t_engage: float, t_end: float, out: Path, segments: dict | None = None) -> None:
    """trajectory.csv and edges.csv of the engaged window in mission time (t = 0 at engagement); after a
    re-plan (``segments``, more than one) each segment's edges on its own restarted bounds."""
    from rundir import edge_series, segment_edge_rows, write_edge_rows_csv, write_edges_csv, write_trajectory_csv
    from scenario.adapt import figure_spec

    sel = (traj.t_s >= t_engage) & (traj.t_s <= t_end)
    t = traj.t_s[sel] - t_engage
    p = traj.positions_m[sel]
    write_trajectory_csv(out / TRAJECTORY.name, t, p)
    spec = figure_spec(scenario)
    if segments is not None and len(segments["segments"]) > 1:
        write_edge_rows_csv(out / EDGES.name, segment_edge_rows(t, p, spec, segments))
    else:
        write_edges_csv(out / EDGES.name, t, spec.edge_i, spec.edge_j, *edge_series(t, p, spec))


def run(args: argparse.Namespace) -> int:
    from scenario import ConfigError

    config = ROOT / "configs" / SCENARIOS[args.scenario] if args.scenario in SCENARIOS else Path(args.scenario)
    out = Path(args.run_dir) if args.run_dir else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    if args.speedup <= 0:
        print("formation demo: --speedup must be > 0", file=sys.stderr)
        return 2
    if args.view is not None:
        from view.address import ViewAddressError, allowed_view_address

        try:
            allowed_view_address(args.view, expose=False)
        except ViewAddressError as exc:
            print(f"formation demo: {exc} (the demo serves loopback only: run formation gcs --view-expose "
                  "yourself to expose it)", file=sys.stderr)
            return 2
    try:
        result = run_demo(config, out, autopilot=args.autopilot, speedup=args.speedup, base_port=args.base_port,
                          joystick_port=args.joystick_port, timeout_s=args.timeout_s, progress=not args.quiet,
                          lockstep=not args.free_run, ports=args.ports, view=args.view)
    except ConfigError as exc:
        print(f"formation demo: {exc}", file=sys.stderr)
        return 2
    except (RuntimeError, TimeoutError, ValueError) as exc:
        print(f"formation demo: {exc}", file=sys.stderr)
        return 1
    s = result.summary
    reached = ", ".join("-" if x is None else f"{x:.1f} s" for x in s["waypoints_reached_s"])
    print(f"report: {(result.out_dir / REPORT_HTML).resolve()}")
    print(f"mission complete: {s['mission_complete']}   waypoints reached at: {reached}")
    print(f"max bound ratio {s['max_bound_ratio']:.3f}   min pair distance {s['min_pair_distance_m']:.2f} m   "
          f"min obstacle clearance {s['min_obstacle_clearance_m']:.2f} m   final edge error "
          f"{s['final_edge_error_max_m']:.3f} m   contacts {s['contacts']}")
    ok = s["mission_complete"] and s["contacts"] == 0 and s["max_bound_ratio"] < 1 and result.gcs_exit == 0
    return 0 if ok else 1
