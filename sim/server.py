"""The simulator process core: one Fleet, one autopilot and one MAVLink port per vehicle, one loop.

Scheduling: physics advances in chunks of ``chunk_s`` simulated seconds (default 10 ms = 10 steps at
1 kHz). After each chunk every autopilot runs its mode logic and telemetry, and the packets it
produced go out as one datagram per destination (split at ``MAX_DATAGRAM`` bytes). Between chunks the
loop waits on all sockets at once (``selectors``) until the next chunk is due by the wall clock
times ``speedup``. If the loop falls behind it runs chunks back to back; if it is still more than
``MAX_LAG_WALL_S`` of wall time behind, it says so once on stderr and drops the backlog (simulated
time then runs slower than asked, never in bursts).

Lockstep (``lockstep``, ``formation sim --lockstep``; for tests and batch runs, never a model of a real
vehicle): simulated time starts with the first datagram that reaches a vehicle (so a ground station
that is slow to start does not find the scenario's faults already past; it must send first, as a
``udpout`` ground station does), and runs at most ``lockstep_lead_s`` past the newest ``time_boot_ms``
stamp of a SET_POSITION_TARGET_LOCAL_NED or SYSTEM_TIME that reached any vehicle's socket
(``formation gcs --lockstep`` stamps the vehicle time it has seen, every control tick). A ground
station that falls behind (a busy machine, a stalled process) then stops vehicle time instead of
flying late, so a flight ends the same way at any ``speedup`` and machine load. If no new stamp comes
for ``lockstep_wait_s`` wall seconds (the ground station died, or does not stamp) the simulator runs
free at ``speedup`` until stamps come again.

Each vehicle i (system id i+1, component 1) owns one port in the layout ``ports`` (:mod:`mavio.ports`,
:mod:`sim.transport`): ``base`` binds UDP 127.0.0.1:base_port+i and answers whoever sent to it (the
in-process default); ``px4`` is PX4 SITL's offboard link (binds 14580+i, sends to 127.0.0.1:14540+i from
boot, locks onto the first sender); ``ardupilot`` is ArduPilot SITL's SERIAL0 (a TCP server on 5760+10i).
Every vehicle also sends everything to each ``outs`` address. In lockstep, while no ground station has
sent anything yet, every vehicle repeats its boot HEARTBEAT once a wall second, so a client that
listens first (``udpin`` on the px4 layout, a TCP client) finds it.

Logs (``log_dir``, :class:`rundir.TruthLogWriter`): trajectory.csv (mission ENU, true state, every
``1/log_rate_hz`` simulated seconds) and events.jsonl; columns and keys in :mod:`rundir.schema`.
Both are written with whole-line ``os.write`` calls, so a killed run leaves only complete rows.

Receiving (:meth:`SimServer.handle_datagram`, the byte-level entry point): every UDP datagram is
parsed on its own (a frame cut off at the end of a datagram is discarded, never glued to the next
datagram); a TCP stream (the ardupilot layout) is first cut into whole frames, each batch of which is
one "datagram" here. What cannot be used is counted by kind in ``rx_rejected`` (:meth:`SimServer.rejections`):
``bad_prefix`` (bytes that start no frame), ``bad_crc``, ``bad_length``, ``bad_header`` (unknown
incompat flags), ``parse_error``, ``truncated``, ``unknown_msgid``, the signing refusals
``unsigned`` / ``bad_signature`` / ``replay``, and the autopilots' semantic refusals
(``setpoints_refused``, ``commands_refused``, ``param_set_refused``, ``manual_dropped``,
``not_for_me``: addressed to another system or component). A handler that raises is logged
(``handler_error``) and counted in ``handler_errors``; the link keeps running.

Link impairments (``impairment``, :mod:`sim.impair`): per impaired vehicle an uplink and a downlink
:class:`sim.impair.Impairment` sharing one outage chain, fed with SIMULATED time, so delays and
outages are the same in vehicle time at any ``speedup``; released once per chunk. Signing
(``signing_key``): every vehicle boots with MAVLink 2 signing on (see :mod:`sim.signing`).
Scripted faults (``faults``, default ``world.faults``): :mod:`sim.faults`; with ``faults_on_signal`` their
times count from :meth:`SimServer.arm_faults` (``formation sim --faults-on-sigusr1``). At shutdown every vehicle
gets one ``link_stats`` event (impairment counters, rejections, silent drops).
"""

from __future__ import annotations

import math
import selectors
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mavio.framing import HEADER_LEN_V2, MARKER_V2, frame_length_v2
from mavio.geo import ned_to_enu
from mavio.keys import KEY_LEN, fingerprint
from mavio.ports import LAYOUTS, ardupilot_port, px4_local_port, px4_remote_port
from mavio.signing import REJECT_REASONS, signing_timestamp
from mavio.urls import LinkAddress, parse_url
from rundir import TruthLogWriter
from scenario.model import Fault
from scenario.world import World
from sim.autopilot import AUTOPILOTS, Autopilot, TelemetryNoise, VehicleState
from sim.faults import FaultRunner, scripted_faults
from sim.fleet import Fleet
from sim.impair import Impairment, ImpairmentSpec, link_pair
from sim.params import VehicleParams, load_vehicle_params
from sim.transport import (
    MAX_PEERS,  # noqa: F401 - re-exported: the base layout's peer limits
    PEER_TIMEOUT_WALL_S,  # noqa: F401
    PortError,
    Px4UdpPort,
    TcpServerPort,
    UdpListenPort,
    VehiclePort,
)
from sim.view_feed import TruthFeed

MAX_DATAGRAM = 1200  # bytes; keeps --out datagrams under a typical path MTU
MAX_LAG_WALL_S = 1.0
# lockstep gate: message id -> byte offset of time_boot_ms in the payload (SET_POSITION_TARGET_LOCAL_NED;
# SYSTEM_TIME, which `formation gcs --lockstep` sends in the ticks without setpoints)
LOCKSTEP_STAMPS = {84: 0, 2: 8}
# vehicle seconds the simulator may run past the newest stamp: more than a control tick + a telemetry
# period + the worst link delay (0.05 + 0.05 + 0.07 with --delay-ms 50 --jitter-ms 20), or the ground
# station, which ticks on the vehicle time it has seen, would wait for data the simulator has not sent
LOCKSTEP_LEAD_S = 0.25
LOCKSTEP_WAIT_S = 1.0  # wall seconds it waits for a ground station before it runs free
LOG_FLUSH_WALL_S = 0.25
MAX_EVENTS_KEPT = 100_000
BOOT_HEARTBEAT_WALL_S = 1.0  # lockstep, before any ground station spoke: the boot HEARTBEAT's repeat
PARSE_REJECTS = ("bad_prefix", "bad_crc", "bad_length", "bad_header", "parse_error", "truncated", "unknown_msgid",
                 "unsigned", "bad_signature", "replay")
SEMANTIC_REJECTS = ("setpoints_refused", "commands_refused", "param_set_refused", "manual_dropped", "not_for_me")


def _bad_data_kind(reason: str) -> str:
    r = reason.lower()
    if "prefix" in r:
        return "bad_prefix"
    if "crc" in r:
        return "bad_crc"
    if "signature" in r:
        return "signature"
    if "length" in r:
        return "bad_length"
    if "incompat" in r:
        return "bad_header"
    return "parse_error"


class SimError(RuntimeError):
    """The simulator cannot start (bad argument, port in use)."""


#: what ``--out`` takes: MAVLink outputs over UDP from each vehicle's own socket (a broadcast or TCP output
#: would need sockets of their own)
OUT_KINDS = ("udpout",)
OUT_HINT = "formation sim sends --out from each vehicle's UDP socket"


def parse_out(url: str | LinkAddress) -> tuple[str, int]:
    """An output (``udpout:HOST:PORT`` or any spelling of one; ``udp:`` and a bare ``HOST:PORT`` send, as
    MAVProxy's ``--out``) -> (host, port); :class:`mavio.errors.UrlError` (a ValueError) naming the url."""
    if isinstance(url, LinkAddress):
        url = url.text or url.canonical
    return parse_url(url, OUT_KINDS, what="--out", hint=OUT_HINT, udp="udpout").endpoint


class SimServer:
    """Simulated MAVLink vehicles on UDP; see the module docstring."""

    def __init__(self, world: World, autopilot: str = "ardupilot", base_port: int = 14540,
                 speedup: float = 1.0, seed: int = 0, log_dir: str | Path | None = None,
                 outs: Sequence[str | LinkAddress] = (), params: VehicleParams | None = None, *,
                 physics_hz: float = 1000.0, chunk_s: float = 0.01, ready_delay_s: float = 2.0,
                 stream_on_boot: bool | None = None, noise: TelemetryNoise | None = None,
                 wind: Any = None, host: str = "127.0.0.1", log_rate_hz: float = 50.0,
                 quiet: bool = False, impairment: ImpairmentSpec | None = None,
                 impair_vehicles: Sequence[int] | None = None, signing_key: bytes | None = None,
                 faults: Sequence[Fault] | None = None, lockstep: bool = False,
                 lockstep_lead_s: float = LOCKSTEP_LEAD_S, lockstep_wait_s: float = LOCKSTEP_WAIT_S,
                 ports: str = "base", faults_on_signal: bool = False) -> None:
        if autopilot not in AUTOPILOTS:
            raise SimError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
        if ports not in LAYOUTS:
            raise SimError(f"port layout must be one of {', '.join(LAYOUTS)}, got {ports!r}")
        if not (isinstance(speedup, int | float) and math.isfinite(speedup) and speedup > 0):
            raise SimError(f"speedup must be a number > 0, got {speedup!r}")
        n = world.count
        if n > 254:
            raise SimError(f"at most 254 vehicles (MAVLink system ids 1..254), got {n}")
        if ports == "base" and not (isinstance(base_port, int) and 1 <= base_port and base_port + n - 1 <= 65535):
            raise SimError(f"base port {base_port!r} with {n} vehicles leaves the port range 1..65535")
        if not (math.isfinite(log_rate_hz) and log_rate_hz >= 50.0):
            raise SimError(f"log_rate_hz must be >= 50, got {log_rate_hz}")
        try:
            self.outs = [parse_out(u) for u in outs]
        except ValueError as exc:
            raise SimError(str(exc)) from None
        self.world = world
        self.autopilot_name = autopilot
        self.base_port = base_port
        self.host = host
        self.port_layout = ports
        self.ports: list[VehiclePort] = [self._make_port(i) for i in range(n)]
        self.speedup = float(speedup)
        if not (math.isfinite(lockstep_lead_s) and lockstep_lead_s > 0):
            raise SimError(f"lockstep lead must be > 0 s, got {lockstep_lead_s!r}")
        if not (math.isfinite(lockstep_wait_s) and lockstep_wait_s > 0):
            raise SimError(f"lockstep wait must be > 0 s, got {lockstep_wait_s!r}")
        self.lockstep = bool(lockstep)
        self.lockstep_lead_s = float(lockstep_lead_s)
        self.lockstep_wait_s = float(lockstep_wait_s)
        self._gate_s = -math.inf  # newest setpoint stamp (vehicle s) from a ground station; -inf: none streams
        self._gate_wall = 0.0  # wall time it last advanced
        self._heard_gcs = False  # lockstep: simulated time starts with the first datagram that arrives
        self.seed = int(seed)
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.quiet = quiet
        self.vehicle_params = params if params is not None else load_vehicle_params(None)
        self.fleet = Fleet(self.vehicle_params, world.home_ned_m(), physics_hz=physics_hz,
                           ground_down_m=world.ground_down_m, wind=wind, seed=self.seed)
        steps = chunk_s * self.fleet.physics_hz
        if not (math.isfinite(steps) and steps >= 1 and abs(steps - round(steps)) < 1e-6):
            raise SimError(f"chunk_s = {chunk_s} must be a whole number (>= 1) of physics steps")
        self.chunk_steps = int(round(steps))
        self.chunk_s = self.chunk_steps * self.fleet.dt_s
        self.log_interval_s = 1.0 / log_rate_hz
        cls, make_params = AUTOPILOTS[autopilot]
        if stream_on_boot is None:
            stream_on_boot = autopilot == "px4"  # ArduPilot streams nothing until asked; PX4 does
        boot_unix = time.time()
        homes = world.home_ned_m()
        self.autopilots: list[Autopilot] = []
        for i in range(n):
            rng = np.random.default_rng([self.seed, i])
            self.autopilots.append(cls(i, i + 1, self.fleet, homes[i], world.origin, make_params(i + 1),
                                       self._emit, boot_unix_s=boot_unix, ready_delay_s=ready_delay_s,
                                       stream_on_boot=stream_on_boot, noise=noise, rng=rng))
        self.events: list[dict[str, Any]] = []
        self.stats: dict[str, Any] = {"chunks": 0, "rx_datagrams": 0, "rx_messages": 0, "rx_errors": 0,
                                      "tx_datagrams": 0, "tx_bytes": 0, "tx_errors": 0, "lag_drops": 0,
                                      "wall_s": 0.0, "sim_s": 0.0, "handler_errors": 0, "silent_dropped": 0,
                                      "lockstep_waits": 0, "lockstep_wait_wall_s": 0.0, "lockstep_releases": 0}
        self._rx_rejects = [dict.fromkeys(PARSE_REJECTS, 0) for _ in range(n)]
        self._silent_dropped = [0] * n
        # link impairments: (uplink, downlink) per impaired vehicle, None for a perfect link
        self.impairment = impairment if impairment is not None and impairment.active else None
        self._links: list[tuple[Impairment, Impairment] | None] = [None] * n
        if self.impairment is not None:
            which = range(n) if impair_vehicles is None else impair_vehicles
            for i in which:
                if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < n:
                    raise SimError(f"impaired vehicle {i!r} is not an index 0..{n - 1}")
                self._links[i] = link_pair(self.impairment, [self.seed, 1000 + i])
        self._impaired = [i for i in range(n) if self._links[i] is not None]
        # live views for readers of ``stats`` (semantic refusals: :meth:`rejections`)
        self.stats["rx_rejected"] = self._rx_rejects
        self.stats["impairment"] = {i: {"up": lk[0].counters, "down": lk[1].counters}
                                    for i, lk in enumerate(self._links) if lk is not None}
        # signing from boot
        if signing_key is not None:
            if len(signing_key) != KEY_LEN:
                raise SimError(f"signing key must have {KEY_LEN} bytes, got {len(signing_key)}")
            for ap in self.autopilots:
                ap.mav.enable_signing(bytes(signing_key))
        self.signing_at_boot = signing_key is not None
        self.key_fingerprint = fingerprint(signing_key) if signing_key is not None else None
        # scripted faults
        try:
            timeline = scripted_faults(world.faults if faults is None else faults, n)
            self.faults = FaultRunner(timeline, self.fleet, self.autopilots, self._emit, deferred=faults_on_signal)
        except ValueError as exc:
            raise SimError(str(exc)) from None
        # set by arm_faults() (a signal handler may call it); the next physics chunk arms the deferred timeline
        self._arm_faults = threading.Event()
        self._sel: selectors.BaseSelector | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._truth: TruthLogWriter | None = None
        self._next_log_t = 0.0
        self._last_flush_wall = 0.0
        self._contacts: set[tuple[int, str]] = set()
        self._obstacles_ned = world.obstacles_ned_m()
        self._warned_lag = False
        self._opened = False
        self._closed = False
        self._offline = False
        self._offline_out: list[list[bytes]] = [[] for _ in range(n)]

    # ------------------------------------------------------------------ lifecycle
    @property
    def n(self) -> int:
        return self.world.count

    @property
    def t_s(self) -> float:
        return self.fleet.t_s

    def _make_port(self, i: int) -> VehiclePort:
        if self.port_layout == "px4":
            return Px4UdpPort(i, self.host, px4_local_port(i), px4_remote_port(i))
        if self.port_layout == "ardupilot":
            return TcpServerPort(i, self.host, ardupilot_port(i))
        return UdpListenPort(i, self.host, self.base_port + i)

    def port_of(self, i: int) -> int:
        """The port vehicle i binds (UDP, or TCP for the ardupilot layout)."""
        return self.ports[i].port

    def open(self) -> None:
        """Bind every socket and open the logs (idempotent). Raises SimError when a port is taken."""
        if self._opened:
            return
        sel = selectors.DefaultSelector()
        try:
            for i, port in enumerate(self.ports):
                try:
                    port.open(sel)
                except PortError as exc:
                    raise SimError(f"{exc} for vehicle {i} (sysid {i + 1})") from None
        except BaseException:
            for port in self.ports:
                port.close()
            sel.close()
            raise
        self._socks_open = True
        self._sel = sel
        if self.log_dir is not None:
            try:
                self._truth = TruthLogWriter(self.log_dir)
            except OSError as exc:
                self._close_sockets()
                raise SimError(f"cannot write logs in {self.log_dir}: {exc.strerror or exc}") from None
        self._opened = True
        if self.signing_at_boot:
            for i in range(self.n):
                self._emit(i, "signing", {"enabled": True, "by": "key file", "fingerprint": self.key_fingerprint})
        if self.impairment is not None:
            self._emit(None, "impairment", {"spec": self.impairment.describe(), "vehicles": self._impaired,
                                            "time": "simulated"})
        # load (or compile) the physics kernel now, on a throwaway fleet, so the first chunk of the
        # real-time loop does not start seconds late (the first _after_chunk loads the contact kernel)
        Fleet(self.vehicle_params, np.zeros((1, 3)), physics_hz=self.fleet.physics_hz).step(1)
        self._after_chunk()  # t = 0: state snapshot, boot heartbeats, first log row

    def start(self) -> None:
        """Open and run the loop in a background thread."""
        self.open()
        if self._thread is not None:
            raise SimError("already started")
        self._stop.clear()
        self._thread = threading.Thread(target=self.run, args=(self._stop,), name="sim-server", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the background loop (if any) and close sockets and logs."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._opened:
            for i in range(self.n):
                self._emit(i, "link_stats", self.link_stats(i))
        if self._truth is not None:
            self._truth.close()
            self._truth = None
        self._close_sockets()

    def _close_sockets(self) -> None:
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        for port in self.ports:
            port.close()
        self._socks_open = False

    _socks_open = False

    def __enter__(self) -> SimServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ the loop
    def run(self, stop_event: threading.Event | None = None) -> None:
        """Run until ``stop_event`` is set (foreground). Closes nothing: call :meth:`close` after."""
        self.open()
        stop = stop_event if stop_event is not None else self._stop
        wall0 = time.monotonic()
        sim0 = self.fleet.t_s
        start_wall, start_sim = wall0, sim0
        chunk = self.chunk_s
        last_boot_hb = wall0  # open() sent the first ones
        while not stop.is_set():
            now = time.monotonic()
            if self.lockstep and not self._heard_gcs:
                # nobody to wait for yet: a ground station that takes long to start (its imports, a
                # first compile) must not find the scenario's faults already past
                if now - last_boot_hb >= BOOT_HEARTBEAT_WALL_S:
                    last_boot_hb = now
                    self._boot_heartbeats()
                self._poll(0.05)
                wall0 = time.monotonic()
                continue
            if self.lockstep and self.fleet.t_s + chunk > self._gate_s + self.lockstep_lead_s + 1e-9:
                if now - self._gate_wall < self.lockstep_wait_s:
                    # the ground station has not answered the latest telemetry: wait for it (vehicle
                    # time stands still), and do not make up the wall time afterwards
                    self._poll(0.002)
                    waited = time.monotonic() - now
                    self.stats["lockstep_waits"] += 1
                    self.stats["lockstep_wait_wall_s"] += waited
                    wall0 += waited
                    continue
                if math.isfinite(self._gate_s):  # no ground station streams (or it died): run free
                    self.stats["lockstep_releases"] += 1
                    self._emit(None, "lockstep_released", {"last_setpoint_s": round(self._gate_s, 3),
                                                           "waited_wall_s": round(now - self._gate_wall, 3)})
                    self._gate_s = -math.inf
            lag = sim0 + (now - wall0) * self.speedup - self.fleet.t_s
            if lag < chunk:
                self._poll(min((chunk - lag) / self.speedup, 0.05))
                continue
            if lag > MAX_LAG_WALL_S * self.speedup + chunk:
                self.stats["lag_drops"] += 1
                if not self._warned_lag:
                    self._warned_lag = True
                    rate = (self.fleet.t_s - start_sim) / max(now - start_wall, 1e-9)
                    print(f"formation sim: cannot keep up with --speedup {self.speedup:g} "
                          f"({self.n} vehicles): running at about {rate:.2f}x real time", file=sys.stderr)
                wall0, sim0 = now, self.fleet.t_s
            self._poll(0.0)
            self.fleet.step(self.chunk_steps)
            self._after_chunk()
            self.stats["chunks"] += 1
            self.stats["wall_s"] = time.monotonic() - start_wall
            self.stats["sim_s"] = self.fleet.t_s - start_sim

    def step_chunks(self, count: int) -> None:
        """Advance ``count`` chunks now, ignoring the wall clock (tests, benchmarks; no thread)."""
        self.open()
        for _ in range(count):
            self._poll(0.0)
            self.fleet.step(self.chunk_steps)
            self._after_chunk()
            self.stats["chunks"] += 1

    def step_offline(self, count: int) -> None:
        """Advance ``count`` chunks with no sockets, no logs and no wall clock (in-process drivers:
        fuzzing, tests). Feed input with :meth:`handle_datagram`; what the vehicles send collects
        per vehicle for :meth:`take_offline` (after the downlink impairment, if any)."""
        if self._opened:
            raise SimError("step_offline on an opened server: use step_chunks")
        if not self._offline:
            self._offline = True
            self._after_chunk()  # t = 0: state snapshot, boot heartbeats
        for _ in range(count):
            self.fleet.step(self.chunk_steps)
            self._after_chunk()
            self.stats["chunks"] += 1

    def take_offline(self, i: int) -> list[bytes]:
        """The datagrams vehicle i sent since the last call (in-process use, see :meth:`step_offline`)."""
        self._send(i)
        out = self._offline_out[i]
        self._offline_out[i] = []
        return out

    def _boot_heartbeats(self) -> None:
        """Lockstep before the first ground-station datagram: vehicle time stands still, so say the
        vehicles are there again (a listening client, a TCP client that connected late)."""
        for i, ap in enumerate(self.autopilots):
            ap.send_heartbeat()
            self._send(i)

    def _poll(self, timeout_s: float) -> None:
        sel = self._sel
        assert sel is not None
        for key, _ in sel.select(timeout_s):
            i = key.data
            port = self.ports[i]
            errors = port.rx_errors
            got = port.readable(key.fileobj, sel)
            self.stats["rx_errors"] += port.rx_errors - errors  # e.g. ICMP port unreachable from a vanished peer
            for data, addr in got:
                self.stats["rx_datagrams"] += 1
                self.receive(i, data, addr)
            self._send(i)

    def receive(self, i: int, data: bytes, addr: tuple[str, int] | None = None) -> None:
        """A datagram reaches vehicle i's radio: dropped while a silent fault holds, else through the
        uplink impairment (if any) to :meth:`handle_datagram`. What a socket read calls."""
        if self.lockstep:
            self._note_setpoint_stamp(data)
        if self.faults.silent(i):
            self._silent_dropped[i] += 1
            self.stats["silent_dropped"] += 1
            return
        link = self._links[i]
        if link is None:
            self.handle_datagram(i, data, addr)
            return
        t = self.fleet.t_s
        link[0].push(t, (data, addr))
        for d, a in link[0].pop_due(t):
            self.handle_datagram(i, d, a)

    def _note_setpoint_stamp(self, data: bytes) -> None:
        """Lockstep: the newest time_boot_ms of a SET_POSITION_TARGET_LOCAL_NED in a datagram, read
        from the raw MAVLink 2 frames as they reach the radio (before a silent fault, a loss or a
        delay acts on them: the gate follows the ground station's progress, not the link's)."""
        self._heard_gcs = True
        k, n = 0, len(data)
        while k + HEADER_LEN_V2 <= n and data[k] == MARKER_V2:
            plen = data[k + 1]
            at = LOCKSTEP_STAMPS.get(data[k + 7]) if data[k + 8] == 0 and data[k + 9] == 0 else None
            if at is not None:
                payload = bytes(data[k + HEADER_LEN_V2:k + HEADER_LEN_V2 + plen]).ljust(at + 4, b"\0")  # zeros trimmed
                t = int.from_bytes(payload[at:at + 4], "little") / 1000.0
                # a ground station stamps what it has seen: never ahead, never long behind, never 0 (no time)
                if self._gate_s < t <= self.fleet.t_s + 1.0 and t > max(0.0, self.fleet.t_s - 5.0):
                    self._gate_s = t
                    self._gate_wall = time.monotonic()
            k += frame_length_v2(plen, data[k + 2])

    def _release_uplinks(self, t: float) -> None:
        for i in self._impaired:
            link = self._links[i]
            assert link is not None
            for d, a in link[0].pop_due(t):
                if self.faults.silent(i):
                    self._silent_dropped[i] += 1
                    self.stats["silent_dropped"] += 1
                    continue
                self.handle_datagram(i, d, a)

    def handle_datagram(self, i: int, data: bytes, addr: tuple[str, int] | None = None) -> int:
        """Parse one UDP datagram for vehicle i and act on every message in it (the byte-level entry
        point; see the module docstring). ``addr`` (None: no reply address) becomes a peer.
        Returns the number of messages handed to the autopilot."""
        if addr is not None:
            self.ports[i].note_peer(addr)
        ap = self.autopilots[i]
        mav = ap.mav
        rej = self._rx_rejects[i]
        handled = 0
        signing_rejects = [mav.reject_reasons[k] for k in REJECT_REASONS]
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a malformed packet must not stop the simulator
            self.stats["rx_errors"] += 1
            rej["parse_error"] += 1
            msgs = []
        for k, before in zip(REJECT_REASONS, signing_rejects, strict=True):  # counted by the codec, per frame
            rej[k] += mav.reject_reasons[k] - before
        if mav.buf_len() > 0:  # a frame cut off by the end of the datagram: never glue it to the next one
            rej["truncated"] += 1
            self.stats["rx_errors"] += 1
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = 8  # HEADER_LEN_V1 + 2: the parser's idle state
        mav.have_prefix_error = False
        for msg in msgs:
            name = msg.get_type()
            if name == "BAD_DATA":
                self.stats["rx_errors"] += 1
                kind = _bad_data_kind(str(getattr(msg, "reason", "")))
                if kind != "signature":  # a signing refusal is already counted by its reason, above
                    rej[kind] += 1
                continue
            if name.startswith("UNKNOWN_"):
                rej["unknown_msgid"] += 1
                continue
            if msg.get_srcSystem() == ap.sysid and msg.get_srcComponent() == 1:
                continue  # our own packets looped back (e.g. an --out pointing at us)
            self.stats["rx_messages"] += 1
            handled += 1
            try:
                ap.handle(msg)
            except Exception as exc:  # noqa: BLE001 - log and keep the link running
                self.stats["handler_errors"] += 1
                self._emit(i, "handler_error", {"message": name, "error": repr(exc)})
        return handled

    def rejections(self, i: int | None = None) -> dict[str, int]:
        """Rejected input by kind, for vehicle i or summed over all (see the module docstring)."""
        idx = range(self.n) if i is None else [i]
        out = dict.fromkeys(PARSE_REJECTS + SEMANTIC_REJECTS, 0)
        for k in idx:
            for name, v in self._rx_rejects[k].items():
                out[name] += v
            c = self.autopilots[k].counters
            for name in SEMANTIC_REJECTS:
                out[name] += c.get(name, 0)
        return out

    def impairment_counters(self, i: int) -> dict[str, dict[str, int]] | None:
        """{"up": ..., "down": ...} counters of vehicle i's impaired link (None: perfect link)."""
        link = self._links[i]
        if link is None:
            return None
        return {"up": dict(link[0].counters), "down": dict(link[1].counters)}

    def link_stats(self, i: int) -> dict[str, Any]:
        """What vehicle i's link went through: impairment counters, rejected input, silent drops."""
        link = self._links[i]
        out: dict[str, Any] = {"impairment": self.impairment_counters(i),
                               "rejected": {k: v for k, v in self.rejections(i).items() if v},
                               "silent_dropped": self._silent_dropped[i]}
        if link is not None and link[0].outages is not None:
            ch = link[0].outages
            out["outages"] = {"count": ch.outages, "total_s": round(ch.outage_s, 3)}
        sg = self.autopilots[i].mav.signing
        if sg.secret_key is not None:
            out["signing"] = {"good": sg.goodsig_count, "rejected": sg.reject_count}
        return out

    view_feed: TruthFeed | None = None  # --view: the truth handed to the page (sim/view_feed.py)

    def _after_chunk(self) -> None:
        f = self.fleet
        t = f.t_s
        pos = f.pos_ned
        P, V = pos.tolist(), f.vel_ned.tolist()
        E, R, Q = f.euler_rad.tolist(), f.rates_frd.tolist(), f.quat_wxyz.tolist()
        L = f.landed.tolist()
        M = f.motor_rad_s.mean(axis=1).tolist()
        if self._arm_faults.is_set() and self.faults.t_ref_s is None:
            self.faults.arm(t)
        if self.faults.active:
            self.faults.tick(t)
        if self._impaired:
            self._release_uplinks(t)
        if self.stats["chunks"] % 100 == 0:  # about once a simulated second: signing clock >= wall clock
            ts = signing_timestamp()
            for ap in self.autopilots:
                ap.mav.tick_signing_clock(ts)
        for i, ap in enumerate(self.autopilots):
            ap.update(VehicleState(t, P[i], V[i], E[i], R[i], Q[i], L[i], M[i]))
            self._send(i)
        self._check_contacts(t)
        if self.view_feed is not None:
            self.view_feed.offer(self, t, pos)
        if self._truth is not None and t + 1e-9 >= self._next_log_t:
            enu = ned_to_enu(pos) + 0.0  # + 0.0 turns -0.0 into 0.0 for the CSV
            self._truth.positions(t, enu.tolist())
            self._next_log_t += self.log_interval_s
            if self._next_log_t <= t:
                self._next_log_t = t + self.log_interval_s
            now = time.monotonic()
            if now - self._last_flush_wall >= LOG_FLUSH_WALL_S:
                self._truth.flush()
                self._last_flush_wall = now

    def _send(self, i: int) -> None:
        packets = self.autopilots[i].drain()
        link = self._links[i]
        if self.faults.silent(i):
            if packets:
                self._silent_dropped[i] += 1
                self.stats["silent_dropped"] += 1
            if link is None:
                return
            packets = []
        if not packets and link is None:
            self.ports[i].flush()
            return
        datagrams: list[bytes] = []
        if packets:
            cur = b""
            for p in packets:
                if cur and len(cur) + len(p) > MAX_DATAGRAM:
                    datagrams.append(cur)
                    cur = b""
                cur += p
            datagrams.append(cur)
        if link is not None:
            t = self.fleet.t_s
            for dg in datagrams:
                link[1].push(t, dg)
            datagrams = link[1].pop_due(t)
            if not datagrams:
                return
            if self.faults.silent(i):
                self._silent_dropped[i] += 1
                self.stats["silent_dropped"] += 1
                return
        if self._offline:
            self._offline_out[i].extend(datagrams)
            return
        if not self._socks_open:
            return  # not opened (in-process use of handle_datagram / step_chunks)
        port = self.ports[i]
        before = port.tx_datagrams, port.tx_bytes, port.tx_errors
        port.send(datagrams, self.outs)
        st = self.stats
        st["tx_datagrams"] += port.tx_datagrams - before[0]
        st["tx_bytes"] += port.tx_bytes - before[1]
        st["tx_errors"] += port.tx_errors - before[2]

    # ------------------------------------------------------------------ events and logs
    def arm_faults(self) -> None:
        """Start a deferred fault timeline (``faults_on_signal``) at the end of the next physics chunk; safe
        to call from a signal handler or another thread. No effect on a timeline that counts from the start."""
        self._arm_faults.set()

    def _emit(self, i: int | None, kind: str, detail: Any) -> None:
        ev = {"t_s": round(self.fleet.t_s, 3), "id": i, "kind": kind, "detail": detail}
        if len(self.events) < MAX_EVENTS_KEPT:
            self.events.append(ev)
        if self._truth is not None:
            self._truth.event(ev)
        if not self.quiet and kind in ("ground_impact", "contact"):
            print(f"formation sim: t={ev['t_s']:.2f}s vehicle {i}: {kind} {detail}", file=sys.stderr)

    def _check_contacts(self, t: float) -> None:
        now = set(self.fleet.contacts(self._obstacles_ned, self.world.obstacle_radii_m))
        if now == self._contacts:
            return
        for i, what in sorted(now - self._contacts):
            self._emit(i, "contact", what)
        for i, what in sorted(self._contacts - now):
            self._emit(i, "contact_end", what)
        self._contacts = now

    # ------------------------------------------------------------------ for humans
    def table(self) -> str:
        """The vehicle table printed at start-up."""
        rows = [f"{'sysid':>5}  {'port':<12}  {'autopilot':<9}  start (mission ENU, m)"]
        for i in range(self.n):
            e, n_, u = self.world.ground_enu_m[i]
            rows.append(f"{i + 1:>5}  {self.ports[i].describe():<12}  {self.autopilot_name:<9}  "
                        f"({e:8.2f}, {n_:8.2f}, {u:6.2f})")
        return "\n".join(rows)
