"""Real-time factor of `formation sim` with full MAVLink telemetry over UDP.

For 5, 50 and 200 vehicles hovering in GUIDED at 5 m, every vehicle streams its standard telemetry
(HEARTBEAT 1 Hz, ATTITUDE 20, LOCAL_POSITION_NED 20, GLOBAL_POSITION_INT 10, GPS_RAW_INT 5, VFR_HUD 4,
SYS_STATUS 2, EXTENDED_SYS_STATE / BATTERY_STATUS / SYSTEM_TIME 1 Hz: 65 messages per simulated second)
to a receiver in a separate process that counts MAVLink packets. The server loop runs flat out
(``step_chunks``: no wall-clock pacing), so sim seconds / wall seconds is the real-time factor the
process can sustain; ``physics only`` is Fleet.step alone for the same vehicles.

Run: ``.venv/bin/python benchmarks/bench_sim_mavlink.py [--quick]``
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import socket
import sys
import time

import numpy as np

from scenario.world import default_world
from sim.fleet import Fleet, Mode
from sim.server import SimServer

TELEMETRY_PER_S = 65  # messages per simulated second per vehicle (see the docstring)


def _count_packets(buf: bytes) -> int:
    """MAVLink 1/2 packets in one datagram, by walking the headers (no CRC check)."""
    k = n = 0
    while k < len(buf):
        magic = buf[k]
        if magic == 0xFD and k + 3 <= len(buf):
            k += 12 + buf[k + 1] + (13 if buf[k + 2] & 1 else 0)
        elif magic == 0xFE and k + 2 <= len(buf):
            k += 8 + buf[k + 1]
        else:
            break
        n += 1
    return n


def _receiver(port: int, ready: mp.Event, stop: mp.Event, out: mp.Queue) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.05)
    ready.set()
    packets = datagrams = 0
    while not stop.is_set():
        try:
            data = s.recv(65535)
        except TimeoutError:
            continue
        datagrams += 1
        packets += _count_packets(data)
    out.put((packets, datagrams))


def _physics_rtf(n: int, sim_s: float) -> float:
    from sim.params import load_vehicle_params

    f = Fleet(load_vehicle_params(None), np.zeros((n, 3)))
    for i in range(n):
        f.set_target(i, pos_ned=[0.0, 0.0, -5.0])
        f.set_mode(i, Mode.POSITION)
    f.step(10)
    steps = int(sim_s * f.physics_hz)
    t = time.perf_counter()
    f.step(steps)
    return sim_s / (time.perf_counter() - t)


def measure(n: int, sim_s: float, port: int, recv_port: int) -> dict:
    ctx = mp.get_context("spawn")
    ready, stop, out = ctx.Event(), ctx.Event(), ctx.Queue()
    rx = ctx.Process(target=_receiver, args=(recv_port, ready, stop, out), daemon=True)
    rx.start()
    try:
        if not ready.wait(10):
            raise RuntimeError("receiver did not start")
        srv = SimServer(default_world(n), autopilot="ardupilot", base_port=port, speedup=1.0, ready_delay_s=0.0,
                        stream_on_boot=True, outs=[f"udpout:127.0.0.1:{recv_port}"], quiet=True)
        srv.open()
        try:
            for ap in srv.autopilots:  # hover everyone in GUIDED at 5 m
                ap.set_mode(4)
                ap.arm()
                ap.start_takeoff(5.0, 2.5)
            srv.step_chunks(int(3.0 / srv.chunk_s))
            sent0 = srv.stats["tx_datagrams"]
            chunks = int(sim_s / srv.chunk_s)
            t = time.perf_counter()
            srv.step_chunks(chunks)
            wall = time.perf_counter() - t
            sent = srv.stats["tx_datagrams"] - sent0
            heights = [-p[2] for p in srv.fleet.pos_ned.tolist()]
        finally:
            srv.close()
        time.sleep(0.3)
        stop.set()
        packets, datagrams = out.get(timeout=10)
    finally:
        stop.set()
        rx.join(5)
        if rx.is_alive():
            rx.terminate()
    sim = chunks * srv.chunk_s
    return {"vehicles": n, "sim_s": round(sim, 2), "wall_s": round(wall, 3), "rtf_mavlink": round(sim / wall, 2),
            "rtf_physics_only": round(_physics_rtf(n, min(sim, 2.0)), 1),
            "msgs_received": packets, "msgs_expected": int((3.0 + sim) * n * TELEMETRY_PER_S),
            "msgs_per_wall_s": round(packets / wall), "datagrams_sent": sent,
            "hover_height_min_m": round(min(heights), 2)}


def paced(n: int, speedup: float, wall_s: float, port: int) -> dict:
    """The real-time loop (``start()``): does simulated time keep up with wall time * speedup?"""
    srv = SimServer(default_world(n), autopilot="px4", base_port=port, speedup=speedup, ready_delay_s=0.0,
                    stream_on_boot=True, outs=["udpout:127.0.0.1:25999"], quiet=True)
    srv.start()
    try:
        t0, s0 = time.monotonic(), srv.t_s
        time.sleep(wall_s)
        t1, s1 = time.monotonic(), srv.t_s
    finally:
        srv.stop()
    return {"vehicles": n, "speedup": speedup, "wall_s": round(t1 - t0, 2), "sim_s": round(s1 - s0, 2),
            "achieved_x": round((s1 - s0) / (t1 - t0), 2), "lag_drops": srv.stats["lag_drops"]}


def run(quick: bool) -> list[dict]:
    sizes = (5, 50) if quick else (5, 50, 200)
    sim_s = 3.0 if quick else 10.0
    rows = []
    for k, n in enumerate(sizes):
        rows.append(measure(n, sim_s, port=25000 + 300 * k, recv_port=25990 - k))
    return rows


def run_paced(quick: bool) -> list[dict]:
    wall = 1.0 if quick else 3.0
    return [paced(5, 50.0, wall, 25600), paced(50, 2.0, wall, 25700), paced(50, 5.0, wall, 25800)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 and 50 vehicles, 3 s simulated each")
    quick = ap.parse_args().quick
    for title, rows in (("flat out, full telemetry to a counting receiver", run(quick)),
                        ("real-time loop (start()), sim time vs wall time * speedup", run_paced(quick))):
        print(title)
        cols = list(rows[0])
        print("  ".join(f"{c:>18}" for c in cols))
        for r in rows:
            print("  ".join(f"{r[c]!s:>18}" for c in cols))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
