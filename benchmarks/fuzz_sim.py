"""Long fuzz run of the simulator's vehicle ports (byte-level entry point ``SimServer.handle_datagram``).

Entry points: ArduPilot, PX4, ArduPilot with signing from boot, PX4 with signing, each fed
``--inputs`` hostile datagrams in-process (:func:`support.fuzz_sim.run_campaign` in tests/support: valid frames of every
handled message with edge-case fields, MAVLink 1 and 2, truncation, bit flips, wrong CRCs, huge
lengths, unknown ids, random bytes, garbage, several frames per datagram; with signing also unsigned,
wrongly signed and replayed frames), half on the ground and half in flight. After each run the
vehicle must land, take PARAM_SET back to its defaults, pass the state checks and fly a normal
take-off / velocity / land sequence. Then a short run over a real UDP socket (``--socket-inputs``)
against a threaded server, which must still answer a command with exactly one COMMAND_ACK.

Prints one table: inputs, accepted messages, rejected by kind, crashes (must be 0), inputs/s.

    .venv/bin/python benchmarks/fuzz_sim.py [--inputs 100000] [--socket-inputs 20000] [--quick]
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# the fuzzers are test support code (tests/support), not installed: put tests/ on the path
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from support import fuzz_sim as fz  # noqa: E402

KEY = bytes(range(7, 39))
COLUMNS = ("bad_prefix", "bad_crc", "truncated", "bad_header", "unknown_msgid", "parse_error", "unsigned",
           "bad_signature", "replay", "not_for_me", "commands_refused", "setpoints_refused", "param_set_refused",
           "manual_dropped")
SHORT = {"bad_prefix": "prefix", "bad_crc": "crc", "truncated": "trunc", "bad_header": "hdr",
         "unknown_msgid": "unk_id", "parse_error": "parse", "unsigned": "unsig", "bad_signature": "badsig",
         "replay": "replay", "not_for_me": "not_me", "commands_refused": "cmd_ref", "setpoints_refused": "sp_ref",
         "param_set_refused": "prm_ref", "manual_dropped": "man_drop"}


def socket_run(n_inputs: int, port0: int = 35900, seed: int = 5) -> dict:
    """Hostile datagrams over UDP to a threaded server; it must still answer afterwards."""
    from pymavlink.dialects.v20 import ardupilotmega as m2

    from scenario.world import default_world
    from sim.autopilot import ArduCopter
    from sim.server import SimError, SimServer

    for port in range(port0, port0 + 90, 3):
        srv = SimServer(default_world(1), base_port=port, speedup=5.0, quiet=True, ready_delay_s=0.5)
        try:
            srv.start()
            break
        except SimError:
            srv.close()
    else:
        raise RuntimeError("no free port for the socket run")
    ff = fz.FrameFactory(fz.message_types(ArduCopter), seed=[seed, 1])
    rng = np.random.default_rng(seed)
    kinds = [k for k in fz.MUTATIONS if k not in ("bad_signature", "unsigned", "replay")]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    t0 = time.perf_counter()
    try:
        for k in range(n_inputs):
            dg = fz.mutate(ff, 1, kinds[int(rng.integers(len(kinds)))])
            try:
                s.sendto(dg, ("127.0.0.1", port))
            except OSError:
                pass
            if k % 200 == 0:
                time.sleep(0.002)  # let the server drain its socket (UDP drops what overflows)
                for _ in range(1000):
                    try:
                        s.recv(65535)
                    except OSError:
                        break
        wall = time.perf_counter() - t0
        time.sleep(0.3)
        mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        mav.robust_parsing = True
        target = srv.autopilots[0].sysid
        acks = 0
        s.setblocking(True)
        s.settimeout(0.05)
        drain_end = time.monotonic() + 0.5
        while time.monotonic() < drain_end:
            try:
                s.recv(65535)
            except OSError:
                pass
        s.sendto(mav.command_long_encode(target, 1, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
                 ("127.0.0.1", port))
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            try:
                data = s.recv(65535)
            except OSError:
                continue
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_ACK" and msg.command == m2.MAV_CMD_USER_1:
                    acks += 1
        alive = srv._thread is not None and srv._thread.is_alive()
    finally:
        s.close()
        srv.stop()
    return {"inputs": n_inputs, "received": srv.stats["rx_datagrams"], "accepted": srv.stats["rx_messages"],
            "rejected": srv.rejections(), "crashes": srv.stats["handler_errors"] + (0 if alive else 1),
            "inputs_per_s": n_inputs / wall, "acks_after": acks}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=100_000, help="inputs per in-process entry point")
    ap.add_argument("--socket-inputs", type=int, default=20_000, help="datagrams in the over-the-socket run")
    ap.add_argument("--quick", action="store_true", help="10,000 inputs per entry point, 3,000 over the socket")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    n = 10_000 if args.quick else args.inputs
    ns = 3_000 if args.quick else args.socket_inputs
    rows = []
    failures = []
    for name, autopilot, key in (("ardupilot", "ardupilot", None), ("px4", "px4", None),
                                 ("ardupilot+signing", "ardupilot", KEY), ("px4+signing", "px4", KEY)):
        t0 = time.perf_counter()
        try:
            r = fz.run_campaign(autopilot, n, seed=args.seed, key=key)
            r["check"] = "ok"
        except AssertionError as exc:
            failures.append(f"{name}: {exc}")
            print(f"{name}: FAILED: {exc}", file=sys.stderr)
            continue
        r["name"] = name
        r["total_s"] = time.perf_counter() - t0
        rows.append(r)
    sr = socket_run(ns, seed=args.seed + 5)
    sr["name"] = "udp socket (ardupilot)"
    sr["check"] = "ok" if sr["acks_after"] == 1 and sr["crashes"] == 0 else "FAILED"
    if sr["check"] != "ok":
        failures.append(f"socket run: {sr['acks_after']} ACKs after the fuzz, {sr['crashes']} crashes")
    rows.append(sr)

    head = f"{'entry point':<24} {'inputs':>8} {'accepted':>8} " + " ".join(f"{SHORT[c]:>7}" for c in COLUMNS) \
        + f" {'crashes':>7} {'inputs/s':>9}  after"
    print("simulator vehicle-port fuzzing (rejected input by kind; semantic refusals count messages)")
    print(head)
    for r in rows:
        rej = r["rejected"]
        print(f"{r['name']:<24} {r['inputs']:>8} {r['accepted']:>8} " + " ".join(f"{rej.get(c, 0):>7}" for c in COLUMNS)
              + f" {r['crashes']:>7} {r['inputs_per_s']:>9.0f}  {r['check']}")
    for r in rows:
        if "flight" in r:
            f = r["flight"]
            print(f"  {r['name']}: after the fuzz: take-off {f['takeoff_s']:.2f} s, v_north "
                  f"{f['velocity_north_m_s']:.3f} m/s, land {f['land_s']:.2f} s; mode {r['state']['mode']}, "
                  f"parameters restored; {r['total_s']:.1f} s wall")
    if "udp socket (ardupilot)" in [r["name"] for r in rows]:
        print(f"  udp socket: {sr['received']} of {sr['inputs']} datagrams read by the server, "
              f"{sr['acks_after']} COMMAND_ACK to one command afterwards")
    if failures:
        print("FAILED: " + "; ".join(failures))
        return 1
    print(f"crashes = {sum(r['crashes'] for r in rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
