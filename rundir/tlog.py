"""Telemetry log in pymavlink's tlog format: per message an 8-byte big-endian microsecond wall-clock
timestamp followed by the raw MAVLink bytes. ``mavutil.mavlink_connection("x.tlog")`` and
MAVExplorer read it.

The ground station's ``telemetry.tlog`` (:data:`rundir.schema.TELEMETRY_TLOG`).
May import: the standard library.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends every message in and out; flushed at most every ``flush_every_s`` (and on close)."""

    def __init__(self, path: str | Path, flush_every_s: float = 1.0) -> None:
        self.path = Path(path)
        self._f: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._flush_every_s = flush_every_s
        self._last_flush = time.monotonic()
        self.messages = 0

    def write(self, buf: bytes, t_wall_s: float | None = None) -> None:
        if self._f is None:
            return
        t = time.time() if t_wall_s is None else t_wall_s
        self._f.write(_STAMP.pack(int(t * 1e6)) + buf)
        self.messages += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_every_s:
            self._f.flush()
            self._last_flush = now

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
