"""What we touch inside pymavlink beyond its public API, checked on the installed release.

``pyproject.toml`` pins pymavlink to the series these pass on. A release that renames or adds a private
attribute of a message object, changes a message class's layout attributes, or renames a field of
``MAVLinkSigning`` fails here, loudly and by name, instead of corrupting messages at run time:

- ``gcs.codec`` builds message objects by writing their ``__dict__`` directly (the fast decode);
- ``gcs.codec``, ``gcs.telemetry``, ``gcs.adapters`` read ``unpacker``, ``crc_extra``, ``orders``,
  ``ordered_fieldnames``, ``fieldtypes``, ``array_lengths``, ``msgname`` and ``mavlink_map``;
- ``mavio.signing`` sets ``MAVLinkSigning`` fields and installs ``allow_unsigned_callback``.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m2

from gcs.codec import FAST, decode_datagram
from gcs.links import new_codec

CLASS_ATTRS = ("unpacker", "crc_extra", "orders", "ordered_fieldnames", "fieldtypes", "array_lengths", "msgname",
               "fieldnames", "id")
SIGNING_FIELDS = ("secret_key", "timestamp", "link_id", "sign_outgoing", "allow_unsigned_callback",
                  "stream_timestamps", "badsig_count", "goodsig_count", "unsigned_count", "reject_count")


def test_message_classes_keep_the_layout_attributes_we_read() -> None:
    for msgid, spec in FAST.items():
        missing = [a for a in CLASS_ATTRS if not hasattr(spec.cls, a)]
        assert not missing, f"pymavlink {spec.cls.__name__} lost {missing}"
        assert m2.mavlink_map[msgid] is spec.cls
        assert spec.cls.unpacker.size == sum(
            {"float": 4, "double": 8, "int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4,
             "uint32_t": 4, "int64_t": 8, "uint64_t": 8, "char": 1, "uint8_t_mavlink_version": 1}[t]
            * max(1, n) for t, n in zip(spec.cls.fieldtypes, spec.cls.array_lengths, strict=True))


def test_a_fast_decoded_message_has_exactly_pymavlinks_attributes() -> None:
    """Same attribute names and values as pymavlink's own decode, for every fast type: a new private
    attribute in a pymavlink release would be missing from ours and fail here."""
    rng = np.random.default_rng(3)
    tx = m2.MAVLink(None, 7, 1)
    for _, spec in sorted(FAST.items()):
        cls = spec.cls
        values = []
        for t, n in zip(cls.fieldtypes, cls.array_lengths, strict=True):
            v = float(rng.uniform(-100, 100)) if t in ("float", "double") else int(rng.integers(0, 100))
            values.append([v] * n if n else v)
        frame = cls(*values).pack(tx)
        ours = decode_datagram(new_codec(255), frame)[0]
        ref = new_codec(255).parse_buffer(frame)[0]
        assert sorted(vars(ours)) == sorted(vars(ref)), f"{cls.msgname}: pymavlink's message attributes changed"
        for k in vars(ref):
            a, b = getattr(ours, k), getattr(ref, k)
            if k == "_header":
                assert vars(a) == vars(b), cls.msgname
            elif k == "_payload":  # pymavlink's decode keeps the 4 header bytes before it (compid, msgid)
                assert bytes(b)[4:] == bytes(a), (cls.msgname, "pymavlink's received _payload changed")
            else:
                assert a == b or (isinstance(a, float) and np.isnan(a) and np.isnan(b)), (cls.msgname, k)


def test_signing_state_keeps_the_fields_we_set() -> None:
    sg = m2.MAVLink(None, 1, 1).signing
    missing = [f for f in SIGNING_FIELDS if not hasattr(sg, f)]
    assert not missing, f"pymavlink MAVLinkSigning lost {missing}"
    assert isinstance(sg.stream_timestamps, dict)
