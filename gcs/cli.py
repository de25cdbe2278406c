"""``formation gcs SCENARIO``: fly the formation over MAVLink.

Exit codes: 0 mission complete and every vehicle landed and disarmed; 1 mission aborted (safety or
a failed command) and every vehicle landed; 2 bad arguments or scenario; 3 could not start (links,
missing or duplicate vehicles, not ready, a setpoint timeout not set or confirmed; nothing flew);
4 some vehicle not confirmed landed and disarmed; 130 stopped by Ctrl-C / SIGTERM after landing
everything.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from mavio.urls import KINDS, LinkAddress, url_type
from view.address import DEFAULT_VIEW

if TYPE_CHECKING:
    from view.frame import Frame

DESCRIPTION = """\
Connects to every vehicle of the SCENARIO (ArduPilot or PX4, told apart by system id), checks they
are ready, sets their setpoint timeout, takes off, flies the formation law with the human's
MANUAL_CONTROL steering the leader, and lands. Any safety breach holds and lands. Links take every
pymavlink and MAVSDK spelling: udpout:H:P, udpin:H:P, udpbcast:H:P, tcp:H:P, tcpin:H:P, DEVICE[,BAUD],
udp://:P, udpout://H:P, tcpin://H:P, serial://DEVICE:BAUD, ..."""

EXAMPLES = (
    ("formation gcs configs/scenario1.yaml --run-dir runs/gcs",
     "fly formation sim's vehicles on 127.0.0.1:14540+i, record the run"),
    ("formation gcs configs/scenario1.yaml --vehicle tcp:127.0.0.1:5760 --vehicle udp://:14541 "
     "--forward udpout:127.0.0.1:14550", "mixed links, the swarm relayed to a ground control station"),
)

EXIT_CODES = (
    (0, "mission complete, every vehicle landed and disarmed"),
    (1, "mission aborted (safety, a failed command), every vehicle landed"),
    (2, "bad arguments (a malformed URL included) or scenario"),
    (3, "could not start (links, missing or duplicate vehicles, not ready, setpoint timeout): nothing flew"),
    (4, "some vehicle not confirmed landed and disarmed"),
    (130, "Ctrl-C or SIGTERM, after landing every vehicle"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML (configs/scenario1.yaml)")
    p.add_argument("--vehicle", action="append", default=None, metavar="URL", type=url_type(KINDS),
                   help="vehicle link, repeatable, any order (vehicles are told apart by system id; "
                        "vehicles.system_ids gives the formation order): udpout:H:P, udpin:H:P, udpbcast:H:P, "
                        "tcp:H:P, tcpin:H:P, DEVICE[,BAUD] or a MAVSDK URL (a bare H:P or udp:H:P listens, as "
                        "in pymavlink); default: vehicles.links of the scenario, else the SITL ports of --autopilot "
                        "(px4: udpin:127.0.0.1:14540+i, one link on 14549 for i >= 9; ardupilot and auto: "
                        "tcp:127.0.0.1:5760+10i), which `formation sim` serves by default")
    p.add_argument("--autopilot", choices=("auto", "ardupilot", "px4"), default="auto",
                   help="autopilot strategy (auto: from each vehicle's heartbeat)")
    p.add_argument("--joystick", default="udpin:127.0.0.1:14600", metavar="URL", type=url_type(KINDS, none=True),
                   help="where MANUAL_CONTROL arrives, any link URL (default udpin:127.0.0.1:14600; 'none' to "
                        "disable)")
    p.add_argument("--joystick-expose", action="store_true",
                   help="allow a --joystick URL on a non-loopback address (e.g. udpin:0.0.0.0:14600); without "
                        "it the joystick port must be on 127.0.0.0/8; warns when signing (--key) is off")
    p.add_argument("--forward", action="append", default=[], metavar="URL", type=url_type(KINDS, udp="udpout"),
                   help="relay the swarm to a GCS user interface, e.g. udpout:127.0.0.1:14550 or tcpin:0.0.0.0:5760 "
                        "(repeatable; an output, as MAVProxy's --out: a bare H:P or udp:H:P sends)")
    p.add_argument("--run-dir", default=None, metavar="DIR", help="run directory (tlog, CSVs, events, summary)")
    p.add_argument("--sysid", type=int, default=255, metavar="ID", help="this ground station's MAVLink system id")
    p.add_argument("--allow-sender", type=int, action="append", default=None, metavar="ID",
                   help="system ids allowed to send MANUAL_CONTROL (repeatable; default 255)")
    p.add_argument("--discover-timeout-s", type=float, default=30.0, metavar="S",
                   help="wall seconds to wait for every vehicle's first heartbeat (default 30)")
    p.add_argument("--key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key (32 raw bytes or 64 hex digits): sign everything sent, accept "
                        "only correctly signed input on every link")
    p.add_argument("--lockstep", action="store_true",
                   help="only with `formation sim --lockstep` (tests, batch runs; never real vehicles): read the "
                        "vehicles' clock as the newest time they reported and stamp setpoints with it, so the "
                        "simulator waits for this ground station instead of flying on while it is late")
    p.add_argument("--keep-setpoint-timeout", action="store_true",
                   help="keep each vehicle's own GUID_TIMEOUT / COM_OF_LOSS_T instead of setting "
                        "safety.setpoint_timeout_s before arming (the flight is refused when a vehicle's value "
                        "fails a check of control.checks.physical_findings)")
    p.add_argument("--view", nargs="?", const=DEFAULT_VIEW, default=None, metavar="[HOST:]PORT",
                   help=f"serve a live 3D view of the flight in the browser (default {DEFAULT_VIEW} when given "
                        "without a value): vehicles, edges by bound ratio, obstacles, waypoints, the human input, "
                        "the supervisor, a vehicle table and the edge errors against their bounds; read-only")
    p.add_argument("--view-expose", action="store_true",
                   help="allow a --view address that is not loopback (e.g. 0.0.0.0:8080); warns when signing "
                        "(--key) is off")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def is_loopback_url(url: str | LinkAddress) -> bool:
    """Whether a link URL stays on this machine (127.0.0.0/8, localhost; serial counts as local)."""
    import ipaddress

    from mavio.urls import parse_url

    addr = url if isinstance(url, LinkAddress) else parse_url(url)
    if addr.kind == "serial":
        return True
    if addr.host == "localhost":
        return True
    try:
        return ipaddress.ip_address(addr.host).is_loopback
    except ValueError:
        return False  # a host name: cannot tell, treat as exposed


def run(args: argparse.Namespace) -> int:
    from gcs.mission import ExitCode
    from mavio.errors import LinkError
    from mavio.keys import load_key
    from mavio.urls import parse_url
    from scenario import ConfigError, load_scenario

    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if not 1 <= args.sysid <= 255:
        print(f"formation gcs: --sysid must be in 1..255, got {args.sysid}", file=sys.stderr)
        return ExitCode.USAGE
    from scenario import require_flyable

    try:
        scenario = load_scenario(args.scenario)
        require_flyable(scenario)  # a scenario that fails `formation check` is refused: nothing opened
    except ConfigError as exc:
        print(f"formation gcs: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    n = scenario.n_vehicles
    from mavio.ports import client_urls, default_layout

    # a real SITL's ports, which `formation sim --autopilot X` serves by default (auto: sim's default, ardupilot)
    default_urls = client_urls(default_layout("px4" if args.autopilot == "px4" else "ardupilot"), n)
    try:  # the scenario's vehicles.links were checked by its loader
        urls = args.vehicle or [parse_url(u) for u in scenario.vehicles.links] or [parse_url(u) for u in default_urls]
    except LinkError as exc:
        print(f"formation gcs: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    joystick: LinkAddress | None = args.joystick
    if joystick and not is_loopback_url(joystick) and not args.joystick_expose:
        print(f"formation gcs: --joystick {joystick} is not a loopback address: anyone who can reach it could "
              "steer the leader; add --joystick-expose to allow it (and use --key)", file=sys.stderr)
        return ExitCode.USAGE
    view_address = None
    if args.view is not None:
        from view.address import ViewAddressError, allowed_view_address

        try:
            view_address = allowed_view_address(args.view, args.view_expose)
        except ViewAddressError as exc:
            print(f"formation gcs: {exc}", file=sys.stderr)
            return ExitCode.USAGE
    if args.run_dir:
        from pathlib import Path

        from rundir import SUMMARY_JSON, TELEMETRY_TLOG, TRAJECTORY

        old = [n for n in (TELEMETRY_TLOG, SUMMARY_JSON, TRAJECTORY.name) if (Path(args.run_dir) / n).exists()]
        if old:
            print(f"formation gcs: --run-dir {args.run_dir} already holds a run ({', '.join(old)}); "
                  "choose another directory (nothing is overwritten)", file=sys.stderr)
            return ExitCode.USAGE
    key = None
    if args.key:
        try:
            key = load_key(args.key)
        except LinkError as exc:
            print(f"formation gcs: {exc}", file=sys.stderr)
            return ExitCode.USAGE
    if len(set(urls)) != len(urls):  # the same address, however it is spelled
        print(f"formation gcs: the same vehicle link is given twice: {[str(u) for u in urls]}", file=sys.stderr)
        return ExitCode.USAGE
    server = None
    try:
        from gcs.telemetry import warm_up

        warm_up()  # before the event loop: loading the kernels inside it would stall the links
        if view_address is not None:
            server = start_view(scenario, view_address, key is not None, "formation gcs")
        return asyncio.run(fly(scenario, urls, args.autopilot, joystick, args.forward, args.run_dir, args.sysid,
                               tuple(args.allow_sender or (255,)), args.discover_timeout_s, key=key,
                               joystick_expose=args.joystick_expose, lockstep=args.lockstep,
                               keep_setpoint_timeout=args.keep_setpoint_timeout,
                               view_sink=server.offer if server is not None else None))
    except LinkError as exc:
        print(f"formation gcs: {exc}", file=sys.stderr)
        return ExitCode.STARTUP
    except ViewStartError as exc:
        print(f"formation gcs: {exc}", file=sys.stderr)
        return ExitCode.STARTUP
    finally:
        if server is not None:
            server.close()


class ViewStartError(RuntimeError):
    """--view could not serve its page (port taken)."""


def start_view(scenario, address: tuple[str, int], signed: bool, prog: str, title: str = "ground station"):
    """Serve the page on ``address`` (already checked by :func:`view.address.check_view_binding`) from a
    process of its own (:class:`view.process.ViewProcess`); returns it (``offer``, ``close``, ``url``)."""
    from view.address import is_loopback_host
    from view.process import ViewProcess
    from view.scene import scene_from_scenario
    from view.server import ViewError

    server = ViewProcess(scene_from_scenario(scenario), *address, title=f"{scenario.name}: {title}")
    try:
        server.start()
    except (ViewError, OSError) as exc:
        raise ViewStartError(str(exc)) from exc
    print(f"{prog}: live view on {server.url} (read-only)", file=sys.stderr, flush=True)
    if not is_loopback_host(address[0]) and not signed:
        print(f"{prog}: warning: the view is exposed beyond loopback (--view-expose) and signing is off (no --key): "
              "anyone who can reach it sees every vehicle's position, and nothing authenticates the links",
              file=sys.stderr, flush=True)
    return server


async def fly(scenario, urls: Sequence[str | LinkAddress], autopilot: str = "auto",
              joystick: str | LinkAddress | None = None, forward: Sequence[str | LinkAddress] | None = None,
              out: str | None = None, gcs_sysid: int = 255,
              allowed_senders: tuple[int, ...] = (255,), discover_timeout_s: float = 30.0,
              status: bool = True, key: bytes | None = None, joystick_expose: bool = False,
              lockstep: bool = False, keep_setpoint_timeout: bool = False,
              view_sink: Callable[[Frame], None] | None = None) -> int:
    """Open everything, fly the mission, close everything; returns the exit code. ``view_sink`` (``--view``)
    is given a :class:`view.Frame` at most 10 times a second from the control tick; it must not block."""
    from gcs.commands import Commander
    from gcs.human import HumanInput
    from gcs.mission import Mission, MissionOptions
    from gcs.station import GroundStation
    from gcs.status import StatusLine
    from mavio.geo import TangentPlane
    from rundir import RunDirWriter
    from scenario.adapt import controller_from_scenario

    o = scenario.origin
    h = scenario.human
    run_dir = RunDirWriter(out, scenario.path) if out else None
    human = HumanInput(scenario.vehicles.system_ids[0], h.max_speed_m_s, h.frame, h.timeout_s, h.deadband,
                       allowed_senders)
    station = GroundStation(scenario.vehicles.system_ids, TangentPlane(o.latitude_deg, o.longitude_deg, o.altitude_m),
                            gcs_sysid, scenario.vehicles.local_offsets_m if scenario.vehicles.position_source
                            == "local" else None, human,
                            Commander(scenario.gcs.command_timeout_s, scenario.gcs.command_retries),
                            run_dir.tlog if run_dir else None, key=key)
    mission = Mission(scenario, station, controller_from_scenario(scenario), run_dir,
                      MissionOptions(autopilot=autopilot, discover_timeout_s=discover_timeout_s, lockstep=lockstep,
                                     keep_setpoint_timeout=keep_setpoint_timeout),
                      StatusLine() if status else None)
    station.event = mission.event
    if view_sink is not None:
        from gcs.view_feed import ViewFeed

        mission.view_feed = ViewFeed(view_sink)
    try:
        await station.open_vehicle_links(urls)
        if joystick:
            if is_loopback_url(joystick):
                mission.event(f"joystick port {joystick}: loopback only (MANUAL_CONTROL from this machine only; "
                              "--joystick-expose to open it to a network)")
            else:
                mission.event(f"joystick port {joystick}: EXPOSED beyond loopback (--joystick-expose)")
                if key is None:
                    mission.event("warning: the joystick port is exposed and signing is off (no --key): any host "
                                  "that can reach it and spoofs system id 255 can steer the leader")
            await station.open_joystick(joystick)
        for f in forward or []:
            await station.open_forward(f)
        station.start_heartbeat()
        return await mission.run()
    finally:
        station.close()
        if run_dir is not None:
            run_dir.close()
