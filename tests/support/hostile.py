"""The one generator of hostile MAVLink, shared by both fuzzers (:mod:`support.fuzz_sim`, :mod:`support.fuzz_gcs`).

Everything draws from a seeded :class:`numpy.random.Generator`, so an input is a function of its seed.

* Value pools: :data:`INTERESTING_FLOATS` (NaN, +-inf, +-3.4e38, denormals, ...), :data:`INT_RANGES`
  (the range of every integer struct code) and :func:`interesting_ints` (a code's extremes, 0, +-1, ...).
* Values and messages: :func:`random_value` (one field element of a struct code), :func:`random_args` /
  :func:`random_payload` (every field of any dialect class, in wire order; a ``bias`` hook lets a
  fuzzer aim fields such as ``target_system``), framed by :func:`frame` (MAVLink 2, optionally signed,
  or MAVLink 1) with :mod:`mavio.framing`.
* Mutations, each defined once (:data:`FRAME_MUTATIONS` of one frame, by name): truncation, bit flips,
  a wrong CRC, a huge / short length byte, an unknown message id, a garbage prefix; and
  :func:`random_bytes`, :func:`concatenate` (several inputs in one datagram), :func:`random_key` (for a
  frame signed with the wrong key) and :func:`replay` (an earlier signed frame again). The fuzzers'
  own kinds lists (``support.fuzz_sim.MUTATIONS``, ``support.fuzz_gcs.KINDS``) name these.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m2

from mavio.framing import IFLAG_SIGNED, MARKER_V2, SIGNATURE_LEN, pack_v1, pack_v2, signature_block

# ---------------------------------------------------------------------------------- value pools
INTERESTING_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 4.0, 5.0, 7.0, 100.0, 1e6,
                      21196.0, 65535.0, -2147483648.0, 1e38, -1e38, 3.4e38, -3.4e38, 1e-38, 1e-45, -1e-45)
INT_RANGES = {"b": (-128, 127), "B": (0, 255), "h": (-32768, 32767), "H": (0, 65535),
              "i": (-2**31, 2**31 - 1), "I": (0, 2**32 - 1), "q": (-2**63, 2**63 - 1), "Q": (0, 2**64 - 1)}
FLOAT_EDGE_P = 0.6  # a float field takes a value of the pool this often, else a normal draw of random scale
INT_EDGE_P = 0.3  # an integer field takes one of its code's interesting values this often, else uniform
#: message ids no dialect class has (MAVLink 2's 24-bit space), for unknown_id
UNKNOWN_IDS = (0xFFFFFF, 0x123456, 60000, 12999, 4242)
assert not set(UNKNOWN_IDS) & set(m2.mavlink_map)


def interesting_ints(code: str) -> tuple[int, ...]:
    """The extremes of integer struct ``code`` and their neighbours, 0, 1, 2 and (signed) -1."""
    lo, hi = INT_RANGES[code]
    vals = (lo, lo + 1, -1 if lo < 0 else 0, 0, 1, 2, hi - 1, hi)
    return tuple(dict.fromkeys(vals))


_INTERESTING_INTS = {code: interesting_ints(code) for code in INT_RANGES}


def pick(rng: np.random.Generator, seq: Sequence[Any]) -> Any:
    """One element of ``seq``, uniformly."""
    return seq[int(rng.integers(len(seq)))]


def random_float(rng: np.random.Generator) -> float:
    if rng.random() < FLOAT_EDGE_P:
        return pick(rng, INTERESTING_FLOATS)
    return float(rng.normal(0.0, 10.0 ** rng.integers(0, 6)))


def random_int(rng: np.random.Generator, code: str) -> int:
    if rng.random() < INT_EDGE_P:
        return pick(rng, _INTERESTING_INTS[code])
    lo, hi = INT_RANGES[code]
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if code == "Q" else np.int64))


def random_bytes(rng: np.random.Generator, max_len: int = 299) -> bytes:
    """0 to ``max_len`` random bytes (the "random bytes" input; also a char array's contents)."""
    return bytes(rng.integers(0, 256, size=int(rng.integers(0, max_len + 1)), dtype=np.uint8))


def random_value(rng: np.random.Generator, code: str, count: int = 1) -> Any:
    """One element of a field of struct ``code``: a number, or for ``s`` (char[count]) 0..count bytes,
    for ``c`` one byte."""
    if code == "s":
        return random_bytes(rng, count)
    if code == "c":
        return bytes([int(rng.integers(0, 256))])
    if code in "fd":
        return random_float(rng)
    return random_int(rng, code)


# ---------------------------------------------------------------------------------- messages
def message_class(name: str) -> Any:
    """The dialect class of message ``name`` (e.g. ``"HEARTBEAT"``)."""
    return m2.mavlink_map[getattr(m2, "MAVLINK_MSG_ID_" + name)]


def fields(cls: Any) -> list[tuple[str, str, int]]:
    """(name, struct code, count) per wire-order field of a dialect class; ``s`` fields have count = length."""
    codes = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format)
    return [(name, code, int(count) if count else 1)
            for name, (count, code) in zip(cls.ordered_fieldnames, codes, strict=True)]


#: bias(field name, struct code, count) -> a value for one element of that field, or None for a random one
Bias = Callable[[str, str, int], Any]


def random_args(rng: np.random.Generator, cls: Any, bias: Bias | None = None,
                layout: Sequence[tuple[str, str, int]] | None = None) -> list[Any]:
    """Values for every field of ``cls`` in wire order (what ``cls.unpacker.pack`` takes), each drawn by
    :func:`random_value` unless ``bias`` gives one; integers are clamped to their code's range."""
    args: list[Any] = []
    for name, code, count in layout if layout is not None else fields(cls):
        for _ in range(1 if code in "sc" else count):
            v = bias(name, code, count) if bias is not None else None
            if v is None:
                v = random_value(rng, code, count)
            elif code in INT_RANGES:
                lo, hi = INT_RANGES[code]
                v = min(max(int(v), lo), hi)
            args.append(v)
    return args


def random_payload(rng: np.random.Generator, cls: Any, bias: Bias | None = None) -> bytes:
    """A random message of any dialect class: its payload in wire order (see :func:`random_args`)."""
    return struct.pack(cls.unpacker.format, *random_args(rng, cls, bias))


def frame(cls: Any, payload: bytes, seq: int, src: tuple[int, int], *, mavlink1: bool = False,
          key: bytes | None = None, timestamp: int = 0, link_id: int = 0) -> bytes:
    """``payload`` framed: MAVLink 2 (trailing zeros trimmed), signed with ``key`` at ``timestamp`` when
    a key is given; or MAVLink 1 when asked and the id fits (extension bytes kept, as pymavlink does)."""
    if mavlink1 and cls.id < 256:
        return pack_v1(payload, seq, src[0], src[1], cls.id, cls.crc_extra)
    out = pack_v2(payload, seq, src[0], src[1], cls.id, cls.crc_extra, IFLAG_SIGNED if key is not None else 0)
    if key is not None:
        out += signature_block(out, key, link_id, timestamp)
    return out


def random_key(rng: np.random.Generator) -> bytes:
    """A random 32-byte secret key (a frame signed with it carries a bad signature)."""
    return bytes(rng.integers(0, 256, size=32, dtype=np.uint8))


# ---------------------------------------------------------------------------------- mutations
def _signature_len(f: bytes | bytearray) -> int:
    return SIGNATURE_LEN if len(f) > 2 and f[0] == MARKER_V2 and f[2] & IFLAG_SIGNED else 0


def truncate(rng: np.random.Generator, f: bytearray) -> bytes:
    """The frame cut short (0 to len - 1 bytes kept)."""
    return bytes(f[:int(rng.integers(0, len(f)))])


def bitflip(rng: np.random.Generator, f: bytearray) -> bytes:
    """1 to 8 random bits flipped anywhere in the frame."""
    for _ in range(int(rng.integers(1, 9))):
        k = int(rng.integers(len(f)))
        f[k] ^= 1 << int(rng.integers(8))
    return bytes(f)


def bad_crc(rng: np.random.Generator, f: bytearray) -> bytes:
    """One of the two CRC bytes changed (before the signature block of a signed frame)."""
    k = len(f) - _signature_len(f) - 1 - int(rng.integers(2))
    f[k] ^= int(rng.integers(1, 256))
    return bytes(f)


def huge_length(rng: np.random.Generator, f: bytearray) -> bytes:
    """The length byte set to 255 (more payload announced than the datagram holds)."""
    f[1] = 255
    return bytes(f)


def short_length(rng: np.random.Generator, f: bytearray) -> bytes:
    """The length byte set below the payload's length."""
    f[1] = int(rng.integers(0, max(1, f[1])))
    return bytes(f)


def unknown_id(rng: np.random.Generator, f: bytearray) -> bytes:
    """The message id replaced by one the dialect does not define (MAVLink 1: 255; MAVLink 2: one of
    :data:`UNKNOWN_IDS` or a random 24-bit id above 20000 that is not defined)."""
    if f[0] != MARKER_V2:
        f[5] = 255
        return bytes(f)
    if rng.random() < 0.5:
        mid = pick(rng, UNKNOWN_IDS)
    else:
        mid = int(rng.integers(20000, 2**24))
        while mid in m2.mavlink_map:
            mid = int(rng.integers(20000, 2**24))
    f[7:10] = mid.to_bytes(3, "little")
    return bytes(f)


def garbage_prefix(rng: np.random.Generator, f: bytearray) -> bytes:
    """1 to 39 random bytes before the frame."""
    return bytes(rng.integers(0, 256, size=int(rng.integers(1, 40)), dtype=np.uint8)) + bytes(f)


FRAME_MUTATIONS: dict[str, Callable[[np.random.Generator, bytearray], bytes]] = {
    "truncate": truncate, "bitflip": bitflip, "bad_crc": bad_crc, "huge_length": huge_length,
    "short_length": short_length, "unknown_id": unknown_id, "garbage_prefix": garbage_prefix,
}


def mutate_frame(rng: np.random.Generator, f: bytes, mutation: str) -> bytes:
    """``f`` (one whole frame) after :data:`FRAME_MUTATIONS` ``[mutation]``."""
    if not f:
        return b""
    return FRAME_MUTATIONS[mutation](rng, bytearray(f))


def concatenate(datagrams: Sequence[bytes]) -> bytes:
    """Several inputs in one datagram."""
    return b"".join(datagrams)


def replay(rng: np.random.Generator, history: Sequence[bytes], window: int = 200) -> bytes:
    """One of the last ``window`` frames of ``history`` again (a replayed signed frame)."""
    return history[int(rng.integers(max(0, len(history) - window), len(history)))]
