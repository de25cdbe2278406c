"""The Python API: what the ``formation`` commands do, as functions (``import formation``).

Every name here is also a top-level name of the package (``formation.load_scenario`` and so on),
loaded on first use. These are thin wrappers over the code the commands run, with the same checks:

- :func:`load_scenario`, :func:`check_scenario`: read a scenario YAML (``formation check``)
- :func:`simulate_scenario`: the closed loop in this process, into a run directory (``formation simulate``)
- :func:`simulated_vehicles`, :func:`vehicle_urls`: MAVLink quadrotors on UDP (``formation sim``)
- :func:`fly_formation`, :func:`fly_formation_async`: the ground station (``formation gcs``)
- :class:`RunDir`: read a run directory (summary, trajectory, edges, commands, events)

Errors are exceptions, never exit codes: :class:`scenario.ConfigError` (a bad scenario file, naming
the file, the key and the problem; :class:`scenario.ScenarioRefused` when it fails a check),
:class:`ValueError` for a bad argument (the mavio URL errors are ValueErrors too),
:class:`rundir.RunDataError` for a run-directory file that is missing or malformed. A flight's
outcome is its :class:`gcs.mission.ExitCode` (0 mission complete, 1 aborted and landed, ...).

The examples in these docstrings run in the test suite (``tests/test_api.py``), from the repository
root, in a private network namespace; the README's "Using it from Python" shows the same ones.

Importing this module is cheap: the simulator, the ground station (sockets, numba kernels) and the
plots (matplotlib) are imported only by the functions that use them.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rundir import (
    COMMANDS,
    EDGES,
    EVENTS_JSONL,
    EVENTS_LOG,
    SUMMARY_JSON,
    TELEMETRY_TLOG,
    TRAJECTORY,
    RunDataError,
    Trajectory,
    load_trajectory,
    read_csv,
    read_edges,
    read_events,
    read_summary,
)
from scenario import Scenario, require_flyable
from scenario import check_scenario as _check_scenario
from scenario import load_scenario as _load_scenario

if TYPE_CHECKING:
    from control.checks import Finding
    from formation.simulate import SimulationResult
    from gcs.mission import ExitCode
    from sim.server import SimServer

__all__ = ["RunDir", "check_scenario", "fly_formation", "fly_formation_async", "load_scenario",
           "simulate_scenario", "simulated_vehicles", "vehicle_urls"]

ScenarioLike = Scenario | str | Path
"""A loaded :class:`scenario.Scenario`, or the path of its YAML file."""


def load_scenario(path: str | Path, *, check: bool = False) -> Scenario:
    """Read a scenario YAML file into frozen dataclasses (``configs/scenario1.yaml`` is the annotated example).

    Raises :class:`scenario.ConfigError` naming the file, the key and the problem. With ``check=True`` it
    also raises :class:`scenario.ScenarioRefused` (a ConfigError whose ``failed`` lists the findings) when
    any check of ``formation check`` fails, as ``formation gcs`` and ``formation simulate`` refuse it.

    >>> import formation
    >>> sc = formation.load_scenario("configs/scenario1.yaml", check=True)
    >>> sc.name, sc.n_vehicles, sc.formation.d_low_m
    ('scenario1', 5, 1.6)
    >>> formation.load_scenario("configs/paper_as_printed.yaml", check=True)
    Traceback (most recent call last):
      ...
    scenario.adapt.ScenarioRefused: configs/paper_as_printed.yaml: refused: fails formation check (...
    """
    scenario = _load_scenario(path)
    if check:
        require_flyable(scenario)
    return scenario


def _scenario(scenario: ScenarioLike) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else _load_scenario(scenario)


def check_scenario(scenario: ScenarioLike) -> list[Finding]:
    """Every finding of ``formation check`` (pass / warn / fail, with the numbers) for a scenario or its file.

    A :class:`control.checks.Finding` has ``name``, ``severity`` ("pass", "warn", "fail"), ``detail`` (a
    sentence with the numbers), ``values`` (the numbers by name) and ``ok`` (False only when it failed).

    >>> import formation
    >>> findings = formation.check_scenario("configs/scenario1.yaml")
    >>> all(f.ok for f in findings), len(findings) > 10
    (True, True)
    >>> [f.name for f in formation.check_scenario("configs/paper_as_printed.yaml") if not f.ok][:3]
    ['infinitesimal_rigidity', 'minimal_rigidity', 'realizability']
    """
    return _check_scenario(_scenario(scenario))


def simulate_scenario(scenario: ScenarioLike, run_dir: str | Path, *, model: str = "kinematic",
                      plots: bool = False, progress: bool = False) -> SimulationResult:
    """Fly a scenario in this process, without a network, and write its run directory (``formation simulate``).

    ``model``: ``"kinematic"`` (single integrators, the paper's analysis model) or ``"quadrotor"`` (the
    simulator's rigid-body dynamics and low-level control). ``run_dir`` gets trajectory.csv, edges.csv,
    commands.csv, summary.json and scenario.yaml, and with ``plots=True`` the PNG figures (matplotlib).
    The scenario is refused (:class:`scenario.ScenarioRefused`) when a check fails, as by the command.
    Returns a :class:`formation.simulate.SimulationResult`: ``summary`` (the summary.json dict), ``out_dir``
    and ``log`` (the run in memory).

    >>> import formation, tempfile
    >>> run = formation.simulate_scenario("configs/scenario1.yaml", tempfile.mkdtemp())
    >>> run.summary["mission_complete"], run.summary["bound_violations"]
    (True, 0)
    >>> run.summary["waypoints_reached_s"]  # mission seconds after engagement
    [14.3, 23.55, 53.2]
    """
    if model not in ("kinematic", "quadrotor"):
        raise ValueError(f"model must be 'kinematic' or 'quadrotor', got {model!r}")
    from formation.simulate import run_simulation

    sc = _scenario(scenario)
    require_flyable(sc)
    return run_simulation(sc, Path(run_dir), model=model, plots=plots, progress=progress)


def simulated_vehicles(scenario: ScenarioLike, *, autopilot: str = "ardupilot", base_port: int = 14540,
                       speedup: float = 1.0, lockstep: bool = False, log_dir: str | Path | None = None,
                       position_noise: str = "gps", seed: int = 0, faults: bool = True,
                       ready_delay_s: float = 2.0, quiet: bool = True) -> SimServer:
    """The scenario's vehicles as simulated MAVLink quadrotors on UDP (``formation sim --world``).

    Vehicle i (system id i + 1) listens on ``127.0.0.1:base_port + i`` and behaves like ArduCopter or PX4
    (``autopilot``). The result is a :class:`sim.server.SimServer`, not yet started: ``with`` starts it (a
    background thread runs the vehicles at ``speedup`` simulated seconds per wall second) and stops it,
    closing every socket. ``lockstep`` (tests and batch runs, with a ground station flying in lockstep):
    simulated time waits for the ground station. ``log_dir`` gets the truth log (trajectory.csv,
    events.jsonl); ``position_noise`` is "none", "rtk" or "gps" (what the vehicles report against the
    truth); ``faults=False`` ignores the scenario's ``faults:`` timeline. Raises
    :class:`sim.server.SimError` (a RuntimeError) for a bad argument or a port in use.

    >>> import formation
    >>> with formation.simulated_vehicles("configs/scenario1.yaml", base_port=14540) as sim:
    ...     print(sim.n, formation.vehicle_urls(sim)[:2])
    5 ['udpout:127.0.0.1:14540', 'udpout:127.0.0.1:14541']
    """
    import dataclasses

    from scenario.adapt import world_from_scenario
    from sim.autopilot import TelemetryNoise
    from sim.estimator import POSITION_NOISE_PRESETS
    from sim.server import SimError, SimServer

    if position_noise not in POSITION_NOISE_PRESETS:
        raise SimError(f"position_noise must be one of {', '.join(POSITION_NOISE_PRESETS)}, got {position_noise!r}")
    world = world_from_scenario(_scenario(scenario))
    if not faults:
        world = dataclasses.replace(world, faults=())
    return SimServer(world, autopilot=autopilot, base_port=base_port, speedup=speedup, seed=seed,
                     log_dir=log_dir, ready_delay_s=ready_delay_s, noise=TelemetryNoise(position=position_noise),
                     quiet=quiet, lockstep=lockstep)


def vehicle_urls(server: SimServer) -> list[str]:
    """The ground station's link URL of every vehicle of a simulator, leader first (``udpout:HOST:PORT``).

    >>> import formation
    >>> formation.vehicle_urls(formation.simulated_vehicles("configs/scenario1.yaml", base_port=15000))
    ['udpout:127.0.0.1:15000', 'udpout:127.0.0.1:15001', 'udpout:127.0.0.1:15002', \
'udpout:127.0.0.1:15003', 'udpout:127.0.0.1:15004']
    """
    return [f"udpout:{server.host}:{server.port_of(i)}" for i in range(server.n)]


def _flight_links(vehicles: Sequence[str] | SimServer) -> list[str]:
    if isinstance(vehicles, str):
        raise ValueError(f"vehicles must be a list of link URLs or a simulator, got the string {vehicles!r}")
    if isinstance(vehicles, Sequence):
        return list(vehicles)
    return vehicle_urls(vehicles)


async def fly_formation_async(scenario: ScenarioLike, vehicles: Sequence[str] | SimServer, *,
                              run_dir: str | Path | None = None, autopilot: str = "auto",
                              joystick: str | None = None, joystick_expose: bool = False,
                              forward: Sequence[str] = (), gcs_sysid: int = 255,
                              allowed_senders: Sequence[int] = (255,), discover_timeout_s: float = 30.0,
                              key: bytes | None = None, lockstep: bool | None = None,
                              keep_setpoint_timeout: bool = False, status: bool = False) -> ExitCode:
    """The coroutine of :func:`fly_formation` (same arguments and result), for a program with its own event loop.

    It loads the ground station's compiled kernels first if this process has not (0.4 s, about 15 s the
    first time on a machine), blocking the loop meanwhile: call ``gcs.telemetry.warm_up()`` before the loop
    starts to keep that out of it. Here no vehicle answers within ``discover_timeout_s``, so nothing flies:

    >>> import asyncio, formation
    >>> async def main():
    ...     links = [f"udpout:127.0.0.1:{14540 + i}" for i in range(5)]
    ...     return await formation.fly_formation_async("configs/scenario1.yaml", links, discover_timeout_s=1.0)
    >>> asyncio.run(main())
    <ExitCode.STARTUP: 3>
    """
    from gcs.cli import fly, is_loopback_url
    from gcs.mission import ExitCode
    from mavio.urls import parse_url

    sc = _scenario(scenario)
    require_flyable(sc)
    urls = _flight_links(vehicles)
    if not urls:
        raise ValueError(f"vehicles: no link for the {sc.n_vehicles} vehicles of {sc.name}")
    if len({parse_url(u) for u in urls}) != len(urls):  # one address however it is spelled
        raise ValueError(f"vehicles: the same link is given twice: {urls}")
    if autopilot not in ("auto", "ardupilot", "px4"):
        raise ValueError(f"autopilot must be 'auto', 'ardupilot' or 'px4', got {autopilot!r}")
    if not 1 <= gcs_sysid <= 255:
        raise ValueError(f"gcs_sysid must be in 1..255, got {gcs_sysid}")
    for u in [*urls, *([joystick] if joystick else [])]:
        parse_url(u)  # UrlError (a ValueError) naming the URL
    for u in forward:
        parse_url(u, udp="udpout")  # as the ground station opens a forward (an output, like MAVProxy's --out)
    if joystick and not joystick_expose and not is_loopback_url(joystick):
        raise ValueError(f"joystick {joystick} is not a loopback address: anyone who can reach it could steer the "
                         "leader; pass joystick_expose=True to allow it (and sign with key=)")
    if run_dir is not None:
        old = [n for n in (TELEMETRY_TLOG, SUMMARY_JSON, TRAJECTORY.name) if (Path(run_dir) / n).exists()]
        if old:
            raise ValueError(f"run_dir {run_dir} already holds a run ({', '.join(old)}); nothing is overwritten")
    if lockstep is None:  # fly as the simulator runs: a lockstep simulator waits for a stamping ground station
        lockstep = bool(getattr(vehicles, "lockstep", False))
    code = await fly(sc, urls, autopilot, joystick, list(forward), None if run_dir is None else str(run_dir),
                     gcs_sysid, tuple(allowed_senders), discover_timeout_s, status=status, key=key,
                     joystick_expose=joystick_expose, lockstep=lockstep, keep_setpoint_timeout=keep_setpoint_timeout)
    return ExitCode(code)


def fly_formation(scenario: ScenarioLike, vehicles: Sequence[str] | SimServer, *,
                  run_dir: str | Path | None = None, autopilot: str = "auto", joystick: str | None = None,
                  joystick_expose: bool = False, forward: Sequence[str] = (), gcs_sysid: int = 255,
                  allowed_senders: Sequence[int] = (255,), discover_timeout_s: float = 30.0,
                  key: bytes | None = None, lockstep: bool | None = None, keep_setpoint_timeout: bool = False,
                  status: bool = False) -> ExitCode:
    """Fly the formation over MAVLink with the ground station (``formation gcs``); blocks until it is over.

    ``vehicles``: the link URLs, usually one per vehicle, in any order (vehicles are told apart by system
    id; ``udpout:H:P``, ``udpin:H:P``, ``tcp:H:P``, ``DEVICE,BAUD``; a scenario may list them as
    ``vehicles.links``), or a simulator from :func:`simulated_vehicles`. It discovers the vehicles,
    sets their setpoint timeouts, arms, takes off, flies the mission, lands and disarms. Returns the
    :class:`gcs.mission.ExitCode`: OK (0) mission complete and all landed, ABORTED (1) a safety action
    landed everyone, STARTUP (3) nothing flew, NOT_LANDED (4), INTERRUPTED (130, Ctrl-C after landing).
    ``run_dir`` (must not hold a run) gets telemetry.tlog, the CSV files, events.log and summary.json.
    ``joystick``: where MANUAL_CONTROL arrives (e.g. ``udpin:127.0.0.1:14600``; None: no human input).
    ``lockstep`` (None: as the simulator given in ``vehicles`` runs) stamps every control tick with the
    vehicles' clock, so a lockstep simulator waits for this ground station. ``status`` prints the live status
    line. Raises :class:`scenario.ConfigError` / :class:`scenario.ScenarioRefused` for a bad scenario and
    ValueError for a bad argument, before opening anything.

    A short flight: scenario 1 with one waypoint 7 m away, five ArduCopter-like vehicles at 20x in lockstep
    (about 70 s of vehicle time, some 10 s of wall time):

    >>> import formation, pathlib, tempfile, yaml
    >>> work = pathlib.Path(tempfile.mkdtemp())
    >>> raw = yaml.safe_load(open("configs/scenario1.yaml"))
    >>> raw["navigation"].update(waypoints_m=[[6.0, 3.0, 7.0]], hold_after_last_s=2.0)
    >>> _ = (work / "hop.yaml").write_text(yaml.safe_dump(raw))
    >>> hop = formation.load_scenario(work / "hop.yaml", check=True)
    >>> with formation.simulated_vehicles(hop, speedup=20, lockstep=True, log_dir=work / "truth") as sim:
    ...     code = formation.fly_formation(hop, sim, run_dir=work / "gcs")
    >>> code
    <ExitCode.OK: 0>
    >>> summary = formation.RunDir(work / "gcs").summary()
    >>> summary["mission_complete"], summary["max_bound_ratio"] < 1
    (True, True)
    """
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        pass  # no loop running: this call runs one
    else:
        raise RuntimeError("fly_formation blocks until the flight is over; inside a running event loop, "
                           "await fly_formation_async(...) instead")
    from gcs.telemetry import warm_up

    warm_up()  # before the event loop (see fly_formation_async)
    return asyncio.run(fly_formation_async(
        scenario, vehicles, run_dir=run_dir, autopilot=autopilot, joystick=joystick,
        joystick_expose=joystick_expose, forward=forward, gcs_sysid=gcs_sysid, allowed_senders=allowed_senders,
        discover_timeout_s=discover_timeout_s, key=key, lockstep=lockstep,
        keep_setpoint_timeout=keep_setpoint_timeout, status=status))


@dataclass(frozen=True)
class RunDir:
    """A run directory: what ``formation simulate``, ``formation gcs --out`` and ``formation sim --log`` write.

    Each reader reads its file when called (columns and clocks: :mod:`rundir.schema`) and raises
    :class:`rundir.RunDataError` naming the file (and line) when it is missing or malformed. Positions are
    mission ENU metres; ``t_s`` is mission time (0 = engagement), except in the simulator's truth log
    (simulated time since boot).

    >>> import formation, tempfile
    >>> run = formation.RunDir(formation.simulate_scenario("configs/scenario1.yaml", tempfile.mkdtemp()).out_dir)
    >>> run.summary()["min_pair_distance_m"] > 1.6
    True
    >>> traj = run.trajectory()
    >>> traj.positions_m.shape[1:], float(traj.t_s[0])
    ((5, 3), 0.0)
    >>> edges = run.edges()
    >>> sorted(edges), bool((edges["error_m"] < edges["rho_up_m"]).all())
    (['distance_m', 'error_m', 'i', 'j', 'rho_low_m', 'rho_up_m', 'segment', 't_s'], True)
    >>> run.events()
    Traceback (most recent call last):
      ...
    rundir.readers.RunDataError: .../events.jsonl: file not found
    """

    path: Path

    def __init__(self, path: str | Path) -> None:
        object.__setattr__(self, "path", Path(path))

    def summary(self) -> dict[str, Any]:
        """summary.json: the run's figures (mission_complete, waypoints_reached_s, max_bound_ratio, ...)."""
        return read_summary(self._file(SUMMARY_JSON))

    def trajectory(self, n_vehicles: int | None = None) -> Trajectory:
        """trajectory.csv: ``t_s`` (T,) and ``positions_m`` (T, n, 3), times at which every vehicle has a row."""
        p = self._file(TRAJECTORY.name)
        try:
            return load_trajectory(p, n_vehicles)
        except ValueError as exc:
            raise RunDataError(p, str(exc).removeprefix(f"{p}: ")) from None

    def edges(self) -> dict[str, np.ndarray]:
        """edges.csv by column (t_s, i, j, distance_m, error_m, rho_low_m, rho_up_m, segment), one row per edge
        and time; ``segment`` indexes segments.json (0 in files written before that column)."""
        return read_edges(self._file(EDGES.name))

    def commands(self) -> dict[str, np.ndarray]:
        """commands.csv by column: each vehicle's world-frame velocity command and the human input with its weight."""
        return read_csv(self._file(COMMANDS.name), COMMANDS.columns)

    def events(self) -> list[dict[str, Any]]:
        """events.jsonl, the simulator's events (``formation sim --log``): dicts with t_s, id, kind, detail."""
        p = self._file(EVENTS_JSONL)
        try:
            return read_events(p)
        except ValueError as exc:  # json.JSONDecodeError
            raise RunDataError(p, f"not valid JSON lines: {exc}") from None

    def event_log(self) -> list[str]:
        """events.log, the ground station's phase transitions and safety actions, one line each."""
        return self._file(EVENTS_LOG).read_text(encoding="utf-8").splitlines()

    def _file(self, name: str) -> Path:
        p = self.path / name
        if not p.is_file():
            raise RunDataError(p, "file not found")
        return p
