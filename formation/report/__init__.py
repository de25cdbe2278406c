"""``formation report``: plots of a run directory in the style of the paper's figures 5-19, and an
offline HTML report.

A run directory (from ``formation simulate``, ``formation gcs --run-dir`` or the demo) holds
``trajectory.csv``, ``edges.csv``, ``commands.csv``, ``summary.json`` and ``scenario.yaml``
(:mod:`rundir.schema`). Only ``trajectory.csv`` is required: every other file that is missing removes
the plots (or the decorations: obstacles, waypoints) that need it, and the report says so.

- :mod:`formation.report.reading`   the run directory to arrays (:func:`load_run`, :class:`RunData`)
- :mod:`formation.report.plotting`  the matplotlib figures (:func:`write_plots`)
- :mod:`formation.report.page`      the HTML page (:func:`write_report_html`)

This package keeps the public entry points: the CLI (:func:`add_arguments`, :func:`run`) and what
``formation simulate`` and ``formation demo`` call (:func:`write_plots`, :func:`write_report_html`).
May import: its submodules, ``rundir``, ``scenario``, the standard library.

    formation report runs/2026-01-01T00-00 --html
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from formation.report.page import PLOTS, write_report_html
from formation.report.plotting import (
    envelope_indices,
    plot_commands,
    plot_edge_errors,
    plot_human,
    plot_leader_vs_centroid,
    plot_paths_3d,
    plot_snapshots,
    snapshot_indices,
    write_plots,
)
from formation.report.reading import RunData, load_run
from rundir import COMMANDS, EDGES, REPORT_HTML, TRAJECTORY, RunDataError, read_csv
from scenario import ConfigError
from view.address import DEFAULT_VIEW

__all__ = [
    "PLOTS", "RunData", "RunDataError", "add_arguments", "envelope_indices", "load_run", "plot_commands",
    "plot_edge_errors", "plot_human", "plot_leader_vs_centroid", "plot_paths_3d", "plot_snapshots", "read_csv",
    "run", "snapshot_indices", "write_plots", "write_report_html",
]


DESCRIPTION = """\
Draws the plots of a run directory written by formation simulate, gcs --run-dir or demo in the style
of the paper's figures (paths in 3D, snapshots, edge errors in their bounds, commands, the human's
input), and with --html an offline report.html showing them all. On a sweep directory (formation
sweep --out DIR) it writes DIR/sweep.html instead."""

EXAMPLES = (
    ("formation report runs/gcs", "the PNG plots, next to the CSV files"),
    ("formation report runs/demo --view", "replay the run in the browser on 127.0.0.1:8080 (slider, play, pause)"),
    ("formation report runs/s1 --html --title 'scenario 1'", "and report.html"),
    ("formation report runs/kE", "a sweep directory: sweep.html (success rates, distributions, worst runs)"),
)

EXIT_CODES = (
    (0, "plots written"),
    (2, "bad arguments, or not a run directory (no trajectory.csv) or an unreadable one"),
    (3, "--view: the page could not be served (port in use)"),
    (130, "Ctrl-C (with --view: how the replay ends)"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="DIR", type=Path,
                        help=f"run directory with {TRAJECTORY.name} (and {EDGES.name}, {COMMANDS.name}, ...), "
                        "or a sweep directory with sweep.json")
    parser.add_argument("--html", action="store_true", help=f"also write DIR/{REPORT_HTML} showing every plot")
    parser.add_argument("--title", default=None, help="title of the HTML report")
    parser.add_argument("--view", nargs="?", const=DEFAULT_VIEW, default=None, metavar="[HOST:]PORT",
                        help=f"instead of plotting, replay the run in the live view's page (default {DEFAULT_VIEW} "
                             "when given without a value) with a time slider, play and pause, until Ctrl-C; needs "
                             "DIR/scenario.yaml")
    parser.add_argument("--view-expose", action="store_true",
                        help="allow a --view address that is not loopback (e.g. 0.0.0.0:8080)")


def run(args: argparse.Namespace) -> int:
    d: Path = args.run_dir
    if (d / "sweep.json").is_file():  # a sweep directory (formation sweep): its sweep.html
        from formation.sweep.report import write_sweep_report

        try:
            print(write_sweep_report(d))
        except (OSError, ValueError, KeyError) as exc:
            print(f"formation report: {d}: not a readable sweep directory: {exc}", file=sys.stderr)
            return 2
        return 0
    if not (d / TRAJECTORY.name).is_file():
        what = "does not exist" if not d.exists() else f"has no {TRAJECTORY.name} (not a run directory)"
        print(f"formation report: {d} {what}", file=sys.stderr)
        return 2
    if args.view is not None:
        return _replay(d, args.view, args.view_expose, args.title)
    start = time.monotonic()
    notes: list[str] = []
    try:
        written = write_plots(d, notes=notes)
        if args.html:
            written.append(write_report_html(d, args.title))
    except (RunDataError, ConfigError) as exc:
        print(f"formation report: {exc}", file=sys.stderr)
        return 2
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    for p in written:
        print(p)
    print(f"{len(written)} files in {time.monotonic() - start:.1f} s", file=sys.stderr)
    return 0


def _replay(d: Path, view: str, expose: bool, title: str | None) -> int:
    import threading

    from rundir import SCENARIO_YAML
    from scenario import load_scenario
    from view.address import ViewAddressError, allowed_view_address
    from view.replay import Replay
    from view.scene import scene_from_scenario
    from view.server import ViewError, ViewServer

    try:
        host, port = allowed_view_address(view, expose)
    except ViewAddressError as exc:
        print(f"formation report: {exc}", file=sys.stderr)
        return 2
    if not (d / SCENARIO_YAML).is_file():
        print(f"formation report: {d} has no {SCENARIO_YAML}: the replay needs the scenario flown", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(d / SCENARIO_YAML)
        scene = scene_from_scenario(scenario)
        replay = Replay(d, scene)
    except (RunDataError, ConfigError) as exc:
        print(f"formation report: {exc}", file=sys.stderr)
        return 2
    server = ViewServer(scene, host, port, replay=replay, title=title or f"{scenario.name}: replay of {d}")
    try:
        server.start()
    except (ViewError, OSError) as exc:
        print(f"formation report: {exc}", file=sys.stderr)
        return 3
    import signal

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"formation report: replaying {d} ({replay.t0_s:.1f} .. {replay.t1_s:.1f} s) on {server.url}; "
          "Ctrl-C to stop", file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        server.close()
    return 130
