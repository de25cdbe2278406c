"""MAVLink 2 signing for the simulated vehicles: key files and a stricter signature check.

Key file (``formation sim --key FILE``): exactly 32 raw bytes, or 64 hexadecimal digits (surrounding
whitespace allowed). :func:`load_key` never puts key material into an error message.

:class:`SimMAVLink` is pymavlink's MAVLink codec with one change to incoming signature checks:
pymavlink records a packet's timestamp for its stream *before* it checks the signature, so a single
forged (or bit-flipped) packet with a far-future timestamp would make every later genuine packet
of that stream look like a replay. Here the signature is checked first and only a correctly signed
packet moves the stream's timestamp, as ArduPilot's ``mavlink_signature_check`` does. Replay rule
(as the MAVLink spec): a packet whose timestamp is not above the last accepted one of its stream
(link id, system, component) is refused; a new stream is accepted only if its timestamp is at most
one minute behind the vehicle's own signing clock. Each refusal is classified in
``reject_reasons``: ``unsigned``, ``bad_signature``, ``replay``.
"""

from __future__ import annotations

import hashlib
import os
import stat
import string
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

KEY_LEN = 32
SIGNING_EPOCH_UNIX_S = 1420070400.0  # 2015-01-01 00:00:00 UTC
NEW_STREAM_WINDOW_10US = 6_000_000  # one minute in signing units


class KeyFileError(ValueError):
    """A signing key file that cannot be used (the message never contains key material)."""


def load_key(path: str | Path) -> bytes:
    """Read a 32-byte signing key: raw bytes or 64 hex digits."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise KeyFileError(f"cannot read key file {p}: {exc.strerror or exc}") from None
    if len(data) == KEY_LEN:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_LEN and all(chr(b) in string.hexdigits for b in text):
        return bytes.fromhex(text.decode("ascii"))
    raise KeyFileError(f"key file {p}: expected {KEY_LEN} raw bytes or {2 * KEY_LEN} hex digits "
                       f"({len(data)} bytes found)")


def fingerprint(key: bytes) -> str:
    """16 hex digits naming a key without revealing it (the formula ``formation keygen`` prints)."""
    return hashlib.sha256(b"formation-signing-key-fingerprint\x00" + bytes(key)).hexdigest()[:16]


def key_file_warning(path: str | Path) -> str | None:
    """A warning when the key file is readable by group or others (None: permissions are safe)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        return f"key file {path} is accessible by group/others (mode {stat.S_IMODE(mode):o}); use chmod 600"
    return None


def now_10us() -> int:
    """The signing clock: 10 microsecond units since 2015-01-01 (wall time)."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 1e5)


def _allow_radio_status(mav: Any, msg_id: int) -> bool:
    if msg_id == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS:
        mav.last_reject = None
        return True
    if mav.last_reject is None:  # not already refused by check_signature
        mav.last_reject = "unsigned"
    return False


class SimMAVLink(mavlink2.MAVLink):
    """pymavlink's codec with the signature check described in the module docstring."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.last_reject: str | None = None
        self.reject_reasons = {"unsigned": 0, "bad_signature": 0, "replay": 0}

    def enable_signing(self, key: bytes) -> None:
        """Sign everything sent, accept only correctly signed packets (and unsigned RADIO_STATUS)."""
        if len(key) != KEY_LEN:
            raise KeyFileError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
        sg = self.signing
        sg.secret_key = bytes(key)
        sg.sign_outgoing = True
        sg.timestamp = max(sg.timestamp, now_10us())
        sg.allow_unsigned_callback = _allow_radio_status

    def disable_signing(self) -> None:
        sg = self.signing
        sg.secret_key = None
        sg.sign_outgoing = False
        sg.allow_unsigned_callback = None

    @property
    def signing_enabled(self) -> bool:
        return self.signing.secret_key is not None

    def tick_signing_clock(self, ts_10us: int) -> None:
        """Keep the outgoing timestamp at least the wall clock (called once per physics chunk)."""
        sg = self.signing
        if sg.secret_key is not None and ts_10us > sg.timestamp:
            sg.timestamp = ts_10us

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        sg = self.signing
        assert sg.secret_key is not None
        h = hashlib.sha256()
        h.update(sg.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            self.last_reject = "bad_signature"
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = sg.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                self.last_reject = "replay"
                return False
        elif timestamp + NEW_STREAM_WINDOW_10US < sg.timestamp:
            self.last_reject = "replay"
            return False
        sg.stream_timestamps[stream] = timestamp
        sg.timestamp = max(sg.timestamp, timestamp)
        return True

    def take_reject(self) -> str:
        """Why the last packet was refused by signing (resets it); counts it in ``reject_reasons``."""
        why = self.last_reject or "bad_signature"
        self.last_reject = None
        self.reject_reasons[why] += 1
        return why
