"""The report's HTML page: every PNG of a run (relative links) and the table of summary.json figures.

Self-contained apart from the PNG files beside it: no script, no network, no external style.
May import: ``rundir`` (file names, summary.json), ``scenario`` (scenario.yaml), the standard library.
"""

from __future__ import annotations

import html
import json
import math
import os
import time
from pathlib import Path
from typing import Any

from rundir import (
    COMMANDS,
    COMMANDS_X_PNG,
    COMMANDS_Y_PNG,
    COMMANDS_Z_PNG,
    EDGE_ERRORS_PNG,
    EDGES,
    HUMAN_PNG,
    LEADER_VS_CENTROID_PNG,
    PATHS_3D_PNG,
    REPORT_HTML,
    SCENARIO_YAML,
    SNAPSHOTS_PNG,
    SUMMARY_JSON,
    TRAJECTORY,
    VIEW_PNG,
    has_data_row,
    read_summary,
)
from scenario import Scenario, load_scenario

# file name -> caption, in the order the report shows them (paper figure numbers in brackets)
PLOTS: dict[str, str] = {
    VIEW_PNG: "The live 3D view (--view) while the formation flew: leader red, edges coloured by their bound "
              "ratio, obstacles grey with their inflated spheres, waypoints (reached green, current yellow)",
    PATHS_3D_PNG: "3D paths of every vehicle; red spheres are the obstacles, green spheres the "
                  "waypoints (tolerance radius) (fig. 6/13)",
    SNAPSHOTS_PNG: "The formation at 12 instants, top view and side view; the gray circle is the "
                   "enclosing sphere r_c around the centroid (fig. 5/12)",
    LEADER_VS_CENTROID_PNG: "Leader path vs the formation centroid (fig. 7/15)",
    EDGE_ERRORS_PNG: "Distance errors e_ij(t) inside their prescribed bounds (fig. 8/16)",
    COMMANDS_X_PNG: "Velocity commands along the x axis, mission ENU frame (fig. 9/17)",
    COMMANDS_Y_PNG: "Velocity commands along the y axis, mission ENU frame (fig. 10/18)",
    COMMANDS_Z_PNG: "Velocity commands along the z axis, mission ENU frame (fig. 11/19)",
    HUMAN_PNG: "Human velocity commands u(t) and the blending weight r(p) of eq. 12 (fig. 14)",
}



def _fmt_number(v: Any, digits: int = 3) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}f}" if math.isfinite(v) else str(v)
    if v is None:
        return "n/a"
    return str(v)


def _fmt_waypoints(v: Any) -> str:
    if not isinstance(v, list):
        return _fmt_number(v, 1)
    return ", ".join("not reached" if x is None else f"w{k + 1}: {_fmt_number(x, 1)}" for k, x in enumerate(v))


def _summary_rows(summary: dict[str, Any], sc: Scenario | None) -> list[tuple[str, str, str, str, str]]:
    """(quantity, value, unit, requirement, verdict) for the known keys, then any other key."""
    floor = sc.workspace.floor_z_m if sc is not None else None
    d_low = sc.formation.d_low_m if sc is not None else None
    r_c = sc.formation.enclosing_radius_m if sc is not None else None

    def check(v: Any, ok: Any) -> str:
        if not isinstance(v, (int, float)) or isinstance(v, bool) or ok is None:
            return ""
        return "pass" if ok(float(v)) else "FAIL"

    spec: list[tuple[str, str, str, int, str, Any]] = [
        ("mission_complete", "Mission complete", "", 0, "true", lambda v: bool(v)),
        ("waypoints_reached_s", "Waypoints reached at", "s", 1, "", None),
        ("duration_s", "Duration", "s", 1, "", None),
        ("t_engage_s", "Formation engaged at (t = 0 of \u03c1(t))", "s", 1, "", None),
        ("max_bound_ratio", "Max bound ratio e/\u03c1 (after engagement)", "", 3, "< 1", lambda v: v < 1),
        ("final_edge_error_max_m", "Max |edge error| over the last 10 s", "m", 3, "", None),
        ("min_pair_distance_m", "Min distance between two vehicles", "m", 3,
         f"> d_low = {d_low:g} m" if d_low is not None else "",
         (lambda v: v > d_low) if d_low is not None else None),
        ("max_leader_distance_m", "Max distance of a vehicle from the leader", "m", 3,
         f"\u2264 r_c = {r_c:g} m" if r_c is not None else "",
         (lambda v: v <= r_c) if r_c is not None else None),
        ("min_obstacle_clearance_m", "Min clearance to an obstacle surface", "m", 3, "> 0 m", lambda v: v > 0),
        ("min_altitude_m", "Min altitude", "m", 3, f"\u2265 floor = {floor:g} m" if floor is not None else "",
         (lambda v: v >= floor) if floor is not None else None),
        ("max_speed_m_s", "Max speed of a vehicle", "m/s", 3, "", None),
        ("human_input_s", "Time with human input", "s", 1, "", None),
        ("bound_violations", "Control steps outside the bounds", "", 0, "= 0", lambda v: v == 0),
        ("feedforward", "Feed-forward mode", "", 0, "", None),
        ("model", "Vehicle model", "", 0, "", None),
        ("control_rate_hz", "Control rate", "Hz", 0, "", None),
        ("source", "Source of positions", "", 0, "", None),
    ]
    rows = []
    for key, label, unit, digits, req, ok in spec:
        if key not in summary:
            continue
        v = summary[key]
        if key == "waypoints_reached_s":
            value = _fmt_waypoints(v)
            verdict = "" if not isinstance(v, list) else ("pass" if all(x is not None for x in v) else "FAIL")
            req = "all reached"
        elif key == "mission_complete":
            value = _fmt_number(v)
            verdict = "pass" if v is True else "FAIL"
        else:
            value = _fmt_number(v, digits)
            verdict = check(v, ok)
        rows.append((label, value, unit, req, verdict))
    known = {s[0] for s in spec}
    for key in sorted(set(summary) - known):
        rows.append((key, _fmt_number(summary[key]) if not isinstance(summary[key], (list, dict))
                     else json.dumps(summary[key]), "", "", ""))
    return rows


_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 2em auto; max-width: 1200px;
       padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; } td, th { padding: 0.3em 0.8em; border-bottom: 1px solid #e4e4e4;
  text-align: left; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.pass { color: #17803d; font-weight: 600; } .FAIL { color: #c0262d; font-weight: 700; }
figure { margin: 1.5em 0; } img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.95em; } .note { color: #8a5a00; } code { background: #f3f3f3; }
"""


def write_report_html(run_dir: Path, title: str | None = None, plots_dir: Path | None = None) -> Path:
    """Write ``run_dir/report.html``: every PNG of the run (relative links) and the summary table.

    Self-contained apart from the PNG files beside it: no script, no network, no external style.
    Does not draw; call :func:`write_plots` first.
    """
    d = Path(run_dir)
    pdir = d if plots_dir is None else Path(plots_dir)
    sp = d / SUMMARY_JSON
    summary = read_summary(sp) if sp.exists() else None
    sc: Scenario | None = None
    if (d / SCENARIO_YAML).exists():
        sc = load_scenario(d / SCENARIO_YAML)
    if title is None:
        title = f"Formation run {sc.name}" if sc is not None else f"Formation run {d.resolve().name}"

    e = html.escape
    parts = [f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
             f"<title>{e(title)}</title><style>{_CSS}</style></head><body>",
             f"<h1>{e(title)}</h1>"]
    meta = [f"Run directory: <code>{e(str(d.resolve()))}</code>"]
    if sc is not None:
        meta.append(f"Scenario: <b>{e(sc.name)}</b>" + (f": {e(sc.description)}" if sc.description else ""))
    if summary is not None and "source" in summary:
        meta.append(f"Positions from: {e(str(summary['source']))}")
    meta.append(f"Report written {e(time.strftime('%Y-%m-%d %H:%M:%S %Z'))}")
    parts.append("<p>" + "<br>".join(meta) + "</p>")

    parts.append("<h2>Summary</h2>")
    if summary is None:
        parts.append(f'<p class="note">{SUMMARY_JSON} is missing: no figures to show.</p>')
    else:
        parts.append("<table><tr><th>Quantity</th><th>Value</th><th>Unit</th><th>Requirement</th>"
                     "<th>Check</th></tr>")
        for label, value, unit, req, verdict in _summary_rows(summary, sc):
            parts.append(f"<tr><td>{e(label)}</td><td class=\"num\">{e(value)}</td><td>{e(unit)}</td>"
                         f"<td>{e(req)}</td><td class=\"{e(verdict)}\">{e(verdict)}</td></tr>")
        parts.append("</table>")

    inputs = (TRAJECTORY.name, EDGES.name, COMMANDS.name, SUMMARY_JSON, SCENARIO_YAML)
    missing_inputs = [f for f in inputs if not (d / f).exists()]
    no_rows = [f for f in inputs if f.endswith(".csv") and (d / f).exists() and not has_data_row(d / f)]
    missing_plots = [f for f in PLOTS if not (pdir / f).exists()]
    if missing_inputs or missing_plots or no_rows:
        parts.append("<h2>Missing</h2><ul>")
        parts += [f'<li class="note">input file {e(f)} is not in the run directory</li>' for f in missing_inputs]
        parts += [f'<li class="note">input file {e(f)} has no data rows</li>' for f in no_rows]
        parts += [f'<li class="note">plot {e(f)} was not drawn</li>' for f in missing_plots]
        parts.append("</ul>")

    parts.append("<h2>Figures</h2>")
    pngs = [pdir / f for f in PLOTS if (pdir / f).exists()]
    pngs += sorted(p for p in pdir.glob("*.png") if p.name not in PLOTS)
    if not pngs:
        parts.append(f'<p class="note">No plots found; run <code>formation report {e(str(d))}</code>.</p>')
    for p in pngs:
        rel = Path(os.path.relpath(p, d)).as_posix()
        caption = PLOTS.get(p.name, p.stem.replace("_", " "))
        parts.append(f'<figure><a href="{e(rel)}"><img src="{e(rel)}" alt="{e(caption)}"></a>'
                     f"<figcaption>{e(caption)}</figcaption></figure>")
    parts.append("</body></html>\n")
    out = d / REPORT_HTML
    out.write_text("\n".join(parts), encoding="utf-8")
    return out

