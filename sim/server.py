"""The simulator process core: one Fleet, one autopilot and one UDP socket per vehicle, one loop.

Scheduling: physics advances in chunks of ``chunk_s`` simulated seconds (default 10 ms = 10 steps at
1 kHz). After each chunk every autopilot runs its mode logic and telemetry, and the packets it
produced go out as one datagram per destination (split at ``MAX_DATAGRAM`` bytes). Between chunks the
loop waits on all sockets at once (``selectors``) until the next chunk is due by the wall clock
times ``speedup``. If the loop falls behind it runs chunks back to back; if it is still more than
``MAX_LAG_WALL_S`` of wall time behind, it says so once on stderr and drops the backlog (simulated
time then runs slower than asked, never in bursts).

Each vehicle i (system id i+1, component 1) owns the socket 127.0.0.1:base_port+i, answers whoever
sent to it last (and any other address that sent within ``PEER_TIMEOUT_WALL_S``, at most
``MAX_PEERS``, so two ground stations on one vehicle do not steal each other's link), and also sends
everything to each ``outs`` address.

Logs (``log_dir``): ``trajectory.csv`` (``t_s,id,x_m,y_m,z_m``, mission ENU, true state, every
``1/log_rate_hz`` simulated seconds) and ``events.jsonl`` (``{"t_s", "id", "kind", "detail"}``).
Both are written with whole-line ``os.write`` calls, so a killed run leaves only complete rows.
"""

from __future__ import annotations

import json
import math
import os
import selectors
import socket
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim.autopilot import AUTOPILOTS, Autopilot, TelemetryNoise, VehicleState
from sim.fleet import Fleet
from sim.params import VehicleParams, load_vehicle_params
from sim.world import World, ned_to_enu

MAX_DATAGRAM = 1200  # bytes; keeps --out datagrams under a typical path MTU
MAX_LAG_WALL_S = 1.0
LOG_FLUSH_WALL_S = 0.25
MAX_EVENTS_KEPT = 100_000
PEER_TIMEOUT_WALL_S = 10.0
MAX_PEERS = 4


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


class SimError(RuntimeError):
    """The simulator cannot start (bad argument, port in use)."""


def parse_out(url: str) -> tuple[str, int]:
    """``udpout:HOST:PORT`` -> (host, port)."""
    if not isinstance(url, str) or not url.startswith("udpout:"):
        raise ValueError(f"--out {url!r}: expected udpout:HOST:PORT")
    rest = url[len("udpout:"):]
    host, sep, port_s = rest.rpartition(":")
    if not sep or not host:
        raise ValueError(f"--out {url!r}: expected udpout:HOST:PORT")
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"--out {url!r}: port {port_s!r} is not an integer") from None
    if not 1 <= port <= 65535:
        raise ValueError(f"--out {url!r}: port {port} out of range 1..65535")
    return host, port


class SimServer:
    """Simulated MAVLink vehicles on UDP; see the module docstring."""

    def __init__(self, world: World, autopilot: str = "ardupilot", base_port: int = 14540,
                 speedup: float = 1.0, seed: int = 0, log_dir: str | Path | None = None,
                 outs: Sequence[str] = (), params: VehicleParams | None = None, *,
                 physics_hz: float = 1000.0, chunk_s: float = 0.01, ready_delay_s: float = 2.0,
                 stream_on_boot: bool | None = None, noise: TelemetryNoise | None = None,
                 wind: Any = None, host: str = "127.0.0.1", log_rate_hz: float = 50.0,
                 quiet: bool = False) -> None:
        if autopilot not in AUTOPILOTS:
            raise SimError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
        if not (isinstance(speedup, int | float) and math.isfinite(speedup) and speedup > 0):
            raise SimError(f"speedup must be a number > 0, got {speedup!r}")
        n = world.count
        if n > 254:
            raise SimError(f"at most 254 vehicles (MAVLink system ids 1..254), got {n}")
        if not (isinstance(base_port, int) and 1 <= base_port and base_port + n - 1 <= 65535):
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
        self.speedup = float(speedup)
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
        self.stats = {"chunks": 0, "rx_datagrams": 0, "rx_messages": 0, "rx_errors": 0, "tx_datagrams": 0,
                      "tx_bytes": 0, "tx_errors": 0, "lag_drops": 0, "wall_s": 0.0, "sim_s": 0.0}
        self._socks: list[socket.socket] = []
        self._peers: list[dict[tuple[str, int], float]] = [{} for _ in range(n)]  # addr -> last wall time
        self._sel: selectors.BaseSelector | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._traj_fd: int | None = None
        self._events_fd: int | None = None
        self._traj_lines: list[str] = []
        self._next_log_t = 0.0
        self._last_flush_wall = 0.0
        self._contacts: set[tuple[int, str]] = set()
        self._obstacles_ned = world.obstacles_ned_m()
        self._warned_lag = False
        self._opened = False
        self._closed = False

    # ------------------------------------------------------------------ lifecycle
    @property
    def n(self) -> int:
        return self.world.count

    @property
    def t_s(self) -> float:
        return self.fleet.t_s

    def port_of(self, i: int) -> int:
        return self.base_port + i

    def open(self) -> None:
        """Bind every socket and open the logs (idempotent). Raises SimError when a port is taken."""
        if self._opened:
            return
        sel = selectors.DefaultSelector()
        try:
            for i in range(self.n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    s.bind((self.host, self.base_port + i))
                except OSError as exc:
                    s.close()
                    raise SimError(f"cannot bind UDP {self.host}:{self.base_port + i} for vehicle {i} "
                                   f"(sysid {i + 1}): {exc.strerror or exc}") from None
                s.setblocking(False)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                self._socks.append(s)
                sel.register(s, selectors.EVENT_READ, i)
        except BaseException:
            for s in self._socks:
                s.close()
            self._socks = []
            sel.close()
            raise
        self._sel = sel
        if self.log_dir is not None:
            try:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND
                self._traj_fd = os.open(self.log_dir / "trajectory.csv", flags, 0o644)
                self._events_fd = os.open(self.log_dir / "events.jsonl", flags, 0o644)
            except OSError as exc:
                self._close_sockets()
                raise SimError(f"cannot write logs in {self.log_dir}: {exc.strerror or exc}") from None
            _write_all(self._traj_fd, b"t_s,id,x_m,y_m,z_m\n")
        self._opened = True
        # load (or compile) the physics kernel now, on a throwaway fleet, so the first chunk of the
        # real-time loop does not start seconds late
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
        self._flush_logs()
        for fd in (self._traj_fd, self._events_fd):
            if fd is not None:
                os.close(fd)
        self._traj_fd = self._events_fd = None
        self._close_sockets()

    def _close_sockets(self) -> None:
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        for s in self._socks:
            s.close()
        self._socks = []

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
        while not stop.is_set():
            now = time.monotonic()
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

    def _poll(self, timeout_s: float) -> None:
        sel = self._sel
        assert sel is not None
        for key, _ in sel.select(timeout_s):
            i = key.data
            sock = self._socks[i]
            ap = self.autopilots[i]
            for _ in range(256):
                try:
                    data, addr = sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self.stats["rx_errors"] += 1  # e.g. ICMP port unreachable from a vanished peer
                    break
                self.stats["rx_datagrams"] += 1
                peers = self._peers[i]
                peers.pop(addr, None)
                peers[addr] = time.monotonic()  # most recent last
                if len(peers) > MAX_PEERS:
                    peers.pop(next(iter(peers)))
                try:
                    msgs = ap.mav.parse_buffer(data) or []
                except Exception:  # noqa: BLE001 - a malformed packet must not stop the simulator
                    self.stats["rx_errors"] += 1
                    continue
                for msg in msgs:
                    if msg.get_type() == "BAD_DATA":
                        self.stats["rx_errors"] += 1
                        continue
                    if msg.get_srcSystem() == ap.sysid and msg.get_srcComponent() == 1:
                        continue  # our own packets looped back (e.g. an --out pointing at us)
                    self.stats["rx_messages"] += 1
                    try:
                        ap.handle(msg)
                    except Exception as exc:  # noqa: BLE001 - log and keep the link running
                        self._emit(i, "handler_error", {"message": msg.get_type(), "error": repr(exc)})
            self._send(i)

    def _after_chunk(self) -> None:
        f = self.fleet
        t = f.t_s
        pos = f.pos_ned
        P, V = pos.tolist(), f.vel_ned.tolist()
        E, R, Q = f.euler_rad.tolist(), f.rates_frd.tolist(), f.quat_wxyz.tolist()
        L = f.landed.tolist()
        M = f.motor_rad_s.mean(axis=1).tolist()
        for i, ap in enumerate(self.autopilots):
            ap.update(VehicleState(t, P[i], V[i], E[i], R[i], Q[i], L[i], M[i]))
            self._send(i)
        self._check_contacts(t)
        if self._traj_fd is not None and t + 1e-9 >= self._next_log_t:
            enu = ned_to_enu(pos) + 0.0  # + 0.0 turns -0.0 into 0.0 for the CSV
            ts = f"{t:.3f}"
            self._traj_lines.extend(f"{ts},{i},{e[0]:.4f},{e[1]:.4f},{e[2]:.4f}\n"
                                    for i, e in enumerate(enu.tolist()))
            self._next_log_t += self.log_interval_s
            if self._next_log_t <= t:
                self._next_log_t = t + self.log_interval_s
            now = time.monotonic()
            if now - self._last_flush_wall >= LOG_FLUSH_WALL_S:
                self._flush_logs()
                self._last_flush_wall = now

    def _send(self, i: int) -> None:
        packets = self.autopilots[i].drain()
        if not packets:
            return
        dests = list(self.outs)
        peers = self._peers[i]
        if peers:
            now = time.monotonic()
            last = next(reversed(peers))
            for addr in [a for a, t in peers.items() if now - t > PEER_TIMEOUT_WALL_S and a != last]:
                del peers[addr]
            dests.extend(a for a in reversed(peers) if a not in dests)
        if not dests:
            return
        datagrams: list[bytes] = []
        cur = b""
        for p in packets:
            if cur and len(cur) + len(p) > MAX_DATAGRAM:
                datagrams.append(cur)
                cur = b""
            cur += p
        datagrams.append(cur)
        sock = self._socks[i]
        for d in dests:
            for dg in datagrams:
                try:
                    sock.sendto(dg, d)
                except OSError:
                    self.stats["tx_errors"] += 1
                    continue
                self.stats["tx_datagrams"] += 1
                self.stats["tx_bytes"] += len(dg)

    # ------------------------------------------------------------------ events and logs
    def _emit(self, i: int, kind: str, detail: Any) -> None:
        ev = {"t_s": round(self.fleet.t_s, 3), "id": i, "kind": kind, "detail": detail}
        if len(self.events) < MAX_EVENTS_KEPT:
            self.events.append(ev)
        if self._events_fd is not None:
            _write_all(self._events_fd, (json.dumps(ev, default=str) + "\n").encode())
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

    def _flush_logs(self) -> None:
        if self._traj_fd is not None and self._traj_lines:
            _write_all(self._traj_fd, "".join(self._traj_lines).encode())
            self._traj_lines = []

    # ------------------------------------------------------------------ for humans
    def table(self) -> str:
        """The vehicle table printed at start-up."""
        rows = [f"{'sysid':>5}  {'port':>5}  {'autopilot':<9}  start (mission ENU, m)"]
        for i in range(self.n):
            e, n_, u = self.world.ground_enu_m[i]
            rows.append(f"{i + 1:>5}  {self.base_port + i:>5}  {self.autopilot_name:<9}  "
                        f"({e:8.2f}, {n_:8.2f}, {u:6.2f})")
        return "\n".join(rows)
