"""The live terminal status line of ``formation gcs``.

The run directory of ``formation gcs --run-dir DIR`` (its files, columns and writer) is :mod:`rundir`.
May import: the standard library.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class StatusLine:
    """Live status on stderr: rewritten in place on a terminal, one line every few seconds otherwise."""

    def __init__(self, stream: TextIO | None = None, period_s: float | None = None) -> None:
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.period_s = period_s if period_s is not None else (0.25 if self.tty else 5.0)
        self._last = 0.0

    def show(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.period_s:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r\x1b[K" + text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def end(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
