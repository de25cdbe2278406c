"""The mission state machine of ``formation gcs``.

connect -> telemetry -> health -> mode -> arm + take-off -> climb -> (PX4: pre-stream, OFFBOARD) ->
hover at the initial positions -> PPC bounds at t = 0 -> engaged (waypoints) -> hold at the last ->
land -> disarm. Every transition is logged with its reason.

Any failure (a refused or unanswered command, a timeout, a safety decision, Ctrl-C / SIGTERM)
takes every vehicle to a safe state: hold (keep streaming position-hold setpoints for a few
seconds), then land all, wait until they are down, disarm. Setpoints are only ever sent by the
control tick, so nothing streams once the ground station stops; the autopilots' own setpoint
timeouts (ArduPilot GUID_TIMEOUT, PX4 COM_OF_LOSS_T) then stop the vehicles.

Re-attach: a ground station that finds vehicles already armed (the previous one was killed) never
arms or takes off: it logs each armed vehicle with why it counts as airborne (EXTENDED_SYS_STATE
landed_state, altitude above home, HEARTBEAT system_status), requests telemetry, holds where they
are for ``hold_before_land_s``, lands every armed vehicle and disarms it (exit code 1 when all are
down, 4 otherwise; ``reattached: true`` in summary.json).

Lost and faulty vehicles (see :mod:`gcs.supervisor`): every one makes the others hold, then all land.
A vehicle that cannot fly (tilted, spinning, off its velocity command: a motor loss) is landed
first while the others hold ``safety.land_clearance_m`` horizontally clear of it; then the others land.
A vehicle we no longer hear (position older than ``LATE_POSITION_S`` when the hold begins, or one
whose last report predates the hold and that goes quiet during it) may still fly its last formation
setpoint: the others move with its predicted path until its own setpoint timeout stops it
(:class:`Escort`), then hold at least ``land_clearance_m`` horizontally clear of where it stopped, and
land only once they are clear (they come down vertically; it may hover there until its failsafe).
Commands to the vehicles are retried at least ``MIN_RETRIES`` times with the ACK timeout in the
vehicle's clock (:mod:`gcs.adapters`), so a lossy link does not fail a take-off or a landing.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import enum
import logging
import math
import multiprocessing
import signal
import time
from collections import deque
from collections.abc import Collection
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from control.checks import CheckSpec
from control.frames import world_to_heading_frd
from control.law import ControlOutput, FormationController
from control.ppc import distance_uncertainty
from control.replan import ready as replan_ready
from control.replan import replan, restart_check
from gcs.adapters import SETPOINT_MSG_ID, Autopilot, VehicleTimeoutError, adapter_for, velocity_payloads, wait_until
from gcs.commands import CommandError
from gcs.links import send_payload_rows
from gcs.loop import Pacer, goto_velocity, saturate, separate
from gcs.replanning import (
    Recovery,
    isolation,
    keep_out_radius,
    recovery,
    resume_goal,
    segment_record,
    shape_goal,
    straight_move_clearance,
)
from gcs.setpoint_timeout import SetpointTimeoutError, SetpointTimeouts
from gcs.station import GroundStation, StartupError
from gcs.status import StatusLine
from gcs.supervisor import LATE_POSITION_S, Level, Supervisor, VehicleHealth
from gcs.vehicle import MAV_LANDED_STATE_ON_GROUND, VehicleState, fleet_positions, fleet_yaws
from gcs.view_feed import ViewFeed
from rundir import (
    SEGMENTS_JSON,
    SUMMARY_JSON,
    TRAJECTORY,
    RunDirWriter,
    load_trajectory,
    summarize,
    summarize_segments,
    write_segments,
    write_summary,
)
from scenario.adapt import check_spec, figure_spec
from scenario.model import Scenario

log = logging.getLogger("gcs.mission")


CONFIRM_SILENT_POSITIONS = 5  # see Mission.position_ages
LOCKSTEP_SILENT_WALL_S = 3.0  # lockstep: a simulator that sends nothing for this long has died
# lockstep: ticks this late are flown, not skipped, and are no reason to hold: the simulator waits for
# us, and what we see of its clock jumps by up to its lead (0.25 s) + a tick
LOCKSTEP_LATE_TOLERANCE_S = 0.3


class Phase(enum.Enum):
    CONNECT = "connect"
    TELEMETRY = "telemetry"
    HEALTH = "health"
    MODE = "mode"
    ARM_TAKEOFF = "arm+takeoff"
    CLIMB = "climb"
    OFFBOARD = "offboard"
    HOVER = "hover"
    CHECK = "check"
    ENGAGED = "engaged"
    HOLD_LAST = "hold-last"
    ISOLATE = "isolate"  # on_vehicle_loss continue: holding clear of a lost vehicle, re-planning
    ABORT_HOLD = "abort-hold"
    LAND = "land"
    DISARM = "disarm"
    DONE = "done"


class ExitCode(enum.IntEnum):
    OK = 0  # mission complete, every vehicle landed and disarmed
    ABORTED = 1  # mission aborted (safety, command failure), every vehicle landed and disarmed
    USAGE = 2  # bad arguments or scenario file
    STARTUP = 3  # could not start (links, vehicles missing or duplicated, not ready): nothing flew
    NOT_LANDED = 4  # some vehicle could not be confirmed landed and disarmed
    INTERRUPTED = 130  # Ctrl-C / SIGTERM; every vehicle landed and disarmed


BRAKE_MAX_S = 3.0  # escort: the others brake for at most this long after a lost vehicle's predicted stop
BRAKE_DONE_M_S = 0.1  # ... or until every one of them is this slow
HOVER_SLACK_M = 0.2  # a vehicle holding within this of its clearance target counts as clear of a lost one
PRESTREAM_MIN_SETPOINTS = 5  # setpoints streamed (ticks) before the switch to OFFBOARD, whatever the duration


@dataclass
class Escort:
    """The others moving with a lost vehicle's predicted path (see Mission._plan_escort)."""

    lost_vehicle: int
    velocity: np.ndarray  # ENU m/s it keeps until t_stop
    t_start: float  # vehicle s
    t_stop: float  # vehicle s: its setpoint timeout runs out (its last report + the timeout)
    start: np.ndarray  # (n, 3) positions at t_start
    lost: list[int]


@dataclass(frozen=True)
class LostVehicle:
    """Where a vehicle we no longer hear is predicted to stop (its last setpoint, then its timeout)."""

    velocity: np.ndarray  # ENU m/s it flies until t_stop
    t_stop: float  # vehicle s
    stop_enu: np.ndarray  # where it comes to rest: last report + velocity to t_stop + braking distance


def _has_pose(v: VehicleState) -> bool:
    return v.clock.valid and v.position_enu is not None and v.yaw_ned_rad is not None


def _ready(a: Autopilot, v: VehicleState, need_ekf: bool) -> bool:
    return not a.readiness(v, need_ekf)


def _not_ready_text(a: Autopilot, v: VehicleState, need_ekf: bool) -> str:
    return "; ".join(a.readiness(v, need_ekf))


def _above(v: VehicleState, altitude_m: float) -> bool:
    return (v.relative_alt_m or 0.0) >= altitude_m


def _altitude_text(v: VehicleState) -> str:
    return f"at {v.relative_alt_m} m"


class MissionAbort(Exception):
    def __init__(self, level: Level, reason: str) -> None:
        self.level = level
        self.reason = reason
        super().__init__(reason)


@dataclass(frozen=True)
class MissionOptions:
    autopilot: str = "auto"  # auto | ardupilot | px4
    discover_timeout_s: float = 30.0  # wall seconds for every vehicle's first heartbeat
    hover_speed_m_s: float = 1.0  # speed limit while flying to the hover positions and holding
    hover_gain_per_s: float = 0.8
    hover_settle_s: float = 1.0  # all inside hover_tolerance_m for this long
    hold_before_land_s: float = 3.0  # abort: hold this long, then land
    climb_fraction: float = 0.8  # take-off counts as done at this fraction of the altitude
    land_speed_m_s: float = 0.5  # for the landing timeout only
    predict_ahead_ticks: float = 1.0  # latency compensation: positions predicted this many ticks ahead
    keep_setpoint_timeout: bool = False  # keep each vehicle's GUID_TIMEOUT / COM_OF_LOSS_T (judged, not set)
    lockstep: bool = False  # with `formation sim --lockstep`: the clock is the newest reported vehicle time


class Mission:
    def __init__(self, scenario: Scenario, station: GroundStation, controller: FormationController,
                 run_dir: RunDirWriter | None = None,
                 options: MissionOptions | None = None, status: StatusLine | None = None) -> None:
        self.scenario = scenario
        self.station = station
        self.ctrl = controller
        self.run_dir = run_dir
        self.opt = options or MissionOptions()
        self.status = status
        self.human = station.human
        self.supervisor = Supervisor(scenario.safety, scenario.workspace)
        self.phase = Phase.CONNECT
        self.vehicles: list[VehicleState] = []
        self.adapters: list[Autopilot] = []
        self.pacer: Pacer | None = None
        self.stream_mode: str | None = None  # None, "hover", "hold", "formation"
        self.hold_positions: np.ndarray | None = None
        self.hover_targets: np.ndarray | None = None
        self.supervise = False
        self.check_modes = False
        self.t_engage: float | None = None  # leader clock at the first formation tick (t = 0 of rho)
        self.t_first_tick: float | None = None
        self.t_land: float | None = None  # mission time when landing began
        self.complete_t: float | None = None
        self.waypoints_reached: list[float | None] = [None] * len(scenario.navigation.waypoints_m)
        self.last_out: ControlOutput | None = None
        self.human_input_s = 0.0
        self.max_bound_ratio = 0.0
        self.abort: MissionAbort | None = None
        self.interrupted = False
        self.result_reason = ""
        self._abort_event = asyncio.Event()
        self._log_trajectory = True
        self.need_ekf: list[bool] = []
        self.summary: dict[str, Any] | None = None
        self.faulty = set()
        self.lost: dict[int, LostVehicle] = {}  # vehicles we stopped hearing during a hold (index -> prediction)
        self.t_hold: float | None = None  # vehicle s: the safe-state hold began
        # (vehicle s, commanded ENU velocities) of the last TRACK_WINDOW_S, and per vehicle since when and
        # how it has not followed them
        self._cmd_hist: deque[tuple[float, np.ndarray]] = deque()
        self._off_since: list[float | None] = []
        self._off_what: list[str] = []
        self.setpoint_timeouts = SetpointTimeouts(scenario.safety.setpoint_timeout_s, self.opt.keep_setpoint_timeout,
                                                  self.event)
        # on_vehicle_loss continue (issue 15): who flies the formation (original indices, its leader first),
        # who gets setpoints, which lost vehicles are confirmed down, and the formation's segments
        self.active: list[int] = []
        self.commanded: set[int] = set()
        self.down: set[int] = set()
        self.formation_spec: CheckSpec | None = None
        self.segments: list[dict[str, Any]] = []
        self.losses: list[dict[str, Any]] = []
        self.recovering = False
        self.move_targets: np.ndarray | None = None  # stream "move": the isolation translation's targets
        self._seg_t0 = 0.0  # mission time of the current segment's t = 0
        self._restart_pending = False
        self._fly_on_task: asyncio.Task | None = None

    # -- logging ------------------------------------------------------------------------------
    def mission_time(self) -> float | None:
        if self.t_engage is None or not self.vehicles:
            return None
        return self.vehicles[0].clock.now_s() - self.t_engage

    def _mission_clock(self) -> tuple[float, int] | None:
        t = self.mission_time()
        if t is None:
            return None
        return t, int(self.vehicles[0].clock.now_s() * 1000)

    def event(self, text: str) -> None:
        t = self.mission_time()
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()) + f".{int(time.time() * 1000) % 1000:03d}Z"
        line = f"{stamp} t={t:+.2f}s {text}" if t is not None else f"{stamp} {text}"
        if self.run_dir is not None:
            self.run_dir.event(line)
        log.info("%s", text)

    def _enter(self, phase: Phase, reason: str) -> None:
        self.event(f"phase {self.phase.value} -> {phase.value}: {reason}")
        self.phase = phase

    def flag_abort(self, level: Level, reason: str) -> None:
        """Ask the mission to go to a safe state (first reason wins; a LAND request upgrades a HOLD)."""
        if self.abort is None:
            self.abort = MissionAbort(level, reason)
            self.event(f"abort ({level.name}): {reason}")
            self._abort_event.set()
        elif level > self.abort.level:
            self.abort = MissionAbort(level, self.abort.reason + "; then " + reason)
            self.event(f"abort escalated to {level.name}: {reason}")

    def request_stop(self, signame: str) -> None:
        if self.interrupted:
            self.event(f"{signame} again: already holding/landing, please wait")
            return
        self.interrupted = True
        self.flag_abort(Level.HOLD, f"{signame}: hold, land, disarm, exit")

    # -- run ----------------------------------------------------------------------------------
    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        for sig, name in ((signal.SIGINT, "Ctrl-C"), (signal.SIGTERM, "SIGTERM")):
            try:
                loop.add_signal_handler(sig, self.request_stop, name)
            except (NotImplementedError, RuntimeError, ValueError):
                pass  # not the main thread (tests)
        status_task = asyncio.create_task(self._status_loop(), name="status")
        try:
            return await self._run()
        finally:
            self._stop_replanner()
            status_task.cancel()
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.remove_signal_handler(sig)
                except (NotImplementedError, RuntimeError, ValueError):
                    pass
            if self.status is not None:
                self.status.show(self.status_text(), force=True)
                self.status.end()

    async def _run(self) -> int:
        self.event(f"connecting to {len(self.station.system_ids)} vehicles "
                   f"{list(self.station.system_ids)} on {', '.join(link.url for link in self.station.links)}")
        try:
            disc = asyncio.create_task(self.station.discover(self.opt.discover_timeout_s))
            stop = asyncio.create_task(self._abort_event.wait())
            await asyncio.wait({disc, stop}, return_when=asyncio.FIRST_COMPLETED)
            if not disc.done():
                disc.cancel()
                self.result_reason = self.abort.reason if self.abort else "stopped"
                self.event(f"stopped before every vehicle was found: {self.result_reason}")
                self._write_summary()
                return ExitCode.INTERRUPTED if self.interrupted else ExitCode.STARTUP
            stop.cancel()
            self.vehicles = disc.result()
            self.active = list(range(len(self.vehicles)))
            self.commanded = set(self.active)
            self._off_since = [None] * len(self.vehicles)
            self._off_what = [""] * len(self.vehicles)
            if self.opt.lockstep:
                for v in self.vehicles:
                    v.clock.table.lockstep = True
                self.event("lockstep: the vehicles' clock is the newest time they reported (formation sim "
                           "--lockstep waits for this ground station)")
            self.adapters = [adapter_for(v.autopilot, self.opt.autopilot, self.station.commander)
                             for v in self.vehicles]
        except (StartupError, ValueError) as exc:
            stop.cancel()
            self.result_reason = str(exc)
            self.event(f"start-up failed: {exc}")
            self._write_summary()
            return ExitCode.STARTUP
        self.station.started = True
        self.station.mission_clock = self._mission_clock
        for v, a in zip(self.vehicles, self.adapters, strict=True):
            self.event(f"vehicle {v.sysid}: {a.name} strategy, mode {a.mode_name(v)}, "
                       f"{'armed' if v.armed else 'disarmed'}")
        already = [v.sysid for v in self.vehicles if v.armed]
        if already:
            return await self._reattach(already)

        fly = asyncio.create_task(self._fly(), name="fly")
        stop = asyncio.create_task(self._abort_event.wait())
        ticker: asyncio.Task | None = None
        completed = False
        try:
            await asyncio.wait({fly, stop}, return_when=asyncio.FIRST_COMPLETED)
            if fly.done() and fly.exception() is None and self.abort is None:
                completed = True
            elif fly.done() and (failure := fly.exception()) is not None:
                if isinstance(failure, MissionAbort):
                    self.flag_abort(failure.level, failure.reason)
                else:
                    self.flag_abort(Level.HOLD, f"{type(failure).__name__}: {failure}")
            else:
                fly.cancel()
                try:
                    await fly
                except BaseException:  # noqa: BLE001 - cancelled on purpose
                    pass
        finally:
            stop.cancel()
        ticker = self._ticker_task
        airborne_ever = any(v.armed for v in self.vehicles) or self._armed_any
        if completed:
            self.result_reason = "mission complete"
            landed = await self._safe_down(Level.LAND, "mission complete")
        else:
            assert self.abort is not None
            self.result_reason = self.abort.reason
            landed = await self._safe_down(self.abort.level, self.abort.reason)
        self._stop_replanner()
        await self.setpoint_timeouts.restore(self.vehicles, self.adapters)
        if ticker is not None:
            ticker.cancel()
        self._write_summary()
        self._enter(Phase.DONE, f"{self.result_reason}; "
                                f"{'all vehicles landed and disarmed' if landed else 'NOT all vehicles landed'}")
        if not landed:
            return ExitCode.NOT_LANDED
        if completed:
            return ExitCode.OK
        if self.interrupted:
            return ExitCode.INTERRUPTED
        return ExitCode.ABORTED if airborne_ever else ExitCode.STARTUP

    _ticker_task: asyncio.Task | None = None
    _armed_any = False

    async def _reattach(self, armed: list[int]) -> int:
        """Started while vehicles are armed (a previous ground station died): never arm or take off;
        hold the airborne ones where they are, then land and disarm everything that is armed."""
        g = self.scenario.gcs
        vs, ads = self.vehicles, self.adapters
        local = self.scenario.vehicles.position_source == "local"
        self.reattached = True
        self._armed_any = True
        self.event(f"re-attach: vehicle(s) {armed} already armed (a previous ground station stopped?): "
                   "no arming, no take-off; hold, then land and disarm")
        try:
            await asyncio.gather(*[a.request_telemetry(v, g.rate_hz, local) for v, a in zip(vs, ads, strict=True)],
                                 return_exceptions=True)
            await self._all([wait_until(v, partial(_has_pose, v), 10.0, "position and attitude telemetry")
                             for v in vs])
        except (VehicleTimeoutError, CommandError) as exc:
            self.event(f"re-attach: {exc}; landing without a hold")
        for v, a in zip(vs, ads, strict=True):
            if v.armed:
                air = self._airborne_reason(v)
                self.event(f"re-attach: vehicle {v.sysid} armed, mode {a.mode_name(v)}, "
                           f"{'airborne: ' + air if air else 'on the ground'}")
        self.pacer = Pacer(vs[0].clock, g.rate_hz, LOCKSTEP_LATE_TOLERANCE_S if self.opt.lockstep else 0.0)
        self._ticker_task = asyncio.create_task(self._ticker(), name="control-tick")
        self.hold_positions = self.positions()
        if np.all(np.isfinite(self.hold_positions)):
            self.stream_mode = "hold"
        self.result_reason = f"re-attached to armed vehicle(s) {armed}: held, landed"
        self.setpoint_timeouts.start_reattach(vs, ads, self.scenario)
        landed = await self._safe_down(Level.HOLD, f"re-attach to armed vehicle(s) {armed}")
        await self.setpoint_timeouts.restore(vs, ads)
        self._ticker_task.cancel()
        self._write_summary()
        self._enter(Phase.DONE, f"{self.result_reason}; "
                                f"{'all vehicles landed and disarmed' if landed else 'NOT all vehicles landed'}")
        return ExitCode.ABORTED if landed else ExitCode.NOT_LANDED

    reattached = False
    faulty: set[int] = set()  # indices of vehicles that cannot fly (motor loss, loss of control)

    @staticmethod
    def _airborne_reason(v: VehicleState) -> str:
        """Why an armed vehicle counts as flying ('' = on the ground)."""
        if v.landed_state is not None and v.landed_state != MAV_LANDED_STATE_ON_GROUND:
            return f"EXTENDED_SYS_STATE landed_state {v.landed_state}"
        if v.relative_alt_m is not None and v.relative_alt_m > 0.3:
            return f"{v.relative_alt_m:.1f} m above home"
        if v.system_status == 4 and v.landed_state is None:
            return "HEARTBEAT system_status ACTIVE"
        return ""

    async def _all(self, coros: list) -> None:
        """Run per-vehicle steps concurrently; the first failure is raised after all have finished."""
        results = await asyncio.gather(*coros, return_exceptions=True)
        errors = [r for r in results if isinstance(r, BaseException)]
        for e in errors[1:]:
            self.event(f"also failed: {e}")
        if errors:
            raise errors[0]

    async def _fly(self) -> None:
        sc = self.scenario
        g = sc.gcs
        vs, ads = self.vehicles, self.adapters
        local = sc.vehicles.position_source == "local"

        self._enter(Phase.TELEMETRY, "all vehicles found; requesting telemetry (SET_MESSAGE_INTERVAL)")
        refused = await asyncio.gather(*[a.request_telemetry(v, g.rate_hz, local)
                                         for v, a in zip(vs, ads, strict=True)])
        self.need_ekf = []
        for v, a, r in zip(vs, ads, refused, strict=True):
            if r:
                self.event(f"vehicle {v.sysid}: refused optional telemetry {r}; readiness without it")
            self.need_ekf.append("EKF_STATUS_REPORT" in a.telemetry(g.rate_hz, local) and "EKF_STATUS_REPORT" not in r)
        for w in await asyncio.gather(*[a.gcs_sysid_warning(v, self.station.gcs_sysid)
                                         for v, a in zip(vs, ads, strict=True)]):
            if w:
                self.event(f"warning: {w}")
        await self._all([wait_until(v, partial(_has_pose, v), 10.0, "position and attitude telemetry")
                         for v in vs])
        self.pacer = Pacer(vs[0].clock, g.rate_hz, LOCKSTEP_LATE_TOLERANCE_S if self.opt.lockstep else 0.0)
        self._ticker_task = asyncio.create_task(self._ticker(), name="control-tick")

        self._enter(Phase.HEALTH, f"telemetry flowing; waiting up to {g.ready_timeout_s:g} s for readiness")
        await self._all([wait_until(v, partial(_ready, a, v, e), g.ready_timeout_s, "ready to arm",
                                    partial(_not_ready_text, a, v, e))
                         for v, a, e in zip(vs, ads, self.need_ekf, strict=True)])

        try:  # before any mode change or arming: a vehicle without its setpoint timeout does not fly
            await self.setpoint_timeouts.configure(vs, ads, sc)
        except SetpointTimeoutError as exc:
            raise MissionAbort(Level.HOLD, f"refusing to fly, nothing armed: {exc}") from None
        before = [(v, a) for v, a in zip(vs, ads, strict=True) if a.mode_before_arm]
        if before:
            self._enter(Phase.MODE, f"all ready; setting {before[0][1].offboard_mode_name} on "
                                    f"{[v.sysid for v, _ in before]}")
            await self._all([a.set_offboard(v) for v, a in before])

        self._enter(Phase.ARM_TAKEOFF, f"arming and taking off to {g.takeoff_altitude_m:g} m")
        await self._all([self._arm_takeoff(v, a) for v, a in zip(vs, ads, strict=True)])

        self._enter(Phase.CLIMB, "take-off accepted by all")
        climb_s = g.takeoff_altitude_m / 0.5 + 20.0
        target = self.opt.climb_fraction * g.takeoff_altitude_m
        await self._all([wait_until(v, partial(_above, v, target), climb_s, f"altitude {target:.1f} m",
                                    partial(_altitude_text, v))
                         for v in vs])

        after = [(v, a) for v, a in zip(vs, ads, strict=True) if not a.mode_before_arm]
        self.hold_positions = self.positions()
        self.stream_mode = "hold"
        if after:
            pre = max(a.prestream_s for _, a in after)
            self._enter(Phase.OFFBOARD, f"streaming setpoints {pre:g} s before {after[0][1].offboard_mode_name}")
            ticks0 = self.pacer.ticks if self.pacer is not None else 0
            await self.sleep_vehicle(pre + 0.2)
            # and at least PRESTREAM_MIN_SETPOINTS of them sent: a busy machine skips late ticks, and an
            # autopilot refuses OFFBOARD without a stream (seen: 2 setpoints in 1.2 s at speed-up 10, refused)
            if self.pacer is not None:
                pacer = self.pacer
                await wait_until(vs[0], lambda: pacer.ticks - ticks0 >= PRESTREAM_MIN_SETPOINTS, pre + 10.0,
                                 f"{PRESTREAM_MIN_SETPOINTS} setpoints streamed before the offboard mode")
            await self._all([a.set_offboard(v) for v, a in after])

        targets = sc.start_positions()
        self._enter(Phase.HOVER, "flying to the initial hover positions")
        self.hover_targets = targets
        self.stream_mode = "hover"
        self.supervise = True
        self.check_modes = True
        dist = float(np.max(np.linalg.norm(targets - self.positions(), axis=1)))
        hover_timeout = dist / self.opt.hover_speed_m_s * 2 + 30.0
        settle_since: list[float | None] = [None]

        def settled() -> bool:
            err = np.linalg.norm(self.positions() - targets, axis=1)
            now = vs[0].clock.now_s()
            if np.all(err <= g.hover_tolerance_m):
                since = settle_since[0] if settle_since[0] is not None else now
                settle_since[0] = since
                return now - since >= self.opt.hover_settle_s
            settle_since[0] = None
            return False

        await wait_until(vs[0], settled, hover_timeout, f"all within {g.hover_tolerance_m:g} m of their hover "
                         "positions", lambda: "errors " + np.array2string(
                             np.linalg.norm(self.positions() - targets, axis=1), precision=2))

        self._enter(Phase.CHECK, "hovering; checking the PPC bounds at t = 0")
        problems = self.ctrl.check_initial(self.positions())
        if problems:
            raise MissionAbort(Level.HOLD, "PPC bounds violated at t = 0: " + "; ".join(problems))

        # t = 0 of rho(t) is the first tick that flies the formation (_tick sets t_engage), not a tick
        # planned here: a tick skipped under load would otherwise start the run late
        self.ctrl.engage(0.0)
        self._start_replanner()
        self.formation_spec = check_spec(sc)
        edges0 = np.stack([self.ctrl.spec.edge_i, self.ctrl.spec.edge_j], 1)
        self.segments = [segment_record(0, 0.0, self.active, edges0, self.formation_spec.d_star, sc, "initial", [],
                                        "the scenario's formation")]
        self.stream_mode = "formation"
        self._enter(Phase.ENGAGED, f"formation engaged (its next tick is t = 0 of rho(t)); feed-forward "
                                   f"{sc.formation.feedforward}; {len(self.waypoints_reached)} waypoints")
        limit = sc.simulation.max_duration_s
        await wait_until(vs[0], lambda: self.complete_t is not None, limit, "last waypoint")
        self._enter(Phase.HOLD_LAST, f"last waypoint reached at t = {self.complete_t:.2f} s; holding "
                                     f"{sc.navigation.hold_after_last_s:g} s")
        await self.sleep_vehicle(sc.navigation.hold_after_last_s)

    async def _arm_takeoff(self, v: VehicleState, a: Autopilot) -> None:
        await a.arm(v)
        self._armed_any = True
        self.event(f"vehicle {v.sysid}: armed")
        await a.takeoff(v, self.scenario.gcs.takeoff_altitude_m)  # promptly: ArduCopter disarms after ~10 s
        self.event(f"vehicle {v.sysid}: take-off accepted")

    async def sleep_vehicle(self, seconds: float) -> None:
        v = self.vehicles[0]
        t0 = v.clock.now_s()
        await wait_until(v, lambda: v.clock.now_s() - t0 >= seconds, seconds + 1.0, "sleep")

    # -- safe state ---------------------------------------------------------------------------
    def _landed(self, v: VehicleState) -> bool:
        return (not v.armed) or v.landed_state == MAV_LANDED_STATE_ON_GROUND

    async def _safe_down(self, level: Level, reason: str) -> bool:
        vs, ads = self.vehicles, self.adapters
        if self._fly_on_task is not None and not self._fly_on_task.done():
            self._fly_on_task.cancel()  # a re-plan in progress must not resume the formation any more
            self.recovering = False
        airborne = [(v, a) for v, a in zip(vs, ads, strict=True) if v.armed]
        self.supervise = False
        if not airborne:
            self.stream_mode = None
            self.event(f"no vehicle is armed ({reason}); nothing to land")
            return True
        # an abort at LAND level holds too, but only as long as it takes to tell a vehicle that cannot
        # fly (a bound broken by a failing motor): landing it among the others would be worse
        hold_s = (self.opt.hold_before_land_s if level < Level.LAND
                  else self.scenario.safety.tracking_time_s + 0.5 if self.abort is not None else None)
        if hold_s is not None and any(a.in_offboard(v) for v, a in airborne):
            self._enter(Phase.ABORT_HOLD, f"{reason}: holding {hold_s:g} s before landing")
            self.hold_positions = self.positions()
            self.t_hold = self.vehicles[0].clock.now_s()
            self._escort = self._plan_escort()
            self.stream_mode = "hold"
            try:
                await self.sleep_vehicle(hold_s)
                await self._clear_of_lost_before_landing()
            except Exception as exc:
                self.event(f"hold interrupted: {exc}")
        self.t_land = self.mission_time()
        self._log_trajectory = False
        to_land = airborne
        faulty = [(v, a) for k, (v, a) in enumerate(zip(vs, ads, strict=True)) if k in self.faulty and v.armed]
        if faulty and self.stream_mode == "hold" and len(faulty) < len(airborne):
            await self._land_faulty_first(faulty)
            to_land = [(v, a) for v, a in airborne if v.armed and not self._landed(v)]
        self._enter(Phase.LAND, f"{reason}: landing {[v.sysid for v, _ in to_land]}")
        self.stream_mode = None  # setpoints would fight the landing
        results = await asyncio.gather(*[a.land(v) for v, a in to_land], return_exceptions=True)
        for (v, a), r in zip(to_land, results, strict=True):
            if isinstance(r, BaseException):
                self.event(f"vehicle {v.sysid}: land failed ({r}); retrying")
                try:
                    await a.land(v)
                except (CommandError, VehicleTimeoutError) as exc:
                    self.event(f"vehicle {v.sysid}: land failed again ({exc}); "
                               "relying on its own failsafe (setpoint timeout)")
        heights = [v.relative_alt_m or 0.0 for v, _ in airborne]
        timeout = max(heights) / self.opt.land_speed_m_s + 30.0
        ages = dict(zip([v.sysid for v in vs], self.position_ages(), strict=True))
        reachable = [(v, a) for v, a in to_land if ages[v.sysid] < self.scenario.safety.stale_telemetry_s]
        waits = await asyncio.gather(*[wait_until(v, partial(self._landed, v), timeout, "landed")
                                       for v, _ in reachable], return_exceptions=True)
        for (v, _), r in zip(reachable, waits, strict=True):
            if isinstance(r, BaseException):
                self.event(f"vehicle {v.sysid}: {r}")
        self._enter(Phase.DISARM, "landed" if all(self._landed(v) for v, _ in airborne) else "landing timed out")
        for (v, a) in airborne:
            if v.armed and self._landed(v):
                try:
                    await a.disarm(v)
                except (CommandError, VehicleTimeoutError) as exc:
                    self.event(f"vehicle {v.sysid}: disarm failed: {exc}")
        down = [v.sysid for v, _ in airborne if not v.armed]
        up = [v.sysid for v, _ in airborne if v.armed]
        self.event(f"disarmed: {down}" + (f"; NOT confirmed landed/disarmed: {up}" if up else ""))
        return not up

    async def _land_faulty_first(self, faulty: list[tuple[VehicleState, Autopilot]]) -> None:
        """A vehicle that cannot fly (motor loss) drifts while it comes down: land it first while the
        others keep holding, pushed at least safety.land_clearance_m horizontally clear of it."""
        ids = [v.sysid for v, _ in faulty]
        self.event(f"vehicle(s) {ids} cannot fly: landing them first; the others hold at least "
                   f"{self.scenario.safety.land_clearance_m:g} m clear of them")
        for (v, _), r in zip(faulty, await asyncio.gather(*[a.land(v) for v, a in faulty], return_exceptions=True),
                             strict=True):
            if isinstance(r, BaseException):
                self.event(f"vehicle {v.sysid}: land failed ({r})")
        timeout = max(v.relative_alt_m or 0.0 for v, _ in faulty) / self.opt.land_speed_m_s + 30.0
        waits = await asyncio.gather(*[wait_until(v, partial(self._landed, v), timeout, "landed")
                                       for v, _ in faulty], return_exceptions=True)
        down = [v.sysid for (v, _), w in zip(faulty, waits, strict=True) if not isinstance(w, BaseException)]
        self.event(f"vehicle(s) {down} down; landing the others" if down else
                   f"vehicle(s) {ids} not confirmed down within {timeout:.0f} s; landing the others anyway")

    # -- on_vehicle_loss continue: isolate, re-plan, restart, resume (issue 15) ----------------------
    def _begin_fly_on(self, reasons: str, declared: set[int], about: list[set[int]]) -> None:
        """The supervisor holds for reasons each ``about`` some vehicles (``declared``: those it says are
        lost): hold as for an abort; then, if lost vehicles explain every reason, fly on without them."""
        if self.recovering:
            return
        self.recovering = True
        self.event(f"vehicle loss: {reasons}; safety.on_vehicle_loss continue: hold, isolate, re-plan")
        self.hold_positions = self.positions()
        self.t_hold = self.vehicles[0].clock.now_s()
        self._escort = self._plan_escort()
        self.stream_mode = "hold"
        # the re-plan may take seconds (up to four formation checks on graphs that are not complete): start
        # it now for the vehicles that look lost, so that the hold is not lengthened by it when they are the ones
        self._loss_t = self.mission_time()
        ages = self.position_ages()
        suspects = frozenset(declared | {k for k in self.active if ages[k] > LATE_POSITION_S})
        self._early_plan = (suspects, self._start_replan(suspects)) if suspects else None
        self._fly_on_task = asyncio.create_task(self._fly_on(reasons, declared, about), name="fly-on")

    _early_plan: tuple[frozenset[int], asyncio.Future] | None = None
    _loss_t: float | None = None  # mission time the supervisor held for the loss being handled

    _replanner: concurrent.futures.ProcessPoolExecutor | None = None

    def _start_replanner(self) -> None:
        """on_vehicle_loss continue: a process for the re-planner, started (and its imports warmed) at
        engagement. A process, not a thread: its formation checks (seconds of Python and SciPy) would
        otherwise share the GIL with the control tick, which then comes late (seen: 3 s of vehicle time
        at speed-up 8 on a busy machine, and the timing watchdog landed everyone). Not niced: on a saturated
        machine a niced re-planner starved for minutes while the formation held."""
        if self._replanner is None and self.scenario.safety.on_vehicle_loss == "continue":
            self._replanner = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("spawn"))
            self._replanner.submit(replan_ready)  # start it and import the re-planner now, not at the first loss

    def _stop_replanner(self) -> None:
        if self._replanner is not None:
            self._replanner.shutdown(wait=False, cancel_futures=True)
            self._replanner = None

    def _start_replan(self, lost: Collection[int]) -> asyncio.Future:
        """control.replan.replan of the current formation without ``lost`` (original indices), in the
        re-planner process."""
        spec = self.formation_spec
        assert spec is not None
        act = self.active
        local_lost = [act.index(k) for k in lost]
        p_local = self.positions()[act]
        successors = [act.index(k) for k in self.scenario.formation.successors if k in act]
        self._start_replanner()
        assert self._replanner is not None
        return asyncio.get_running_loop().run_in_executor(
            self._replanner, partial(replan, spec, local_lost, p_local, 0, successors,
                                     names=[self.vehicles[k].sysid for k in act]))  # the events name sysids

    async def _fly_on(self, reasons: str, declared: set[int], about: list[set[int]]) -> None:
        try:
            await self._fly_on_steps(reasons, declared, about)
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # noqa: BLE001 - any failure of the re-plan lands everyone
            log.exception("re-plan failed")
            self.flag_abort(Level.HOLD, f"re-plan after the loss failed: {type(exc).__name__}: {exc}")
        finally:
            self.recovering = False

    def _lost_now(self, declared: set[int]) -> dict[int, str]:
        """Flying vehicles that are lost after the hold, with why: silent, out of the offboard mode, unable
        to fly (tilt, off its command), a degraded link, or declared lost by the supervisor."""
        sf = self.scenario.safety
        ages = self.position_ages()
        out: dict[int, str] = {}
        for k in self.active:
            v, a = self.vehicles[k], self.adapters[k]
            if ages[k] > sf.stale_telemetry_s / 2:
                out[k] = f"silent ({ages[k]:.1f} s without a position)"
            elif k in self.faulty:
                out[k] = "cannot fly (tilted or off its command)"
            elif not a.in_offboard(v):
                out[k] = f"left the offboard mode (now {a.mode_name(v)})"
            elif v.recent_loss > sf.max_link_loss:
                out[k] = f"link degraded ({100 * v.recent_loss:.0f} % loss)"
            elif k in declared:
                out[k] = "declared lost by the supervisor"
        return out

    async def _fly_on_steps(self, reasons: str, declared: set[int], about: list[set[int]]) -> None:
        sc, sf = self.scenario, self.scenario.safety
        vs = self.vehicles
        hold_s = self.opt.hold_before_land_s
        self._enter(Phase.ISOLATE, f"{reasons}: holding {hold_s:g} s, then isolating the lost vehicle(s)")
        await self.sleep_vehicle(hold_s)
        if self.abort is not None:
            return
        lost = self._lost_now(declared)
        if len(lost) == len(self.active) and all(why.startswith("silent") for why in lost.values()):
            self.flag_abort(Level.HOLD, f"{reasons}; every vehicle is silent: the ground station's links or this "
                                        "machine stalled, not a vehicle: landing")
            return
        if not lost or not all(c & set(lost) for c in about):
            self.flag_abort(Level.HOLD, f"{reasons}; " + (
                f"the vehicles lost after the {hold_s:g} s hold ({sorted(vs[k].sysid for k in lost)}) do not explain "
                "every reason" if lost else f"no vehicle found lost after the {hold_s:g} s hold"))
            return
        t_loss = self._loss_t
        for k, why in sorted(lost.items()):
            self.losses.append({"id": k, "sysid": vs[k].sysid, "t_s": t_loss, "reason": why, "landed_t_s": None})
        remaining = [k for k in self.active if k not in lost]
        self.event(f"lost: {', '.join(f'vehicle {vs[k].sysid} {why}' for k, why in sorted(lost.items()))}; "
                   f"{len(remaining)} remain {[vs[k].sysid for k in remaining]}")
        if len(remaining) < 2:
            self.flag_abort(Level.HOLD, f"{len(remaining)} vehicle(s) left after losing "
                                        f"{sorted(vs[k].sysid for k in lost)}: no formation to fly, landing")
            return
        # isolate: LAND (then disarm) every lost vehicle whose link still takes commands; the others hold
        # clear of it (hold targets), a silent one is escorted until its own setpoint timeout stops it
        heard = [k for k in lost if not lost[k].startswith("silent")]
        self.faulty |= set(heard)
        for k in lost:
            if k not in self.lost:
                self.lost[k] = self._predict_lost(k)
        for k in heard:
            self.commanded.discard(k)
        landings = [asyncio.create_task(self._land_lost(k)) for k in heard]
        if self._escort is not None:
            await wait_until(vs[0], lambda: self._escort is None,
                             BRAKE_MAX_S + 2 * max(self.setpoint_timeout_s(vs[k].sysid) for k in lost) + 5.0,
                             "the escort of the silent vehicle(s)")
        for k in lost:
            self.commanded.discard(k)
        self.hold_positions = self.positions()
        if landings:
            await asyncio.gather(*landings)
        if self.abort is not None:
            return
        # re-plan over the rest (pure math, in a thread), started during the hold if these were the suspects
        act = self.active
        t0 = time.monotonic()
        early, self._early_plan = self._early_plan, None
        if early is not None and early[0] == frozenset(lost):
            plan = await early[1]
            how = "started during the hold"
        else:
            if early is not None:
                early[1].cancel()
            plan = await self._start_replan(lost)
            how = "after the hold"
        took = time.monotonic() - t0
        vertices = [act[v] for v in plan.vertices]
        failed = [f"{f.name}: {f.detail}" for f in plan.failed]
        if not plan.ok or plan.spec is None:
            self.flag_abort(Level.HOLD, "re-plan: cannot fly on with " f"{[vs[k].sysid for k in remaining]}: "
                            + "; ".join(list(plan.reasons) + failed))
            return
        if self.abort is not None:
            return
        edges_orig = [[vertices[i], vertices[j]] for i, j in np.asarray(plan.spec.edges, dtype=int).tolist()]
        verdicts = {v: sum(f.severity == v for f in plan.findings) for v in ("pass", "warn", "fail")}
        checks = ", ".join(f"{f.name} {f.severity}" for f in plan.findings)
        self.event(f"re-plan ({how}, waited {took:.2f} s): {plan.outcome}, graph {plan.graph} over vehicles "
                   f"{[vs[k].sysid for k in vertices]}, leader {vs[vertices[0]].sysid} ({plan.leader_rule}); "
                   f"edges {edges_orig} d* {np.round(plan.spec.d_star, 3).tolist()}; formation check on the new graph: "
                   f"{verdicts['pass']} pass, {verdicts['warn']} warn, {verdicts['fail']} fail ({checks})"
                   + (f"; {plan.reshape.detail}" if plan.reshape is not None else ""))
        # the lost vehicles not confirmed down are obstacles: spheres of the leader's configuration space keep
        # every vehicle of the translating formation clear of them (gcs.replanning); first the leader must be
        # outside those spheres
        p = self.positions()
        avoid = self._avoid_points(p)
        rec = recovery(sc, plan, vertices, p, avoid)
        ctl_spec, lost_pts, keep_out = rec.spec, rec.lost_points, rec.keep_out_m
        # a lost vehicle we still hear (not confirmed down) is a moving obstacle: its spheres follow its newest
        # position every tick (Mission._follow_lost); a silent one's stay at its predicted stop
        self._recovery = rec
        if len(lost_pts):
            self.event(f"obstacles: lost vehicle(s) {[vs[k].sysid for k in rec.lost_ids]} at "
                       f"{np.round(lost_pts, 2).tolist()}, keep-out {keep_out:.2f} m (min_pair_distance_m, or contact "
                       f"distance + u + contact margin if larger); {len(rec.spheres[1])} spheres for the leader's "
                       f"navigation function (slack {rec.slack_m:.2f} m)")
            goal_k = next((k for k, x in enumerate(self.waypoints_reached) if x is None),
                          len(self.waypoints_reached) - 1)
            iso = isolation(rec, sc, p, goal_k)
            if iso is None:
                self.flag_abort(Level.HOLD, "re-plan: no straight move takes the remaining formation clear of the "
                                            "lost vehicle(s) inside the workspace: landing")
                return
            if float(np.linalg.norm(iso.delta_m)) > 0:
                self.event(f"isolation: {iso.detail}")
                targets = p.copy()
                targets[vertices] = p[vertices] + iso.delta_m
                self.move_targets = targets
                self.stream_mode = "move"
                tol = self.scenario.gcs.hover_tolerance_m
                await wait_until(vs[vertices[0]], lambda: bool(np.all(np.linalg.norm(
                    self.positions()[vertices] - targets[vertices], axis=1) <= tol)),
                    float(np.linalg.norm(iso.delta_m)) / self.opt.hover_speed_m_s * 2 + 10.0, "the isolation move")
                if self.abort is not None:
                    return
        # restart the bounds at the current errors: rho(0) must contain each of them with a margin; a
        # re-shaped formation whose current errors are outside first flies to its new shape
        rc = restart_check(plan.spec, self.positions()[vertices], rec.restart_margin_m)
        if not rc.ok:
            # fly to the desired shape first: the re-shaped one, or the desired realization (the scenario's
            # orientation) about the navigation point
            self.event(f"restart check where they hold: {rc.detail}; flying to the "
                       f"{'re-shaped' if len(rec.shapes) > 1 else 'desired'} shape first")
            if not await self._move_to_shape(vertices, shape_goal(rec, plan, self.positions()), lost_pts, keep_out):
                return
            rc = restart_check(plan.spec, self.positions()[vertices], rec.restart_margin_m)
        u = rec.restart_margin_m - sf.restart_margin_m
        self.event(f"restart check (margin u {u:.3f} + safety.restart_margin_m {sf.restart_margin_m:g} m): {rc.detail}")
        if not rc.ok:
            self.flag_abort(Level.HOLD, f"re-plan: the restarted bounds do not contain the current errors: {rc.detail}")
            return
        old_leader = act[0]
        self.ctrl = FormationController(ctl_spec)
        self.formation_spec = plan.spec
        self.active = vertices
        self.commanded = set(vertices)
        if vertices[0] != old_leader:
            self.event(f"leader: vehicle {vs[vertices[0]].sysid} leads now ({plan.leader_rule}); MANUAL_CONTROL "
                       f"addressed to {vs[vertices[0]].sysid}, to 0 or to the old leader {vs[old_leader].sysid} "
                       "steers it")
            if self.human is not None:
                self.human.new_leader(vs[vertices[0]].sysid)
        now = self.mission_time() or 0.0
        # the segment flown ends where the supervisor held for the loss: the hold, the isolation and the re-plan
        # belong to no formation (the lost vehicle's edges are dropped, the new bounds not yet started)
        # (a silent one's: at its last position; after it the estimate of its edges is an extrapolation)
        end = min(self._loss_t if self._loss_t is not None else now, now)
        ages = self.position_ages()  # vehicle seconds behind the fleet's newest position (clocks differ)
        last = [now - ages[k] for k in lost if lost[k].startswith("silent") and math.isfinite(ages[k])]
        end = max(min([end, *last]), float(self.segments[-1]["t0_s"]))
        self.segments[-1]["t_end_s"] = end
        self.segments.append(segment_record(len(self.segments), now, vertices, plan.spec.edges, plan.spec.d_star, sc,
                                            str(plan.outcome), sorted(set(self.segments[-1]["lost"]) | set(lost)),
                                            f"lost {sorted(vs[k].sysid for k in lost)}: {plan.leader_rule}",
                                            plan.nav_point))
        self._restart_pending = True
        self.move_targets = None
        self.stream_mode = "formation"
        self.supervise = True
        self._enter(Phase.ENGAGED, f"flying on with {len(vertices)} vehicles {[vs[k].sysid for k in vertices]} "
                                   f"(segment {len(self.segments) - 1}; its bounds restart at its first tick)")

    _recovery: Recovery | None = None  # the last re-plan's (its spheres are the flown spec's)

    def _follow_lost(self, p: np.ndarray) -> None:
        """The navigation function's spheres of each lost vehicle still heard and not down follow its newest
        position (gcs.replanning.Recovery.follow); a silent or landed one's stay where they are."""
        assert self._recovery is not None
        ages = self.position_ages()
        self._recovery.follow({k: p[k] for k in self._recovery.lost_ids
                               if k not in self.down and ages[k] <= LATE_POSITION_S})

    async def _move_to_shape(self, vertices: list[int], goal: np.ndarray, lost_pts: np.ndarray,
                             keep_out: float) -> bool:
        """Fly the remaining vehicles straight to ``goal`` ((m, 3), :func:`gcs.replanning.shape_goal`),
        checking first that the straight, simultaneous paths keep every pair min_pair_distance_m apart and
        every vehicle keep_out from the lost ones. False (and an abort) when they would not."""
        sf = self.scenario.safety
        p = self.positions()
        start = p[vertices]
        pair, near = straight_move_clearance(start, goal, lost_pts)
        if pair < sf.min_pair_distance_m or near < keep_out:
            self.flag_abort(Level.HOLD, f"re-plan: the straight move to the new shape would bring vehicles "
                                        f"{pair:.2f} m from each other or {near:.2f} m from a lost one (limits "
                                        f"{sf.min_pair_distance_m:g} / {keep_out:.2f} m): landing")
            return False
        targets = p.copy()
        targets[vertices] = goal
        self.move_targets = targets
        self.stream_mode = "move"
        tol = self.scenario.gcs.hover_tolerance_m
        dist = float(np.linalg.norm(goal - start, axis=1).max())
        self.event(f"re-shape move: up to {dist:.2f} m (closest pair {pair:.2f} m, closest to a lost vehicle "
                   f"{near:.2f} m on the way)")
        await wait_until(self.vehicles[vertices[0]], lambda: bool(np.all(np.linalg.norm(
            self.positions()[vertices] - targets[vertices], axis=1) <= tol)),
            dist / self.opt.hover_speed_m_s * 2 + 10.0, "the re-shape move")
        return self.abort is None

    async def _land_lost(self, k: int) -> None:
        """LAND a lost vehicle that still hears us, then disarm it once it is down (both best effort: a
        refusal is logged; the vehicle stays an obstacle until it is confirmed down)."""
        v, a = self.vehicles[k], self.adapters[k]
        try:
            await a.land(v)
            self.event(f"vehicle {v.sysid} (lost): LAND accepted")
            timeout = (v.relative_alt_m or 0.0) / self.opt.land_speed_m_s + 20.0
            await wait_until(v, partial(self._landed, v), timeout, "landed")
            if v.armed:
                await a.disarm(v)
            self.down.add(k)
            t = self.mission_time()
            for rec in self.losses:
                if rec["id"] == k and rec["landed_t_s"] is None:
                    rec["landed_t_s"] = t
            self.event(f"vehicle {v.sysid} (lost): landed and disarmed; no longer an obstacle")
        except (CommandError, VehicleTimeoutError) as exc:
            self.event(f"vehicle {v.sysid} (lost): not confirmed down ({exc}); it stays an obstacle")

    # -- a lost vehicle is a moving obstacle ------------------------------------------------------
    _escort: Escort | None = None

    def setpoint_timeout_s(self, sysid: int) -> float:
        """The setpoint timeout a vehicle flies by: the scenario's, set and confirmed before arming, or
        with --keep-setpoint-timeout its own (read and judged before arming)."""
        st = self.setpoint_timeouts
        if st.keep and sysid in st.previous:
            return float(st.previous[sysid])
        return st.seconds

    def _predict_lost(self, k: int) -> LostVehicle:
        """A vehicle we no longer hear flies the command it had when it last reported until its own
        setpoint timeout, then brakes at vehicles.brake_accel_m_s2 and holds."""
        v = self.vehicles[k]
        t_l = v.position_t_s
        vel = np.array(v.velocity_enu, dtype=float)
        for t_cmd, cmd in reversed(self._cmd_hist):
            if t_cmd <= t_l + 1e-6:  # the command it was flying when it last reported
                vel = np.array(cmd[k], dtype=float)
                break
        t_stop = t_l + self.setpoint_timeout_s(v.sysid)
        last = np.full(3, np.nan) if v.position_enu is None else np.array(v.position_enu, dtype=float)
        speed = float(np.linalg.norm(vel))
        brake = vel * (speed / (2.0 * self.scenario.vehicles.brake_accel_m_s2))
        stop = last + vel * (t_stop - t_l) + brake
        return LostVehicle(vel, t_stop, stop)

    def _plan_escort(self, reported_before: float | None = None) -> Escort | None:
        """A vehicle we no longer hear keeps its last setpoint until its own timeout stops it (then its
        autopilot brakes and holds). Its path is predicted from its last report; every vehicle (it too,
        in case it still hears us) is commanded the same velocity until that timeout and then 0, so
        the formation moves with it as one body and brakes like it: nobody holds in its way.

        Lost: a position older than LATE_POSITION_S (a late position is where a silent vehicle shows
        first); with ``reported_before``, only vehicles whose last report came before that time (during
        a hold: a vehicle that last reported after the hold began has a hold setpoint, not a formation one).
        """
        ages = self.position_ages()
        lost = [k for k, a in enumerate(ages) if a > LATE_POSITION_S and k not in self.faulty and k not in self.lost
                and k in self.commanded
                and (reported_before is None or self.vehicles[k].position_t_s < reported_before)]
        if not lost or len(lost) >= len(self.commanded):
            return None
        for j in lost:
            self.lost[j] = self._predict_lost(j)
        k = max(lost, key=lambda j: self.vehicles[j].position_t_s)
        v, pred = self.vehicles[k], self.lost[k]
        now = self.vehicles[0].clock.now_s()
        self.event(f"vehicle(s) {[self.vehicles[j].sysid for j in lost]} not heard for "
                   f"{max(ages[j] for j in lost):.2f} s: vehicle {v.sysid} predicted to fly "
                   f"{np.round(pred.velocity, 2).tolist()} m/s until t = {pred.t_stop - (self.t_engage or 0.0):.2f} s "
                   f"(its setpoint timeout {self.setpoint_timeout_s(v.sysid):g} s after its last report), then brake "
                   f"and hold at {np.round(pred.stop_enu, 2).tolist()}; the others move with it")
        return Escort(k, pred.velocity, now, pred.t_stop, self.positions(), lost)

    def _escort_velocity(self, t: float, p: np.ndarray) -> np.ndarray:
        e = self._escort
        assert e is not None
        n = len(p)
        if t < e.t_stop:
            targets = e.start + e.velocity * (t - e.t_start)
            v = np.tile(e.velocity, (n, 1))
            ok = [i for i in range(n) if i not in e.lost and i in self.commanded and np.all(np.isfinite(p[i]))]
            v[ok] += saturate(self.opt.hover_gain_per_s * (targets[ok] - p[ok]), 0.5)
            return v
        # braking: a plain 0 for everyone (their autopilots shape the stop as the lost one's does); then
        # hold where each stopped, clear of the lost one
        speeds = np.array([np.linalg.norm(self.vehicles[i].velocity_enu) for i in range(n)
                           if i not in e.lost and i in self.commanded])
        if t < e.t_stop + BRAKE_MAX_S and (not len(speeds) or speeds.max() > BRAKE_DONE_M_S):
            return np.zeros((n, 3))
        self.event(f"vehicle {self.vehicles[e.lost_vehicle].sysid}'s predicted stop passed: holding where stopped "
                   "(clear of where it stopped)")
        self._escort = None
        self.hold_positions = p.copy()
        return goto_velocity(p, self._clear_of_faulty(self.hold_positions, p), self.opt.hover_gain_per_s,
                             self.opt.hover_speed_m_s)

    def _avoid_points(self, p: np.ndarray) -> dict[int, np.ndarray]:
        """Where the vehicles the others must keep clear of are: a faulty one where it is, a lost one
        where it is when we hear it again, else where it is predicted to stop."""
        ages = self.position_ages() if self.lost else []
        out = {f: p[f] for f in self.faulty if np.all(np.isfinite(p[f])) and f not in self.down}
        for k, pred in self.lost.items():
            if k not in out and k not in self.down:
                fresh = ages[k] <= LATE_POSITION_S and np.all(np.isfinite(p[k]))
                out[k] = p[k] if fresh else pred.stop_enu
        return out

    def _obstacle_columns(self, targets: np.ndarray, movable: np.ndarray) -> np.ndarray:
        """Hold targets pushed horizontally out of every obstacle's footprint that lies below them: from a
        hold the vehicles come down vertically, and one held above an obstacle would land on it (seen: a
        formation that went over an obstacle, held there by the timing watchdog, landed one vehicle on it).
        The footprint: the obstacle's radius + the contact distance 2 x vehicles.radius_m + u."""
        obs = self.scenario.workspace.obstacles
        if not obs:
            return targets
        sc = self.scenario
        reach = 2.0 * sc.vehicles.radius_m + distance_uncertainty(sc.vehicles.position_sigma_m)
        out = targets.copy()
        for o in obs:
            c, r = np.asarray(o.center_m, dtype=float), float(o.radius_m)
            for k in np.flatnonzero(movable):
                if not np.all(np.isfinite(out[k])) or out[k, 2] < c[2] - r - reach:
                    continue  # the obstacle is wholly above it: coming down misses it
                d = out[k, :2] - c[:2]
                n = float(np.linalg.norm(d))
                if n >= r + reach:
                    continue
                d, n = (d, n) if n > 1e-6 else (np.array([1.0, 0.0]), 1.0)
                out[k, :2] = c[:2] + d / n * (r + reach + HOVER_SLACK_M)
        return out

    def _columns_clear(self, p: np.ndarray) -> bool:
        """No flying vehicle has an obstacle below it within its footprint (see _obstacle_columns)."""
        movable = np.array([k in self.commanded for k in range(len(p))])
        return bool(np.allclose(self._obstacle_columns(p, movable), p, atol=1e-9))

    def _clear_of_faulty(self, targets: np.ndarray, p: np.ndarray) -> np.ndarray:
        targets = self._obstacle_columns(targets, np.array([k in self.commanded for k in range(len(targets))]))
        avoid = self._avoid_points(p)
        if not avoid:
            return targets
        # flying on (continue): the others only keep out of reach; before they land, land_clearance_m
        # horizontally (they come down vertically): a 3 m push would stretch the shape to be re-planned
        clear = (max(keep_out_radius(self.scenario), self.scenario.safety.min_pair_distance_m) if self.recovering
                 else self.scenario.safety.land_clearance_m)
        out = targets.copy()
        for f, pf in avoid.items():
            out[f] = pf  # never drive it: it is landing, out of control, or does not hear us
            for k in range(len(out)):
                if k in avoid:
                    continue
                d = out[k, :2] - pf[:2]
                n = float(np.linalg.norm(d))
                if n >= clear:
                    continue
                if n < 1e-6:
                    d = p[k, :2] - pf[:2]
                    n = float(np.linalg.norm(d))
                    d, n = (d, n) if n > 1e-6 else (np.array([1.0, 0.0]), 1.0)
                out[k, :2] = pf[:2] + d / n * clear
        movable = np.array([k not in avoid for k in range(len(out))])
        # horizontally: from these targets the vehicles come down vertically
        return separate(out, self.scenario.formation.d_low_m, movable, horizontal=True)

    async def _clear_of_lost_before_landing(self) -> None:
        """The others come down vertically: with a lost vehicle possibly hovering where it stopped, they
        land only once each is land_clearance_m horizontally clear of it, and no vehicle has an obstacle
        below it (or after a bounded wait)."""
        lost = {j for j in self.lost if j not in self.down}
        if not lost and self._columns_clear(self.positions()):
            return
        clear = self.scenario.safety.land_clearance_m

        def cleared() -> bool:
            if self._escort is not None:
                return False
            p = self.positions()
            avoid = self._avoid_points(p)
            return self._columns_clear(p) and all(
                float(np.linalg.norm(p[k, :2] - avoid[j][:2])) >= clear - HOVER_SLACK_M
                for j in lost if j in avoid for k in range(len(p)) if k not in avoid and np.all(np.isfinite(p[k])))

        # its timeout and braking, then the way out at hover speed (vehicle 0's clock may be a lost one's: its
        # clock is extrapolated, so the wait still ends); out of an obstacle's footprint at hover speed
        biggest = max((o.radius_m for o in self.scenario.workspace.obstacles), default=0.0)
        wait_s = (BRAKE_MAX_S + max((self.setpoint_timeout_s(self.vehicles[j].sysid) for j in lost), default=0.0)
                  + 2.0 * max(clear, 2.0 * biggest) / self.opt.hover_speed_m_s)
        v = self.vehicles[0]
        try:
            await wait_until(v, cleared, wait_s, "clear of the lost vehicle(s) and of obstacles below")
            self.event(f"every vehicle {clear:g} m horizontally clear of lost vehicle(s) "
                       f"{sorted(self.vehicles[j].sysid for j in lost)} and of obstacles below: landing")
        except VehicleTimeoutError:
            self.event(f"not every vehicle clear of lost vehicle(s) {sorted(self.vehicles[j].sysid for j in lost)} "
                       f"and of obstacles below after {wait_s:.1f} s: landing anyway")

    # -- control tick -------------------------------------------------------------------------
    def positions(self, ahead_s: float = 0.0) -> np.ndarray:
        """Newest positions, extrapolated with each vehicle's velocity to its clock's now + ``ahead_s``."""
        return fleet_positions(self.vehicles, ahead_s)

    async def _ticker(self) -> None:
        assert self.pacer is not None
        while True:
            t, dt = await self.pacer.next_tick()
            self._watch_timing()
            try:
                self._tick(t, dt)
            except Exception as exc:
                if self.abort is None:
                    log.exception("control tick failed")
                self.flag_abort(Level.HOLD, f"control tick failed: {type(exc).__name__}: {exc}")
                self.stream_mode = "hold" if self.stream_mode == "formation" else self.stream_mode

    def _watch_timing(self) -> None:
        """The ground station's own timing: a tick later than safety.max_tick_late_s (vehicle time) or
        a run of ticks that each skipped one means its commands fly late: hold (once)."""
        pc = self.pacer
        streaming, self._streamed_last_tick = self._streamed_last_tick, self.stream_mode is not None
        if pc is None or not self.supervise or self.abort is not None or not streaming:
            return  # (the first tick of a stream may follow a pause of the stream: not lateness)
        budget = self.scenario.safety.max_tick_late_s
        if self.opt.lockstep:
            budget = max(budget, LOCKSTEP_LATE_TOLERANCE_S)
        why = None
        if pc.late_s > budget:
            why = (f"a control tick came {pc.late_s:.3f} s late (vehicle time; budget safety.max_tick_late_s = "
                   f"{budget:g} s)")
        elif pc.late_run >= self.scenario.safety.max_late_ticks:
            why = f"{pc.late_run} control ticks in a row came late (skipped ticks; {pc.skipped} in all)"
        if why is not None:
            self.supervise = False
            if self.stream_mode == "formation":  # this very tick holds: no formation command flies late
                self.hold_positions = self.positions()
                self.stream_mode = "hold"
            self.flag_abort(Level.HOLD, f"ground station late: {why}: it was stalled or overloaded (a speed-up "
                                        "this machine cannot sustain?) and its commands would fly late")

    _streamed_last_tick = False
    view_feed: ViewFeed | None = None  # --view: the tick hands the page a snapshot (gcs/view_feed.py)

    def _tick(self, t: float, dt: float) -> None:
        vs = self.vehicles
        if self.t_first_tick is None:
            self.t_first_tick = t
        # a command holds for one tick (zero-order hold): predict to the middle of its interval
        p = self.positions(self.opt.predict_ahead_ticks * dt if self.pacer is None else
                           self.opt.predict_ahead_ticks * self.pacer.dt_s)
        yaws = fleet_yaws(vs)
        mode = self.stream_mode
        out: ControlOutput | None = None
        v_enu: np.ndarray | None = None
        everyone = len(self.commanded) == len(vs)
        cmd = slice(None) if everyone else sorted(self.commanded)
        if not np.all(np.isfinite(p[cmd])) or not np.all(np.isfinite(yaws[cmd])):
            mode = None  # cannot command without every position and heading (the supervisor acts)
        if mode == "formation" and self.t_engage is None:
            self.t_engage = t
        if mode == "formation" and self.t_engage is not None:
            tm = t - self.t_engage
            act = self.active
            if self._restart_pending:  # t = 0 of the re-planned formation's bounds is its first tick
                self._restart_pending = False
                self._seg_t0 = tm
                self.segments[-1]["t0_s"] = tm
                sf = self.scenario.safety
                goal = resume_goal(self.waypoints_reached, self._loss_t if self._loss_t is not None else tm,
                                   sf.stale_telemetry_s + sf.tracking_time_s)
                self.ctrl.resume(tm, goal, [x if k < goal else None for k, x in enumerate(self.waypoints_reached)])
                self.event(f"re-planned formation engaged: t = 0 of its bounds at mission t = {tm:.2f} s, "
                           f"from waypoint {min(goal + 1, len(self.waypoints_reached))}")
            u = self.human.velocity_enu(vs[act[0]].yaw_ned_rad) if self.human is not None else np.zeros(3)
            if self._recovery is not None:
                self._follow_lost(p)
            out = self.ctrl.step(tm, p if everyone else p[act], u, dt)
            self.last_out = out
            self.max_bound_ratio = max(self.max_bound_ratio, out.max_bound_ratio)
            for k, (old, new) in enumerate(zip(self.waypoints_reached, out.waypoints_reached_s, strict=True)):
                if old is None and new is not None:
                    self.waypoints_reached[k] = new = new + self._seg_t0  # the law's clock counts from the segment
                    self.event(f"waypoint {k + 1}/{len(self.waypoints_reached)} reached at t = {new:.2f} s")
            if out.mission_complete and self.complete_t is None:
                self.complete_t = tm
            if self.human is not None and self.human.active():
                self.human_input_s += dt
            if everyone:
                v_enu = out.velocity_enu
                ei, ej = out.edge_i, out.edge_j
            else:
                v_enu = np.zeros((len(vs), 3))
                v_enu[act] = out.velocity_enu
                ia = np.asarray(act)
                ei, ej = ia[out.edge_i], ia[out.edge_j]
            if self.run_dir is not None and self._log_trajectory:
                self.run_dir.edges(tm, ei, ej, out.distance_m, out.error_m, out.rho_low_m, out.rho_up_m,
                                   segment=max(len(self.segments) - 1, 0))
                self.run_dir.commands(tm, v_enu, u, out.human_weight)
        elif mode == "move" and self.move_targets is not None:
            v_enu = np.zeros((len(vs), 3))
            v_enu[cmd] = goto_velocity(p[cmd], self.move_targets[cmd], self.opt.hover_gain_per_s,
                                       self.opt.hover_speed_m_s)
        elif mode == "hover" and self.hover_targets is not None:
            v_enu = goto_velocity(p, self.hover_targets, self.opt.hover_gain_per_s, self.opt.hover_speed_m_s)
        elif mode == "hold" and self._escort is None and self.t_hold is not None and (
                self.abort is not None or self.recovering) and (
                escort := self._plan_escort(reported_before=self.t_hold)) is not None:
            self._escort = escort  # went quiet during the hold, last heard before it: it may fly a formation setpoint
            v_enu = self._escort_velocity(t, p)
        elif mode == "hold" and self._escort is not None:
            v_enu = self._escort_velocity(t, p)
        elif mode == "hold" and self.hold_positions is not None:
            v_enu = goto_velocity(p, self._clear_of_faulty(self.hold_positions, p), self.opt.hover_gain_per_s,
                                  self.opt.hover_speed_m_s)
        if v_enu is not None:
            self._record_commands(t, v_enu)
            to = vs if everyone else [vs[k] for k in cmd]  # type: ignore[union-attr]
            frd = world_to_heading_frd(v_enu if everyone else v_enu[cmd], yaws if everyone else yaws[cmd])
            stamps_ms = np.array([int(v.clock.now_s() * 1000) for v in to], dtype=np.int64)
            ads = self.adapters if everyone else [self.adapters[k] for k in cmd]  # type: ignore[union-attr]
            send_payload_rows([v.link for v in to], SETPOINT_MSG_ID,  # type: ignore[misc]  # Links, seen as senders
                              velocity_payloads(to, ads, frd, stamps_ms), [v.sysid for v in to])
        elif self.opt.lockstep:
            self._lockstep_keepalive()
        self._log_row(t, p)
        if self.supervise:
            self._supervise(p, out)
        elif mode in ("hold", "move") and (self.abort is not None or self.recovering):
            self._watch_faulty()
        if self.view_feed is not None:
            self.view_feed.offer(self, t, p, out)

    TRACK_WINDOW_S = 1.0  # a vehicle follows its command if it matches any command of this last window

    def _record_commands(self, t: float, v_enu: np.ndarray) -> None:
        self._cmd_hist.append((t, np.array(v_enu, dtype=float)))
        while self._cmd_hist and self._cmd_hist[0][0] < t - self.TRACK_WINDOW_S:
            self._cmd_hist.popleft()

    def _tracking(self, t: float) -> list[tuple[float, str]]:
        """Per vehicle: vehicle seconds it has been unable to follow its velocity command, and how."""
        hist = self._cmd_hist
        if not hist or hist[-1][0] - hist[0][0] < 0.5 * self.TRACK_WINDOW_S:
            return [(0.0, "")] * len(self.vehicles)
        cmds = np.stack([c for _, c in hist])  # (T, n, 3)
        out = []
        for k, v in enumerate(self.vehicles):
            err = cmds[:, k, :] - v.velocity_enu
            exy = float(np.min(np.linalg.norm(err[:, :2], axis=1)))
            ez = float(np.min(np.abs(err[:, 2])))
            spin = abs(v.yaw_rate_rad_s)
            sf = self.scenario.safety
            if exy > sf.tracking_error_xy_m_s or ez > sf.tracking_error_z_m_s or spin > sf.max_yaw_rate_rad_s:
                self._off_since[k] = self._off_since[k] if self._off_since[k] is not None else t
                self._off_what[k] = (f"velocity error {exy:.1f} m/s horizontal, {ez:.1f} m/s vertical, "
                                     f"yaw rate {spin:.2f} rad/s for a command of 0")
            else:
                self._off_since[k] = None
            since = self._off_since[k]
            out.append((t - since if since is not None else 0.0, self._off_what[k]))
        return out

    def _lockstep_keepalive(self) -> None:
        """Lockstep, no setpoints this tick (arming, take-off, landing): SYSTEM_TIME stamped with the
        vehicle time we have seen, so `formation sim --lockstep` waits for us in every phase."""
        from pymavlink.dialects.v20 import ardupilotmega as m2

        stamp = int(self.vehicles[0].clock.now_s() * 1000) & 0xFFFFFFFF
        msg = m2.MAVLink_system_time_message(int(time.time() * 1e6), stamp)
        for link in {id(v.link): v.link for v in self.vehicles}.values():
            link.send(msg)

    def _watch_faulty(self) -> None:
        """While holding after an abort (whatever its reason), a vehicle tilted past the limit or unable
        to follow its hold command cannot fly (motor loss): it lands first, the others keep clear."""
        sf = self.scenario.safety
        track = self._tracking(self.vehicles[0].clock.now_s())
        ages = self.position_ages()
        # only vehicles we hear and command: a silent one's stale velocity, or one a pilot took over,
        # does not follow our hold for reasons of its own
        new = {k for k, (v, a, tr, age) in enumerate(zip(self.vehicles, self.adapters, track, ages, strict=True))
               if k not in self.faulty and k in self.commanded and age <= sf.stale_telemetry_s / 2 and a.in_offboard(v)
               and (v.tilt_rad > np.radians(sf.max_tilt_deg) or tr[0] >= sf.tracking_time_s)}
        if new:
            self.faulty |= new
            self.event(f"vehicle(s) {sorted(self.vehicles[k].sysid for k in new)} cannot follow the hold "
                       f"({'; '.join(track[k][1] or 'tilted' for k in sorted(new))}): treated as unable to fly")

    def _supervise(self, p: np.ndarray, out: ControlOutput | None) -> None:
        ages = self.position_ages()
        track = self._tracking(self.vehicles[0].clock.now_s())
        act = self.active  # (all, unless on_vehicle_loss continue has dropped lost ones)
        health = [VehicleHealth(self.vehicles[k].sysid, ages[k], self.adapters[k].in_offboard(self.vehicles[k]),
                                self.adapters[k].mode_name(self.vehicles[k]), self.vehicles[k].tilt_rad, track[k][0],
                                track[k][1], self.vehicles[k].recent_loss) for k in act]
        if len(act) != len(self.vehicles):
            p = p[act]
            if self._near_lost(p):
                return
        worst = None
        ratio = None
        if out is not None:
            ratio = out.max_bound_ratio
            k = int(np.argmax(out.bound_ratio)) if len(out.bound_ratio) else 0
            worst = (int(out.edge_i[k]), int(out.edge_j[k])) if len(out.bound_ratio) else None
        pf = np.where(np.isfinite(p), p, 0.0) if not np.all(np.isfinite(p)) else p
        d = self.supervisor.check(pf, health, ratio, worst, check_modes=self.check_modes)
        if d.level >= Level.HOLD:
            sf = self.scenario.safety
            self.faulty |= {act[k] for k, h in enumerate(health) if h.tilt_rad > np.radians(sf.max_tilt_deg)
                            or h.not_following_s >= sf.tracking_time_s}
        if d.level == Level.WARN:
            for r in d.reasons:
                self.event(f"warning: {r}")
        elif d.level >= Level.HOLD:
            self.supervise = False
            if self.scenario.safety.on_vehicle_loss == "continue" and d.about_vehicles():
                self._begin_fly_on("; ".join(d.reasons), {act[k] for k in d.lost()},
                                   [{act[k] for k in c} for c in d.culprits])
            else:
                self.flag_abort(d.level, "; ".join(d.reasons))

    def _near_lost(self, p_active: np.ndarray) -> bool:
        """A flying vehicle closer than the contact distance + u + contact margin to a lost one that is not
        down: hold, land (the navigation function's spheres keep it min_pair_distance_m + slack away)."""
        avoid = self._avoid_points(self.positions())
        limit = keep_out_radius(self.scenario)  # the navigation function keeps min_pair_distance_m + slack
        for j, pj in avoid.items():
            d = np.linalg.norm(p_active - pj, axis=1)
            k = int(np.argmin(d))
            if d[k] < limit:
                self.supervise = False
                self.flag_abort(Level.HOLD, f"vehicle {self.vehicles[self.active[k]].sysid} is {d[k]:.2f} m from lost "
                                            f"vehicle {self.vehicles[j].sysid} (< {limit:.2f} m: contact distance + "
                                            "u + contact margin)")
                return True
        return False

    def position_ages(self) -> list[float]:
        """Age of each vehicle's newest position, in vehicle seconds, measured against the newest
        position of the whole fleet: a pause of the ground station or of a simulator (which at
        --speedup K stretches every wall-clock hiccup K times) delays every vehicle alike and is
        not mistaken for one lost vehicle. If the whole fleet falls silent, the wall-clock age of
        its newest position counts (in wall seconds: lenient for a sped-up simulator, exact at 1x)."""
        rate = max(self.vehicles[0].clock.rate, 1e-3)
        pos_msg = "LOCAL_POSITION_NED" if self.scenario.vehicles.position_source == "local" else "GLOBAL_POSITION_INT"
        arrivals = [v.last_wall.get(pos_msg, -math.inf) for v in self.vehicles]
        newest = max(arrivals)
        silent_s = time.monotonic() - newest
        if getattr(getattr(self, "opt", None), "lockstep", False):
            # vehicle time only: the simulator stops its clock while we are behind, so wall time says
            # nothing about age; a simulator silent for LOCKSTEP_SILENT_WALL_S has died
            now = self.vehicles[0].clock.now_s()
            if silent_s > LOCKSTEP_SILENT_WALL_S:
                return [math.inf] * len(self.vehicles)
            return [now - v.position_t_s if math.isfinite(a) else math.inf
                    for v, a in zip(self.vehicles, arrivals, strict=True)]
        ages = [(newest - a) * rate if math.isfinite(a) else math.inf for a in arrivals]
        stale = self.scenario.safety.stale_telemetry_s
        if silent_s > stale:
            ages = [max(age, silent_s) for age in ages]
        # beyond stale/2, a vehicle counts as silent only once most of the others have delivered
        # CONFIRM_SILENT_POSITIONS positions since its last one: after a stall, a simulator at
        # --speedup K resumes vehicle by vehicle, and a few ms of wall skew are K times more in
        # vehicle time (after a stall of 1/K s, beyond stale itself); a vehicle that really went
        # silent is confirmed within 0.25 s at 20 Hz. A silent fleet is not waited for.
        counts = [v.positions_received for v in self.vehicles]
        if len(self._pos_seen) != len(counts):
            self._pos_seen = [-1] * len(counts)
            self._pos_snap = [list(counts) for _ in counts]
        for k, c in enumerate(counts):
            if c != self._pos_seen[k]:
                self._pos_seen[k] = c
                self._pos_snap[k] = list(counts)
        if len(counts) > 1:
            for k, age in enumerate(ages):
                if stale / 2 < age and (age <= stale or silent_s <= stale):
                    fresh = sorted(counts[j] - self._pos_snap[k][j] for j in range(len(counts)) if j != k)
                    if fresh[len(fresh) // 2] < CONFIRM_SILENT_POSITIONS:
                        ages[k] = stale / 2
        return ages

    _pos_seen: list[int] = []
    _pos_snap: list[list[int]] = []

    def _log_row(self, t: float, p: np.ndarray) -> None:
        # the engaged window only, in mission time (t = 0 at engagement), like every run directory;
        # take-off and landing are in telemetry.tlog
        if (self.run_dir is None or not self._log_trajectory or self.t_engage is None or t < self.t_engage - 1e-9
                or not np.all(np.isfinite(p))):
            return
        self.run_dir.trajectory(t - self.t_engage, p)

    # -- status and summary -------------------------------------------------------------------
    def status_text(self) -> str:
        n_wp = len(self.waypoints_reached)
        wp = sum(1 for x in self.waypoints_reached if x is not None)
        t = self.mission_time()
        parts = [f"{self.phase.value}", f"t={t:.1f}s" if t is not None else "t=-",
                 f"wp {min(wp + 1, n_wp)}/{n_wp}" if wp < n_wp else f"wp {n_wp}/{n_wp} done"]
        if self.last_out is not None:
            parts.append(f"bound {self.last_out.max_bound_ratio:.2f} (max {self.max_bound_ratio:.2f})")
        if self.losses and self.vehicles:  # flying on after a loss: who leads, how many fly, which segment
            parts.append(f"leader {self.vehicles[self.active[0]].sysid}, {len(self.active)} flying, "
                         f"segment {len(self.segments) - 1}" + (" (re-planning)" if self.recovering else ""))
        if self.human is not None:
            parts.append(f"human {'ON' if self.human.active() else 'off'}")
        for v, a in zip(self.vehicles, self.adapters, strict=False):
            age = v.link_age_s()
            parts.append(f"{v.sysid}:{a.mode_name(v)}/{'A' if v.armed else 'D'}/"
                         f"{age:.1f}s" if math.isfinite(age) else f"{v.sysid}:?")
        return " | ".join(parts)

    async def _status_loop(self) -> None:
        while True:
            if self.status is not None:
                self.status.show(self.status_text())
            await asyncio.sleep(0.25)

    def _write_summary(self) -> None:
        if self.run_dir is None:
            return
        self.run_dir.close_tables()
        extra = {
            "exit_reason": self.result_reason,
            "t_engage_vehicle_s": self.t_engage,
            "t_land_s": self.t_land,
            "waypoints_reached_gcs_s": self.waypoints_reached,
            "ticks": self.pacer.ticks if self.pacer else 0,
            "ticks_skipped": self.pacer.skipped if self.pacer else 0,
            "human": self.human.counters() if self.human is not None else None,
            "links": self.station.link_stats(),
            "rejected": self.station.rejected_counters(),
            "reattached": self.reattached,
            "setpoint_timeout": self.setpoint_timeouts.summary(),
            "autopilots": [a.name for a in self.adapters],
            "autopilot": (self.adapters[0].name if len({a.name for a in self.adapters}) == 1
                          else [a.name for a in self.adapters]) if self.adapters else None,
        }
        summary: dict[str, Any]
        if self.t_engage is None:
            summary = {"mission_complete": False, "source": "estimate", "feedforward":
                       self.scenario.formation.feedforward, "note": "formation never engaged"}
        else:
            try:
                traj = load_trajectory(self.run_dir.path / TRAJECTORY.name, len(self.vehicles))
                summary = summarize(traj, figure_spec(self.scenario), t_engage_s=0.0, t_end_s=self.t_land,
                                    source="estimate", human_input_s=self.human_input_s)
            except (ValueError, OSError) as exc:
                summary = {"mission_complete": False, "source": "estimate",
                           "feedforward": self.scenario.formation.feedforward, "note": f"no figures: {exc}"}
        summary.update(extra)
        if self.segments:
            self.segments[-1]["t_end_s"] = self.t_land
            doc = {"n": len(self.vehicles), "segments": self.segments, "losses": self.losses,
                   "final": "completed" if self.complete_t is not None else f"land_all: {self.result_reason}"}
            write_segments(self.run_dir.path / SEGMENTS_JSON, doc)
            summary["segments"] = len(self.segments)
            summary["losses"] = self.losses
            summary["flying_at_end"] = [self.vehicles[k].sysid for k in self.active]
            if len(self.segments) > 1 and self.t_engage is not None:
                # after a re-plan the figures are the segments' (each on its own restarted bounds; waypoints
                # by the centroid of the vehicles still flying), not the scenario graph's over every vehicle
                try:
                    traj = load_trajectory(self.run_dir.path / TRAJECTORY.name, len(self.vehicles))
                    seg = summarize_segments(traj, figure_spec(self.scenario), doc, t_engage_s=0.0,
                                             t_end_s=self.t_land, source="estimate",
                                             contact_distance_m=2 * self.scenario.vehicles.radius_m)
                    summary.update(seg)
                except (ValueError, OSError) as exc:
                    summary["segments_note"] = f"no segment figures: {exc}"
        rej: dict[str, int] = extra["rejected"]  # type: ignore[assignment]
        self.event("rejected input: " + ", ".join(f"{k} {v}" for k, v in rej.items() if k != "total")
                   + f" (total {rej['total']})")
        write_summary(self.run_dir.path / SUMMARY_JSON, summary)
        self.summary = summary
