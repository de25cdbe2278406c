"""``formation simulate``: the closed loop in one process, without a network.

Two vehicle models:
- ``kinematic``: single integrators, p' = v_command (the paper's analysis model);
- ``quadrotor``: the simulator's rigid-body dynamics with its cascaded low-level controllers
  (``sim.fleet``), flown by world-frame velocity setpoints, exactly what an autopilot gets.

This and the ground station are the only places where the control law meets a vehicle model.
"""

from __future__ import annotations

import argparse
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formation.metrics import summarize
from rundir import (
    COMMANDS,
    EDGES,
    SCENARIO_YAML,
    SUMMARY_JSON,
    TRAJECTORY,
    Trajectory,
    write_commands_csv,
    write_edges_csv,
    write_summary,
    write_trajectory_csv,
)
from scenario import ConfigError, Scenario, load_scenario
from scenario.adapt import controller_from_scenario, edge_arrays, human_velocity_at

DESCRIPTION = """\
The closed loop in one process, without a network: the formation law flies either single
integrators (the paper's analysis model) or the simulator's quadrotor dynamics, and the run is
written as a run directory (trajectory.csv, edges.csv, commands.csv, summary.json, PNG plots)."""

EXAMPLES = (
    ("formation simulate configs/scenario1.yaml --run-dir runs/s1", "kinematic vehicles"),
    ("formation simulate configs/scenario1.yaml --model quadrotor --run-dir runs/s1q", "quadrotor dynamics"),
)

EXIT_CODES = (
    (0, "mission complete"),
    (1, "the mission did not complete (or the run could not be written)"),
    (2, "bad arguments, or a scenario that is unreadable or fails formation check"),
    (130, "Ctrl-C"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML file")
    p.add_argument("--run-dir", default=None, metavar="DIR", help="run directory (default runs/simulate-<name>)")
    p.add_argument("--model", choices=("kinematic", "quadrotor"), default="kinematic",
                   help="vehicle model (default kinematic)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


@dataclass
class RunLog:
    """Everything a run records, in memory; written once at the end."""

    t: list[float] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)
    human_u: list[np.ndarray] = field(default_factory=list)
    human_r: list[float] = field(default_factory=list)
    edge_dist: list[np.ndarray] = field(default_factory=list)
    edge_err: list[np.ndarray] = field(default_factory=list)
    rho_low: list[np.ndarray] = field(default_factory=list)
    rho_up: list[np.ndarray] = field(default_factory=list)
    step_ratio_max: float = 0.0  # max bound ratio at every control step, not only at logged ones
    violations: int = 0


@dataclass
class SimulationResult:
    summary: dict
    out_dir: Path
    log: RunLog


class KinematicFleet:
    """Single-integrator vehicles: the position follows the commanded world velocity exactly."""

    def __init__(self, start_enu: np.ndarray) -> None:
        self.p = np.array(start_enu, dtype=float)

    def positions(self) -> np.ndarray:
        return self.p

    def apply(self, v_enu: np.ndarray, dt: float) -> None:
        self.p = self.p + v_enu * dt


class QuadrotorFleet:
    """The simulator's quadrotor model: take off from the floor, climb to the initial hover positions
    in position hold, then fly world-frame velocity setpoints at a constant heading (north)."""

    def __init__(self, start_enu: np.ndarray, floor_z_m: float, physics_hz: float = 1000.0,
                 settle_tolerance_m: float = 0.05, max_takeoff_s: float = 60.0) -> None:
        from mavio.geo import enu_to_ned, ned_to_enu
        from sim.fleet import Fleet, Mode
        from sim.params import load_vehicle_params

        self._to_ned, self._to_enu = enu_to_ned, ned_to_enu
        hover_ned = enu_to_ned(start_enu)
        self.fleet = Fleet(load_vehicle_params(None), hover_ned, physics_hz=physics_hz, ground_down_m=-floor_z_m)
        for i in range(self.fleet.n):
            self.fleet.set_target(i, pos_ned=hover_ned[i], vel_ned=np.zeros(3), yaw_rad=0.0)
            self.fleet.set_mode(i, Mode.POSITION)
        # engagement waits for every vehicle to be at its hover position and nearly still
        waited = 0.0
        while waited < max_takeoff_s:
            self.fleet.advance(0.1)
            waited += 0.1
            err = np.linalg.norm(self.fleet.pos_ned - hover_ned, axis=1).max()
            if err < settle_tolerance_m and np.linalg.norm(self.fleet.vel_ned, axis=1).max() < 0.05:
                break
        else:
            raise RuntimeError(f"the quadrotors did not settle at their hover positions within {max_takeoff_s} s")
        self.takeoff_s = waited
        for i in range(self.fleet.n):
            self.fleet.set_mode(i, Mode.VELOCITY)

    def positions(self) -> np.ndarray:
        return self._to_enu(self.fleet.pos_ned)

    def apply(self, v_enu: np.ndarray, dt: float) -> None:
        v_ned = self._to_ned(v_enu)
        for i in range(self.fleet.n):
            self.fleet.set_target(i, vel_ned=v_ned[i], yaw_rad=0.0)
        self.fleet.advance(dt)


def run_simulation(scenario: Scenario, out_dir: Path, model: str = "kinematic", plots: bool = True,
                   progress: bool = True) -> SimulationResult:
    ctrl = controller_from_scenario(scenario)
    start = scenario.start_positions() if scenario.formation.offsets_m is not None else _realized_start(scenario)
    problems = ctrl.check_initial(start)
    if problems:
        raise ValueError("initial configuration outside the PPC bounds at t = 0: " + "; ".join(problems))
    if model == "kinematic":
        fleet: KinematicFleet | QuadrotorFleet = KinematicFleet(start)
    else:
        fleet = QuadrotorFleet(start, scenario.workspace.floor_z_m)

    dt = 1.0 / scenario.simulation.rate_hz
    log_every = max(1, round(scenario.simulation.rate_hz / scenario.simulation.log_rate_hz))
    log = RunLog()
    ctrl.engage(0.0)
    t = 0.0
    done_at: float | None = None
    steps = int(np.ceil(scenario.simulation.max_duration_s / dt))
    bar = _progress(scenario.simulation.max_duration_s, f"simulate {scenario.name}", progress)
    human_s = 0.0
    for k in range(steps + 1):
        p = fleet.positions()
        u = human_velocity_at(scenario, t)
        out = ctrl.step(t, p, u, dt)
        log.step_ratio_max = max(log.step_ratio_max, out.max_bound_ratio)
        log.violations += out.violations
        if np.any(u):
            human_s += dt
        if k % log_every == 0:
            log.t.append(t)
            log.positions.append(p.copy())
            log.commands.append(out.velocity_enu.copy())
            log.human_u.append(u.copy())
            log.human_r.append(out.human_weight)
            log.edge_dist.append(out.distance_m)
            log.edge_err.append(out.error_m)
            log.rho_low.append(out.rho_low_m)
            log.rho_up.append(out.rho_up_m)
            if bar:
                bar.update(t, waypoint=min(out.waypoint_index + 1, len(scenario.navigation.waypoints_m)),
                           ratio=f"{out.max_bound_ratio:.2f}")
        if out.mission_complete and done_at is None:
            done_at = t
        if done_at is not None and t >= done_at + scenario.navigation.hold_after_last_s:
            break
        fleet.apply(out.velocity_enu, dt)
        t = (k + 1) * dt  # no drift from summing dt
    if bar:
        bar.close()

    out_dir.mkdir(parents=True, exist_ok=True)
    traj = Trajectory(np.array(log.t), np.array(log.positions))
    summary = summarize(traj, scenario, t_engage_s=0.0, source="truth", human_input_s=human_s)
    # the logged samples can miss a peak between them: report the worst over every control step
    summary["max_bound_ratio"] = max(summary["max_bound_ratio"], log.step_ratio_max)
    summary["bound_violations"] = log.violations
    summary["model"] = model
    summary["control_rate_hz"] = scenario.simulation.rate_hz
    _write_csvs(out_dir, scenario, log)
    write_summary(out_dir / SUMMARY_JSON, summary)
    shutil.copyfile(scenario.path, out_dir / SCENARIO_YAML)
    if plots:
        from formation.report import write_plots

        write_plots(out_dir)
    return SimulationResult(summary, out_dir, log)


def _realized_start(scenario: Scenario) -> np.ndarray:
    from control.rigidity import best_realization

    i, j, d = edge_arrays(scenario)
    p, _ = best_realization(scenario.n_vehicles, np.stack([i, j], axis=1), d)
    return np.asarray(scenario.navigation.start_m) + p - p[0]


def _progress(total: float, label: str, enabled: bool):
    if not enabled:
        return None
    try:
        from formation.progress import Progress
    except ImportError:  # pragma: no cover - the progress module ships with the package
        return None
    return Progress(total, label)


def _write_csvs(out: Path, scenario: Scenario, log: RunLog) -> None:
    t = np.array(log.t)
    write_trajectory_csv(out / TRAJECTORY.name, t, np.array(log.positions))
    write_commands_csv(out / COMMANDS.name, t, np.array(log.commands), np.array(log.human_u), np.array(log.human_r))
    i, j, _ = edge_arrays(scenario)
    write_edges_csv(out / EDGES.name, t, i, j, np.array(log.edge_dist), np.array(log.edge_err),
                    np.array(log.rho_low), np.array(log.rho_up))


def run(args: argparse.Namespace) -> int:
    import sys

    from scenario import require_flyable

    try:
        scenario = load_scenario(args.scenario)
        require_flyable(scenario)  # a scenario that fails `formation check` is refused like a bad file
    except ConfigError as exc:
        print(f"formation simulate: {exc}", file=sys.stderr)
        return 2
    out = Path(args.run_dir) if args.run_dir else Path("runs") / f"simulate-{scenario.name}"
    try:
        result = run_simulation(scenario, out, model=args.model, plots=not args.no_plots,
                                progress=not args.quiet)
    except ValueError as exc:
        print(f"formation simulate: {exc}", file=sys.stderr)
        return 1
    s = result.summary
    reached = ", ".join("-" if x is None else f"{x:.1f} s" for x in s["waypoints_reached_s"])
    print(f"mission_complete={s['mission_complete']} waypoints: {reached} "
          f"max_bound_ratio={s['max_bound_ratio']:.3f} min_pair={s['min_pair_distance_m']:.2f} m "
          f"min_clearance={s['min_obstacle_clearance_m']} m  -> {out}")
    # exit 1 when the mission did not complete, so scripts can tell
    return 0 if s["mission_complete"] else 1
