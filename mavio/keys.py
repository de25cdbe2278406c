"""MAVLink 2 signing key files, their permissions and fingerprints (one reader for every command).

Key file (``formation sim/gcs/joystick --key FILE``, written by ``formation keygen``): exactly 32 raw
bytes, or 64 hexadecimal digits (surrounding whitespace allowed). The secret key of the MAVLink 2
signing spec is 32 bytes (https://mavlink.io/en/guide/message_signing.html). No error message ever
contains key material.
"""

from __future__ import annotations

import hashlib
import os
import stat
import string
from pathlib import Path

from mavio.errors import KeyFileError

KEY_LEN = 32


def load_key(path: str | Path) -> bytes:
    """Read a 32-byte signing key: raw bytes or 64 hex digits. Raises :class:`KeyFileError`."""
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
    raise KeyFileError(f"key file {p}: must hold exactly {KEY_LEN} bytes (expected {KEY_LEN} raw bytes or "
                       f"{2 * KEY_LEN} hex digits; {len(data)} bytes found)")


def key_file_warning(path: str | Path) -> str | None:
    """A warning when the key file is accessible by group or others (None: permissions are safe, or
    the file cannot be examined)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        return f"key file {path} is accessible by group/others (mode {stat.S_IMODE(mode):o}); use chmod 600"
    return None


def fingerprint(key: bytes) -> str:
    """16 hex digits naming a key without revealing it: the first 8 bytes of
    SHA-256(``b"formation-signing-key-fingerprint\\0"`` + key) (what ``formation keygen`` prints)."""
    return hashlib.sha256(b"formation-signing-key-fingerprint\x00" + bytes(key)).hexdigest()[:16]
