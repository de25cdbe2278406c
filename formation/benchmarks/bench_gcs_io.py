"""Ground-station I/O: telemetry in, control step, setpoints out, for 5, 50 and 200 vehicles (issue 7).

Vehicles: one sender process plays N vehicles. Every telemetry frame it packs one datagram per
vehicle with GLOBAL_POSITION_INT + ATTITUDE (and HEARTBEAT once a second, each vehicle at its own phase), as a
simulator does,
and then sends the frame as one burst, from system id i + 1 to the ground-station port BASE + i.
Each vehicle's MAVLink sequence numbers run on, and the sender counts what it sent, so loss is
exact. It also receives the setpoints and takes their kernel arrival stamps (SO_TIMESTAMPNS).

Ground station (one process, one thread, so at most one core; its CPU share is printed; pinned to the
first CPU and the vehicles to the second, see :func:`_pin`):

- ``ours``: the gcs receive path: :class:`gcs.station.GroundStation` with one ``udpin`` link per
  vehicle (:mod:`gcs.links`: every UDP socket behind one epoll descriptor, :mod:`gcs.codec` decoding
  whole datagrams, the hot telemetry as value tuples), routing by system id and
  :meth:`gcs.vehicle.VehicleState.handle_fields`; then, at 50 Hz in vehicle time, the control step of
  ``gcs.mission.Mission._tick`` in formation mode (``fleet_positions``, the ``FormationController``
  over a rigid graph of N vehicles, heading-frame rotation, the ArduPilot adapter's
  SET_POSITION_TARGET_LOCAL_NED payload on each vehicle's link).
- ``mavutil``: the common pymavlink script doing the same job: one ``mavutil.mavlink_connection``
  per vehicle, polled round-robin with blocking ``recv_match(blocking=True, timeout=1 ms)``, the same
  projection and control step, ``mav.set_position_target_local_ned_send`` per vehicle.

A tick for vehicle time t runs as soon as every vehicle's position stamped >= t has arrived (or
10 ms after the first one did, when some are missing). Each setpoint carries the ``time_boot_ms``
of the position it was computed from, so latency = kernel arrival of the setpoint at the vehicle
minus the moment the vehicle sent that position: an upper bound of arrival-to-departure inside the
ground station (it adds two loopback hops, tens of microseconds).

Two measurements: (1) the nominal load, 50 Hz telemetry and a 50 Hz loop (``--rate-hz``): message rate,
loss and latency p50 / p99 over repeats; (2) a ramp of the telemetry rate (the loop stays at 50 Hz)
to the highest total message rate received without loss: every message sent arrives within 0.5 s
after the sender stops (kernel drops and an unread backlog both count as lost), and no backlog builds
up (median latency under two loop periods, and that of the window's last quarter < first quarter
+ one loop period): a ground station seconds behind its vehicles is not keeping up.
The mavutil connections keep their default socket buffers, as such scripts do; ours asks for 8 MB.
Then, to say where the time goes, (3) each stage of our receive path and of the tick, in-process on
the same datagrams (:func:`breakdown`). ``--pyspy FILE`` / ``--profile FILE`` sample a single
``--vehicles`` trial.

    .venv/bin/python -m formation.benchmarks.bench_gcs_io [--quick] [--vehicles 200] [--rate-hz 50] [--duration-s 5]
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import select
import socket
import statistics
import struct
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

from formation.bench import cpu_pressure_us

PORT_BLOCK = 30000  # trial slot s: ground station on PORT_BLOCK + 250 s + i, vehicles' socket on + 240
SLOTS = 7
ORIGIN = (47.397742, 8.545594, 488.0)
LOOP_HZ = 50.0
WARMUP_S = 2.5  # telemetry before the measured window (discovery, the clocks' first fits, first ticks)
DRAIN_S = 0.5  # the ground station may read this long after the sender stops
TICK_GRACE_S = 0.010  # a tick with missing positions runs this long after the first fresh one
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux
MSG_ID_SET_POSITION_TARGET_LOCAL_NED = 84
BOOT_MS = 10_000


def _pin(cpu: int) -> None:
    """The ground station on the first CPU, the vehicles on the second (BENCH_PIN=0: let the scheduler
    place them). Unpinned, the two often share a CPU during a telemetry burst (the scheduler tends to wake
    a task where its waker runs): at 200 vehicles the share of time some task waited for a CPU was 7%
    against 0.7% pinned, and the setpoint p99 8.5 ms against 4.3-4.8 ms (same machine, same hour). Both
    ground stations, ours and the mavutil script, are pinned alike."""
    if os.environ.get("BENCH_PIN", "1") == "0":
        return
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[cpu % len(cpus)]})
    except (AttributeError, OSError):
        pass


def _kernel_drops(ports: set[int]) -> int:
    """Datagrams the kernel dropped on our UDP sockets (last column of /proc/net/udp)."""
    drops = 0
    try:
        with open("/proc/net/udp") as f:
            next(f)
            for line in f:
                cols = line.split()
                if int(cols[1].split(":")[1], 16) in ports:
                    drops += int(cols[-1])
    except (OSError, ValueError, IndexError):
        return -1
    return drops


def _formation(n: int) -> np.ndarray:
    from control.graphs import henneberg_formation

    p, _ = henneberg_formation(n)
    return p + np.array([0.0, 0.0, 20.0])


def _controller(n: int):
    """FormationController over a Henneberg graph of n vehicles, the spec of bench_control."""
    from control.law import FormationController
    from formation.benchmarks.bench_control import benchmark_spec

    spec, _ = benchmark_spec(n, lift_m=20.0)
    ctrl = FormationController(spec)
    ctrl.engage(BOOT_MS / 1000.0)
    return ctrl


# -- the vehicles ---------------------------------------------------------------------------------
def _vehicles(n: int, slot: int, hz: float, seconds: float, conn) -> None:
    """Send telemetry for ``WARMUP_S + seconds``; report counts and setpoint latencies over ``conn``."""
    from pymavlink.dialects.v20 import ardupilotmega as m2

    from gcs.codec import encode
    from mavio.geo import TangentPlane

    _pin(1)
    base = PORT_BLOCK + 250 * slot
    plane = TangentPlane(*ORIGIN)
    geo = [plane.to_geodetic(p) for p in _formation(n)]
    mavs = [m2.MAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(n)]
    addrs = [("127.0.0.1", base + i) for i in range(n)]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.bind(("127.0.0.1", base + 240))
    sock.setblocking(False)
    hb = m2.MAVLink_heartbeat_message(2, 3, 1 | 16 | 64 | 8 | 128, 4, 4, 3)
    att = m2.MAVLink_attitude_message(0, 0.01, -0.02, 0.3, 0.0, 0.0, 0.0)
    gpi = [m2.MAVLink_global_position_int_message(0, int(round(g[0] * 1e7)), int(round(g[1] * 1e7)),
                                                  int(round(g[2] * 1000)), 20000, 0, 0, 0, 0) for g in geo]
    sent = [0] * n
    send_t: dict[tuple[int, int], float] = {}  # (sysid, time_boot_ms) -> wall (CLOCK_REALTIME) at sendto
    lat: list[float] = []
    lat_frame: list[float] = []  # from the last position of the frame (all the tick needs) to the setpoint
    frame_last: dict[int, float] = {}  # time_boot_ms -> wall at the frame's last sendto
    spread: list[float] = []  # first to last sendto of a frame
    setpoints = 0
    hb_every = max(1, int(round(hz)))
    warm_frames = int(WARMUP_S * hz)
    frames_total = int((WARMUP_S + seconds) * hz)
    anc = socket.CMSG_SPACE(16)

    def pack(msg, mav) -> bytes:
        b = encode(mav, msg)  # as msg.pack(mav), a third of the cost: the sender keeps up at high rates
        mav.seq = (mav.seq + 1) & 0xFF
        return b

    def receive() -> None:
        nonlocal setpoints
        while True:
            try:
                data, cmsgs, _, _ = sock.recvmsg(2048, anc)
            except BlockingIOError:
                return
            t_rx = None
            for level, kind, cdata in cmsgs:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = struct.unpack("qq", cdata[:16])
                    t_rx = sec + nsec * 1e-9
            k = 0
            while k + 12 <= len(data) and data[k] == 0xFD:  # MAVLink 2 packets in the datagram
                plen = data[k + 1]
                msgid = data[k + 7] | data[k + 8] << 8 | data[k + 9] << 16
                if msgid == MSG_ID_SET_POSITION_TARGET_LOCAL_NED and plen >= 51:
                    tb = struct.unpack_from("<I", data, k + 10)[0]
                    target = data[k + 10 + 50]
                    setpoints += 1
                    t_tx = send_t.pop((target, tb), None)
                    if t_tx is not None and t_rx is not None:
                        lat.append(t_rx - t_tx)
                        lat_frame.append(t_rx - frame_last[tb])
                k += 12 + plen + (13 if data[k + 2] & 1 else 0)

    t0 = time.time()
    k = 0
    while k < frames_total:
        due = min(frames_total, int((time.time() - t0) * hz) + 1)
        while k < due:
            tb = BOOT_MS + int(k * 1000.0 / hz)
            att.time_boot_ms = tb
            measured = k >= warm_frames
            bufs, counts = [], []
            for i in range(n):  # the whole frame first, then one burst of datagrams, as a simulator sends
                mav = mavs[i]
                g = gpi[i]
                g.time_boot_ms = tb
                buf = pack(g, mav) + pack(att, mav)
                if (k + i) % hb_every == 0:  # each vehicle at its own phase, as vehicles booted apart do
                    buf += pack(hb, mav)
                bufs.append(buf)
                counts.append(2 + ((k + i) % hb_every == 0))
            ts = first = time.time()
            for i in range(n):
                ts = time.time()
                try:
                    sock.sendto(bufs[i], addrs[i])
                except OSError:
                    continue  # counted as not sent
                sent[i] += counts[i]
                if measured:
                    send_t[(i + 1, tb)] = ts
            if measured:
                frame_last[tb] = ts
                spread.append(ts - first)
            k += 1
        receive()
        wait = t0 + k / hz - time.time()
        if wait > 0:
            select.select([sock], [], [], wait)
    t_end = time.time()
    duration = t_end - t0
    stop_at = t_end + DRAIN_S
    while time.time() < stop_at:  # the last setpoints
        select.select([sock], [], [], 0.05)
        receive()
    sock.close()
    conn.send({"sent": sent, "latency_s": lat, "latency_frame_s": lat_frame, "frame_spread_s": spread,
               "setpoints": setpoints, "frames": k, "send_s": duration,
               "measured_s": duration - WARMUP_S, "t_end": t_end})


# -- our ground station ---------------------------------------------------------------------------
class _Ticker:
    """50 Hz ticks in vehicle time, each as soon as every vehicle's position for it is in."""

    def __init__(self, n: int, step) -> None:
        self.n = n
        self.step = step  # step(tick_ms) sends the setpoints
        self.period_ms = 1000.0 / LOOP_HZ
        self.next_ms: float | None = None
        self.timer = None
        self.ticks = 0
        self.partial = 0
        self.step_s: list[float] = []

    def positions(self, stamps_ms: np.ndarray, loop_call_later) -> None:
        """After a batch of telemetry: the vehicles' latest position stamps (ms, 0 for none yet)."""
        if self.next_ms is None:
            first = stamps_ms[stamps_ms > 0]
            if not len(first):
                return
            self.next_ms = (first.min() // self.period_ms) * self.period_ms
        fresh = int(np.count_nonzero(stamps_ms >= self.next_ms))
        if fresh == self.n:
            self.fire(False)
        elif fresh and self.timer is None:
            self.timer = loop_call_later(TICK_GRACE_S, self.fire, True)

    def fire(self, partial: bool) -> None:
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None
        t = time.perf_counter()
        try:
            if self.step():
                self.step_s.append(time.perf_counter() - t)
                self.ticks += 1
                self.partial += partial
        finally:
            self.next_ms += self.period_ms


def _ours(n: int, slot: int, ready, conn, profile: str | None = None, view: bool = False) -> None:
    _pin(0)
    if profile is None:
        asyncio.run(_ours_main(n, slot, ready, conn, view))
        return
    import cProfile

    prof = cProfile.Profile()
    prof.enable()
    try:
        asyncio.run(_ours_main(n, slot, ready, conn, view))
    finally:
        prof.disable()
        prof.dump_stats(profile)


def _off_gcs_cpus() -> set[int] | None:
    """The CPUs other than the one :func:`_pin` gives the ground station (None when not pinning). The
    page's process and the browser run there: on this 2-core machine the ground station has its core, as
    it would on an operator's machine with a browser open, and what is measured is what the view does to
    the ground station's process, not a browser starving its core (measured with both on the ground
    station's core at 200 vehicles: 95 % CPU pressure, ticks up to 1 s late)."""
    if os.environ.get("BENCH_PIN", "1") == "0":
        return None
    try:  # the first CPU of the machine's, as _pin(0) takes it (here maybe from the pinned process itself)
        rest = set(range(os.cpu_count() or 1)) - {min(os.sched_getaffinity(0))}
    except (AttributeError, OSError):
        return None
    return rest or None


def view_port(slot: int) -> int:
    """The live view's TCP port in trial slot ``slot`` (beside the slot's UDP ports)."""
    return PORT_BLOCK + 250 * slot + 245


def _view_scene(n: int, ctrl):
    """The page of ``--view`` for the benchmark's formation: its graph, one waypoint, no obstacles."""
    from view.scene import Scene

    p = _formation(n)
    c = p.mean(axis=0)
    return Scene(name=f"bench {n}", sysids=tuple(range(1, n + 1)), obstacle_centers_m=np.zeros((0, 3)),
                 obstacle_radii_m=np.zeros(0), inflation_m=1.0, workspace_center_m=c,
                 workspace_radius_m=float(np.max(np.linalg.norm(p - c, axis=1))) + 10.0, floor_z_m=0.0,
                 waypoints_m=c[None, :] + [0.0, 0.0, 5.0], waypoint_tolerance_m=1.0,
                 edge_i=np.asarray(ctrl.spec.edge_i), edge_j=np.asarray(ctrl.spec.edge_j), vehicle_radius_m=0.4)


async def _ours_main(n: int, slot: int, ready, conn, view: bool = False) -> None:
    from control.frames import world_to_heading_frd
    from gcs.adapters import SETPOINT_MSG_ID, ArduPilot, velocity_payloads
    from gcs.commands import Commander
    from gcs.links import after_receive, send_payload_rows
    from gcs.station import GroundStation
    from gcs.telemetry import POS_T
    from gcs.vehicle import fleet_positions, fleet_yaws
    from mavio.geo import TangentPlane

    base = PORT_BLOCK + 250 * slot
    loop = asyncio.get_running_loop()
    station = GroundStation(tuple(range(1, n + 1)), TangentPlane(*ORIGIN), event=lambda s: None)
    await station.open_vehicle_links([f"udpin:127.0.0.1:{base + i}" for i in range(n)])
    station.start_heartbeat()
    adapters = [ArduPilot(Commander())] * n
    ctrl = _controller(n)
    vs: list = []
    human_u = np.zeros(3)
    dt = 1.0 / LOOP_HZ
    feed = page = shim = None
    if view:  # `formation gcs --view`: the page's process, fed by the ground station's own feed code
        from gcs.supervisor import Decision
        from gcs.view_feed import ViewFeed
        from view.process import ViewProcess

        page = ViewProcess(_view_scene(n, ctrl), "127.0.0.1", view_port(slot), title=f"bench {n}",
                           cpus=_off_gcs_cpus())
        page.start()
        feed = ViewFeed(page.offer)
        shim = types.SimpleNamespace(t_engage=None, abort=None, supervisor=types.SimpleNamespace(last=Decision()),
                                     vehicles=vs, adapters=adapters, human=None, active=list(range(len(vs))),
                                     phase=types.SimpleNamespace(value="engaged"), waypoints_reached=[None])

    def step() -> bool:  # Mission._tick, formation mode
        p = fleet_positions(vs, dt)
        yaws = fleet_yaws(vs)
        if not np.all(np.isfinite(p)) or not np.all(np.isfinite(yaws)):
            return False  # cannot command without every position and heading
        out = ctrl.step(vs[0].clock.now_s(), p, human_u, dt)
        frd = world_to_heading_frd(out.velocity_enu, yaws)
        payloads = velocity_payloads(vs, adapters, frd, np.round(table.f[rows, POS_T] * 1000.0).astype(np.int64))
        t = time.perf_counter()
        send_payload_rows(links, SETPOINT_MSG_ID, payloads, sysids)
        send_s.append(time.perf_counter() - t)
        if feed is not None:  # as Mission._tick: the snapshot hook after the setpoints
            feed.offer(shim, vs[0].clock.now_s(), p, out)
        return True

    ticker = _Ticker(n, step)
    send_s: list[float] = []  # of each tick, the sends
    table = rows = None  # the vehicles' fleet table and rows, once discovered
    links: list = []
    sysids: list[int] = []

    def on_batch() -> None:  # after every batch the receive kernel took in
        if rows is not None:
            ticker.positions(np.round(table.f[rows, POS_T] * 1000.0), loop.call_later)

    stop_listening = after_receive(on_batch)
    ready.set()
    while len(station.by_sysid) < n:  # discovery: every vehicle's heartbeat (the rest of discover())
        if conn.poll():
            break
        await asyncio.sleep(0.01)
    vs.extend(station.by_sysid[s] for s in station.system_ids if s in station.by_sysid)
    if vs:
        links.extend(v.link for v in vs)
        sysids.extend(v.sysid for v in vs)
        table, rows = vs[0].fleet_row[0], np.array([v.fleet_row[1] for v in vs])
    cpu0, sys0, wall0 = time.process_time(), os.times().system, time.perf_counter()
    while not conn.poll():
        await asyncio.sleep(0.02)
    cpu_s, sys_s = time.process_time() - cpu0, os.times().system - sys0
    cpu = cpu_s / (time.perf_counter() - wall0)
    ports = {base + i for i in range(n)}
    drops = _kernel_drops(ports)
    received = [0] * n
    for v in station.by_sysid.values():
        received[v.sysid - 1] = v.link.rx_messages
    stop_listening()
    station.close()
    frames_sent = page.sent if page is not None else None
    if page is not None:
        page.close()
    conn.send({"received": received, "view_frames_sent": frames_sent, "ticks": ticker.ticks,
               "partial_ticks": ticker.partial,
               "step_s": ticker.step_s, "send_s": send_s, "cpu_fraction": cpu, "cpu_s": cpu_s, "sys_s": sys_s,
               "kernel_drops": drops,
               "handler_errors": sum(link.handler_errors for link in station.links)})


# -- the pymavlink-script baseline ----------------------------------------------------------------
def _mavutil(n: int, slot: int, ready, conn, profile: str | None = None) -> None:
    _pin(0)
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    from control.frames import world_to_heading_frd
    from mavio.geo import TangentPlane

    base = PORT_BLOCK + 250 * slot
    plane = TangentPlane(*ORIGIN)
    conns = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{base + i}", source_system=255, dialect="ardupilotmega")
             for i in range(n)]
    ctrl = _controller(n)
    pos = np.full((n, 3), np.nan)
    vel = np.zeros((n, 3))
    stamp = np.zeros(n, dtype=np.int64)
    yaw = np.full(n, np.nan)
    have_yaw: set[int] = set()
    ready.set()
    period_ms = 1000.0 / LOOP_HZ
    next_ms = None
    fresh: set[int] = set()
    first_fresh = 0.0
    ticks = partial = 0
    step_s: list[float] = []
    dt = 1.0 / LOOP_HZ
    cpu0, sys0, wall0 = time.process_time(), os.times().system, time.perf_counter()

    def step() -> None:
        out = ctrl.step(int(stamp.max()) / 1000.0, pos, np.zeros(3), dt)
        frd = world_to_heading_frd(out.velocity_enu, yaw)
        for i, c in enumerate(conns):
            c.mav.set_position_target_local_ned_send(int(stamp[i]), i + 1, 1, 9, 1479, 0.0, 0.0, 0.0,
                                                     float(frd[i, 0]), float(frd[i, 1]), float(frd[i, 2]),
                                                     0.0, 0.0, 0.0, 0.0, 0.0)

    def tick(is_partial: bool) -> None:
        nonlocal ticks, partial, next_ms
        t = time.perf_counter()
        step()
        step_s.append(time.perf_counter() - t)
        ticks += 1
        partial += is_partial
        fresh.clear()
        next_ms += period_ms

    running = True
    while running:
        for i, c in enumerate(conns):
            msg = c.recv_match(blocking=True, timeout=0.001)
            if msg is None:
                continue
            mtype = msg.get_type()
            if mtype == "GLOBAL_POSITION_INT":
                pos[i] = plane.to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt / 1000.0)
                vel[i] = (msg.vy / 100.0, msg.vx / 100.0, -msg.vz / 100.0)
                stamp[i] = msg.time_boot_ms
                if next_ms is None:
                    next_ms = (msg.time_boot_ms // period_ms) * period_ms
                if msg.time_boot_ms >= next_ms and i not in fresh and len(have_yaw) == n:
                    fresh.add(i)
                    if len(fresh) == 1:
                        first_fresh = time.perf_counter()
                    if len(fresh) == n:
                        tick(False)
            elif mtype == "ATTITUDE":
                yaw[i] = msg.yaw
                have_yaw.add(i)
        if fresh and time.perf_counter() - first_fresh > TICK_GRACE_S and not np.isnan(pos).any():
            tick(True)
        if conn.poll():
            running = False
    cpu_s, sys_s = time.process_time() - cpu0, os.times().system - sys0
    cpu = cpu_s / (time.perf_counter() - wall0)
    drops = _kernel_drops({base + i for i in range(n)})
    received = [c.mav.total_packets_received for c in conns]
    for c in conns:
        c.close()
    conn.send({"received": received, "ticks": ticks, "partial_ticks": partial, "step_s": step_s,
               "cpu_fraction": cpu, "cpu_s": cpu_s, "sys_s": sys_s, "kernel_drops": drops, "handler_errors": 0})


# -- where the time goes (in-process, no sockets) -------------------------------------------------
def breakdown(n: int = 200, frames: int = 100) -> dict:
    """Cost per message (us) of each stage of our receive path and per tick (ms) of the control step,
    measured in-process on the same datagrams the vehicle process sends (best of 5 passes)."""
    from pymavlink.dialects.v20 import ardupilotmega as m2

    from control.frames import world_to_heading_frd
    from gcs import telemetry
    from gcs.adapters import SETPOINT_MSG_ID, ArduPilot, velocity_payloads
    from gcs.codec import FAST, decode_datagram, pack_payload
    from gcs.commands import Commander
    from gcs.links import Link, new_codec
    from gcs.station import GroundStation
    from gcs.vehicle import FIELD_MESSAGE_IDS, VehicleState, fleet_positions
    from mavio.geo import TangentPlane
    from mavio.urls import parse_url

    plane = TangentPlane(*ORIGIN)
    geo = [plane.to_geodetic(p) for p in _formation(n)]
    mavs = [m2.MAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(n)]
    hb = m2.MAVLink_heartbeat_message(2, 3, 1 | 16 | 64 | 8 | 128, 4, 4, 3)

    def datagrams(frame0: int) -> list[list[bytes]]:
        out = [[] for _ in range(n)]
        for k in range(frame0, frame0 + frames):
            tb = BOOT_MS + 20 * k
            for i in range(n):
                g = geo[i]
                msgs = [m2.MAVLink_global_position_int_message(tb, int(g[0] * 1e7), int(g[1] * 1e7),
                                                               int(g[2] * 1000), 20000, 0, 0, 0, 0),
                        m2.MAVLink_attitude_message(tb, 0.01, -0.02, 0.3, 0.0, 0.0, 0.0)]
                if k % 50 == 0:
                    msgs.append(hb)
                buf = b""
                for m in msgs:
                    buf += m.pack(mavs[i])
                    mavs[i].seq = (mavs[i].seq + 1) & 0xFF
                out[i].append(buf)
        return out

    n_msgs = sum(2 + (k % 50 == 0) for k in range(frames)) * n
    frame = [0]  # next frame to generate: time runs on across passes, as it does in flight

    def next_data() -> list[list[bytes]]:
        data = datagrams(frame[0])
        frame[0] += frames
        return data

    def per_msg(fn, prepare=next_data, passes: int = 5) -> float:
        ts = []
        for _ in range(passes):
            data = prepare()
            t = time.perf_counter()
            fn(data)
            ts.append(time.perf_counter() - t)
        return 1e6 * min(ts) / n_msgs  # the least disturbed pass

    codecs = [new_codec(255) for _ in range(n)]

    def parse_only(data) -> None:  # the baseline decoder: pymavlink's parser
        for i in range(n):
            c = codecs[i]
            for d in data[i]:
                c.parse_buffer(d)

    def decode_objects(data) -> None:  # gcs.codec, pymavlink's message objects
        for i in range(n):
            c = codecs[i]
            for d in data[i]:
                decode_datagram(c, d)

    def decode_values(data) -> None:  # gcs.codec, the hot telemetry as value tuples (the station's path)
        for i in range(n):
            c = codecs[i]
            for d in data[i]:
                decode_datagram(c, d, FIELD_MESSAGE_IDS)

    station = GroundStation(tuple(range(1, n + 1)), plane, event=lambda s: None)
    links = [station.attach_vehicle_link(Link(f"udpin:127.0.0.1:{30000 + i}",
                                              parse_url(f"udpin:127.0.0.1:{30000 + i}"), 255)) for i in range(n)]
    station.links = links

    # the station stamps arrivals with time.monotonic(): make wall time follow the vehicles' time (speed-up 1),
    # so that VehicleClock refits as often as in flight (every 0.2 wall seconds)
    import gcs.station as station_mod
    fake_now = [0.0]
    wall0 = time.monotonic() - BOOT_MS / 1000.0
    real_time = station_mod.time
    station_mod.time = types.SimpleNamespace(monotonic=lambda: fake_now[0])

    def full(data) -> None:
        for k in range(len(data[0])):
            fake_now[0] = wall0 + (BOOT_MS + 20 * (frame[0] - frames + k)) / 1000.0
            for i in range(n):
                links[i].feed(data[i][k])

    try:
        full(next_data())  # discovery
        while frame[0] < 250:  # 5 s of history: the clocks' sample windows are full, as in steady flight
            full(next_data())
        feed_us = per_msg(full)
    finally:
        station_mod.time = real_time

    def decoded_data() -> list:
        out = []
        for i, ds in enumerate(next_data()):
            for d in ds:
                msgs = decode_datagram(codecs[i], d)
                w = wall0 + msgs[0].time_boot_ms / 1000.0
                out.extend((i + 1, m, w) for m in msgs)
        return out

    def handle_only(decoded) -> None:
        by = station.by_sysid
        for sid, m, w in decoded:
            by[sid].handle(m, w)

    def stamped_data() -> list:
        return [(by_clock[sid], m.time_boot_ms, w) for sid, m, w in decoded_data() if m.get_msgId() != 0]

    by_clock = {sid: v.clock for sid, v in station.by_sysid.items()}

    def clock_only(stamps) -> None:
        for c, tb, w in stamps:
            c.add(tb, w)

    # the receive kernel on the same datagrams (all but the recvfrom): the vehicles share one table, as behind
    # the event loop's sockets
    table = telemetry.FleetTable(n)
    shared = types.SimpleNamespace(fleet_table=lambda: table)
    vs_shared = [VehicleState(i + 1, shared, plane) for i in range(n)]
    slot_of = np.full(256, -1, dtype=np.int64)
    slot_of[1:n + 1] = [v.fleet_row[1] for v in vs_shared]
    take_all = _take_all_kernel()

    def flat_data() -> tuple:
        data = next_data()
        order = [(k, i) for k in range(frames) for i in range(n)]  # frame by frame, as they arrive
        chunks = [data[i][k] for k, i in order]
        ends = np.cumsum([len(c) for c in chunks])
        walls = np.array([wall0 + (BOOT_MS + 20 * (frame[0] - frames + k)) / 1000.0 for k, _ in order])
        return np.frombuffer(b"".join(chunks), dtype=np.uint8), ends - [len(c) for c in chunks], ends, walls

    def kernel(flat) -> None:
        taken[0] = take_all(*flat, slot_of, table.f, table.i, table.samples, table.peaks, table.gaps,
                            table.window_s, table.max_samples)

    taken = [0]
    kernel(flat_data())  # compile, discovery
    while frame[0] < 500:
        kernel(flat_data())
    kernel_us = per_msg(kernel, flat_data) * n_msgs / taken[0]  # per message it took

    n_stamped = 2 * n * frames
    row = {"area": "gcs_io", "kind": "breakdown", "vehicles": n, "messages": n_msgs,
           "kernel_us": kernel_us, "kernel_share": taken[0] / n_msgs,
           "parse_buffer_us": per_msg(parse_only),
           "codec_objects_us": per_msg(decode_objects),
           "codec_values_us": per_msg(decode_values),
           "feed_route_handle_us": feed_us,
           "vehicle_handle_us": per_msg(handle_only, decoded_data),
           "vehicle_clock_add_us": per_msg(clock_only, stamped_data) * n_msgs / n_stamped}
    # the control step of one tick: controller, heading-frame rotation, setpoint encode, sendto
    ctrl = _controller(n)
    vs = [station.by_sysid[s] for s in station.system_ids]
    adapter = ArduPilot(Commander())
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    dest = sock.getsockname()
    p = np.array([v.position_enu for v in vs])
    yaws = np.array([v.yaw_ned_rad for v in vs])
    reps = 50
    t = time.perf_counter()
    for _ in range(reps):
        out = ctrl.step(20.0, p, np.zeros(3), 0.02)
    row["tick_controller_ms"] = 1e3 * (time.perf_counter() - t) / reps
    t = time.perf_counter()
    for _ in range(reps):
        fleet_positions(vs_shared, 0.02)
    row["tick_positions_ms"] = 1e3 * (time.perf_counter() - t) / reps
    frd = world_to_heading_frd(out.velocity_enu, yaws)
    adapters = [adapter] * n
    stamps = np.full(n, 1000)
    t = time.perf_counter()
    for _ in range(reps):
        body = velocity_payloads(vs, adapters, frd, stamps)  # the ground station's setpoint payloads
    row["tick_encode_ms"] = 1e3 * (time.perf_counter() - t) / reps
    bufs = [pack_payload(links[k].mav, SETPOINT_MSG_ID, body[k].tobytes()) for k in range(n)]  # framed
    t = time.perf_counter()
    for _ in range(reps):  # Python's sendto, frame by frame
        for b in bufs:
            sock.sendto(b, dest)
        _drain(sock)
    row["tick_sendto_ms"] = 1e3 * (time.perf_counter() - t) / reps
    # the same frames by gcs.links.send_payload_rows' compiled loop
    ip = telemetry.ipv4(dest[0])
    args = (np.full(n, sock.fileno()), np.full(n, ip), np.full(n, dest[1]), np.zeros(n, dtype=np.int64),
            np.arange(1, n + 1), np.ones(n, dtype=np.int64), SETPOINT_MSG_ID, FAST[SETPOINT_MSG_ID].extra[0], body,
            np.zeros((n, body.shape[1] + 12), dtype=np.uint8), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64))
    telemetry.send_frames(*args)
    t = time.perf_counter()
    for _ in range(reps):
        telemetry.send_frames(*args)
        _drain(sock)
    row["tick_send_kernel_ms"] = 1e3 * (time.perf_counter() - t) / reps
    sock.close()
    return row


def _drain(sock: socket.socket) -> None:
    """Empty a socket that receives what the breakdown sends (so its buffer never fills)."""
    sock.setblocking(False)
    try:
        while True:
            sock.recv(2048)
    except BlockingIOError:
        pass


def _take_all_kernel():
    """A compiled loop of :func:`gcs.telemetry.take_datagram` over datagrams laid end to end."""
    import numba

    from gcs import telemetry

    take = telemetry.take_datagram

    @numba.njit
    def take_all(buf, starts, ends, walls, slot_of, f, i, samples, peaks, gaps, window_s, max_samples):
        scratch = np.zeros(64, dtype=np.uint8)
        v = np.zeros(9)
        frames = np.zeros((64, 2), dtype=np.int64)
        taken = 0
        for k in range(starts.size):
            taken += take(buf, starts[k], ends[k], slot_of, f, i, samples, peaks, gaps, window_s, max_samples,
                          scratch, v, walls[k], frames, 0)
        return taken

    return take_all


def print_breakdown(r: dict) -> None:
    print(f"Where our ground station's time goes, in-process on the same datagrams ({r['vehicles']} vehicles, "
          f"{r['messages']} messages; best of 5 passes)")
    print(f"  per message: receive kernel (gcs.telemetry: frame checks, CRC, value checks, clock, update; without "
          f"the recvfrom) {r['kernel_us']:.2f} us; it takes {100 * r['kernel_share']:.0f}% of these messages, and the "
          f"rest, like everything on links it does not serve, go to the Python path:")
    print(f"  per message: Link.feed + routing + VehicleState update {r['feed_route_handle_us']:.1f} us, of which "
          f"decoding {r['codec_values_us']:.1f} us (gcs.codec; as pymavlink objects {r['codec_objects_us']:.1f} us; "
          f"pymavlink's parse_buffer {r['parse_buffer_us']:.1f} us) and VehicleClock.add "
          f"{r['vehicle_clock_add_us']:.1f} us per stamped message; VehicleState.handle of an object "
          f"{r['vehicle_handle_us']:.1f} us")
    print(f"  per 50 Hz tick: controller {r['tick_controller_ms']:.2f} ms, predicted positions "
          f"{r['tick_positions_ms']:.2f} ms, setpoint payloads {r['tick_encode_ms']:.2f} ms, "
          f"sendto {r['tick_sendto_ms']:.2f} ms (by the compiled send loop, encode and sendto: "
          f"{r['tick_send_kernel_ms']:.2f} ms)")


# -- one trial ------------------------------------------------------------------------------------
_slot_counter = 0


def _attach_browser(url: str):
    """One headless Chromium on the page (tests/support's flags; the machine's network is closed), or None
    when chromium, chromium-driver or selenium is missing."""
    import shutil
    import tempfile

    chromium, driver_exe = shutil.which("chromium"), shutil.which("chromedriver")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        return None
    if not chromium or not driver_exe:
        return None
    opts = Options()
    opts.binary_location = chromium
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--window-size=1400,850", f"--user-data-dir={tempfile.mkdtemp(prefix='bench-chromium-')}"):
        opts.add_argument(flag)
    cpus = _off_gcs_cpus()
    before = os.sched_getaffinity(0) if cpus is not None else None
    try:
        if cpus is not None:
            os.sched_setaffinity(0, cpus)  # chromedriver and chromium inherit it
        d = webdriver.Chrome(options=opts, service=Service(driver_exe))
    finally:
        if before is not None:
            os.sched_setaffinity(0, before)
    d.get(url)
    return d


def _page_frames(driver) -> int | None:
    """How many frames the page drew (its ``#formation-view-state``), None when it shows none."""
    import json

    raw = driver.execute_script("const e = document.getElementById('formation-view-state'); "
                                "return e ? e.dataset.state : null;")
    return int(json.loads(raw)["drawn"]) if raw else None


def trial(impl: str, n: int, hz: float, seconds: float, profile: str | None = None, pyspy: str | None = None) -> dict:
    """Run the ground station ``impl`` ('ours', 'ours+view': with ``--view`` and one browser on the page, or
    'mavutil') against n vehicles at ``hz`` telemetry."""
    global _slot_counter
    slot = _slot_counter % SLOTS
    _slot_counter += 1
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    gcs_parent, gcs_child = ctx.Pipe()
    veh_parent, veh_child = ctx.Pipe()
    target = _mavutil if impl == "mavutil" else _ours
    view = impl == "ours+view"
    gcs = ctx.Process(target=target, args=(n, slot, ready, gcs_child, profile, *((True,) if view else ())),
                      daemon=not view)  # (a daemonic process may not start the view's process)
    browser = None
    page_frames = None
    veh = ctx.Process(target=_vehicles, args=(n, slot, hz, seconds, veh_child), daemon=True)
    gcs.start()
    psi0 = cpu_pressure_us()
    t_psi = time.perf_counter()
    try:
        if not ready.wait(90):
            raise RuntimeError(f"{impl} ground station did not start")
        if view:
            browser = _attach_browser(f"http://127.0.0.1:{view_port(slot)}/")
        veh.start()
        spy = None
        if pyspy:  # sample the ground station from outside (collapsed stacks, one line per stack)
            exe = Path(sys.executable).with_name("py-spy")
            spy = subprocess.Popen([str(exe), "record", "-p", str(gcs.pid), "-o", pyspy, "--format", "raw", "-r", "200",
                                    "-d", str(int(WARMUP_S + seconds)), "--nonblocking"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if not veh_parent.poll(WARMUP_S + seconds + 60):
            raise RuntimeError("vehicle process did not finish")
        v = veh_parent.recv()
        time.sleep(0.05)
        if browser is not None:
            page_frames = _page_frames(browser)
        gcs_parent.send("stop")
        if not gcs_parent.poll(60):
            raise RuntimeError(f"{impl} ground station did not report")
        g = gcs_parent.recv()
        if spy is not None:
            spy.wait(30)
    finally:
        if browser is not None:
            browser.quit()
        for p in (veh, gcs):
            p.join(5)
            if p.is_alive():
                p.terminate()
                p.join(2)
    psi1 = cpu_pressure_us()
    pressure = (psi1 - psi0) / 1e6 / (time.perf_counter() - t_psi) if psi0 is not None and psi1 is not None else None
    sent, received = sum(v["sent"]), sum(g["received"])
    lat = np.array(v["latency_s"]) * 1e3
    lat_f = np.array(v["latency_frame_s"]) * 1e3
    q = len(lat) // 4
    growth = float(np.median(lat[-q:]) - np.median(lat[:q])) if q >= 5 else None
    # rate over the sender's time plus its drain: what the ground station had to absorb
    rate_in = sent / v["send_s"]
    return {"impl": impl, "vehicles": n, "telemetry_hz": hz, "seconds": seconds,
            "sent": sent, "received": received, "lost": max(0, sent - received),
            "kernel_drops": g["kernel_drops"], "rate_offered": rate_in,
            "rate_received": received / v["send_s"],
            "latency_p50_ms": float(np.percentile(lat, 50)) if len(lat) else None,
            "latency_p99_ms": float(np.percentile(lat, 99)) if len(lat) else None,
            "latency_max_ms": float(lat.max()) if len(lat) else None,
            "latency_growth_ms": growth, "setpoints_matched": int(len(lat)), "ticks": g["ticks"],
            "frame_latency_p50_ms": float(np.percentile(lat_f, 50)) if len(lat_f) else None,
            "frame_latency_p99_ms": float(np.percentile(lat_f, 99)) if len(lat_f) else None,
            "frame_spread_ms": 1e3 * float(np.median(v["frame_spread_s"])) if v["frame_spread_s"] else None,
            "partial_ticks": g["partial_ticks"],
            "step_ms": 1e3 * float(np.median(g["step_s"])) if g["step_s"] else None,
            "step_p99_ms": 1e3 * float(np.percentile(g["step_s"], 99)) if g["step_s"] else None,
            "view_frames_sent": g.get("view_frames_sent"), "browser": browser is not None if view else None,
            "page_frames": page_frames,
            "send_ms": 1e3 * float(np.median(g["send_s"])) if g.get("send_s") else None,
            "gcs_cpu_fraction": g["cpu_fraction"], "handler_errors": g["handler_errors"],
            "cpu_us_per_msg": 1e6 * g["cpu_s"] / received if received else None,
            "sys_share": g["sys_s"] / g["cpu_s"] if g["cpu_s"] else None, "cpu_pressure": pressure}


def _spread(rows: list[dict], key: str) -> tuple[float | None, float | None, float | None]:
    vals = [r[key] for r in rows if r[key] is not None]
    if not vals:
        return None, None, None
    return statistics.median(vals), min(vals), max(vals)


def _summary(impl: str, n: int, trials: list[dict], hz: float, seconds: float) -> dict:
    row = {"area": "gcs_io", "kind": "nominal", "impl": impl, "vehicles": n, "telemetry_hz": hz,
           "loop_hz": LOOP_HZ, "repeats": len(trials), "seconds": seconds,
           "lost": sum(t["lost"] for t in trials), "sent": sum(t["sent"] for t in trials),
           "kernel_drops": sum(max(t["kernel_drops"], 0) for t in trials),
           "partial_ticks": sum(t["partial_ticks"] for t in trials), "ticks": sum(t["ticks"] for t in trials)}
    if impl == "ours+view":
        row["browser"] = all(t["browser"] for t in trials)
        row["page_frames"] = [t["page_frames"] for t in trials]
        row["view_frames_sent"] = [t["view_frames_sent"] for t in trials]
    for key in ("rate_received", "latency_p50_ms", "latency_p99_ms", "latency_max_ms", "step_ms", "step_p99_ms",
                "send_ms",
                "gcs_cpu_fraction", "cpu_us_per_msg", "frame_latency_p50_ms", "frame_latency_p99_ms",
                "frame_spread_ms", "cpu_pressure"):
        row[key], row[key + "_min"], row[key + "_max"] = _spread(trials, key)
    return row


def nominal(n: int, impl: str, repeats: int, seconds: float, hz: float = LOOP_HZ) -> dict:
    """The 50 Hz load, repeated: one summary row."""
    return _summary(impl, n, [trial(impl, n, hz, seconds) for _ in range(repeats)], hz, seconds)


def nominal_pair(n: int, repeats: int, seconds: float, hz: float = LOOP_HZ) -> tuple[dict, dict]:
    """Both ground stations, their trials interleaved so that both meet the same machine load."""
    trials: dict[str, list[dict]] = {"mavutil": [], "ours": []}
    for _ in range(repeats):
        for impl in trials:
            trials[impl].append(trial(impl, n, hz, seconds))
    return _summary("mavutil", n, trials["mavutil"], hz, seconds), _summary("ours", n, trials["ours"], hz, seconds)


def view_pair(n: int, repeats: int, seconds: float, hz: float = LOOP_HZ) -> tuple[dict, dict]:
    """Our ground station without and with ``--view`` (one browser on the page), trials interleaved."""
    trials: dict[str, list[dict]] = {"ours": [], "ours+view": []}
    for _ in range(repeats):
        for impl in trials:
            trials[impl].append(trial(impl, n, hz, seconds))
    plain, view = (_summary(impl, n, trials[impl], hz, seconds) for impl in trials)
    plain["kind"] = view["kind"] = "view"
    for key in ("step_p99_ms", "latency_p99_ms"):
        view[f"ratio_{key}"] = view[key] / plain[key] if plain[key] and view[key] else None
    return plain, view


def sustained(t: dict) -> bool:
    """Every message received and the ground station keeping up: median latency under two loop periods,
    and no backlog building up (the median latency of the last quarter of the window exceeds that of the
    first quarter by less than one loop period)."""
    period_ms = 1000.0 / LOOP_HZ
    return (t["lost"] == 0 and t["latency_growth_ms"] is not None and t["latency_growth_ms"] < period_ms
            and t["latency_p50_ms"] is not None and t["latency_p50_ms"] < 2 * period_ms)


def ramp(n: int, impl: str, seconds: float, start_rate: float, max_rate: float, factor: float = 2.0,
         confirm: int = 0) -> dict:
    """Raise the total message rate by ``factor`` until a level loses messages; refine once in between."""
    levels: list[dict] = []
    best: dict | None = None
    rate = start_rate
    fail_rate = None
    sender_limited = False
    while rate <= max_rate:
        t = trial(impl, n, rate / (2.0 * n), seconds)
        levels.append(t)
        if not sustained(t):
            fail_rate = rate
            break
        best = t
        if t["rate_offered"] < 0.9 * rate:  # the vehicles' process cannot send faster
            sender_limited = True
            break
        rate *= factor
    if best is not None and fail_rate is not None:
        mid = (best["rate_offered"] * fail_rate) ** 0.5
        t = trial(impl, n, mid / (2.0 * n), seconds)
        levels.append(t)
        if sustained(t):
            best = t
    confirms = []
    if best is not None:
        confirms = [trial(impl, n, best["telemetry_hz"], seconds) for _ in range(confirm)]
    ok = [best] + [c for c in confirms if sustained(c)] if best is not None else []
    rates = [c["rate_received"] for c in ok]
    row = {"area": "gcs_io", "kind": "max_rate", "impl": impl, "vehicles": n, "seconds": seconds,
           "levels": [{k: lv[k] for k in ("rate_offered", "lost", "kernel_drops", "latency_p99_ms",
                                          "latency_growth_ms", "gcs_cpu_fraction", "cpu_pressure")}
                      for lv in levels + confirms],
           "sender_limited": sender_limited or fail_rate is None,
           "max_rate_no_loss": statistics.median(rates) if rates else 0.0,
           "max_rate_no_loss_min": min(rates) if rates else 0.0,
           "max_rate_no_loss_max": max(rates) if rates else 0.0,
           "confirm_repeats": len(confirms), "confirm_failed": sum(not sustained(c) for c in confirms),
           "first_lossy_rate": fail_rate}
    if best is not None:
        row["latency_p99_ms_at_max"] = best["latency_p99_ms"]
    return row


def run(quick: bool = False, sizes: tuple[int, ...] = (5, 50, 200)) -> list[dict]:
    repeats, seconds = (1, 1.5) if quick else (3, 5.0)
    rows = []
    for n in sizes:
        base, ours = nominal_pair(n, repeats, seconds)
        ours["ratio_rate"] = (ours["rate_received"] / base["rate_received"]) if base["rate_received"] else None
        ours["ratio_p99"] = (base["latency_p99_ms"] / ours["latency_p99_ms"]
                             if base["latency_p99_ms"] and ours["latency_p99_ms"] else None)
        rows += [base, ours]
    rows += list(view_pair(sizes[-1], repeats, seconds))
    ramp_sizes = (sizes[-1],) if quick else sizes
    for n in ramp_sizes:
        start = 5000.0
        base = ramp(n, "mavutil", seconds if not quick else 1.5, start, 400_000.0, confirm=0 if quick else 2)
        ours = ramp(n, "ours", seconds if not quick else 1.5, start, 400_000.0, confirm=0 if quick else 2)
        ours["ratio_rate"] = (ours["max_rate_no_loss"] / base["max_rate_no_loss"]) if base["max_rate_no_loss"] else None
        rows += [base, ours]
    rows.append(breakdown(sizes[-1], frames=50 if quick else 100))
    return rows


def _f(x, fmt: str = ".2f") -> str:
    return "-" if x is None else format(x, fmt)


def print_table(rows: list[dict]) -> None:
    nom = [r for r in rows if r.get("kind") == "nominal"]
    if nom:
        print(f"Ground station I/O at {LOOP_HZ:g} Hz telemetry and a {LOOP_HZ:g} Hz loop, one thread, "
              "median [min..max] over repeats; latency = position sent -> its setpoint back at the vehicle")
        print("  (p99 frame: from the frame's last position, i.e. without the wait for the other vehicles' positions; "
              "spread: the vehicles' own first-to-last send of a frame; step: the tick, of it send: its setpoints' "
              "sendto calls; psi: share of time some task on the machine waited for a CPU)")
        print(f"{'vehicles':>8} {'impl':>8} {'msg/s received':>26} {'lost':>6} {'p50 ms':>20} {'p99 ms':>20} "
              f"{'p99 frame':>20} {'spread':>6} {'step ms':>8} {'of it send':>10} {'cpu':>5} {'cpu us/msg':>10} "
              f"{'psi':>4} "
              f"{'p99 mavutil/ours':>16}")
        for r in nom:
            rate = f"{_f(r['rate_received'], '.0f')} [{_f(r['rate_received_min'], '.0f')}.." \
                   f"{_f(r['rate_received_max'], '.0f')}]"
            p50 = f"{_f(r['latency_p50_ms'])} [{_f(r['latency_p50_ms_min'])}..{_f(r['latency_p50_ms_max'])}]"
            p99 = f"{_f(r['latency_p99_ms'])} [{_f(r['latency_p99_ms_min'])}..{_f(r['latency_p99_ms_max'])}]"
            p99f = (f"{_f(r['frame_latency_p99_ms'])} [{_f(r['frame_latency_p99_ms_min'])}.."
                    f"{_f(r['frame_latency_p99_ms_max'])}]")
            ratio = f"{r['ratio_p99']:.2f}x" if r.get("ratio_p99") else ""
            print(f"{r['vehicles']:>8} {r['impl']:>8} {rate:>26} {r['lost']:>6} {p50:>20} {p99:>20} "
                  f"{p99f:>20} {_f(r['frame_spread_ms']):>6} {_f(r['step_ms'], '.2f'):>8} "
                  f"{_f(r.get('send_ms'), '.2f'):>10} "
                  f"{_f(r['gcs_cpu_fraction'], '.0%'):>5} "
                  f"{_f(r['cpu_us_per_msg'], '.1f'):>10} {_f(r.get('cpu_pressure'), '.0%'):>4} {ratio:>16}")
    vw = [r for r in rows if r.get("kind") == "view"]
    if vw:
        print("Ground station with --view (the page in its own process, fed at <= 10 Hz by the tick) and one "
              "headless Chromium on it, against the same ground station without; trials interleaved, median "
              "[min..max]; tick = the control step (law, setpoints, and the view's snapshot hook)")
        print(f"{'vehicles':>8} {'impl':>10} {'tick ms':>8} {'tick p99 ms':>22} {'latency p99 ms':>22} {'lost':>6} "
              f"{'psi':>4} {'page frames':>12} {'p99 view/plain':>15}")
        for r in vw:
            tp = f"{_f(r['step_p99_ms'])} [{_f(r['step_p99_ms_min'])}..{_f(r['step_p99_ms_max'])}]"
            lp = f"{_f(r['latency_p99_ms'])} [{_f(r['latency_p99_ms_min'])}..{_f(r['latency_p99_ms_max'])}]"
            frames = "" if r["impl"] != "ours+view" else (
                ",".join(str(x) for x in r["page_frames"]) if r.get("browser") else "no browser")
            ratio = (f"tick {_f(r.get('ratio_step_p99_ms'))}x, latency {_f(r.get('ratio_latency_p99_ms'))}x"
                     if r["impl"] == "ours+view" else "")
            print(f"{r['vehicles']:>8} {r['impl']:>10} {_f(r['step_ms']):>8} {tp:>22} {lp:>22} {r['lost']:>6} "
                  f"{_f(r.get('cpu_pressure'), '.0%'):>4} {frames:>12} {ratio:>15}")
    for r in rows:
        if r.get("kind") == "breakdown":
            print_breakdown(r)
    mx = [r for r in rows if r.get("kind") == "max_rate"]
    if mx:
        print("Ground station: highest total message rate received without loss and without a growing backlog "
              f"(telemetry ramped, loop at {LOOP_HZ:g} Hz), median [min..max] over the passing repeats")
        print(f"{'vehicles':>8} {'impl':>8} {'msg/s without loss':>30} {'first failing':>13} {'p99 ms':>8} "
              f"{'ours/mavutil':>12}")
        for r in mx:
            rate = f"{r['max_rate_no_loss']:.0f} [{r['max_rate_no_loss_min']:.0f}..{r['max_rate_no_loss_max']:.0f}]"
            first = "sender" if r["sender_limited"] else _f(r["first_lossy_rate"], ".0f")
            ratio = f"{r['ratio_rate']:.1f}x" if r.get("ratio_rate") else ""
            print(f"{r['vehicles']:>8} {r['impl']:>8} {rate:>30} {first:>13} "
                  f"{_f(r.get('latency_p99_ms_at_max'), '.2f'):>8} {ratio:>12}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--vehicles", type=int, default=None, help="one trial of each ground station at this size")
    ap.add_argument("--rate-hz", type=float, default=LOOP_HZ, help="telemetry rate per vehicle for --vehicles")
    ap.add_argument("--duration-s", type=float, default=3.0)
    ap.add_argument("--impl", choices=("ours", "ours+view", "mavutil", "both"), default="both")
    ap.add_argument("--profile", metavar="FILE", help="cProfile the ground station of --vehicles into FILE.IMPL")
    ap.add_argument("--pyspy", metavar="FILE", help="py-spy the ground station of --vehicles into FILE.IMPL (raw)")
    a = ap.parse_args()
    if a.vehicles:
        for impl in (("mavutil", "ours") if a.impl == "both" else (a.impl,)):
            t = trial(impl, a.vehicles, a.rate_hz, a.duration_s, f"{a.profile}.{impl}" if a.profile else None,
                      f"{a.pyspy}.{impl}" if a.pyspy else None)
            print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in t.items()})
        return 0
    print_table(run(a.quick))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
