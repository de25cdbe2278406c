"""Hostile input for the simulator's vehicle ports: generators, mutators, an in-process ground station.

Used by ``tests/test_sim_fuzz.py`` (short hypothesis run) and ``benchmarks/fuzz_sim.py`` (long run).
The entry point under test is :meth:`sim.server.SimServer.handle_datagram` (one UDP datagram in),
driven in-process on a server stepped with :meth:`sim.server.SimServer.step_offline`.

* :func:`message_types` - every message the simulated autopilot handles (its ``on_*`` methods),
  plus a few it does not.
* :class:`FrameFactory` - valid MAVLink 2 (and 1) frames of those messages with field values drawn
  from edge cases (NaN, +-inf, +-3.4e38, denormals, type minima/maxima, out-of-range enums and
  commands), addressed mostly to the vehicle, signed when a key is given; framed with
  :mod:`mavio.framing` (pymavlink's CRC, the spec's signature block).
* :func:`mutate` - truncation, bit flips, wrong CRC, huge / wrong length byte, unknown message id,
  random bytes, garbage prefix, several frames in one datagram, bad signature, replay.
* :class:`OfflineGCS` - a ground station talking to one vehicle of an offline server, and
  :func:`check_vehicle_state` / :func:`fly_normal_sequence`, the "no corrupted state" checks.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m2

from mavio.framing import IFLAG_SIGNED, pack_v1, pack_v2, signature_block
from mavio.signing import GROUND_STATION_POLICY, SignedMAVLink, signing_timestamp

INTERESTING_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 5.0, 4.0, 100.0, 1e6,
                      21196.0, 3.4e38, -3.4e38, 1e-45, -1e-45, 1e-38, 65535.0, -2147483648.0)
_INT_RANGES = {"b": (-128, 127), "B": (0, 255), "h": (-32768, 32767), "H": (0, 65535),
               "i": (-2**31, 2**31 - 1), "I": (0, 2**32 - 1), "q": (-2**63, 2**63 - 1), "Q": (0, 2**64 - 1)}
EXTRA_TYPES = ("HEARTBEAT", "ATTITUDE", "STATUSTEXT", "RADIO_STATUS", "SYSTEM_TIME", "RC_CHANNELS_OVERRIDE")
COMMANDS = (400, 176, 22, 21, 20, 511, 510, 512, 520, 410, 115, 192, 0, 1, 31000, 65535)
PARAM_NAMES = (b"GUID_TIMEOUT", b"MAV_SYSID", b"SYSID_THISMAV", b"MAV_GCS_SYSID", b"ARMING_CHECK", b"WPNAV_SPEED_UP",
               b"COM_OF_LOSS_T", b"MAV_SYS_ID", b"RTL_ALT", b"NOPE", b"", b"\xff\xfe\x00x", b"A" * 16)
FRAMES = (0, 1, 3, 5, 6, 7, 8, 9, 12, 200, 255)
MASKS = (3527, 1479, 0, 0xFFFF, 3576, 0x0DC0, 0x0200, 0x0E38, 2503)
PROTECTED = ("SETUP_SIGNING",)  # never addressed to the vehicle with a real key (it would lock the fuzzer out)


def message_types(autopilot_cls: type) -> tuple[str, ...]:
    """Names of every message ``autopilot_cls`` handles, plus :data:`EXTRA_TYPES`."""
    handled = sorted(a[3:] for a in dir(autopilot_cls) if a.startswith("on_") and a[3:].isupper())
    return tuple(handled) + tuple(t for t in EXTRA_TYPES if t not in handled)


def _fields(cls: Any) -> list[tuple[str, str, int]]:
    """(name, struct code, count) per wire-order field; 's' fields have count = length."""
    codes = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format)
    out = []
    for name, (count, code) in zip(cls.ordered_fieldnames, codes, strict=True):
        out.append((name, code, int(count) if count else 1))
    return out


class FrameFactory:
    """Valid frames with edge-case fields (see the module docstring). Deterministic for a seed."""

    def __init__(self, types: Sequence[str], seed: Any = 0, *, src: tuple[int, int] = (255, 191),
                 key: bytes | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.types = tuple(types)
        self.classes = {t: m2.mavlink_map[getattr(m2, "MAVLINK_MSG_ID_" + t)] for t in self.types}
        self.layout = {t: _fields(c) for t, c in self.classes.items()}
        self.mav = m2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        self.key = key
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp()
        self.history: list[bytes] = []  # signed frames sent, for replays

    # ------------------------------------------------------------------ values
    def _float(self) -> float:
        r = self.rng
        if r.random() < 0.6:
            return INTERESTING_FLOATS[int(r.integers(len(INTERESTING_FLOATS)))]
        return float(r.normal(0.0, 10.0 ** r.integers(0, 6)))

    def _int(self, code: str) -> int:
        lo, hi = _INT_RANGES[code]
        r = self.rng.random()
        if r < 0.3:
            return int(self.rng.choice([lo, hi, 0, 1, hi - 1, lo + 1 if lo < 0 else 2]))
        if code == "Q":
            return int(self.rng.integers(0, 2**63)) * 2 + int(self.rng.integers(0, 2))
        return int(self.rng.integers(lo, hi, endpoint=True))

    def _value(self, msg_type: str, name: str, code: str, count: int, sysid: int) -> list[Any]:
        r = self.rng
        pick = lambda seq: seq[int(r.integers(len(seq)))]  # noqa: E731
        if code == "s":
            if name == "param_id":
                return [pick(PARAM_NAMES)[:count]]
            return [bytes(r.integers(0, 256, size=int(r.integers(0, count + 1)), dtype=np.uint8))]
        if code == "c":
            return [bytes([int(r.integers(0, 256))])]
        vals: list[Any] = []
        for _ in range(count):
            if code in "fd":
                vals.append(self._float())
                continue
            v = self._int(code)
            u = r.random()
            if name in ("target_system", "target") and u < 0.85:
                v = pick((sysid, sysid, sysid, 0, 255 if code == "B" else sysid))
            elif name == "target_component" and u < 0.85:
                v = pick((1, 0, 1, 190))
            elif name == "command" and u < 0.85:
                v = pick(COMMANDS)
            elif name == "coordinate_frame" and u < 0.85:
                v = pick(FRAMES)
            elif name == "type_mask" and u < 0.85:
                v = pick(MASKS)
            elif name == "mission_type" and u < 0.8:
                v = pick((0, 1, 2, 255))
            elif name == "custom_mode" and u < 0.8:
                v = pick((0, 2, 4, 5, 6, 9, 16, 17, 3, 393216, 50593792, 67371008, 100925440))
            elif name == "base_mode" and u < 0.8:
                v = pick((1, 0, 217, 255))
            elif name in ("x", "y", "z", "r") and msg_type == "MANUAL_CONTROL" and u < 0.5:
                v = pick((0, 500, 1000, -1000, -1, 32767, -32768))
            if code in _INT_RANGES:
                lo, hi = _INT_RANGES[code]
                v = min(max(int(v), lo), hi)
            vals.append(v)
        return vals

    # ------------------------------------------------------------------ frames
    def message(self, sysid: int, msg_type: str | None = None) -> tuple[str, bytes]:
        """(type, payload bytes in wire order) of one message with edge-case fields for vehicle ``sysid``."""
        t = msg_type or self.types[int(self.rng.integers(len(self.types)))]
        cls = self.classes[t]
        args: list[Any] = []
        for name, code, count in self.layout[t]:
            args.extend(self._value(t, name, code, count, sysid))
        if t in PROTECTED:
            # keep secret_key all zero (signing off) or address another system
            offsets, k = {}, 0
            for name, code, count in self.layout[t]:
                offsets[name] = (k, 1 if code == "s" else count)
                k += offsets[name][1]
            if self.key is None and self.rng.random() < 0.5:  # (signed, a zero key would turn signing off)
                at, n = offsets["secret_key"]
                args[at:at + n] = [0] * n
            else:
                args[offsets["target_system"][0]] = (sysid % 250) + 2  # != sysid, != 0
        payload = struct.pack(cls.unpacker.format, *args)
        return t, payload

    def frame(self, t: str, payload: bytes, *, mavlink1: bool = False, sign: bool | None = None,
              key: bytes | None = None) -> bytes:
        """Frame a payload (MAVLink 2, trailing zeros trimmed; or MAVLink 1), CRC and optional signature."""
        cls = self.classes[t]
        mav = self.mav
        seq = mav.seq
        mav.seq = (mav.seq + 1) % 256
        sign = (self.key is not None) if sign is None else sign
        if mavlink1 and cls.id < 256:
            return pack_v1(payload, seq, mav.srcSystem, mav.srcComponent, cls.id, cls.crc_extra)
        out = pack_v2(payload, seq, mav.srcSystem, mav.srcComponent, cls.id, cls.crc_extra,
                      IFLAG_SIGNED if sign else 0)
        if sign:
            k = key if key is not None else self.key
            assert k is not None
            mav.signing.timestamp += 1
            out += signature_block(out, k, 0, mav.signing.timestamp)
            self.history.append(out)
        return out

    def valid(self, sysid: int, msg_type: str | None = None) -> bytes:
        t, payload = self.message(sysid, msg_type)
        return self.frame(t, payload)


MUTATIONS = ("valid", "mavlink1", "truncate", "bitflip", "bad_crc", "huge_length", "short_length", "unknown_id",
             "random_bytes", "garbage_prefix", "multi", "bad_signature", "unsigned", "replay")


def mutate(ff: FrameFactory, sysid: int, kind: str) -> bytes:
    """One hostile datagram of mutation ``kind`` (one of :data:`MUTATIONS`)."""
    r = ff.rng
    if kind == "random_bytes":
        return bytes(r.integers(0, 256, size=int(r.integers(0, 300)), dtype=np.uint8))
    if kind == "multi":
        return b"".join(mutate(ff, sysid, MUTATIONS[int(r.integers(0, 6))]) for _ in range(int(r.integers(2, 6))))
    if kind == "replay" and ff.history:
        return ff.history[int(r.integers(max(0, len(ff.history) - 200), len(ff.history)))]
    t, payload = ff.message(sysid)
    if kind == "mavlink1":
        return ff.frame(t, payload, mavlink1=True)
    if kind == "unsigned":
        return ff.frame(t, payload, sign=False)
    if kind == "bad_signature":
        return ff.frame(t, payload, sign=True, key=bytes(r.integers(0, 256, size=32, dtype=np.uint8)))
    f = bytearray(ff.frame(t, payload))
    if kind == "valid" or kind == "replay":
        return bytes(f)
    if kind == "truncate":
        return bytes(f[:int(r.integers(0, len(f)))])
    if kind == "bitflip":
        for _ in range(int(r.integers(1, 9))):
            k = int(r.integers(len(f)))
            f[k] ^= 1 << int(r.integers(8))
        return bytes(f)
    sig = 13 if f[0] == 253 and f[2] & 1 else 0
    if kind == "bad_crc":
        f[len(f) - sig - 2] ^= 1 + int(r.integers(255))
        return bytes(f)
    if kind == "huge_length":
        f[1] = 255
        return bytes(f)
    if kind == "short_length":
        f[1] = int(r.integers(0, max(1, f[1])))
        return bytes(f)
    if kind == "unknown_id":
        if f[0] == 253:
            mid = int(r.integers(20000, 2**24))
            f[7], f[8], f[9] = mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16
        else:
            f[5] = 255
        return bytes(f)
    if kind == "garbage_prefix":
        return bytes(r.integers(0, 256, size=int(r.integers(1, 40)), dtype=np.uint8)) + bytes(f)
    raise ValueError(f"unknown mutation {kind!r}")


# ---------------------------------------------------------------------------------- in-process GCS
class OfflineGCS:
    """A ground station (system 255, component 190) on vehicle ``i`` of an offline server."""

    def __init__(self, srv: Any, i: int = 0, key: bytes | None = None, sysid: int = 255) -> None:
        self.srv = srv
        self.i = i
        self.mav = SignedMAVLink(None, srcSystem=sysid, srcComponent=190, policy=GROUND_STATION_POLICY)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.enable_signing(key)
        self.last: dict[str, Any] = {}
        self.acks: list[Any] = []
        self.statustexts: list[str] = []
        self.received = 0

    @property
    def target(self) -> int:
        return self.srv.autopilots[self.i].sysid

    def send(self, msg: Any) -> None:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.srv.receive(self.i, data, None)  # as a socket read: silent faults and impairments apply

    def collect(self) -> None:
        for dg in self.srv.take_offline(self.i):
            for msg in self.mav.parse_buffer(dg) or []:
                t = msg.get_type()
                if t == "BAD_DATA":
                    continue
                self.received += 1
                self.last[t] = msg
                if t == "COMMAND_ACK":
                    self.acks.append(msg)
                elif t == "STATUSTEXT":
                    self.statustexts.append(msg.text)

    def step(self, chunks: int = 1) -> None:
        self.srv.step_offline(chunks)
        self.collect()

    def command(self, cmd: int, *params: float) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.acks)
        self.send(self.mav.command_long_encode(self.target, 1, cmd, 0, *p))
        self.collect()
        acks = [a for a in self.acks[n:] if a.command == cmd]
        if len(acks) != 1:
            raise AssertionError(f"command {cmd}: {len(acks)} COMMAND_ACKs (want exactly 1)")
        return int(acks[0].result)

    def param_set(self, name: str, value: float, mav_type: int) -> None:
        self.send(self.mav.param_set_encode(self.target, 1, name.encode(), value, mav_type))
        self.collect()

    def run_for(self, sim_s: float, every_s: float | None = None, send: Callable[[], None] | None = None) -> None:
        chunk = self.srv.chunk_s
        n = int(round(sim_s / chunk))
        every = max(1, int(round(every_s / chunk))) if every_s else 0
        for k in range(n):
            if send is not None and every and k % every == 0:
                send()
            self.step(1)

    def wait(self, pred: Callable[[OfflineGCS], bool], max_sim_s: float, every_s: float | None = None,
             send: Callable[[], None] | None = None, what: str = "condition") -> float:
        chunk = self.srv.chunk_s
        every = max(1, int(round(every_s / chunk))) if every_s else 0
        for k in range(int(round(max_sim_s / chunk))):
            if send is not None and every and k % every == 0:
                send()
            self.step(1)
            if pred(self):
                return (k + 1) * chunk
        raise AssertionError(f"{what} not met within {max_sim_s} s of simulated time")


def check_vehicle_state(srv: Any, i: int, make_params: Callable[[int], Any], boot_sysid: int,
                        signing: bool) -> dict[str, Any]:
    """The "no corrupted state" checks after hostile input; returns what was checked, raises AssertionError.

    * every parameter equals its default updated, in order, by the ``param_set`` events (nothing
      else changed a parameter), and is finite and within its range;
    * the mode is a mode of the autopilot and the last ``mode`` event's target (if any);
    * signing is on exactly when it was configured at boot (no SETUP_SIGNING could change it);
    * no handler raised (``handler_errors`` = 0).
    """
    ap = srv.autopilots[i]
    expect = make_params(boot_sysid)
    for ev in srv.events:
        if ev["kind"] == "param_set" and ev["id"] == i:
            expect.set(ev["detail"]["name"], ev["detail"]["value"])
    bad = [n for n in ap.params.names if ap.params.get(n) != expect.get(n) or not math.isfinite(ap.params.get(n))]
    assert not bad, f"parameters changed behind the log's back: {bad}"
    for n in ap.params.names:
        spec = ap.params.spec(n)
        assert spec.minimum <= ap.params.get(n) <= spec.maximum, n
    name = ap.mode_name(ap.mode)
    assert ap.mode_number(name) == ap.mode, f"mode {ap.mode} is not a mode of {ap.NAME}"
    modes = [e["detail"]["to"] for e in srv.events if e["kind"] == "mode" and e["id"] == i]
    if modes:
        assert modes[-1] == name, f"mode {name} but the last mode event says {modes[-1]}"
    assert ap.mav.signing_enabled == signing, "signing state changed"
    assert srv.stats["handler_errors"] == 0, [e for e in srv.events if e["kind"] == "handler_error"][:3]
    return {"mode": name, "params_changed": sum(ap.params.get(n) != make_params(boot_sysid).get(n)
                                                for n in ap.params.names)}


def restore(gcs: OfflineGCS, make_params: Callable[[int], Any], boot_sysid: int) -> None:
    """Bring a fuzzed vehicle back to a known state over MAVLink: land and disarm, default parameters."""
    ap = gcs.srv.autopilots[gcs.i]
    if ap.armed and ap.in_air:
        gcs.command(m2.MAV_CMD_NAV_LAND)
        gcs.wait(lambda g: not ap.armed or not ap.in_air, 120.0, what="landing after the fuzz")
    if ap.armed:
        gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    gcs.run_for(0.5)
    defaults = make_params(boot_sysid)
    sysid_names = {"SYSID_THISMAV", "MAV_SYSID", "MAV_SYS_ID"}
    for n in ap.params.names:
        if n not in sysid_names and ap.params.get(n) != defaults.get(n):
            gcs.param_set(n, defaults.encode(n), defaults.spec(n).mav_type)
    for n in ap.params.names:
        if n in sysid_names and ap.params.get(n) != defaults.get(n):
            gcs.param_set(n, defaults.encode(n), defaults.spec(n).mav_type)
    gcs.run_for(0.2)
    bad = [n for n in ap.params.names if ap.params.get(n) != defaults.get(n)]
    assert not bad, f"PARAM_SET could not restore {bad}"
    assert ap.sysid == boot_sysid


def fly_normal_sequence(gcs: OfflineGCS, autopilot: str) -> dict[str, float]:
    """Take off to 5 m, fly north at 1 m/s for 3 s, land and disarm; returns figures (raises AssertionError)."""
    ap = gcs.srv.autopilots[gcs.i]
    f = gcs.srv.fleet
    i = gcs.i
    if ap.t < ap.ready_delay_s:
        gcs.wait(lambda g: ap.t >= ap.ready_delay_s, 10.0, what="ready to arm")
    home_d = f.pos_ned[i, 2]
    mask = 1479
    if autopilot == "ardupilot":
        assert gcs.command(m2.MAV_CMD_DO_SET_MODE, 1, 4) == m2.MAV_RESULT_ACCEPTED
        assert gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m2.MAV_RESULT_ACCEPTED
        assert gcs.command(m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == m2.MAV_RESULT_ACCEPTED
    else:
        assert gcs.command(m2.MAV_CMD_DO_SET_MODE, 1, 4, 3) == m2.MAV_RESULT_ACCEPTED  # Hold
        assert gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m2.MAV_RESULT_ACCEPTED
        assert gcs.command(m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                           ap.home_geo[2] + 5.0) == m2.MAV_RESULT_ACCEPTED
    took = gcs.wait(lambda g: abs(home_d - f.pos_ned[i, 2] - 5.0) < 0.3, 15.0, what="take-off to 5 m")

    def north() -> None:
        gcs.send(gcs.mav.set_position_target_local_ned_encode(int(ap.t * 1000), gcs.target, 1,
                                                              m2.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 1.0, 0, 0,
                                                              0, 0, 0, 0, 0))

    if autopilot == "px4":
        gcs.run_for(1.3, 0.1, north)
        assert gcs.command(m2.MAV_CMD_DO_SET_MODE, 1, 6, 0) == m2.MAV_RESULT_ACCEPTED
    gcs.run_for(3.0, 0.1, north)
    vn = float(f.vel_ned[i, 0])
    assert abs(vn - 1.0) < 0.15, f"velocity north {vn:.3f} m/s, want 1"
    assert gcs.command(m2.MAV_CMD_NAV_LAND) == m2.MAV_RESULT_ACCEPTED
    landed = gcs.wait(lambda g: not ap.armed, 30.0, what="land and disarm")
    assert abs(f.pos_ned[i, 2] - home_d) < 0.05
    return {"takeoff_s": took, "velocity_north_m_s": vn, "land_s": landed}


def take_off_for_fuzz(gcs: OfflineGCS, autopilot: str) -> None:
    """Put the vehicle in the air in GUIDED (ArduPilot) or OFFBOARD (PX4) hovering, for fuzzing in flight."""
    ap = gcs.srv.autopilots[gcs.i]
    if ap.t < ap.ready_delay_s:
        gcs.wait(lambda g: ap.t >= ap.ready_delay_s, 10.0, what="ready")

    def hover() -> None:
        gcs.send(gcs.mav.set_position_target_local_ned_encode(int(ap.t * 1000), gcs.target, 1,
                                                              m2.MAV_FRAME_LOCAL_NED, 1479, 0, 0, 0, 0, 0, 0,
                                                              0, 0, 0, 0, 0))

    if autopilot == "ardupilot":
        gcs.command(m2.MAV_CMD_DO_SET_MODE, 1, 4)
        gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
        gcs.run_for(4.0)
    else:
        gcs.command(m2.MAV_CMD_DO_SET_MODE, 1, 4, 3)
        gcs.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, ap.home_geo[2] + 5.0)
        gcs.run_for(5.0)
        gcs.run_for(1.3, 0.1, hover)
        gcs.command(m2.MAV_CMD_DO_SET_MODE, 1, 6, 0)


def run_campaign(autopilot: str, n_inputs: int, seed: int = 0, key: bytes | None = None,
                 flying_fraction: float = 0.5, inputs_per_chunk: int = 20,
                 kinds: Sequence[str] | None = None) -> dict[str, Any]:
    """Fuzz one vehicle's byte-level entry point in-process, then check it (see the module docstring).

    The first ``1 - flying_fraction`` of the inputs hit the vehicle on the ground, the rest while it
    hovers in GUIDED / OFFBOARD (taken there by a legitimate ground station); physics advances one
    chunk every ``inputs_per_chunk`` inputs. Afterwards the vehicle is landed and its parameters
    restored over MAVLink, its state checked (:func:`check_vehicle_state`) and a normal flight
    flown (:func:`fly_normal_sequence`). Returns counts and figures; raises AssertionError on a
    failed check. ``crashes`` counts exceptions out of the entry point and handler errors.
    """
    import time

    from scenario.world import default_world
    from sim.autopilot import AUTOPILOTS
    from sim.server import SimServer

    cls, make_params = AUTOPILOTS[autopilot]
    srv = SimServer(default_world(1), autopilot=autopilot, quiet=True, ready_delay_s=1.0, signing_key=key,
                    seed=seed)
    ff = FrameFactory(message_types(cls), seed=[seed, 1], key=key)
    rng = np.random.default_rng([seed, 2])
    if kinds is None:
        kinds = MUTATIONS if key is not None else tuple(k for k in MUTATIONS
                                                         if k not in ("bad_signature", "unsigned", "replay"))
    gcs = OfflineGCS(srv, 0, key=key)
    srv.step_offline(1)
    by_kind = dict.fromkeys(kinds, 0)
    crashes = 0
    accepted = 0
    takeoff_at = int(n_inputs * (1.0 - flying_fraction))
    wall = 0.0
    for k in range(n_inputs):
        if k == takeoff_at and flying_fraction > 0:
            restore(gcs, make_params, 1)
            take_off_for_fuzz(gcs, autopilot)
        kind = kinds[int(rng.integers(len(kinds)))]
        dg = mutate(ff, srv.autopilots[0].sysid, kind)
        by_kind[kind] += 1
        t0 = time.perf_counter()
        try:
            accepted += srv.handle_datagram(0, dg, None)
        except Exception:  # noqa: BLE001 - counted: the entry point must never raise
            crashes += 1
        if k % inputs_per_chunk == 0:
            srv.step_offline(1)
            srv.take_offline(0)
        wall += time.perf_counter() - t0
    crashes += srv.stats["handler_errors"]
    rejected = srv.rejections()
    events = [e for e in srv.events if e["kind"] == "handler_error"]
    srv.stats["handler_errors"] = 0  # counted above; the state check looks for new ones
    restore(gcs, make_params, 1)
    state = check_vehicle_state(srv, 0, make_params, 1, key is not None)
    flight = fly_normal_sequence(gcs, autopilot)
    return {"autopilot": autopilot, "signing": key is not None, "inputs": n_inputs, "by_mutation": by_kind,
            "accepted": accepted, "rejected": rejected, "crashes": crashes, "crash_events": events[:5],
            "inputs_per_s": n_inputs / wall if wall > 0 else math.inf, "state": state, "flight": flight,
            "counters": dict(srv.autopilots[0].counters)}
