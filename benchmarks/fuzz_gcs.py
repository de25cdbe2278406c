"""Fuzz the ground station's byte-level entry points: >= 100,000 inputs per entry point and mode.

Entry points: a vehicle link and the joystick link of a real :class:`gcs.station.GroundStation`
(:mod:`support.fuzz_gcs` in tests/support: transport-less links, so every input takes a datagram's path through
``Link.feed``), unsigned and with signing on. Inputs: random bytes, valid MAVLink 1 / 2 frames
with extreme fields (NaN, inf, integer extremes), truncated, bit-flipped, wrong CRC, huge length,
unknown message id, concatenations. After every input the invariants of ``Target.check`` are
asserted (no handler exception, nothing non-finite or out of range in what the control law reads).

Prints one row per entry point: inputs, inputs/s, slowest input (ms: no hang), accepted messages,
rejected counters, invariant failures.

    .venv/bin/python benchmarks/fuzz_gcs.py [--inputs 100000] [--seed 1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# the fuzzers are test support code (tests/support), not installed: put tests/ on the path
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as m2  # noqa: E402
from support.fuzz_gcs import SYSTEM_IDS, Target, make_input  # noqa: E402

from mavio.signing import signing_timestamp  # noqa: E402

KEY = bytes(range(32))


def seed_vehicles(t: Target, key: bytes | None) -> None:
    """Known vehicles first, so that their message handlers (not only discovery) are reached."""
    for sysid in SYSTEM_IDS:
        mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if key is not None:
            mav.signing.secret_key = key
            mav.signing.sign_outgoing = True
            mav.signing.timestamp = signing_timestamp()
        t.feed("vehicle", bytes(m2.MAVLink_heartbeat_message(2, 3, 81, 4, 3, 3).pack(mav)))


def run(entry: str, signed: bool, n: int, seed: int) -> dict:
    key = KEY if signed else None
    t = Target(key)
    seed_vehicles(t, key)
    rng = np.random.default_rng(seed)
    failures = 0
    worst = 0.0
    t0 = time.perf_counter()
    for _ in range(n):
        _, data = make_input(rng)
        s = time.perf_counter()
        t.feed(entry, data)
        worst = max(worst, time.perf_counter() - s)
        try:
            t.check()
        except AssertionError:
            failures += 1
            t = Target(key)
            seed_vehicles(t, key)
    wall = time.perf_counter() - t0
    link = t.vehicle_link if entry == "vehicle" else t.joystick_link
    c = t.counters()
    return {"entry": f"{entry}{' (signed)' if signed else ''}", "inputs": n, "rate": n / wall,
            "worst_ms": worst * 1e3, "accepted": link.rx_messages, "undecodable": c["undecodable"],
            "signing": c["signing_unsigned"] + c["signing_bad_signature"] + c["signing_replay"]
            + c["signing_unverifiable"],
            "invalid": c["invalid_values"], "unknown_sys": c["unknown_system"],
            "manual_rej": c.get("manual_control_sender", 0) + c.get("manual_control_target", 0)
            + c.get("manual_control_value", 0), "failures": failures}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=100_000, help="inputs per entry point and mode")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rows = [run(e, s, args.inputs, args.seed + k) for k, (e, s) in
            enumerate((("vehicle", False), ("joystick", False), ("vehicle", True), ("joystick", True)))]
    head = (f"{'entry point':<20} {'inputs':>8} {'inputs/s':>9} {'slowest':>9} {'accepted':>9} {'undecod.':>9} "
            f"{'signing':>8} {'invalid':>8} {'unk.sys':>8} {'man.rej':>8} {'failures':>8}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['entry']:<20} {r['inputs']:>8} {r['rate']:>9.0f} {r['worst_ms']:>7.2f}ms {r['accepted']:>9} "
              f"{r['undecodable']:>9} {r['signing']:>8} {r['invalid']:>8} {r['unknown_sys']:>8} "
              f"{r['manual_rej']:>8} {r['failures']:>8}")
    return 1 if any(r["failures"] for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
