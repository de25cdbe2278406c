"""Reading a run directory for the report: every file that exists, pivoted to arrays (:class:`RunData`).

The files and their columns are :mod:`rundir.schema`; the parsing is :mod:`rundir.readers` (errors
name the file and line). Only trajectory.csv is required: a missing or header-only optional file
becomes a note saying what it removes.
May import: ``rundir``, ``scenario`` (scenario.yaml), numpy, the standard library.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rundir import (
    COMMANDS,
    EDGES,
    SCENARIO_YAML,
    SEGMENTS_JSON,
    SUMMARY_JSON,
    TRAJECTORY,
    RunDataError,
    read_csv,
    read_edges,
    read_segments,
    read_summary,
)
from scenario import Scenario, load_scenario


def _ids(p: Path, values: np.ndarray, name: str) -> np.ndarray:
    ints = np.rint(values)
    if np.any(np.abs(values - ints) > 1e-9) or np.any(ints < 0):
        raise RunDataError(p, f"column {name!r} must hold non-negative integer vehicle ids")
    return ints.astype(int)


@dataclass
class RunData:
    """A run directory, loaded and pivoted to arrays. ``None`` where the file is missing."""

    run_dir: Path
    times: np.ndarray  # (T,) s
    ids: np.ndarray  # (n,) vehicle ids, sorted; ids[leader] is the leader
    positions: np.ndarray  # (T, n, 3) mission ENU m; NaN where a vehicle was not logged
    leader: int  # index into ids
    edge_times: np.ndarray | None = None  # (Te,)
    edge_pairs: np.ndarray | None = None  # (E, 2) vehicle ids
    edge_error: np.ndarray | None = None  # (Te, E) m
    edge_distance: np.ndarray | None = None
    rho_low: np.ndarray | None = None  # (Te, E) m, magnitude: the lower bound is -rho_low
    rho_up: np.ndarray | None = None
    edge_segment: np.ndarray | None = None  # (Te,) int, index into segments["segments"] (0 without re-plans)
    command_times: np.ndarray | None = None  # (Tc,)
    commands: np.ndarray | None = None  # (Tc, n, 3) m/s, columns ordered like ids
    human: np.ndarray | None = None  # (Tc, 3) m/s, raw human input u(t)
    human_weight: np.ndarray | None = None  # (Tc,) r(p)
    summary: dict[str, Any] | None = None
    segments: dict[str, Any] | None = None  # segments.json, checked; None when absent
    scenario: Scenario | None = None
    notes: list[str] = field(default_factory=list)  # what is missing and what that removes

    @property
    def centroid(self) -> np.ndarray:
        """(T, 3) mean position of every vehicle (the leader included)."""
        return np.nanmean(self.positions, axis=1)

    @property
    def duration_s(self) -> float:
        return float(self.times[-1] - self.times[0])


def _pivot(p: Path, t: np.ndarray, keys: np.ndarray, values: np.ndarray,
           key_order: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Long rows (t, key, values...) to (times, keys, array[T, K, ...]); NaN where a row is absent."""
    times, ti = np.unique(t, return_inverse=True)
    if key_order is None:
        # keys in order of first appearance (edges as the logger lists them, i.e. as the config)
        uniq, first, ki = np.unique(keys, return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        key_order, ki = uniq[order], rank[ki]
    else:
        ki = np.searchsorted(key_order, keys)
        ki = np.clip(ki, 0, len(key_order) - 1)
        unknown = key_order[ki] != keys
        if unknown.any():
            raise RunDataError(p, f"vehicle id {int(keys[unknown][0])} does not appear in {TRAJECTORY.name}")
    out = np.full((len(times), len(key_order)) + values.shape[1:], np.nan)
    out[ti, ki] = values
    return times, key_order, out


def load_run(run_dir: str | Path) -> RunData:
    """Read every file of a run directory that exists. Raises RunDataError / ConfigError on bad files."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RunDataError(d, "is not a directory")
    tp = d / TRAJECTORY.name
    if not tp.exists():
        raise RunDataError(tp, "file not found: this is not a run directory (formation simulate, "
                               "formation gcs --run-dir and formation demo write one)")
    c = read_csv(tp, TRAJECTORY.columns)
    vid = _ids(tp, c["id"], "id")
    xyz = np.stack([c["x_m"], c["y_m"], c["z_m"]], axis=1)
    times, ids, pos = _pivot(tp, c["t_s"], vid, xyz)
    if len(times) < 2:
        raise RunDataError(tp, f"needs at least 2 logged times, has {len(times)}")
    notes: list[str] = []
    if 0 in ids:
        leader = int(np.flatnonzero(ids == 0)[0])
    else:
        leader = 0
        notes.append(f"{TRAJECTORY.name} has no id 0; vehicle {int(ids[0])} is drawn as the leader")
    run = RunData(d, times, ids, pos, leader, notes=notes)

    # a header-only optional file is what a run that stopped before engagement leaves: say so and
    # draw the rest rather than refuse the whole report
    ep = d / EDGES.name
    ec = read_edges(ep, allow_no_rows=True) if ep.exists() else None
    if ec is not None and len(ec["t_s"]) == 0:
        notes.append(f"{EDGES.name} has no data rows: no edge-error plot")
    elif ec is not None:
        i = _ids(ep, ec["i"], "i")
        j = _ids(ep, ec["j"], "j")
        pair_key = i * 100_000 + j  # one scalar per (i, j) so the pivot stays vectorized
        vals = np.stack([ec["error_m"], ec["distance_m"], ec["rho_low_m"], ec["rho_up_m"]], axis=1)
        et, keys, arr = _pivot(ep, ec["t_s"], pair_key, vals)
        run.edge_times = et
        run.edge_pairs = np.stack([keys // 100_000, keys % 100_000], axis=1)
        run.edge_error, run.edge_distance = arr[..., 0], arr[..., 1]
        # the file may store the lower bound as a magnitude (paper: -rho_low < e) or signed
        run.rho_low, run.rho_up = np.abs(arr[..., 2]), arr[..., 3]
        # one segment per logged time (every edge row of a time belongs to the formation then flown)
        _, first = np.unique(ec["t_s"], return_index=True)
        run.edge_segment = ec["segment"][first].astype(int)
    else:
        notes.append(f"{EDGES.name} is missing: no edge-error plot, snapshot edges from {SCENARIO_YAML}")

    cp = d / COMMANDS.name
    cc = read_csv(cp, COMMANDS.columns, allow_no_rows=True) if cp.exists() else None
    if cc is not None and len(cc["t_s"]) == 0:
        notes.append(f"{COMMANDS.name} has no data rows: no velocity-command or human-command plots")
    elif cc is not None:
        vid = _ids(cp, cc["id"], "id")
        v = np.stack([cc["vx_m_s"], cc["vy_m_s"], cc["vz_m_s"]], axis=1)
        ct, _, arr = _pivot(cp, cc["t_s"], vid, v, key_order=ids)
        run.command_times, run.commands = ct, arr
        # the human columns repeat on every row of a time: take the first row of each time
        _, first = np.unique(cc["t_s"], return_index=True)
        run.human = np.stack([cc["human_x_m_s"], cc["human_y_m_s"], cc["human_z_m_s"]], axis=1)[first]
        run.human_weight = cc["human_weight"][first]
    else:
        notes.append(f"{COMMANDS.name} is missing: no velocity-command or human-command plots")

    sp = d / SUMMARY_JSON
    if sp.exists():
        run.summary = read_summary(sp)
    else:
        notes.append(f"{SUMMARY_JSON} is missing: no table of figures")

    gp = d / SEGMENTS_JSON
    if gp.exists():  # only a run that may have re-planned has one; without it the report is as before
        run.segments = read_segments(gp)
        count = len(run.segments["segments"])
        if run.edge_segment is not None and len(run.edge_segment) and int(run.edge_segment.max()) >= count:
            raise RunDataError(ep, f"column 'segment' names segment {int(run.edge_segment.max())}, but "
                                   f"{SEGMENTS_JSON} has {count}")

    yp = d / SCENARIO_YAML
    if yp.exists():
        run.scenario = load_scenario(yp)
    else:
        notes.append(f"{SCENARIO_YAML} is missing: no obstacles or waypoints drawn")
    return run

