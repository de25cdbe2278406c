"""Hostile input for the simulator's vehicle ports: frame factory, mutation kinds, an in-process ground station.

Test support code (see :mod:`support`), built on the shared generator :mod:`support.hostile`. Used by
``tests/test_sim_fuzz.py`` (short hypothesis run), ``tests/test_sim_faults.py`` /
``tests/test_sim_signing.py`` (the in-process ground station) and ``benchmarks/fuzz_sim.py`` (long run).
The entry point under test is :meth:`sim.server.SimServer.handle_datagram` (one UDP datagram in),
driven in-process on a server stepped with :meth:`sim.server.SimServer.step_offline`.

* :func:`message_types` - every message the simulated autopilot handles (its ``on_*`` methods),
  plus a few it does not.
* :class:`FrameFactory` - valid MAVLink 2 (and 1) frames of those messages with field values from
  :mod:`support.hostile`'s pools, aimed like a ground station's (mostly addressed to the vehicle,
  edge-case commands, frames, type masks, modes, parameter names), signed when a key is given.
* :func:`mutate` - one datagram of a :data:`MUTATIONS` kind: :mod:`support.hostile`'s truncation, bit
  flips, wrong CRC, huge / short length byte, unknown message id, random bytes, garbage prefix,
  several frames in one datagram; with signing also bad signature, unsigned and replay.
* :class:`OfflineGCS` - a ground station talking to one vehicle of an offline server, and
  :func:`check_vehicle_state` / :func:`fly_normal_sequence`, the "no corrupted state" checks;
  :func:`run_campaign` puts them together.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m2

from mavio.signing import GROUND_STATION_POLICY, SignedMAVLink, signing_timestamp
from scenario.world import default_world
from sim.autopilot import AUTOPILOTS
from sim.server import SimServer
from support import hostile

EXTRA_TYPES = ("HEARTBEAT", "ATTITUDE", "STATUSTEXT", "RADIO_STATUS", "SYSTEM_TIME", "RC_CHANNELS_OVERRIDE")
COMMANDS = (400, 176, 22, 21, 20, 511, 510, 512, 520, 410, 115, 192, 0, 1, 31000, 65535)
PARAM_NAMES = (b"GUID_TIMEOUT", b"MAV_SYSID", b"SYSID_THISMAV", b"MAV_GCS_SYSID", b"ARMING_CHECK", b"WPNAV_SPEED_UP",
               b"COM_OF_LOSS_T", b"MAV_SYS_ID", b"RTL_ALT", b"NOPE", b"", b"\xff\xfe\x00x", b"A" * 16)
FRAMES = (0, 1, 3, 5, 6, 7, 8, 9, 12, 200, 255)
MASKS = (3527, 1479, 0, 0xFFFF, 3576, 0x0DC0, 0x0200, 0x0E38, 2503)
CUSTOM_MODES = (0, 2, 4, 5, 6, 9, 16, 17, 3, 393216, 50593792, 67371008, 100925440)
PROTECTED = ("SETUP_SIGNING",)  # never addressed to the vehicle with a real key (it would lock the fuzzer out)


def message_types(autopilot_cls: type) -> tuple[str, ...]:
    """Names of every message ``autopilot_cls`` handles, plus :data:`EXTRA_TYPES`."""
    handled = sorted(a[3:] for a in dir(autopilot_cls) if a.startswith("on_") and a[3:].isupper())
    return tuple(handled) + tuple(t for t in EXTRA_TYPES if t not in handled)


class FrameFactory:
    """Valid frames with edge-case fields (see the module docstring). Deterministic for a seed."""

    def __init__(self, types: Sequence[str], seed: Any = 0, *, src: tuple[int, int] = (255, 191),
                 key: bytes | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.types = tuple(types)
        self.classes = {t: hostile.message_class(t) for t in self.types}
        self.layout = {t: hostile.fields(c) for t, c in self.classes.items()}
        self.src = src
        self.seq = 0
        self.key = key
        self.timestamp = signing_timestamp() if key is not None else 0  # of the last signed frame
        self.history: list[bytes] = []  # signed frames sent, for replays

    # ------------------------------------------------------------------ values
    def _bias(self, msg_type: str, sysid: int) -> hostile.Bias:
        """Aim fields the way a ground station would (most often): at vehicle ``sysid``, at commands,
        frames, type masks and modes the autopilots know, at parameter names they have."""
        r = self.rng

        def bias(name: str, code: str, count: int) -> Any:
            if code == "s":
                return hostile.pick(r, PARAM_NAMES)[:count] if name == "param_id" else None
            if code in "cfd":
                return None
            if name in ("target_system", "target") and r.random() < 0.85:
                return hostile.pick(r, (sysid, sysid, sysid, 0, 255 if code == "B" else sysid))
            if name == "target_component" and r.random() < 0.85:
                return hostile.pick(r, (1, 0, 1, 190))
            if name == "command" and r.random() < 0.85:
                return hostile.pick(r, COMMANDS)
            if name == "coordinate_frame" and r.random() < 0.85:
                return hostile.pick(r, FRAMES)
            if name == "type_mask" and r.random() < 0.85:
                return hostile.pick(r, MASKS)
            if name == "mission_type" and r.random() < 0.8:
                return hostile.pick(r, (0, 1, 2, 255))
            if name == "custom_mode" and r.random() < 0.8:
                return hostile.pick(r, CUSTOM_MODES)
            if name == "base_mode" and r.random() < 0.8:
                return hostile.pick(r, (1, 0, 217, 255))
            if name in ("x", "y", "z", "r") and msg_type == "MANUAL_CONTROL" and r.random() < 0.5:
                return hostile.pick(r, (0, 500, 1000, -1000, -1, 32767, -32768))
            return None

        return bias

    # ------------------------------------------------------------------ frames
    def message(self, sysid: int, msg_type: str | None = None) -> tuple[str, bytes]:
        """(type, payload bytes in wire order) of one message with edge-case fields for vehicle ``sysid``."""
        t = msg_type or hostile.pick(self.rng, self.types)
        cls = self.classes[t]
        args = hostile.random_args(self.rng, cls, self._bias(t, sysid), self.layout[t])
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
        return t, cls.unpacker.pack(*args)

    def frame(self, t: str, payload: bytes, *, mavlink1: bool = False, sign: bool | None = None,
              key: bytes | None = None) -> bytes:
        """Frame a payload (MAVLink 2, trailing zeros trimmed; or MAVLink 1), CRC and optional signature."""
        seq = self.seq
        self.seq = (self.seq + 1) % 256
        sign = (self.key is not None) if sign is None else sign
        if not sign or (mavlink1 and self.classes[t].id < 256):
            return hostile.frame(self.classes[t], payload, seq, self.src, mavlink1=mavlink1)
        k = key if key is not None else self.key
        assert k is not None
        self.timestamp += 1
        out = hostile.frame(self.classes[t], payload, seq, self.src, key=k, timestamp=self.timestamp)
        self.history.append(out)
        return out

    def valid(self, sysid: int, msg_type: str | None = None) -> bytes:
        t, payload = self.message(sysid, msg_type)
        return self.frame(t, payload)


#: the kinds of :func:`mutate`; the first 11 need no signing (tests slice ``MUTATIONS[:11]``)
MUTATIONS = ("valid", "mavlink1", "truncate", "bitflip", "bad_crc", "huge_length", "short_length", "unknown_id",
             "random_bytes", "garbage_prefix", "multi", "bad_signature", "unsigned", "replay")


def mutate(ff: FrameFactory, sysid: int, kind: str) -> bytes:
    """One hostile datagram of mutation ``kind`` (one of :data:`MUTATIONS`): a frame of ``ff`` for
    vehicle ``sysid`` changed by :mod:`support.hostile` (its :data:`~support.hostile.FRAME_MUTATIONS`
    by the same names); ``multi`` is 2 to 5 datagrams of the first six kinds in one."""
    r = ff.rng
    if kind == "random_bytes":
        return hostile.random_bytes(r)
    if kind == "multi":
        n = int(r.integers(2, 6))
        return hostile.concatenate([mutate(ff, sysid, MUTATIONS[int(r.integers(0, 6))]) for _ in range(n)])
    if kind == "replay" and ff.history:
        return hostile.replay(r, ff.history)
    t, payload = ff.message(sysid)
    if kind == "mavlink1":
        return ff.frame(t, payload, mavlink1=True)
    if kind == "unsigned":
        return ff.frame(t, payload, sign=False)
    if kind == "bad_signature":
        return ff.frame(t, payload, sign=True, key=hostile.random_key(r))
    f = ff.frame(t, payload)
    if kind == "valid" or kind == "replay":
        return f
    if kind not in hostile.FRAME_MUTATIONS:
        raise ValueError(f"unknown mutation {kind!r}")
    return hostile.mutate_frame(r, f, kind)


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
        # Hold on offboard loss, as the ground station sets it (PX4's default 0 flies home without RC);
        # PX4 carries an INT32 bytewise in the float
        gcs.param_set("COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 5))[0], m2.MAV_PARAM_TYPE_INT32)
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
