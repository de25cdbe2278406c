"""The readers of a run directory (file names and columns: :mod:`rundir.schema`).

- :func:`load_trajectory`: trajectory.csv to (T,) times and (T, n, 3) positions, keeping only the
  times at which every vehicle has a row (the figures, the demo, ``formation bench faults``);
- :func:`read_csv`: strict, by column name, errors naming the file and line (``formation report``);
  :func:`read_edges`: edges.csv with its ``segment`` column (0 in files written before it);
- :func:`read_summary`: summary.json as a dict; :func:`read_events`: events.jsonl as dicts;
- :func:`read_segments`: segments.json, its structure checked (:func:`validate_segments`);
- :func:`has_data_row`: whether a CSV holds more than its header.

May import: the standard library, numpy, :mod:`rundir`. Never imports anything else of ours.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rundir.schema import EDGES, TRAJECTORY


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


def read_edges(path: str | Path, allow_no_rows: bool = False) -> dict[str, np.ndarray]:
    """edges.csv by column (:data:`rundir.schema.EDGES`, strict like :func:`read_csv`). A file written
    before the ``segment`` column existed (its header is the other columns exactly) reads as segment 0
    throughout; any other header must hold every column."""
    p = Path(path)
    cols = read_csv(p, EDGES.columns[:-1], allow_no_rows=allow_no_rows)
    try:
        with p.open(encoding="utf-8") as fh:
            header = [h.strip() for h in fh.readline().split(",")]
    except (OSError, UnicodeDecodeError) as exc:
        raise RunDataError(p, f"cannot read file: {exc}") from exc
    if header == list(EDGES.columns[:-1]):
        return {**cols, "segment": np.zeros(len(cols["t_s"]))}
    full = read_csv(p, EDGES.columns, allow_no_rows=allow_no_rows)
    seg = full["segment"]
    if np.any(seg != np.rint(seg)) or np.any(seg < 0):
        raise RunDataError(p, "column 'segment' must hold non-negative integers (segments.json indices)")
    return full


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


SEGMENT_OUTCOMES = ("initial", "kept", "resolved", "reshaped")
"""The ``outcome`` of a segment: the first one is "initial", every later one a flyable re-plan
(:mod:`control.replan`; a "land" re-plan ends the run and starts no segment)."""


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def validate_segments(doc: Any, path: str | Path) -> None:
    """Check a segments.json document (:data:`rundir.schema.SEGMENTS_JSON`) against its format.

    Raises RunDataError naming ``path`` and the key: a missing or mistyped key, a vehicle index outside
    0..n-1, a leader that is not the first of its vehicles, an edge whose ends do not both fly the
    segment, a d* per edge missing, segments out of order (``index`` = position, ``t0_s`` increasing,
    ``t_end_s`` not before ``t0_s``, every segment but the last ending by the next one's ``t0_s``: null,
    "until the run's end", is the last one's only), or a ``final`` that is neither "completed" nor
    "land_all: ...".
    """
    def fail(key: str, problem: str) -> RunDataError:
        return RunDataError(path, f"{key}: {problem}")

    if not isinstance(doc, dict):
        raise RunDataError(path, "must hold a JSON object")
    for key in ("n", "segments", "losses", "final"):
        if key not in doc:
            raise fail(key, "missing")
    n = doc["n"]
    if not _is_int(n) or n < 1:
        raise fail("n", f"must be a positive integer, got {n!r}")

    def index(key: str, v: Any) -> int:
        if not _is_int(v) or not 0 <= v < n:
            raise fail(key, f"must be a vehicle index 0..{n - 1}, got {v!r}")
        return int(v)

    def number(key: str, v: Any, nullable: bool = False) -> None:
        if v is None and nullable:
            return
        if not _is_num(v):
            raise fail(key, f"must be a finite number{' or null' if nullable else ''}, got {v!r}")

    segs = doc["segments"]
    if not isinstance(segs, list) or not segs:
        raise fail("segments", "must be a non-empty list")
    fields = ("index", "t0_s", "t_end_s", "vehicles", "leader", "edges", "d_star_m", "d_low_m", "d_up_m",
              "rho_inf_m", "lambda_per_s", "upper_bound", "outcome", "lost", "reason")
    prev_t0 = -math.inf
    for k, seg in enumerate(segs):
        at = f"segments[{k}]"
        if not isinstance(seg, dict):
            raise fail(at, "must be an object")
        missing = [f for f in fields if f not in seg]
        if missing:
            raise fail(f"{at}.{missing[0]}", "missing")
        if seg["index"] != k or not _is_int(seg["index"]):
            raise fail(f"{at}.index", f"must be {k} (its position in the list), got {seg['index']!r}")
        number(f"{at}.t0_s", seg["t0_s"])
        number(f"{at}.t_end_s", seg["t_end_s"], nullable=True)
        if seg["t0_s"] <= prev_t0:
            raise fail(f"{at}.t0_s", f"must be after the previous segment's t0_s {prev_t0}, got {seg['t0_s']}")
        prev_t0 = seg["t0_s"]
        if seg["t_end_s"] is not None and seg["t_end_s"] < seg["t0_s"]:
            raise fail(f"{at}.t_end_s", f"{seg['t_end_s']} is before t0_s {seg['t0_s']}")
        if k > 0 and (segs[k - 1]["t_end_s"] is None or segs[k - 1]["t_end_s"] > seg["t0_s"]):
            # null means "until the run's end": only the last segment may say so
            raise fail(f"segments[{k - 1}].t_end_s", f"must end by the next segment's t0_s {seg['t0_s']}, got "
                                                     f"{segs[k - 1]['t_end_s']!r}")
        veh = seg["vehicles"]
        if not isinstance(veh, list) or len(veh) < 2:
            raise fail(f"{at}.vehicles", f"must list at least 2 vehicles (a formation), got {veh!r}")
        vs = [index(f"{at}.vehicles", v) for v in veh]
        if len(set(vs)) != len(vs):
            raise fail(f"{at}.vehicles", f"lists a vehicle twice: {veh}")
        if index(f"{at}.leader", seg["leader"]) != vs[0]:
            raise fail(f"{at}.leader", f"{seg['leader']} must be the first of vehicles {veh}")
        edges, d_star = seg["edges"], seg["d_star_m"]
        if not isinstance(edges, list) or not edges:
            raise fail(f"{at}.edges", "must be a non-empty list of [i, j] pairs")
        for e in edges:
            if (not isinstance(e, list) or len(e) != 2 or not all(_is_int(x) for x in e) or e[0] == e[1]
                    or e[0] not in vs or e[1] not in vs):
                raise fail(f"{at}.edges", f"{e!r} is not a pair [i, j] of two distinct vehicles of {veh}")
        if not isinstance(d_star, list) or len(d_star) != len(edges) or not all(_is_num(d) and d > 0 for d in d_star):
            raise fail(f"{at}.d_star_m", f"must hold one positive distance per edge ({len(edges)}), got {d_star!r}")
        for key in ("d_low_m", "d_up_m", "rho_inf_m", "lambda_per_s"):
            number(f"{at}.{key}", seg[key])
        if seg["upper_bound"] not in ("corrected", "as_printed"):
            raise fail(f"{at}.upper_bound", f"must be 'corrected' or 'as_printed', got {seg['upper_bound']!r}")
        if seg["outcome"] not in SEGMENT_OUTCOMES:
            raise fail(f"{at}.outcome", f"must be one of {', '.join(SEGMENT_OUTCOMES)}, got {seg['outcome']!r}")
        if (k == 0) != (seg["outcome"] == "initial"):
            raise fail(f"{at}.outcome", "'initial' is the first segment's outcome and only its")
        if not isinstance(seg["lost"], list):
            raise fail(f"{at}.lost", f"must be a list of vehicle indices, got {seg['lost']!r}")
        lost = {index(f"{at}.lost", v) for v in seg["lost"]}
        if lost & set(vs):
            raise fail(f"{at}.lost", f"vehicles {sorted(lost & set(vs))} are both lost and flying")
        if not isinstance(seg["reason"], str):
            raise fail(f"{at}.reason", "must be a string")
    losses = doc["losses"]
    if not isinstance(losses, list):
        raise fail("losses", "must be a list")
    for k, loss in enumerate(losses):
        at = f"losses[{k}]"
        if not isinstance(loss, dict):
            raise fail(at, "must be an object")
        for key in ("id", "sysid", "t_s", "reason", "landed_t_s"):
            if key not in loss:
                raise fail(f"{at}.{key}", "missing")
        index(f"{at}.id", loss["id"])
        if not _is_int(loss["sysid"]) or not 1 <= loss["sysid"] <= 255:
            raise fail(f"{at}.sysid", f"must be a MAVLink system id 1..255, got {loss['sysid']!r}")
        number(f"{at}.t_s", loss["t_s"])
        number(f"{at}.landed_t_s", loss["landed_t_s"], nullable=True)
        if not isinstance(loss["reason"], str):
            raise fail(f"{at}.reason", "must be a string")
    final = doc["final"]
    if not isinstance(final, str) or not (final == "completed" or final.startswith("land_all")):
        raise fail("final", f"must be 'completed' or 'land_all: <reason>', got {final!r}")


def read_segments(path: str | Path) -> dict[str, Any]:
    """segments.json as a dict, its structure checked (:func:`validate_segments`); RunDataError (with
    the line for bad JSON) on a missing file, invalid JSON or content that breaks the format."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RunDataError(p, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RunDataError(p, f"cannot read file: {exc}") from exc
    try:
        # strict JSON: NaN and Infinity are refused (the writer never writes them)
        doc = json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise RunDataError(p, f"not valid JSON: {exc.msg}", exc.lineno) from exc
    except ValueError as exc:
        raise RunDataError(p, str(exc)) from exc
    validate_segments(doc, p)
    return doc


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"not strict JSON: {name}")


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
