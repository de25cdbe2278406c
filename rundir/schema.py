"""The run-directory schema: every file name and every CSV column list, once.

Frames and clocks: positions are in the mission ENU frame (x east, y north, z up, metres, origin at
the scenario's geodetic origin); velocities are world-frame (mission ENU) in m/s. ``t_s`` is in
seconds; which clock it counts is said per file below. Column names carry their unit (``_m``,
``_m_s``, ``_s``); ``id``, ``i`` and ``j`` are vehicle indices (0 = the leader, system id - 1).

Three writers make run directories (``formation gcs --run-dir``, ``formation sim --run-dir`` and
``formation simulate``) and ``formation demo`` assembles one from the first two; the readers are the
figures (:mod:`rundir.figures`), ``formation report``, the demo and ``formation bench faults``.

May import: the standard library. Never imports anything else of ours.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CsvFile:
    """A CSV file of a run directory: its name and its columns (the header line, in this order)."""

    name: str
    columns: tuple[str, ...]

    @property
    def header(self) -> str:
        """The header line without its newline."""
        return ",".join(self.columns)


TRAJECTORY = CsvFile("trajectory.csv", ("t_s", "id", "x_m", "y_m", "z_m"))
"""Positions, one row per vehicle and logged time, time-major.

- ``formation gcs --run-dir``: the ground station's estimates at every control tick of the engaged window
  (up to the start of landing); ``t_s`` is mission time in the vehicles' clock, 0 = engagement.
- ``formation sim --run-dir``: the true state every ``1/log_rate_hz`` simulated seconds from boot;
  ``t_s`` is simulated time (the vehicles' clock), so engagement is at the ground station's
  ``t_engage_vehicle_s`` (summary.json).
- ``formation simulate`` and the demo's top level: the truth, mission time, 0 = engagement.

Read by :func:`rundir.readers.load_trajectory` (figures, demo, bench) and ``formation report``.
"""

EDGES = CsvFile("edges.csv", ("t_s", "i", "j", "distance_m", "error_m", "rho_low_m", "rho_up_m", "segment"))
"""Per formation edge (i, j) and logged time of the engaged window: the distance, the error
e = distance - d*, and the prescribed bounds -rho_low < e < rho_up (rho_low stored as a magnitude).
``segment`` (integer) is the index into :data:`SEGMENTS_JSON` ``segments`` of the formation the row
belongs to: after a re-plan (``safety.on_vehicle_loss: continue``) the edges, d* and bounds are the
new segment's, its bounds restarted at its ``t0_s``; 0 for a run that never re-planned.
Mission time, 0 = engagement. Written by the ground station (its estimates), ``formation simulate``
and the demo (both from the truth); read by ``formation report`` (the edge-error plot; files written
before the ``segment`` column existed read as segment 0)."""

COMMANDS = CsvFile("commands.csv", ("t_s", "id", "vx_m_s", "vy_m_s", "vz_m_s",
                                    "human_x_m_s", "human_y_m_s", "human_z_m_s", "human_weight"))
"""Per vehicle and logged time of the engaged window: the world-frame velocity command, the raw
human velocity u(t) (the same on every row of a time) and its blending weight r(p) (0..1).
Mission time, 0 = engagement. Written by the ground station and ``formation simulate`` (the demo
copies the ground station's); read by ``formation report`` (command and human plots)."""

SUMMARY_JSON = "summary.json"
"""Strict JSON (no NaN): the figures of :func:`rundir.figures.summarize` (``source`` "estimate" from
the ground station, "truth" from ``formation simulate`` and the demo) and what each writer adds
(the ground station: ``t_engage_vehicle_s``, ``t_land_s``, exit reason, link counters). Read by the
demo, ``formation report`` (the table), ``formation bench faults`` and the benchmarks."""

SEGMENTS_JSON = "segments.json"
"""Strict JSON, written by ``formation gcs --run-dir`` (one segment when no vehicle was lost): the
formation segments of the run, one per re-plan after a lost vehicle (``safety.on_vehicle_loss``).
``n`` vehicles; ``segments`` in order, each with ``index``, ``t0_s`` and ``t_end_s`` (mission time of
the ground station, 0 = engagement; ``t_end_s`` null: until the run's end), ``vehicles`` (original
indices 0..n-1 flying the formation, its ``leader`` first), ``edges`` (original indices) with their
``d_star_m``, the scenario's bounds ``d_low_m``, ``d_up_m``, ``rho_inf_m``, ``lambda_per_s``,
``upper_bound`` (restarted at ``t0_s``: rho(t - t0_s) of eqs. 16-17), ``outcome`` ("initial", "kept",
"resolved", "reshaped"), ``lost`` (cumulative) and ``reason``; ``losses``, each with ``id``,
``sysid``, ``t_s``, ``reason`` and ``landed_t_s`` (null: never confirmed landed); ``final``
("completed" or "land_all: <reason>"). Written by :func:`rundir.writers.write_segments`, read (and
validated) by :func:`rundir.readers.read_segments`: ``formation report`` (re-plan lines, per-segment
bounds, lost vehicles' paths) and ``formation bench faults`` (figures per segment,
:func:`rundir.figures.summarize_segments`)."""

EVENTS_LOG = "events.log"
"""The ground station's text log, one line per phase transition and safety action with its reason,
line-buffered. Read by people and by ``formation bench faults`` (waits for lines in it)."""

EVENTS_JSONL = "events.jsonl"
"""The simulator's events, one JSON object per line with the keys of :data:`EVENT_FIELDS`
(``t_s`` simulated time, ``id`` the vehicle index or null). Read by the demo (contacts) and
``formation bench faults``."""

EVENT_FIELDS = ("t_s", "id", "kind", "detail")
"""The keys of one :data:`EVENTS_JSONL` line, in the order they are written."""

TELEMETRY_TLOG = "telemetry.tlog"
"""Every MAVLink message the ground station sent or received, pymavlink tlog format
(:mod:`rundir.tlog`; take-off and landing are only here). Read by MAVExplorer, pymavlink and
``formation bench faults``."""

SCENARIO_YAML = "scenario.yaml"
"""A byte copy of the scenario file flown (every writer). Read by ``formation report``."""

REPORT_HTML = "report.html"
"""``formation report --html`` and the demo: the page showing the PNG plots below and the summary."""

VIEW_PNG = "live_view.png"
"""A screenshot of the live 3D view (``--view``) taken while the run flew, by whoever watched it (the
browser test saves one during the demo); report.html shows it first when it is there."""

# the PNG plots of ``formation report`` (written beside the data, linked from report.html)
PATHS_3D_PNG = "paths_3d.png"
SNAPSHOTS_PNG = "snapshots.png"
LEADER_VS_CENTROID_PNG = "leader_vs_centroid.png"
EDGE_ERRORS_PNG = "edge_errors.png"
COMMANDS_X_PNG = "commands_x.png"
COMMANDS_Y_PNG = "commands_y.png"
COMMANDS_Z_PNG = "commands_z.png"
COMMANDS_PNGS = (COMMANDS_X_PNG, COMMANDS_Y_PNG, COMMANDS_Z_PNG)  # by axis x, y, z
HUMAN_PNG = "human.png"

# ``formation demo``: the subdirectories and process logs beside the truth run at its top level
DEMO_TRUTH_DIR = "truth"
"""The simulator's ``--run-dir`` directory (trajectory.csv in simulated time, events.jsonl)."""
DEMO_GCS_DIR = "gcs"
"""The ground station's ``--run-dir`` directory."""
DEMO_SIM_LOG = "sim.log"
DEMO_GCS_LOG = "gcs.log"
DEMO_JOYSTICK_LOG = "joystick.log"
