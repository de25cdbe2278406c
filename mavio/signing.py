"""MAVLink 2 message signing: the signing clock, one signature check and the unsigned-message policy.

Spec: https://mavlink.io/en/guide/message_signing.html. Timestamps count 10 microsecond units since
2015-01-01 00:00:00 UTC (:data:`SIGNING_EPOCH_UNIX_S`); a signature is the first 6 bytes of
SHA-256(secret_key + frame up to the timestamp) (:mod:`mavio.framing`).

:func:`check_signature` - the one check both the simulator and the ground station use. pymavlink's
own check records a packet's timestamp for its stream *before* it checks the signature, so one forged
or bit-flipped packet with a far-future timestamp would make every later genuine packet of that stream
look like a replay (a one-packet denial of service). Here the signature is checked first and only a
correctly signed packet moves the stream's timestamp (as ArduPilot's ``mavlink_signature_check``).
Replay rule (the spec's): a packet whose timestamp is not above the last accepted one of its stream
(link id, system, component) is refused; a new stream only if its timestamp is at most one minute
behind our own signing clock.

:class:`SigningPolicy` - which packets are accepted *without* a valid signature, decided here once:

- A vehicle (:data:`VEHICLE_POLICY`) accepts RADIO_STATUS unsigned, or wrongly signed, and nothing
  else, as ArduPilot does (``GCS_Signing.cpp``: ``accept_unsigned_callback`` lets RADIO_STATUS through
  "unsigned (or incorrectly signed)", because a telemetry radio injects it and cannot sign; ArduPilot's
  list also has the old RADIO (166), which the simulated vehicle never received and still refuses; and
  it trusts USB channel 0 entirely, which a UDP simulator does not have).
- The ground station (:data:`GROUND_STATION_POLICY`) accepts nothing unsigned: it reads no radio
  status, and every message it acts on must come from a key holder.
- ``formation joystick`` (:data:`ACCEPT_UNSIGNED_POLICY`) signs what it sends but accepts anything:
  the replies (``mission_t``) only pace its script.

:class:`SignedMAVLink` - pymavlink's codec with that check and a policy; every refusal is counted by
reason in ``reject_reasons``: ``unsigned``, ``bad_signature``, ``replay``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavio.errors import KeyFileError
from mavio.framing import signature, signature_link_id, signature_timestamp
from mavio.keys import KEY_LEN

SIGNING_EPOCH_UNIX_S = 1420070400.0  # 2015-01-01 00:00:00 UTC
NEW_STREAM_WINDOW_10US = 6_000_000  # one minute in signing units
REJECT_REASONS = ("unsigned", "bad_signature", "replay")


def signing_timestamp(wall_s: float | None = None) -> int:
    """The signing clock at ``wall_s`` (default: now): 10 us units since 2015-01-01 (0 before then)."""
    now = time.time() if wall_s is None else wall_s
    return int(max(now - SIGNING_EPOCH_UNIX_S, 0.0) * 100_000)


@dataclass(frozen=True)
class SigningPolicy:
    """What is accepted without a valid signature (see the module docstring): the message ids in
    ``unsigned_ids``, or everything when ``accept_all_unsigned``. Like ArduPilot's and pymavlink's
    callback, it is asked for unsigned packets and for packets whose signature failed."""

    unsigned_ids: frozenset[int] = frozenset()
    accept_all_unsigned: bool = False

    def accepts_unsigned(self, msg_id: int) -> bool:
        return self.accept_all_unsigned or msg_id in self.unsigned_ids


VEHICLE_POLICY = SigningPolicy(unsigned_ids=frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS}))
GROUND_STATION_POLICY = SigningPolicy()
ACCEPT_UNSIGNED_POLICY = SigningPolicy(accept_all_unsigned=True)


def check_signature(signing: Any, msgbuf: bytes | bytearray, src_system: int, src_component: int) -> str | None:
    """Check a signed frame against ``signing`` (pymavlink's ``MAVLinkSigning``: ``secret_key``,
    ``timestamp``, ``stream_timestamps``). None: correctly signed and fresh (then, only then, the
    stream's timestamp and our clock move up to it); else why not: ``bad_signature`` or ``replay``."""
    assert signing.secret_key is not None
    if signature(signing.secret_key, msgbuf[:-6]) != bytes(msgbuf[-6:]):
        return "bad_signature"
    timestamp = signature_timestamp(msgbuf)
    stream = (signature_link_id(msgbuf), src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:
            return "replay"
    elif timestamp + NEW_STREAM_WINDOW_10US < signing.timestamp:
        return "replay"
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return None


class SignedMAVLink(mavlink2.MAVLink):
    """pymavlink's codec with :func:`check_signature` and a :class:`SigningPolicy` (class attribute
    ``policy``, or the ``policy`` argument). Signing is off until :meth:`enable_signing`."""

    policy: SigningPolicy = GROUND_STATION_POLICY

    def __init__(self, *args: Any, policy: SigningPolicy | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if policy is not None:
            self.policy = policy
        self.reject_reasons = dict.fromkeys(REJECT_REASONS, 0)
        self._signed_reject: str | None = None

    def enable_signing(self, key: bytes, link_id: int = 0) -> None:
        """Sign everything sent (``link_id`` tells this link's stream apart; the timestamp starts at
        the wall clock and only grows) and accept only what :func:`check_signature` and the policy let
        through; anything else becomes BAD_DATA ("Invalid signature"), counted in ``reject_reasons``."""
        if len(key) != KEY_LEN:
            raise KeyFileError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
        sg = self.signing
        sg.secret_key = bytes(key)
        sg.sign_outgoing = True
        sg.link_id = link_id & 0xFF
        sg.timestamp = max(sg.timestamp, signing_timestamp())
        sg.allow_unsigned_callback = self._unsigned

    def disable_signing(self) -> None:
        sg = self.signing
        sg.secret_key = None
        sg.sign_outgoing = False
        sg.allow_unsigned_callback = None

    @property
    def signing_enabled(self) -> bool:
        return self.signing.secret_key is not None

    def tick_signing_clock(self, ts_10us: int) -> None:
        """Keep the outgoing timestamp at least ``ts_10us`` (e.g. the wall clock)."""
        sg = self.signing
        if sg.secret_key is not None and ts_10us > sg.timestamp:
            sg.timestamp = ts_10us

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        self._signed_reject = check_signature(self.signing, msgbuf, srcSystem, srcComponent)
        return self._signed_reject is None

    def _unsigned(self, _mav: Any, msg_id: int) -> bool:
        """pymavlink's ``allow_unsigned_callback``: asked for every unsigned or wrongly signed packet."""
        why = self._signed_reject or "unsigned"
        self._signed_reject = None
        if self.policy.accepts_unsigned(msg_id):
            return True
        self.reject_reasons[why] += 1
        return False
