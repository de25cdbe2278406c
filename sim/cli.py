"""``formation sim [SCENARIO]``: simulated MAVLink quadrotors on the real SITLs' ports until Ctrl-C (exit 130).

Ports (``--ports``, :mod:`mavio.ports`, :mod:`sim.transport`): ``px4`` (the default with ``--autopilot
px4``) is PX4 SITL's offboard link, vehicle i binds UDP 14580+i and sends to 127.0.0.1:14540+i (14549 for
i > 9) from boot, then answers the first address that talks to it; ``ardupilot`` (the default with
``--autopilot ardupilot``) is ArduPilot SITL's SERIAL0, a TCP server on 5760+10i; ``base`` is this
project's own layout, vehicle i listens on UDP ``--base-port``+i (default 14540) and answers whoever
sends to it. Scripts written for a real SITL connect unchanged: ``udpin:127.0.0.1:14540`` (MAVSDK
``udpin://0.0.0.0:14540``) for px4, ``tcp:127.0.0.1:5760`` for ardupilot.

The only place in ``sim/`` that reads a scenario (the positional ``SCENARIO``): it is loaded with
:func:`scenario.load_scenario` and turned into a :class:`scenario.world.World` here, with its
``faults:`` timeline (applied at their simulated times, see :mod:`sim.faults`).

Link impairments (``--loss``, ``--burst-loss-s``, ``--burst-every-s``, ``--delay-ms``, ``--jitter-ms``,
``--duplicate``, ``--reorder``; :mod:`sim.impair`) act on every vehicle's link, or only on those
named by ``--impair-vehicle I`` (repeatable); seeded by ``--seed``. Their delays and outages run in
SIMULATED time: a run at ``--speedup K`` is the same flight as one in real time.
``--key FILE`` turns MAVLink 2 signing on from boot (:mod:`sim.signing`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
import threading
from typing import Any

from mavio.ports import DEFAULT_BASE_PORT, LAYOUTS, default_layout
from mavio.urls import url_type
from rundir.schema import EVENTS_JSONL, TRAJECTORY
from sim.impair import add_impairment_arguments, spec_from_args
from sim.server import OUT_HINT, OUT_KINDS

EXIT_STOPPED = 130  # the normal end: Ctrl-C or SIGTERM

DESCRIPTION = """\
Each vehicle is a rigid-body quadrotor with its cascaded low-level controllers behind an emulated
ArduPilot or PX4 MAVLink interface on its own UDP port. With a SCENARIO, the vehicles stand at its
start positions around its origin, with its obstacles, floor and scripted faults. Runs until
stopped; --speedup runs faster than real time (link impairments act in simulated time)."""

EXAMPLES = (
    ("formation sim configs/scenario1.yaml --count 5", "five ArduCopters on TCP 5760, 5770, .. 5800 (as SITL)"),
    ("formation sim --autopilot px4 --count 2", "two PX4 vehicles sending to UDP 14540, 14541 (as PX4 SITL)"),
    ("formation sim configs/scenario1.yaml --loss 0.1 --delay-ms 50 --run-dir runs/truth",
     "lossy links, the true trajectory written to runs/truth"),
)

EXIT_CODES = (
    (2, "bad arguments, scenario, vehicle file or key file; a port already in use"),
    (EXIT_STOPPED, "stopped by Ctrl-C or SIGTERM (the normal end of a run)"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", metavar="SCENARIO", default=None,
                        help="scenario YAML: origin, start positions, obstacles, floor, faults (default: "
                             "vehicles in a row at a default origin)")
    parser.add_argument("--count", type=int, default=None,
                        help="number of vehicles (default: the SCENARIO's count, else 1)")
    parser.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                        help="which autopilot to emulate (default ardupilot)")
    parser.add_argument("--ports", choices=LAYOUTS, default=None,
                        help="port layout (default: the --autopilot's own SITL layout). px4: vehicle i binds UDP "
                             "127.0.0.1:14580+i and sends to 127.0.0.1:14540+i (14549 for i > 9) from boot, then "
                             "answers the first sender only (connect with udpin:127.0.0.1:14540); ardupilot: a TCP "
                             "server on 127.0.0.1:5760+10i, one client at a time (tcp:127.0.0.1:5760); base: "
                             "vehicle i listens on UDP 127.0.0.1:BASE_PORT+i and answers whoever sends to it "
                             "(udpout:127.0.0.1:14540)")
    parser.add_argument("--base-port", type=int, default=None,
                        help=f"with --ports base: vehicle i listens on UDP 127.0.0.1:BASE_PORT+i "
                             f"(default {DEFAULT_BASE_PORT})")
    parser.add_argument("--speedup", type=float, default=1.0, metavar="K",
                        help="simulated seconds per wall-clock second (default 1; < 1 allowed)")
    parser.add_argument("--seed", type=int, default=0, help="seed for wind gusts and sensor noise")
    parser.add_argument("--run-dir", metavar="DIR", default=None,
                        help=f"write the truth: DIR/{TRAJECTORY.name} and DIR/{EVENTS_JSONL}")
    parser.add_argument("--out", metavar="URL", action="append", default=[],
                        type=url_type(OUT_KINDS, udp="udpout", hint=OUT_HINT),
                        help="MAVLink output: also send every vehicle's packets there (repeatable); "
                             "udpout:HOST:PORT, udpout://HOST:PORT, or MAVProxy's HOST:PORT / udp:HOST:PORT")
    parser.add_argument("--vehicle-file", metavar="YAML", default=None,
                        help="vehicle parameter file (default: the paper's hector_quadrotor)")
    parser.add_argument("--physics-hz", type=float, default=1000.0, metavar="HZ", help="physics rate (default 1000)")
    parser.add_argument("--ready-delay-s", type=float, default=2.0, metavar="S",
                        help="simulated seconds after boot until GPS/EKF are ready to arm (default 2)")
    parser.add_argument("--stream", choices=("auto", "on", "off"), default="auto",
                        help="telemetry streams at boot: auto = off for ardupilot (like ArduCopter, "
                             "streams only when asked), on for px4")
    from sim.estimator import DEFAULT_POSITION_NOISE, POSITION_NOISE_PRESETS

    rtk, gps = POSITION_NOISE_PRESETS["rtk"], POSITION_NOISE_PRESETS["gps"]
    parser.add_argument("--position-noise", choices=tuple(POSITION_NOISE_PRESETS), default=DEFAULT_POSITION_NOISE,
                        help="error of the reported position estimates (sim/estimator.py): per vehicle and axis a "
                             "slow Gauss-Markov wander plus a little white noise, in simulated time, seeded by "
                             "--seed and the vehicle index; none = the truth; rtk = centimetre grade "
                             f"({rtk.total_sigma_h_m:.3f} m horizontal, {rtk.total_sigma_v_m:.3f} m vertical per axis, "
                             f"tau {rtk.tau_h_s:g} s); gps = GPS through an EKF, like PX4 SITL "
                             f"({gps.total_sigma_h_m:.3f} m / {gps.total_sigma_v_m:.3f} m, tau {gps.tau_h_s:g} s). "
                             "The vehicles fly on the truth; velocities stay truthful "
                             f"(default {DEFAULT_POSITION_NOISE})")
    parser.add_argument("--gps-noise-m", type=float, default=0.0, metavar="SIGMA_M",
                        help="extra white noise on reported positions, metres, on top of --position-noise and drawn "
                             "anew for every message (default 0)")
    parser.add_argument("--gps-quantum-m", type=float, default=0.0, metavar="STEP_M",
                        help="round reported positions (after --position-noise and --gps-noise-m) to this step, "
                             "metres (default 0: off)")
    parser.add_argument("--key", metavar="FILE", default=None,
                        help="MAVLink 2 signing from boot with this 32-byte key file (raw or 64 hex digits): "
                             "only correctly signed input is accepted, telemetry is signed")
    parser.add_argument("--view", nargs="?", const="127.0.0.1:8080", default=None, metavar="[HOST:]PORT",
                        help="serve a live 3D view of the simulator's truth in the browser (default "
                             "127.0.0.1:8080 when given without a value; needs SCENARIO): true positions, "
                             "trails, obstacles, waypoints, each vehicle's mode and armed state; read-only")
    parser.add_argument("--view-expose", action="store_true",
                        help="allow a --view address that is not loopback (e.g. 0.0.0.0:8080); warns when "
                             "signing (--key) is off")
    parser.add_argument("--no-faults", action="store_true",
                        help="ignore the SCENARIO's faults: timeline")
    parser.add_argument("--faults-on-sigusr1", action="store_true",
                        help="the SCENARIO's fault times count from the simulated time at which this process gets "
                             "SIGUSR1 (none fires before), for harnesses that place faults after an event they see, "
                             "like formation bench faults after the formation engaged")
    parser.add_argument("--lockstep", action="store_true",
                        help="tests and batch runs only: once a ground station streams setpoints, simulated time "
                             "waits for it (at most --lockstep-lead-s past the newest setpoint stamp), so a busy "
                             "machine slows the flight instead of changing it; `formation gcs --lockstep` stamps "
                             "what it has seen. Never a model of a real vehicle")
    parser.add_argument("--lockstep-lead-s", type=float, default=None, metavar="S",
                        help="vehicle seconds the simulator may run past the newest setpoint stamp [0.25]; more than a "
                             "control tick + a telemetry period + the worst link delay")
    parser.add_argument("--lockstep-wait-s", type=float, default=None, metavar="S",
                        help="wall seconds to wait for a silent ground station before running free [1.0]")
    add_impairment_arguments(parser, what="vehicle link")
    parser.add_argument("--impair-vehicle", metavar="I", type=int, action="append", default=None,
                        help="apply the impairments only to vehicle index I (0-based; repeatable; default: all)")


def _fail(msg: str) -> int:
    print(f"formation sim: error: {msg}", file=sys.stderr)
    return 2


def build_server(args: argparse.Namespace) -> Any:
    """The SimServer the arguments describe (raises ValueError with a readable message)."""
    from scenario.adapt import world_from_scenario
    from scenario.world import World, default_world
    from sim.autopilot import TelemetryNoise
    from sim.estimator import DEFAULT_POSITION_NOISE
    from sim.params import load_vehicle_params
    from sim.server import SimServer

    count = args.count
    if count is not None and not 1 <= count <= 254:
        raise ValueError(f"--count must be in 1..254, got {count}")
    if not (math.isfinite(args.speedup) and args.speedup > 0):
        raise ValueError(f"--speedup must be > 0, got {args.speedup}")
    if args.scenario is not None:
        from scenario import load_scenario

        world = world_from_scenario(load_scenario(args.scenario))
        if getattr(args, "no_faults", False):
            world = dataclasses.replace(world, faults=())
        if count is not None and count != world.count:
            if count > world.count:
                raise ValueError(f"--count {count} but {args.scenario} places {world.count} vehicles")
            faults = tuple(f for f in world.faults if f.vehicle is None or f.vehicle < count)
            world = World(world.origin_lat_deg, world.origin_lon_deg, world.origin_alt_m,
                          world.ground_enu_m[:count], world.obstacles_enu_m, world.obstacle_radii_m,
                          world.floor_z_m, faults)
    else:
        world = default_world(count if count is not None else 1)
    params = load_vehicle_params(args.vehicle_file) if args.vehicle_file else None
    noise = TelemetryNoise(position_sigma_m=args.gps_noise_m, position_quantum_m=args.gps_quantum_m,
                           position=getattr(args, "position_noise", None) or DEFAULT_POSITION_NOISE)
    stream = {"auto": None, "on": True, "off": False}[args.stream]
    if not (math.isfinite(args.ready_delay_s) and args.ready_delay_s >= 0):
        raise ValueError(f"--ready-delay-s must be >= 0, got {args.ready_delay_s}")
    spec = spec_from_args(args)
    impair_vehicles = args.impair_vehicle
    if impair_vehicles is not None:
        for i in impair_vehicles:
            if not 0 <= i < world.count:
                raise ValueError(f"--impair-vehicle {i}: not a vehicle index 0..{world.count - 1}")
        if not spec.active:
            raise ValueError("--impair-vehicle needs an impairment (--loss, --delay-ms, ...)")
    key = None
    if args.key is not None:
        from mavio.keys import key_file_warning, load_key

        key = load_key(args.key)
        warn = key_file_warning(args.key)
        if warn:
            print(f"formation sim: warning: {warn}", file=sys.stderr)
    ports = args.ports or default_layout(args.autopilot)
    if args.base_port is not None and ports != "base":
        raise ValueError(f"--base-port applies to --ports base only (the {ports} layout has the SITL's own ports)")
    base_port = DEFAULT_BASE_PORT if args.base_port is None else args.base_port
    return SimServer(world, autopilot=args.autopilot, base_port=base_port, ports=ports, speedup=args.speedup,
                     seed=args.seed, log_dir=args.run_dir, outs=args.out, params=params,
                     physics_hz=args.physics_hz, ready_delay_s=args.ready_delay_s, stream_on_boot=stream,
                     noise=noise, impairment=spec, impair_vehicles=impair_vehicles, signing_key=key,
                     faults_on_signal=bool(getattr(args, "faults_on_sigusr1", False)), **_lockstep_kwargs(args))


def _lockstep_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    from sim.server import LOCKSTEP_LEAD_S, LOCKSTEP_WAIT_S

    lead, wait = getattr(args, "lockstep_lead_s", None), getattr(args, "lockstep_wait_s", None)
    if not getattr(args, "lockstep", False):
        if lead is not None or wait is not None:
            raise ValueError("--lockstep-lead-s / --lockstep-wait-s need --lockstep")
        return {}
    return {"lockstep": True, "lockstep_lead_s": LOCKSTEP_LEAD_S if lead is None else lead,
            "lockstep_wait_s": LOCKSTEP_WAIT_S if wait is None else wait}


def run(args: argparse.Namespace) -> int:
    from sim.server import SimError
    from view.address import ViewAddressError, allowed_view_address

    view_address = None
    if args.view is not None:
        try:
            view_address = allowed_view_address(args.view, args.view_expose)
        except ViewAddressError as exc:
            return _fail(str(exc))
        if args.scenario is None:
            return _fail("--view needs a SCENARIO (the page draws its obstacles and waypoints)")
    try:
        server = build_server(args)
        server.open()
    except (ValueError, SimError, OSError) as exc:
        return _fail(str(exc))
    view = None
    if view_address is not None:
        from view.server import ViewError

        try:
            view = _start_view(args, server, view_address)
        except (ViewError, OSError) as exc:
            server.close()
            print(f"formation sim: {exc}", file=sys.stderr)
            return 3
    stop = threading.Event()
    stopped_by: list[int] = []

    def _on_signal(signum: int, frame: object) -> None:
        stopped_by.append(signum)
        stop.set()

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    if getattr(args, "faults_on_sigusr1", False):
        old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, lambda signum, frame: server.arm_faults())
    print(server.table(), flush=True)
    if server.lockstep:
        print(f"formation sim: lockstep with the ground station's setpoints (lead {server.lockstep_lead_s:g} s "
              f"vehicle time, free after {server.lockstep_wait_s:g} s wall without one)", flush=True)
    print(f"formation sim: {server.n} vehicle(s), {args.autopilot}, {server.port_layout} ports, speedup "
          f"{args.speedup:g}; Ctrl-C to stop", flush=True)
    if server.impairment is not None:
        which = "all vehicles" if args.impair_vehicle is None else f"vehicles {sorted(set(args.impair_vehicle))}"
        print(f"formation sim: link impairments on {which}: {server.impairment.describe()} "
              f"(simulated time, seed {args.seed})", flush=True)
    if server.signing_at_boot:
        print(f"formation sim: MAVLink 2 signing on from boot, key fingerprint {server.key_fingerprint} "
              "(unsigned input is refused)", flush=True)
    if server.faults.pending:
        print(f"formation sim: {len(server.faults.pending)} scripted fault(s) from {args.scenario}"
              + (", their times counted from SIGUSR1" if server.faults.t_ref_s is None else ""), flush=True)
    try:
        server.run(stop)
    finally:
        server.close()
        if view is not None:
            view.close()
        for s, h in old.items():
            signal.signal(s, h)
    st = server.stats
    print(f"formation sim: stopped at t = {server.t_s:.2f} s simulated ({st['wall_s']:.1f} s wall, "
          f"{st['rx_messages']} messages in, {st['tx_datagrams']} datagrams out)", flush=True)
    rej = {k: v for k, v in server.rejections().items() if v}
    if rej:
        print("formation sim: rejected input: " + ", ".join(f"{k} {v}" for k, v in rej.items()), flush=True)
    for i in range(server.n):
        c = server.impairment_counters(i)
        if c is not None:
            up, down = c["up"], c["down"]
            print(f"formation sim: vehicle {i} link: up {up['packets']} in / {up['dropped']} dropped / "
                  f"{up['duplicated']} duplicated / {up['reordered']} reordered / {up['delayed']} delayed; "
                  f"down {down['packets']} / {down['dropped']} / {down['duplicated']} / {down['reordered']} / "
                  f"{down['delayed']}", flush=True)
    return EXIT_STOPPED if stopped_by else 0


def _start_view(args: argparse.Namespace, server, address: tuple[str, int]):  # -> view.process.ViewProcess
    """The page of the truth, from a process of its own; the server's chunks feed it (sim/view_feed.py)."""
    import numpy as np

    from scenario import load_scenario
    from sim.view_feed import TruthFeed
    from view.address import is_loopback_host
    from view.process import ViewProcess
    from view.scene import scene_from_scenario

    sc = load_scenario(args.scenario)
    scene = scene_from_scenario(sc)
    n = server.n  # --count may fly fewer than the scenario places
    keep = (scene.edge_i < n) & (scene.edge_j < n)
    scene = dataclasses.replace(scene, sysids=tuple(ap.sysid for ap in server.autopilots),
                                edge_i=np.asarray(scene.edge_i)[keep], edge_j=np.asarray(scene.edge_j)[keep])
    view = ViewProcess(scene, *address, title=f"{sc.name}: simulator truth")
    view.start()
    server.view_feed = TruthFeed(view.offer)
    print(f"formation sim: live view of the truth on {view.url} (read-only)", flush=True)
    if not is_loopback_host(address[0]) and args.key is None:
        print("formation sim: warning: the view is exposed beyond loopback (--view-expose) and signing is off "
              "(no --key)", file=sys.stderr, flush=True)
    return view
