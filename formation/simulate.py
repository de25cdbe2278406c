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
from typing import Any

import numpy as np

from formation.metrics import summarize
from formation.reactions import LAND_TIMEOUT_S, REACTIONS, Continue, ReactionView
from rundir import (
    COMMANDS,
    EDGES,
    SCENARIO_YAML,
    SEGMENTS_JSON,
    SUMMARY_JSON,
    TRAJECTORY,
    Trajectory,
    segment_edge_rows,
    write_commands_csv,
    write_edge_rows_csv,
    write_edges_csv,
    write_segments,
    write_summary,
    write_trajectory_csv,
)
from scenario import ConfigError, Scenario, load_scenario
from scenario.adapt import edge_arrays, human_velocity_at
from sim.impair import Impairment, ImpairmentSpec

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
    in position hold, then fly world-frame velocity setpoints at a constant heading (north).

    ``wind`` and ``seed``: the simulator's wind model (mean + seeded gusts, :mod:`sim.wind`)."""

    def __init__(self, start_enu: np.ndarray, floor_z_m: float, physics_hz: float = 1000.0,
                 settle_tolerance_m: float = 0.05, max_takeoff_s: float = 60.0, wind: Any = None,
                 seed: int = 0) -> None:
        from mavio.geo import enu_to_ned, ned_to_enu
        from sim.fleet import Fleet, Mode
        from sim.params import load_vehicle_params

        self._to_ned, self._to_enu = enu_to_ned, ned_to_enu
        self.Mode = Mode
        hover_ned = enu_to_ned(start_enu)
        self.fleet = Fleet(load_vehicle_params(None), hover_ned, physics_hz=physics_hz, ground_down_m=-floor_z_m,
                           wind=wind, seed=seed)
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
        p = self.fleet.pos_ned[:, _SWAP_XY]  # NED -> ENU (mavio.geo.ned_to_enu, without its extra copies)
        p[:, 2] *= -1.0
        return p

    def apply(self, v_enu: np.ndarray, dt: float) -> None:
        v_ned = v_enu[:, _SWAP_XY]
        v_ned[:, 2] *= -1.0
        self.fleet.set_velocity_targets(v_ned)
        self.fleet.advance(dt)


_SWAP_XY = [1, 0, 2]


@dataclass(frozen=True)
class Disturbances:
    """What the world does to an in-process run beyond its scenario, all seeded by the run's seed.

    - ``wind_enu_m_s``: constant mean wind, mission ENU; ``gust_std_m_s``: gust standard deviation per axis
      (:class:`sim.wind.WindModel`, one air mass for the fleet); quadrotor model only;
    - ``link``: every vehicle's telemetry (to the law) and setpoint (to the vehicle) link, each direction
      its own seeded :class:`sim.impair.Impairment`, one packet per control step;
    - ``position_noise_m``: white noise (1-sigma per axis) on the positions the law sees.
    """

    wind_enu_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0
    link: ImpairmentSpec = field(default_factory=ImpairmentSpec)
    position_noise_m: float = 0.0

    def __post_init__(self) -> None:
        if len(self.wind_enu_m_s) != 3 or not all(np.isfinite(self.wind_enu_m_s)):
            raise ValueError(f"wind_enu_m_s must be 3 finite numbers, got {self.wind_enu_m_s!r}")
        for name in ("gust_std_m_s", "position_noise_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")

    @property
    def windy(self) -> bool:
        return any(self.wind_enu_m_s) or self.gust_std_m_s > 0


class Outcome:
    """How a run ended (``summary["outcome"]``)."""

    COMPLETE = "complete"  # every waypoint reached, no abort, no contact
    INCOMPLETE = "incomplete"  # out of time, no abort, no contact
    ABORTED_SAFELY = "aborted_safely"  # the reaction to a lost vehicle or a breach landed the fleet, no contact
    CONTACT = "contact"  # a vehicle touched another, an obstacle, or hit the ground hard


def run_simulation(scenario: Scenario, out_dir: Path | None, model: str = "kinematic", plots: bool = True,
                   progress: bool = True, *, seed: int = 0, disturbances: Disturbances | None = None,
                   write: bool = True, scenario_text: str | None = None, reaction: str | None = None,
                   ) -> SimulationResult:
    """Fly ``scenario`` in process. ``write=False`` (a sweep): nothing is written, ``out_dir`` may be None;
    the summary and the in-memory log are returned. ``scenario_text``: the YAML to save as scenario.yaml
    (default: a copy of ``scenario.path``). The same scenario, seed and disturbances give the same run,
    bit for bit.

    Scripted faults (``scenario.faults``, times counted from engagement here): ``silent`` (the vehicle's
    links die), ``motor`` (rotor thrust factor), ``mode`` (the vehicle stops following and holds),
    ``gust`` (extra wind). A lost or faulty vehicle, or a bound ratio at ``safety.land_bound_ratio``,
    starts ``reaction`` (default the scenario's ``safety.on_vehicle_loss``: ``land_all``,
    :class:`formation.reactions.LandAll`, or ``continue``, :class:`formation.reactions.Continue`: the
    ground station's re-plan over the remaining vehicles; the run then has segments, written to
    segments.json, and its figures are the segments', as the ground station's)."""
    from control.fastlaw import fast_controller
    from scenario.adapt import control_spec

    dist_ = disturbances or Disturbances()
    ctrl = fast_controller(control_spec(scenario))
    start = scenario.start_positions() if scenario.formation.offsets_m is not None else _realized_start(scenario)
    problems = ctrl.check_initial(start)
    if problems:
        raise ValueError("initial configuration outside the PPC bounds at t = 0: " + "; ".join(problems))
    faults = tuple(scenario.faults)
    if reaction is None:  # the scenario's: safety.on_vehicle_loss
        reaction = scenario.safety.on_vehicle_loss
    if reaction not in REACTIONS:
        raise ValueError(f"unknown reaction {reaction!r}; known: {', '.join(REACTIONS)}")
    n = scenario.n_vehicles
    if model == "kinematic":
        if dist_.windy or dist_.link.active or dist_.position_noise_m > 0 or faults:
            # the kinematic loop has no vehicle to brake, tilt or lose a link: it flies the law's commands exactly
            raise ValueError("scripted faults and disturbances (wind, link, noise) need the quadrotor model "
                             "(--model quadrotor)")
        fleet: KinematicFleet | QuadrotorFleet = KinematicFleet(start)
    else:
        from sim.wind import WindModel

        w = dist_.wind_enu_m_s
        wind = WindModel(mean_ned_m_s=(w[1], w[0], -w[2]), gust_std_m_s=dist_.gust_std_m_s)
        fleet = QuadrotorFleet(start, scenario.workspace.floor_z_m, wind=wind, seed=seed)
    quad = fleet if isinstance(fleet, QuadrotorFleet) else None

    dt = 1.0 / scenario.simulation.rate_hz
    log_every = max(1, round(scenario.simulation.rate_hz / scenario.simulation.log_rate_hz))
    log = RunLog()
    ctrl.engage(0.0)
    t = 0.0
    done_at: float | None = None
    limit_s = scenario.simulation.max_duration_s
    bar = _progress(limit_s, f"simulate {scenario.name}", progress)
    human_s = 0.0
    sf = scenario.safety
    # -- what only a disturbed or faulty run needs (None / empty on the plain path) -------------------
    links = _Links(n, dist_.link, seed) if dist_.link.active else None
    noise_rng = np.random.default_rng([seed, 7]) if dist_.position_noise_m > 0 else None
    silent_until = np.full(n, -np.inf)  # a silent fault's end (inf: for good)
    held = np.zeros(n, dtype=bool)  # braked and hovering on their own: setpoint timeout (a new setpoint resumes)
    piloted = np.zeros(n, dtype=bool)  # a mode fault: a pilot has it, it follows no setpoint
    last_seen_t = np.zeros(n)  # when the law last got each vehicle's position
    last_setpoint_t = np.zeros(n)
    react = REACTIONS[reaction](scenario)
    flyon = react if isinstance(react, Continue) else None
    act: list[int] | None = None  # after a re-plan: the vehicles the formation flies (its rows), else all
    seg_t0 = 0.0  # mission time of the flown segment's t = 0
    wp_reached: list[float | None] = [None] * len(scenario.navigation.waypoints_m)  # mission time
    last_goal = 0
    pending = list(faults)
    fault_log: list[dict] = []
    gusts: list[tuple[float, int | None]] = []  # (end time, vehicle) of scripted gusts in force
    supervise = bool(faults) or links is not None
    sup_every = max(1, round(scenario.simulation.rate_hz / scenario.gcs.rate_hz))
    tracking_bad = np.zeros(n)  # seconds each vehicle has been off its command
    contacts: set[tuple[int, str]] = set()
    contact_events = 0
    contact_log: list[dict] = []
    impacts = 0
    obstacles_ned = _obstacles_ned(scenario) if quad else None
    radii = np.array([o.radius_m for o in scenario.workspace.obstacles], dtype=float)
    seen = fleet.positions().copy()
    v_cmd = np.zeros((n, 3))
    last_sent = np.zeros((n, 3))  # the last command each vehicle received (ENU)
    abort_t: float | None = None
    react_t: float | None = None  # when the reaction first took over (the loss or breach held)
    hard_impact = _hard_impact_m_s()
    human_profile = bool(scenario.human.profile)
    edge_i, edge_j, d_star = ctrl.spec.edge_i, ctrl.spec.edge_j, ctrl.spec.bounds.d_star
    est_ratio_max = 0.0
    no_human = np.zeros(3)
    silent = np.zeros(n, dtype=bool)
    any_silent = False
    k = 0
    while True:
        truth = fleet.positions()
        # -- scripted faults due now -------------------------------------------------------------
        while pending and pending[0].t_s <= t + 1e-9:
            f = pending.pop(0)
            fault_log.append({"t_s": t, "kind": f.kind, "vehicle": f.vehicle})
            if f.kind == "silent":
                silent_until[f.vehicle] = np.inf if f.duration_s is None else t + f.duration_s
            elif f.kind == "motor":
                assert quad is not None and f.vehicle is not None
                health = quad.fleet.motor_health[f.vehicle]
                health[f.motor] = f.thrust_factor
                quad.fleet.set_motor_health(f.vehicle, health)
            elif f.kind == "mode":  # a pilot took over: the vehicle holds and the ground station sees it at once
                assert f.vehicle is not None  # Fault checks it for every kind but gust
                if quad is not None:
                    quad.fleet.hold(f.vehicle)
                piloted[f.vehicle] = True
                react.start(t, {f.vehicle}, f"vehicle {f.vehicle} switched to {f.mode}")
            elif f.kind == "gust":
                assert quad is not None and f.velocity_m_s is not None
                g = f.velocity_m_s
                for i in range(n) if f.vehicle is None else (f.vehicle,):
                    quad.fleet.set_wind_offset(i, (g[1], g[0], -g[2]))
                gusts.append((t + (f.duration_s or 0.0), f.vehicle))
        if gusts and quad is not None:
            for end, veh in [gz for gz in gusts if gz[0] <= t]:
                for i in range(n) if veh is None else (veh,):
                    quad.fleet.set_wind_offset(i, (0.0, 0.0, 0.0))
                gusts.remove((end, veh))
        if faults:
            silent = silent_until > t
            any_silent = bool(silent.any())
        # -- what the law sees -------------------------------------------------------------------
        if links is None and not any_silent:
            seen = truth if noise_rng is None else truth + noise_rng.normal(0.0, dist_.position_noise_m, (n, 3))
            last_seen_t[:] = t
        else:
            sample = truth if noise_rng is None else truth + noise_rng.normal(0.0, dist_.position_noise_m, (n, 3))
            got, rows = links.telemetry(t, sample, silent) if links is not None else (~silent, sample)
            seen = np.where(got[:, None], rows, seen)
            last_seen_t[got] = t
        u = human_velocity_at(scenario, t) if human_profile else no_human
        if act is not None and flyon is not None:  # a heard lost vehicle moves its spheres (a moving obstacle)
            flyon.follow_lost(seen, t - last_seen_t < 0.5 * sf.stale_telemetry_s)
        out = ctrl.step(t, seen if act is None else seen[act], u, dt)
        if flyon is not None and out.waypoint_index != last_goal:  # a waypoint reached: note it in mission time
            last_goal = out.waypoint_index  # (the law's clock counts from its segment's t = 0)
            for wi, x in enumerate(out.waypoints_reached_s):
                if x is not None and wp_reached[wi] is None:
                    wp_reached[wi] = x + seg_t0
        ratio = out.max_bound_ratio  # what the law saw (the supervisor acts on it)
        if not react.active:
            if seen is truth:
                true_ratio, true_violations = ratio, out.violations
            else:  # noise, loss or a silent vehicle: the figures are the truth's, not the law's estimates
                true_ratio, true_violations = _true_bound_ratio(truth if act is None else truth[act], edge_i,
                                                                edge_j, d_star, out)
                if ratio > est_ratio_max:
                    est_ratio_max = ratio
            if true_ratio > log.step_ratio_max:
                log.step_ratio_max = true_ratio
            log.violations += true_violations
        if human_profile and np.any(u):
            human_s += dt
        if k % log_every == 0:
            log.t.append(t)
            log.positions.append(truth.copy())
            log.commands.append(out.velocity_enu.copy() if act is None or flyon is None
                                else flyon.formation_commands(out.velocity_enu))  # scenario order, every vehicle
            log.human_u.append(u.copy())
            log.human_r.append(out.human_weight)
            log.edge_dist.append(out.distance_m)
            log.edge_err.append(out.error_m)
            log.rho_low.append(out.rho_low_m)
            log.rho_up.append(out.rho_up_m)
            if bar:
                bar.update(min(t, limit_s), waypoint=min(out.waypoint_index + 1, len(scenario.navigation.waypoints_m)),
                           ratio=f"{ratio:.2f}")
        # -- the supervisor: lost, faulty and breaching vehicles (at the ground station's rate) ----
        if quad is not None and obstacles_ned is not None:
            now = quad.fleet.contacts(obstacles_ned, radii)
            if now or contacts:
                now_set = set(now)
                new_contacts = now_set - contacts
                contact_events += len(new_contacts)
                contact_log += [{"t_s": round(t, 3), "vehicle": int(i), "with": what}
                                for i, what in sorted(new_contacts)]
                contacts = now_set
        # (also after an abort: a vehicle found lost then is one the landing need not wait for)
        if supervise and k % sup_every == 0:
            lost = {i for i in range(n) if t - last_seen_t[i] > sf.stale_telemetry_s}
            if quad is not None:
                tilt = np.degrees(np.abs(quad.fleet.euler_rad[:, :2])).max(axis=1)
                lost |= {i for i in range(n) if tilt[i] > sf.max_tilt_deg}
                err = quad.fleet.vel_ned[:, _SWAP_XY] * [1.0, 1.0, -1.0] - v_cmd
                # off its command, or spinning while commanded no yaw rate (a weak rotor's yaw torque), as
                # the ground station's tracking check (gcs.mission._tracking)
                off = (np.hypot(err[:, 0], err[:, 1]) > sf.tracking_error_xy_m_s) | (
                    np.abs(err[:, 2]) > sf.tracking_error_z_m_s) | (
                    np.abs(quad.fleet.rates_frd[:, 2]) > sf.max_yaw_rate_rad_s)
                tracking_bad = np.where(off & ~held & ~piloted, tracking_bad + sup_every * dt, 0.0)
                lost |= {i for i in range(n) if tracking_bad[i] > sf.tracking_time_s}
            lost -= react.gone  # lost before and out of the formation: handled
            if lost:
                react.start(t, lost, "vehicle(s) " + ", ".join(map(str, sorted(lost))) + " lost or faulty")
        if ratio >= sf.land_bound_ratio and not react.active:
            rows = np.flatnonzero(out.bound_ratio >= sf.land_bound_ratio)  # the breaching edges' vehicles
            about = {int(x) for x in np.concatenate([out.edge_i[rows], out.edge_j[rows]])}
            react.start(t, set(), f"bound ratio {ratio:.2f} >= land_bound_ratio {sf.land_bound_ratio}",
                        about if act is None else {act[x] for x in about})
        if react.active and react_t is None:
            react_t = t  # the formation is judged up to here (then: the reaction's, or a new segment's)
        if react.aborted and abort_t is None:
            abort_t = t
            limit_s = max(limit_s, t + LAND_TIMEOUT_S)
        if out.mission_complete and done_at is None and not react.active:
            done_at = t
        if done_at is not None and t >= done_at + scenario.navigation.hold_after_last_s:
            break
        if react.active and quad is not None and react.done(quad.fleet.landed):
            break
        if t >= limit_s:
            break
        # -- commands to the vehicles ----------------------------------------------------------
        if react.active:
            v_cmd = react.commands(ReactionView(t, seen, last_seen_t, last_sent, last_setpoint_t,
                                                t - last_seen_t < 0.5 * sf.stale_telemetry_s,
                                                None if quad is None else quad.fleet.landed,
                                                out.waypoint_index, wp_reached if flyon is not None
                                                else out.waypoints_reached_s))
            resumed = flyon.take_resume() if flyon is not None else None
            if resumed is not None:  # the re-planned formation flies from the next step, a new t = 0
                assert flyon is not None
                ctrl, act, seg_t0 = resumed.controller, resumed.vertices, t
                edge_i, edge_j, d_star = ctrl.spec.edge_i, ctrl.spec.edge_j, ctrl.spec.bounds.d_star
                limit_s += flyon.resumed_after_s  # the recovery's time is not the mission's
                for i in flyon.gone:  # out of the formation: no longer judged for tracking
                    tracking_bad[i] = 0.0
        elif act is None:
            v_cmd = out.velocity_enu
        else:
            assert flyon is not None
            v_cmd = flyon.formation_commands(out.velocity_enu)
        if quad is not None and (links is not None or any_silent or react.active or act is not None
                                 or (faults and piloted.any())):
            got, rows = links.setpoints(t, v_cmd, silent) if links is not None else (~silent, v_cmd)
            if flyon is not None:  # a LAND command reaches a vehicle a pilot had (the mode command wins)
                for i in flyon.landing:
                    if piloted[i] and got[i]:
                        piloted[i] = False
                        held[i] = True  # set to velocity control below, as after its own timeout hold
            got &= ~piloted
            for i in map(int, np.flatnonzero(got & held)):  # a new setpoint ends a vehicle's own timeout hold
                held[i] = False
                quad.fleet.set_mode(i, quad.Mode.VELOCITY)
            if got.any():
                v_ned = rows[:, _SWAP_XY]
                v_ned[:, 2] *= -1.0
                quad.fleet.set_velocity_targets(v_ned, mask=got)
                last_sent = np.where(got[:, None], rows, last_sent)
            last_setpoint_t[got] = t
            for i in range(n):  # the vehicle's own setpoint timeout: brake and hover
                if not held[i] and not piloted[i] and t - last_setpoint_t[i] > sf.setpoint_timeout_s:
                    held[i] = True
                    quad.fleet.hold(i)
            quad.fleet.advance(dt)
        else:
            fleet.apply(v_cmd, dt)
            last_sent = v_cmd
            last_setpoint_t[:] = t
        if quad is not None and k % log_every == 0:  # the touchdown speed is kept until the next contact
            impacts = max(impacts, int(np.sum(quad.fleet.touchdown_speed_m_s > hard_impact)))
        k += 1
        t = k * dt  # no drift from summing dt
    if bar:
        bar.close()

    traj = Trajectory(np.array(log.t), np.array(log.positions))
    summary = summarize(traj, scenario, t_engage_s=0.0, t_end_s=abort_t if flyon is None else react_t,
                        source="truth", human_input_s=human_s)
    if abort_t is not None:  # the formation was dissolved on purpose after the abort: judged up to it
        summary["mission_complete"] = False
    # the logged samples can miss a peak between them: report the worst over every control step
    summary["max_bound_ratio"] = max(summary["max_bound_ratio"], log.step_ratio_max)
    segments = None
    if flyon is not None:
        # (the ground station's words: "completed", or "land_all: <why>"; out of time it lands too)
        segments = flyon.segments_doc("completed" if done_at is not None and abort_t is None
                                      else f"land_all: {react.reason}" if abort_t is not None
                                      else "land_all: the mission did not complete within "
                                           f"simulation.max_duration_s ({scenario.simulation.max_duration_s:g} s)")
        summary["losses"] = flyon.losses
        summary["flying_at_end"] = [int(i) for i in flyon.vertices]
        summary["reaction_events"] = flyon.events
        summary["segments"] = len(flyon.segments)
        if len(flyon.segments) > 1:
            # after a re-plan the figures are the segments' (each on its own restarted bounds; waypoints by the
            # centroid of the vehicles still flying), as the ground station's, not the first graph's
            from rundir import summarize_segments
            from scenario.adapt import figure_spec

            by_seg = summarize_segments(traj, figure_spec(scenario), segments, t_engage_s=0.0, t_end_s=abort_t,
                                        source="truth", contact_distance_m=2 * scenario.vehicles.radius_m)
            summary.update(by_seg)
            seg_max = by_seg["max_bound_ratio"]
            summary["max_bound_ratio"] = max(log.step_ratio_max, seg_max if seg_max is not None else 0.0)
            if abort_t is not None:
                summary["mission_complete"] = False
    summary["bound_violations"] = log.violations
    if links is not None or noise_rng is not None or faults:
        summary["max_bound_ratio_estimate"] = est_ratio_max  # the law's own view, with its stale or noisy inputs
    summary["model"] = model
    summary["control_rate_hz"] = scenario.simulation.rate_hz
    summary["seed"] = int(seed)
    summary["contacts"] = contact_events
    summary["contact_events"] = contact_log[:20]
    summary["ground_impacts"] = impacts
    summary["abort_t_s"] = abort_t
    summary["abort_reason"] = react.reason
    summary["reaction"] = react.name
    summary["faults"] = fault_log
    if contact_events or impacts:
        summary["outcome"] = Outcome.CONTACT
    elif abort_t is not None:
        summary["outcome"] = Outcome.ABORTED_SAFELY
    else:
        summary["outcome"] = Outcome.COMPLETE if summary["mission_complete"] else Outcome.INCOMPLETE
    if links is not None:
        summary["link_counters"] = links.counters()
    if write:
        if out_dir is None:
            raise ValueError("write=True needs an out_dir")
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_csvs(out_dir, scenario, log, segments)
        if segments is not None:
            write_segments(out_dir / SEGMENTS_JSON, segments)
        write_summary(out_dir / SUMMARY_JSON, summary)
        if scenario_text is not None:
            (out_dir / SCENARIO_YAML).write_text(scenario_text)
        else:
            shutil.copyfile(scenario.path, out_dir / SCENARIO_YAML)
        if plots:
            from formation.report import write_plots

            write_plots(out_dir)
    return SimulationResult(summary, out_dir if out_dir is not None else Path(), log)


def _true_bound_ratio(p: np.ndarray, i: np.ndarray, j: np.ndarray, d_star: np.ndarray, out: Any
                      ) -> tuple[float, int]:
    """The max bound ratio and the number of edges outside their bounds of the true positions ``p``, against
    the bounds the law used at this step (``control.ppc.bound_ratio``)."""
    e = np.linalg.norm(p[i] - p[j], axis=-1) - d_star
    rl, ru = out.rho_low_m, out.rho_up_m
    r = np.where(e >= 0, e / ru, -e / rl)
    return float(r.max()) if len(r) else 0.0, int(np.count_nonzero((e <= -rl) | (e >= ru)))


def _hard_impact_m_s() -> float:
    from sim.autopilot.land_detector import HARD_IMPACT_M_S

    return HARD_IMPACT_M_S


def _obstacles_ned(scenario: Scenario) -> np.ndarray:
    from mavio.geo import enu_to_ned

    c = np.array([o.center_m for o in scenario.workspace.obstacles], dtype=float).reshape(-1, 3)
    return enu_to_ned(c)


class _Links:
    """Each vehicle's telemetry and setpoint links, one packet per control step each way; a silent
    vehicle's packets are lost both ways. Loss alone is drawn for all vehicles in one call (independent
    drops, the model of :class:`sim.impair.Impairment` without its per-packet Python); any delay, jitter,
    outage, duplication or reordering flies one seeded Impairment per vehicle and direction."""

    def __init__(self, n: int, spec: ImpairmentSpec, seed: int) -> None:
        self.n = n
        self.loss = spec.loss
        self.loss_only = not any((spec.burst_loss_mean_s, spec.delay_ms, spec.jitter_ms, spec.duplicate,
                                  spec.reorder))
        self.rng = np.random.default_rng([seed, 11])
        self.down = [Impairment(spec, seed=[seed, i, 0]) for i in range(n)]
        self.up = [Impairment(spec, seed=[seed, i, 1]) for i in range(n)]
        self._counts = {"packets": 0, "dropped": 0, "delivered": 0}
        self._last = {0: np.zeros((n, 3)), 1: np.zeros((n, 3))}

    def _pass(self, way: int, t: float, rows: np.ndarray, silent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(delivered now (n,) bool, the newest delivered row per vehicle (n, 3))."""
        if self.loss_only:
            got = (self.rng.random(self.n) >= self.loss) & ~silent
            c = self._counts
            c["packets"] += self.n - int(np.count_nonzero(silent))
            c["delivered"] += int(np.count_nonzero(got))
            c["dropped"] = c["packets"] - c["delivered"]
            return got, rows
        links = self.down if way == 0 else self.up
        got = np.zeros(self.n, dtype=bool)
        out = self._last[way]
        for i, link in enumerate(links):
            if not silent[i]:
                link.push(t, rows[i].copy())
            due = link.pop_due(t)
            if due:
                got[i] = True
                out[i] = due[-1]  # the newest delivered packet is what counts
        return got, out.copy()

    def telemetry(self, t: float, positions: np.ndarray, silent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._pass(0, t, positions, silent)

    def setpoints(self, t: float, v: np.ndarray, silent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._pass(1, t, v, silent)

    def counters(self) -> dict[str, int]:
        if self.loss_only:
            return dict(self._counts)
        out: dict[str, int] = {}
        for link in self.down + self.up:
            for key, val in link.counters.items():
                out[key] = out.get(key, 0) + int(val)
        return out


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


def _write_csvs(out: Path, scenario: Scenario, log: RunLog, segments: dict[str, Any] | None = None) -> None:
    t = np.array(log.t)
    p = np.array(log.positions)
    write_trajectory_csv(out / TRAJECTORY.name, t, p)
    write_commands_csv(out / COMMANDS.name, t, np.array(log.commands), np.array(log.human_u), np.array(log.human_r))
    if segments is not None and len(segments["segments"]) > 1:
        # re-planned: each segment's edges and restarted bounds, from the truth (the segment column marks them)
        from scenario.adapt import figure_spec

        write_edge_rows_csv(out / EDGES.name, segment_edge_rows(t, p, figure_spec(scenario), segments))
        return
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
