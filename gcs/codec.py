"""A fast MAVLink 2 codec for whole datagrams, producing and taking pymavlink's own message objects.

pymavlink's parser walks a byte buffer through several copies and method calls per frame (6.5 to
10 us a message on this machine); at 200 vehicles x 50 Hz x 2 messages that alone is a quarter of a
core. A UDP datagram always holds whole frames, so it can be cut up directly: header fields by index,
the CRC with pymavlink's own CRC backend (``fastcrc``; :mod:`mavio.framing`), the payload with the message class's
``struct`` unpacker, and the message object filled in one dict assignment (1.2 to 1.8 us a message as
value tuples, 2.7 to 4.7 us as objects; see ``formation/benchmarks/bench_gcs_io.py``).

The fast path takes only what it decodes exactly as pymavlink would: unsigned MAVLink 2 frames of
message types without array or string fields (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, COMMAND_ACK,
...). A whole frame of another type (STATUSTEXT, PARAM_VALUE, an unknown id) is handed to the link's
pymavlink codec on its own; anything that is not a well-formed frame of ours (MAVLink 1, a signed
frame, a bad CRC, garbage) goes to pymavlink from that byte on, so its behaviour (BAD_DATA, signing
checks, MAVLink_unknown) is pymavlink's. A frame cut off by the end of the datagram is counted as
BAD_DATA and never glued to the next datagram.
"""

from __future__ import annotations

import operator
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavio.framing import HEADER_LEN_V2, MARKER_V2, mcrf4xx, pack_v2


def _same(values: tuple) -> tuple:
    return values


class _Spec:
    """What the fast path needs of one message class, with its decoder compiled from the class's field
    lists (a dict display per class is about 3x faster than filling the object field by field)."""

    __slots__ = ("cls", "msgid", "name", "unpacker", "size", "extra", "ordered", "build", "field_order")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msgid = cls.id
        self.name = cls.msgname
        self.unpacker = cls.unpacker
        self.size = cls.unpacker.size
        self.extra = bytes((cls.crc_extra,))
        ordered = operator.attrgetter(*cls.ordered_fieldnames)
        self.ordered = ordered if len(cls.ordered_fieldnames) > 1 else (lambda msg: (ordered(msg),))
        # wire order -> field order (pymavlink: the value of fieldnames[i] is t[orders[i]]); a message of
        # one field has the identity order, so itemgetter always gets two or more indices here
        orders = list(cls.orders)
        self.field_order = _same if orders == list(range(len(orders))) else operator.itemgetter(*orders)
        names = ", ".join(f"f{i}" for i in range(len(cls.fieldnames)))
        fields = "".join(f"{name!r}: f{i}, " for i, name in enumerate(cls.fieldnames))
        src = (f"def build(values, header, frame, payload, crc):  # values in field order\n"
               f"    {names}, = values\n"
               f"    m = new(cls)\n"
               f"    m.__dict__ = {{{fields}'_header': header, '_payload': payload, '_msgbuf': frame, '_crc': crc, "
               f"'_fieldnames': fieldnames, '_type': name, '_signed': False, '_link_id': None, '_instances': None, "
               f"'_instance_field': instance_field, '_instance_offset': instance_offset}}\n"
               f"    return m\n")
        scope = {"new": object.__new__, "cls": cls, "fieldnames": cls.fieldnames, "name": cls.msgname,
                 "instance_field": cls.instance_field, "instance_offset": cls.instance_offset}
        exec(src, scope)  # noqa: S102 - generated from pymavlink's own class attributes, as pymavlink is
        self.build = scope["build"]


def _fast_specs() -> dict[int, _Spec]:
    out = {}
    for msgid, cls in mavlink2.mavlink_map.items():
        if not cls.orders or any(cls.array_lengths) or any(t == "char" for t in cls.fieldtypes):
            continue  # arrays and strings: pymavlink turns them into lists / stripped bytes
        out[msgid] = _Spec(cls)
    return out


FAST: dict[int, _Spec] = _fast_specs()

_Header = mavlink2.MAVLink_header


def decode_datagram(mav: Any, data: bytes, field_ids: frozenset[int] = frozenset()) -> list[Any]:
    """Every message in one datagram, in order, as pymavlink ``mav`` would return them (BAD_DATA
    included). ``mav`` must be a robust-parsing codec without signing; it keeps no state between
    datagrams (a frame cut off at the end is BAD_DATA).

    A frame whose id is in ``field_ids`` comes as a tuple ``(msgid, src_system, src_component, seq,
    values, frame)``, its values in field order, instead of an object (none is built): :func:`to_message`
    gives the object, if one is wanted after all."""
    out: list[Any] = []
    k = 0
    n = len(data)
    while k < n:
        if data[k] != MARKER_V2 or k + HEADER_LEN_V2 + 2 > n or data[k + 2] != 0:
            break  # MAVLink 1, signed, garbage or a short tail: pymavlink from here on
        plen = data[k + 1]
        end = k + HEADER_LEN_V2 + plen
        if end + 2 > n:
            break
        msgid = data[k + 7] | data[k + 8] << 8 | data[k + 9] << 16
        spec = FAST.get(msgid)
        if spec is None:
            out.extend(mav.parse_buffer(data[k:end + 2]) or ())  # a whole frame: nothing is left behind
            k = end + 2
            continue
        if mcrf4xx(spec.extra, mcrf4xx(data[k + 1:end], 0xFFFF)) != data[end] | data[end + 1] << 8:
            break  # pymavlink reports the CRC error and resynchronises exactly as it always does
        payload = data[k + HEADER_LEN_V2:end]
        if plen != spec.size:  # MAVLink 2 trims trailing zeros; newer senders may add extensions we do not know
            payload = payload + bytes(spec.size - plen) if plen < spec.size else payload[:spec.size]
        item = (msgid, data[k + 5], data[k + 6], data[k + 4], spec.field_order(spec.unpacker.unpack(payload)),
                data[k:end + 2])
        out.append(item if msgid in field_ids else to_message(item))
        mav.total_packets_received += 1
        mav.total_bytes_received += end + 2 - k
        k = end + 2
    if k < n:
        out.extend(mav.parse_buffer(data[k:]) or ())
        if mav.buf_len() > 0:  # a frame cut off by the end of the datagram
            out.append(mavlink2.MAVLink_bad_data(bytearray(mav.buf[mav.buf_index:]), "truncated by the datagram end"))
            mav.total_receive_errors += 1
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    return out


def to_message(item: tuple) -> Any:
    """The pymavlink message object of a :func:`decode_datagram` tuple."""
    msgid, src, comp, seq, values, frame = item
    plen = frame[1]
    header = _Header(msgid, 0, 0, plen, seq, src, comp)
    return FAST[msgid].build(values, header, bytearray(frame), frame[HEADER_LEN_V2:HEADER_LEN_V2 + plen],
                             frame[-2] | frame[-1] << 8)


def encode(mav: Any, msg: Any) -> bytes | None:
    """``msg`` packed as ``msg.pack(mav)`` would (unsigned MAVLink 2, trailing zeros trimmed), or None
    when the fast path does not apply (signing, arrays or strings): then use ``msg.pack(mav)``."""
    spec = FAST.get(msg.get_msgId())  # not msg.id: RAW_IMU and others have a field of that name
    if spec is None or mav.signing.sign_outgoing or type(msg) is not spec.cls:
        return None
    payload = spec.unpacker.pack(*spec.ordered(msg))
    return frame(mav, spec, payload)


def frame(mav: Any, spec: _Spec, payload: bytes) -> bytes:
    """Header + payload (trailing zeros trimmed, as MAVLink 2 does) + CRC (:func:`mavio.framing.pack_v2`),
    with ``mav``'s sequence number and ids (the caller advances ``mav.seq``)."""
    return pack_v2(payload, mav.seq, mav.srcSystem, mav.srcComponent, spec.msgid, spec.extra[0])


def pack_payload(mav: Any, msgid: int, payload: bytes) -> bytes:
    """A frame for a payload already packed in wire order (``cls.unpacker``), as ``msg.pack(mav)`` of the
    same message would be; signed links take pymavlink's path. The caller advances ``mav.seq``."""
    spec = FAST[msgid]
    if not mav.signing.sign_outgoing:
        return frame(mav, spec, payload)
    msg = spec.cls(*spec.field_order(spec.unpacker.unpack(payload)))
    return bytes(msg.pack(mav))
