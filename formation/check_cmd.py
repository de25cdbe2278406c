"""``formation check SCENARIO [--json]``: can this scenario be flown? (:func:`scenario.check_scenario`).

One line per finding, ``PASS|WARN|FAIL name: detail``, then a summary line. Exit status: 0 when
nothing fails (warnings allowed), 1 when a check fails, 2 when the file cannot be read or does
not match the schema (the ConfigError message goes to stderr).

:func:`scenario.require_flyable` is the same verdict for the commands that fly (``gcs``, ``simulate``,
``demo``): they refuse a scenario that fails any check before starting anything, with the exit
code they use for a bad scenario file.
"""

from __future__ import annotations

import argparse
import json
import sys

from scenario import ConfigError

EXIT_OK, EXIT_FAIL, EXIT_BAD_FILE = 0, 1, 2


DESCRIPTION = """\
One line per finding, PASS|WARN|FAIL name: detail, then a summary line: rigidity of the formation
graph, the PPC bounds against the initial errors, the obstacles against the workspace, the human
input against the speed limits, the setpoint timeout against the braking distance, and more."""

EXAMPLES = (
    ("formation check configs/scenario1.yaml", "the findings as text"),
    ("formation check configs/scenario2.yaml --json", "the findings as a JSON list on stdout"),
)

EXIT_CODES = (
    (EXIT_OK, "nothing fails (warnings allowed)"),
    (EXIT_FAIL, "a check fails"),
    (EXIT_BAD_FILE, "bad arguments, or the file cannot be read or does not match the schema"),
    (130, "Ctrl-C"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", metavar="SCENARIO", help="scenario YAML file")
    parser.add_argument("--json", action="store_true", help="print the findings as a JSON list on stdout")


def run(args: argparse.Namespace) -> int:
    from scenario import check_scenario, load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except ConfigError as exc:
        print(f"formation check: {exc}", file=sys.stderr)
        return EXIT_BAD_FILE
    findings = check_scenario(scenario)
    if args.json:
        json.dump([f.to_dict() for f in findings], sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
    else:
        for f in findings:
            print(f"{f.severity.upper()} {f.name}: {f.detail}")
        counts = {s: sum(f.severity == s for f in findings) for s in ("pass", "warn", "fail")}
        verdict = "FAILED" if counts["fail"] else "ok"
        print(f"{verdict}: {counts['pass']} passed, {counts['warn']} warning(s), {counts['fail']} failed "
              f"({scenario.path})")
    return EXIT_FAIL if any(not f.ok for f in findings) else EXIT_OK
