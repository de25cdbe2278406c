"""The run directory: its schema (file names, CSV columns), its writers and its readers.

Used by the simulator's truth log, the ground station, the in-process runs and the report.
May import: the standard library, numpy. Never imports anything else of ours.

- :mod:`rundir.schema`   every file name and CSV column list, what each file holds, who writes and reads it
- :mod:`rundir.writers`  the ground station's streaming writer, the simulator's truth log, whole tables, summary.json
- :mod:`rundir.tlog`     telemetry.tlog (pymavlink tlog format)
- :mod:`rundir.readers`  trajectory.csv to arrays, strict CSV by column name, summary.json, events.jsonl,
  segments.json (checked)
- :mod:`rundir.figures`  the summary.json figures from a trajectory and plain scenario arrays, and the
  per-segment figures of a run that re-planned after lost vehicles
"""

from rundir.figures import (
    FINAL_WINDOW_S,
    FigureSpec,
    edge_series,
    flying_mask,
    segment_edge_rows,
    summarize,
    summarize_segments,
    waypoint_times,
)
from rundir.readers import (
    RunDataError,
    Trajectory,
    has_data_row,
    load_trajectory,
    read_csv,
    read_edges,
    read_events,
    read_segments,
    read_summary,
    validate_segments,
)
from rundir.schema import (
    COMMANDS,
    COMMANDS_PNGS,
    COMMANDS_X_PNG,
    COMMANDS_Y_PNG,
    COMMANDS_Z_PNG,
    DEMO_GCS_DIR,
    DEMO_GCS_LOG,
    DEMO_JOYSTICK_LOG,
    DEMO_SIM_LOG,
    DEMO_TRUTH_DIR,
    EDGE_ERRORS_PNG,
    EDGES,
    EVENT_FIELDS,
    EVENTS_JSONL,
    EVENTS_LOG,
    HUMAN_PNG,
    LEADER_VS_CENTROID_PNG,
    PATHS_3D_PNG,
    REPORT_HTML,
    SCENARIO_YAML,
    SEGMENTS_JSON,
    SNAPSHOTS_PNG,
    SUMMARY_JSON,
    TELEMETRY_TLOG,
    TRAJECTORY,
    VIEW_PNG,
    CsvFile,
)
from rundir.tlog import TlogWriter
from rundir.writers import (
    RunDirWriter,
    TruthLogWriter,
    write_commands_csv,
    write_edge_rows_csv,
    write_edges_csv,
    write_segments,
    write_summary,
    write_trajectory_csv,
)

__all__ = [
    "COMMANDS", "COMMANDS_PNGS", "COMMANDS_X_PNG", "COMMANDS_Y_PNG", "COMMANDS_Z_PNG", "CsvFile", "DEMO_GCS_DIR",
    "DEMO_GCS_LOG", "DEMO_JOYSTICK_LOG", "DEMO_SIM_LOG", "DEMO_TRUTH_DIR", "EDGES", "EDGE_ERRORS_PNG",
    "EVENTS_JSONL", "EVENTS_LOG", "EVENT_FIELDS", "FINAL_WINDOW_S", "FigureSpec", "HUMAN_PNG",
    "LEADER_VS_CENTROID_PNG", "PATHS_3D_PNG", "REPORT_HTML", "RunDataError", "RunDirWriter", "SCENARIO_YAML",
    "SEGMENTS_JSON", "SNAPSHOTS_PNG", "SUMMARY_JSON", "TELEMETRY_TLOG", "TRAJECTORY", "TlogWriter", "Trajectory",
    "TruthLogWriter", "VIEW_PNG", "edge_series", "flying_mask", "has_data_row", "load_trajectory", "read_csv",
    "read_edges", "read_events", "read_segments", "read_summary", "segment_edge_rows", "summarize",
    "summarize_segments", "validate_segments", "waypoint_times", "write_commands_csv", "write_edge_rows_csv",
    "write_edges_csv", "write_segments", "write_summary", "write_trajectory_csv",
]
