"""Ground-station receive path under load: N UDP senders (one per simulated vehicle, each on its own
link) blast ATTITUDE / GLOBAL_POSITION_INT at a combined target rate; the ground station's links
(gcs.links, one asyncio endpoint and one pymavlink codec per link) decode and dispatch everything to
the vehicle-state handlers. Prints sent, received, lost (from MAVLink sequence numbers) and the rate.

    .venv/bin/python benchmarks/bench_gcs_links.py [--rate 10000] [--links 5] [--seconds 5]
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import socket
import time

BASE_PORT = 26900


def sender(port: int, sysid: int, rate: float, seconds: float, start_at: float) -> None:
    from pymavlink.dialects.v20 import ardupilotmega as m2

    mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    while time.time() < start_at:
        time.sleep(0.001)
    t0 = time.monotonic()
    n = 0
    batch = 10  # like an autopilot, several messages per datagram burst
    while (now := time.monotonic()) - t0 < seconds:
        due = int((now - t0) * rate)
        while n < due:
            for _ in range(batch):
                if n % 2:
                    msg = m2.MAVLink_attitude_message(n, 0.1, 0.2, 0.3, 0, 0, 0)
                else:
                    msg = m2.MAVLink_global_position_int_message(n, 473977420, 85455940, 488000, 1000, 0, 0, 0, 0)
                s.sendto(msg.pack(mav), ("127.0.0.1", port))
                mav.seq = (mav.seq + 1) % 256
                n += 1
        time.sleep(0.0005)
    s.close()
    print(f"  sender {sysid}: {n} messages")


async def receive(links: int, seconds: float) -> tuple[list, float]:
    import numpy as np

    from gcs.links import open_link
    from gcs.vehicle import VehicleState
    from mavio.geo import TangentPlane

    plane = TangentPlane(47.397742, 8.545594, 488.0)
    states = {}
    seqs: dict[int, list[int]] = {}

    def on_message(link, msg):
        sid = msg.get_srcSystem()
        v = states.get(sid)
        if v is None:
            v = states[sid] = VehicleState(sid, link, plane, None)
            seqs[sid] = []
        v.handle(msg)
        seqs[sid].append(msg.get_seq())

    opened = [await open_link(f"udpin:127.0.0.1:{BASE_PORT + k}", 255, on_message) for k in range(links)]
    t0 = time.monotonic()
    await asyncio.sleep(seconds + 1.5)
    elapsed = time.monotonic() - t0
    for link in opened:
        link.close()
    lost = 0
    for s in seqs.values():
        a = np.array(s)
        gaps = (np.diff(a) - 1) % 256  # sequence wraps at 256
        lost += int(gaps.sum())
    return [(link.url, link.rx_messages, link.rx_bad) for link in opened], lost, elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate-hz", type=float, default=10000.0, help="combined messages per second")
    ap.add_argument("--links", type=int, default=5)
    ap.add_argument("--duration-s", type=float, default=5.0)
    a = ap.parse_args()
    start_at = time.time() + 1.0
    procs = [mp.Process(target=sender, args=(BASE_PORT + k, k + 1, a.rate_hz / a.links, a.duration_s, start_at))
             for k in range(a.links)]
    for p in procs:
        p.start()
    try:
        stats, lost, elapsed = asyncio.run(receive(a.links, a.duration_s + 1.0))
    finally:
        for p in procs:
            p.join(timeout=a.duration_s + 10)
            if p.is_alive():
                p.terminate()
    total = sum(s[1] for s in stats)
    print(f"links={a.links} target={a.rate_hz:.0f} msg/s for {a.duration_s:g} s")
    for url, n, bad in stats:
        print(f"  {url}: received {n} (bad {bad})")
    print(f"received {total} messages, lost {lost} (by sequence gaps), {total / a.duration_s:.0f} msg/s average")


if __name__ == "__main__":
    main()
