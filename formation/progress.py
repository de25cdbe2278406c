"""A small terminal progress bar without dependencies.

On a terminal it redraws one line in place (carriage return), at most ``max_rate_hz`` times a
second so that a fast loop does not spend its time printing. When the stream is not a terminal
(a log file, CI, a pipe) carriage returns would pile up into one unreadable line, so it prints a
plain line each time another ~10 % is done instead.

    bar = Progress(120.0, "simulate")
    for t in ...:
        bar.update(t, wp=2, ratio=0.41)
    bar.close()
"""

from __future__ import annotations

import math
import shutil
import sys
import time
from collections.abc import Callable
from typing import IO, Any

_BAR_WIDTH = 28


def _format_field(value: Any) -> str:
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    if not math.isfinite(value):
        return str(value)
    return f"{value:.4g}"


def _format_seconds(s: float) -> str:
    s = max(0.0, s)
    if s < 60:
        return f"{s:.0f}s"
    m, s = divmod(int(round(s)), 60)
    if m < 60:
        return f"{m}m{s:02d}s"
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m"


class Progress:
    """Progress of ``value`` towards ``total`` (any unit: simulated seconds, steps, bytes)."""

    def __init__(self, total: float, label: str, stream: IO[str] | None = None, *,
                 max_rate_hz: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.total = float(total)
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.min_interval_s = 1.0 / max_rate_hz if max_rate_hz > 0 else 0.0
        self._clock = clock
        self._start = clock()
        self._last_draw: float | None = None
        self._last_decile = -1  # non-TTY: the last 10 % step printed
        self._last_printed: tuple[float, dict[str, Any]] | None = None
        self._value = 0.0
        self._fields: dict[str, Any] = {}
        self._line_len = 0
        self._dirty = False  # TTY: an update was skipped by the rate limit
        self.closed = False
        try:
            self.is_tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):  # no isatty, or a closed file
            self.is_tty = False

    # ------------------------------------------------------------------------------------------
    @property
    def fraction(self) -> float:
        """Done fraction in [0, 1]; 0 when the total is unknown (<= 0)."""
        if self.total <= 0 or not math.isfinite(self._value):
            return 0.0
        return min(1.0, max(0.0, self._value / self.total))

    def _text(self, bar: bool) -> str:
        frac = self.fraction
        elapsed = self._clock() - self._start
        parts = [self.label]
        if bar:
            filled = int(round(frac * _BAR_WIDTH))
            parts.append("[" + "#" * filled + "-" * (_BAR_WIDTH - filled) + "]")
        parts.append(f"{100 * frac:3.0f}%")
        parts.append(f"{_format_field(self._value)}/{_format_field(self.total)}")
        parts.append(f"elapsed {_format_seconds(elapsed)}")
        if 0 < frac < 1 and elapsed > 0:
            parts.append(f"eta {_format_seconds(elapsed * (1 - frac) / frac)}")
        parts.extend(f"{k}={_format_field(v)}" for k, v in self._fields.items())
        return " ".join(parts)

    def _draw_tty(self) -> None:
        text = self._text(bar=True)
        width = shutil.get_terminal_size((100, 20)).columns - 1
        text = text[:width]
        # pad with spaces so a shorter line wipes the end of the previous one
        pad = max(0, self._line_len - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._line_len = len(text)
        self._last_draw = self._clock()
        self._dirty = False

    def _draw_plain(self) -> None:
        self.stream.write(self._text(bar=False) + "\n")
        self.stream.flush()
        self._last_decile = int(math.floor(self.fraction * 10 + 1e-9))
        self._last_printed = (self._value, dict(self._fields))

    # ------------------------------------------------------------------------------------------
    def update(self, value: float, **fields: Any) -> None:
        """Set the current value (not an increment) and optional extra fields shown after the bar."""
        if self.closed:
            return
        self._value = float(value)
        if fields:
            self._fields.update(fields)
        if self.is_tty:
            now = self._clock()
            if self._last_draw is None or now - self._last_draw >= self.min_interval_s:
                self._draw_tty()
            else:
                self._dirty = True
        else:
            decile = int(math.floor(self.fraction * 10 + 1e-9))
            if decile > self._last_decile:
                self._draw_plain()

    def close(self) -> None:
        """Draw the final state and end the line. Safe to call twice."""
        if self.closed:
            return
        if self.is_tty:
            if self._dirty or self._last_draw is None:
                self._draw_tty()
            self.stream.write("\n")
            self.stream.flush()
        elif self._last_printed != (self._value, self._fields):
            self._draw_plain()  # the final state, unless that exact line is already printed
        self.closed = True

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
