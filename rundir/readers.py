"""The readers of a run directory (file names and columns: :mod:`rundir.schema`).

- :func:`load_trajectory`: trajectory.csv to (T,) times and (T, n, 3) positions, keeping only the
  times at which every vehicle has a row (the figures, the demo, ``formation bench faults``);
- :func:`read_csv`: strict, by column name, errors naming the file and line (``formation report``);
- :func:`read_summary`: summary.json as a dict; :func:`read_events`: events.jsonl as dicts;
- :func:`has_data_row`: whether a CSV holds more than its header.

May import: the standard library, numpy, :mod:`rundir`. Never imports anything else of ours.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rundir.schema import TRAJECTORY


class RunDataError(ValueError):
    """A run-directory file that is missing, empty or malformed; names the file (and line)."""

    def __init__(self, path: str | Path, problem: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}, line {line}" if line is not None else self.path
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class Trajectory:
    t_s: np.ndarray  # (T,)
    positions_m: np.ndarray  # (T, n, 3) mission ENU


def load_trajectory(path: str | Path, n: int | None = None) -> Trajectory:
    """Read a trajectory.csv (:data:`rundir.schema.TRAJECTORY`); keeps only the times at which every
    vehicle has a row.

    ``n`` vehicles (default: the largest id + 1). Raises ValueError naming the file.
    """
    path = Path(path)
    try:
        with path.open() as fh:
            header = fh.readline().strip()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    if header != TRAJECTORY.header:
        raise ValueError(f"{path}: line 1: expected header {TRAJECTORY.header}, got {header!r}")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: malformed row: {exc}") from exc
    if data.size == 0:
        raise ValueError(f"{path}: no rows")
    ids = data[:, 1].astype(int)
    n = int(ids.max()) + 1 if n is None else n
    # group rows by time; a time that lacks a vehicle (e.g. the last, cut-off write) is dropped
    times, inverse, counts = np.unique(data[:, 0], return_inverse=True, return_counts=True)
    pos = np.full((len(times), n, 3), np.nan)
    ok = ids < n
    pos[inverse[ok], ids[ok]] = data[ok, 2:5]
    complete = (counts >= n) & np.all(np.isfinite(pos), axis=(1, 2))
    return Trajectory(times[complete], pos[complete])


def read_csv(path: str | Path, required: Sequence[str], allow_no_rows: bool = False) -> dict[str, np.ndarray]:
    """Numeric columns of a CSV with a header line, by name (float arrays, one per column).

    The parse is vectorized (``np.loadtxt``); only when it fails are rows scanned one by one to
    name the first bad line. Raises RunDataError for a missing or empty file, a missing column,
    a row with the wrong number of fields, a value that is not a finite number, or no data rows
    (unless ``allow_no_rows``: then empty columns).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RunDataError(p, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RunDataError(p, f"cannot read file: {exc}") from exc
    lines = text.splitlines()
    # keep the line number of every non-blank line so errors can point at the file's own lines
    numbered = [(k + 1, ln) for k, ln in enumerate(lines) if ln.strip()]
    if not numbered:
        raise RunDataError(p, "empty file (no header line)")
    header_no, header_line = numbered[0]
    header = [h.strip() for h in header_line.split(",")]
    missing = [c for c in required if c not in header]
    if missing:
        raise RunDataError(p, f"header has no column {missing[0]!r} (expected columns: "
                              f"{', '.join(required)}; got: {', '.join(header)})", header_no)
    rows = numbered[1:]
    if not rows:
        if allow_no_rows:
            return {name: np.empty(0) for name in required}
        raise RunDataError(p, "no data rows (only a header)", header_no + 1)
    try:
        data = np.loadtxt([ln for _, ln in rows], delimiter=",", dtype=float, ndmin=2, comments=None)
    except ValueError:
        _raise_first_bad_row(p, header, rows)
        raise  # not reached: the scan always finds the row loadtxt choked on
    if data.shape[1] != len(header):
        raise RunDataError(p, f"rows have {data.shape[1]} fields but the header has {len(header)}",
                           rows[0][0])
    cols = [header.index(c) for c in required]
    bad = ~np.isfinite(data[:, cols])
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise RunDataError(p, f"column {required[c]!r} is not a finite number: "
                              f"{rows[r][1].split(',')[cols[c]].strip()!r}", rows[r][0])
    return {name: data[:, k] for name, k in zip(required, cols, strict=True)}


def _raise_first_bad_row(p: Path, header: list[str], rows: list[tuple[int, str]]) -> None:
    for line_no, ln in rows:
        fields = ln.split(",")
        if len(fields) != len(header):
            raise RunDataError(p, f"has {len(fields)} fields, the header has {len(header)}", line_no)
        for name, value in zip(header, fields, strict=True):
            try:
                float(value)
            except ValueError:
                raise RunDataError(p, f"column {name!r} is not a number: {value.strip()!r}", line_no) from None
    raise RunDataError(p, "cannot be parsed as numbers")


def read_summary(path: str | Path) -> dict[str, Any]:
    """summary.json as a dict; RunDataError (with the line) if it is not valid JSON or not an object."""
    p = Path(path)
    try:
        summary = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise RunDataError(p, f"not valid JSON: {exc.msg}", exc.lineno) from exc
    if not isinstance(summary, dict):
        raise RunDataError(p, "must hold a JSON object")
    return summary


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """events.jsonl: one dict per non-blank line (keys :data:`rundir.schema.EVENT_FIELDS`)."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def has_data_row(path: str | Path) -> bool:
    """True when a CSV has a non-blank line after its header (reads only until it finds one)."""
    with Path(path).open(encoding="utf-8", errors="replace") as f:
        seen = 0
        for line in f:
            if line.strip():
                seen += 1
                if seen == 2:
                    return True
    return False
