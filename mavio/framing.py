"""MAVLink frame layout: header, CRC and signature block (MAVLink 1 and 2 serialization spec).

https://mavlink.io/en/guide/serialization.html and .../message_signing.html. A MAVLink 2 frame::

    0xFD len incompat compat seq sysid compid msgid(3, little-endian) payload(len) crc(2) [signature(13)]

``payload`` has its trailing zero bytes trimmed (at least one byte stays); ``crc`` is CRC-16/MCRF4XX
(X.25) over everything after the marker, then the message's CRC_EXTRA byte. When ``incompat`` has bit
0 (``IFLAG_SIGNED``) the signature block follows: ``link_id`` (1), ``timestamp`` (6, little-endian, 10 us
units since 2015-01-01, :mod:`mavio.signing`) and ``signature`` = the first 6 bytes of
SHA-256(secret_key + the frame up to and including the timestamp). A MAVLink 1 frame is
``0xFE len seq sysid compid msgid payload crc`` (no trimming, no signing).

The CRC is pymavlink's own backend (``fastcrc`` when installed, else pymavlink's pure-Python loop).
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as _mavlink2

MARKER_V1 = 0xFE
MARKER_V2 = 0xFD
HEADER_LEN_V1 = 6
HEADER_LEN_V2 = 10
CHECKSUM_LEN = 2
SIGNATURE_LEN = 13  # link id, 6-byte timestamp, 6-byte signature
IFLAG_SIGNED = 0x01
HEADER_V1 = struct.Struct("<BBBBBB")
HEADER_V2 = struct.Struct("<BBBBBBBHB")  # msgid as 16 low bits + 8 high bits


def _mcrf4xx_slow(data: bytes, crc: int) -> int:
    x = _mavlink2.x25crc()
    x.crc = crc
    x.accumulate(bytes(data))
    return x.crc


# mcrf4xx(data, crc) -> crc: CRC-16/MCRF4XX continued over data
mcrf4xx: Callable[[bytes, int], int] = _mavlink2.mcrf4xx if _mavlink2.mcrf4xx is not None else _mcrf4xx_slow


def frame_crc(after_marker: bytes, crc_extra: int) -> int:
    """The checksum of a frame: X.25 over the bytes after the marker (header + payload), then CRC_EXTRA."""
    return mcrf4xx(bytes((crc_extra,)), mcrf4xx(after_marker, 0xFFFF))


def trim_payload(payload: bytes) -> bytes:
    """MAVLink 2 payload truncation: trailing zero bytes removed, at least one byte kept."""
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    return payload[:n]


def pack_v2(payload: bytes, seq: int, src_system: int, src_component: int, msgid: int, crc_extra: int,
            incompat_flags: int = 0) -> bytes:
    """Header + trimmed payload + CRC of a MAVLink 2 frame (no signature block: :func:`signature_block`)."""
    body = trim_payload(payload)
    head = HEADER_V2.pack(MARKER_V2, len(body), incompat_flags, 0, seq, src_system, src_component,
                          msgid & 0xFFFF, msgid >> 16)
    crc = frame_crc(head[1:] + body, crc_extra)
    return head + body + bytes((crc & 0xFF, crc >> 8))


def pack_v1(payload: bytes, seq: int, src_system: int, src_component: int, msgid: int, crc_extra: int) -> bytes:
    """A MAVLink 1 frame (message ids below 256 only)."""
    body = HEADER_V1.pack(MARKER_V1, len(payload), seq, src_system, src_component, msgid) + payload
    crc = frame_crc(body[1:], crc_extra)
    return body + bytes((crc & 0xFF, crc >> 8))


def frame_length_v2(payload_len: int, incompat_flags: int) -> int:
    """Bytes of a whole MAVLink 2 frame with this header."""
    return HEADER_LEN_V2 + payload_len + CHECKSUM_LEN + (SIGNATURE_LEN if incompat_flags & IFLAG_SIGNED else 0)


def signature(key: bytes, signed_part: bytes | bytearray) -> bytes:
    """The 6-byte signature over a frame up to and including its timestamp (``msgbuf[:-6]``)."""
    return hashlib.sha256(bytes(key) + bytes(signed_part)).digest()[:6]


def signature_block(frame: bytes, key: bytes, link_id: int, timestamp_10us: int) -> bytes:
    """The 13 bytes that sign ``frame`` (a MAVLink 2 frame with ``IFLAG_SIGNED`` set, CRC included)."""
    head = bytes((link_id & 0xFF,)) + (timestamp_10us & 0xFFFFFFFFFFFF).to_bytes(6, "little")
    return head + signature(key, bytes(frame) + head)


def signature_timestamp(msgbuf: bytes | bytearray) -> int:
    """The timestamp (10 us units since 2015) of a signed frame."""
    return int.from_bytes(msgbuf[-12:-6], "little")


def signature_link_id(msgbuf: bytes | bytearray) -> int:
    """The link id of a signed frame."""
    return msgbuf[-13]
