"""The ``formation`` command: one entry point, one module per subcommand.

Each subcommand module exposes ``add_arguments(parser)``, ``run(args) -> int`` (the exit code) and its
help as plain data (``sim`` and ``gcs`` cannot import this layer): ``DESCRIPTION`` (a short paragraph),
``EXAMPLES`` (at least two ``(command line, what it does)`` pairs) and ``EXIT_CODES`` (``(code,
meaning)`` pairs). :func:`configure` turns them into the ``--help`` text, adds ``--version`` and the
one-line argument errors (exit 2). Modules are imported lazily so that ``formation check`` does not
pay for matplotlib or sockets.

Conventions every subcommand follows (``tests/test_cli_conventions.py`` walks every parser):

- the scenario is the positional ``SCENARIO`` (a YAML file; ``formation demo`` also takes ``1`` or ``2``
  for the paper's scenarios);
- ``--out URL`` is a MAVLink output (MAVProxy's meaning); ``--run-dir DIR`` is where a command writes
  its files; a flag name means one thing in every subcommand;
- a flag that takes a physical quantity has its unit in its name (``--ready-delay-s``, ``--delay-ms``);
- every link URL is parsed by :func:`mavio.urls.parse_url` (pymavlink and MAVSDK spellings);
- exit codes: 0 success, 1 failure, 2 bad arguments (a malformed URL included), 130 stopped by
  Ctrl-C (or SIGTERM); a command's own codes are in its ``--help``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib.metadata import PackageNotFoundError, version
from types import ModuleType
from typing import NoReturn

try:
    VERSION = version("formation")
except PackageNotFoundError:  # running from a source tree that was never installed
    VERSION = "0+unknown"

EXIT_INTERRUPTED = 130

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "check": ("formation.check_cmd", "check a scenario against the paper's assumptions"),
    "simulate": ("formation.simulate", "fly a scenario in-process (no network) and write a run directory"),
    "sim": ("sim.cli", "run simulated MAVLink quadrotors (ArduPilot or PX4) on the real SITLs' ports"),
    "gcs": ("gcs.cli", "fly the formation over MAVLink (the ground station)"),
    "netem": ("sim.netem", "UDP relay that impairs a link (loss, outages, delay, jitter, duplicates, reordering)"),
    "sweep": ("formation.sweep.cli", "seeded Monte Carlo campaigns of a scenario on Dask (grid x seeds)"),
    "report": ("formation.report", "draw the plots of a run directory"),
    "demo": ("formation.demo", "fly the paper's mission with simulated vehicles, the ground station and the joystick"),
    "bench": ("formation.bench", "benchmarks against the tools users would pick instead ('bench faults': fault runs)"),
    "keygen": ("formation.keygen", "create a MAVLink 2 signing key file (32 bytes, mode 0600)"),
    "joystick": ("formation.joystick", "send MANUAL_CONTROL from a gamepad, the keyboard or a scenario's script"),
}

# two-word commands that live in their own module: `formation bench faults ...`
NESTED: dict[tuple[str, str], tuple[str, str]] = {
    ("bench", "faults"): ("formation.bench_faults", "short fault scenarios: missions, bound breaches, contacts"),
}

DESCRIPTION = """\
Leader-follower formation flight over MAVLink: a ground station that flies a formation of ArduPilot or
PX4 quadrotors (a human steering the leader through a joystick), a MAVLink quadrotor simulator to fly
it against, and the tools around them (scenario checks, in-process simulation, reports, benchmarks).

Each command has its own --help. Link URLs take the pymavlink / MAVProxy spellings (udpin:H:P,
udpout:H:P, udpbcast:H:P, tcp:H:P, tcpin:H:P, DEVICE[,BAUD]) and MAVSDK's (udpin://H:P,
udpout://H:P, udp://:P, tcp://H:P, tcpin://H:P, serial://DEVICE:BAUD)."""

EXAMPLES = (
    ("formation demo", "scenario 2: simulator, ground station and scripted joystick, then a report"),
    ("formation check configs/scenario1.yaml", "is this scenario flyable?"),
    ("formation sim configs/scenario1.yaml --count 5", "five simulated vehicles on UDP 14540+i"),
)

EXIT_CODES = (
    (0, "success"),
    (1, "the command ran and failed (its --help says how)"),
    (2, "bad arguments: unknown flag, malformed URL, unreadable or refused scenario"),
    (130, "stopped by Ctrl-C"),
)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``formation sim: error: ... (see formation sim --help)``, exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def epilog(examples: tuple[tuple[str, str], ...], exit_codes: tuple[tuple[int, str], ...]) -> str:
    """The ``examples:`` and ``exit codes:`` sections of a ``--help``."""
    lines = ["examples:"]
    for cmd, what in examples:
        lines += [f"  {cmd}", f"      {what}"]
    lines += ["", "exit codes:"]
    lines += [f"  {code:<4} {what}" for code, what in exit_codes]
    return "\n".join(lines)


def configure(p: argparse.ArgumentParser, module: ModuleType, summary: str) -> None:
    """Give a subcommand's parser its arguments, its help (description, examples, exit codes) and --version."""
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.description = f"{summary}.\n\n{module.DESCRIPTION}" if getattr(module, "DESCRIPTION", "") else summary
    p.epilog = epilog(module.EXAMPLES, module.EXIT_CODES)
    p.add_argument("--version", action="version", version=f"%(prog)s {VERSION}")
    module.add_arguments(p)


def subcommand_parser(name: str) -> argparse.ArgumentParser:
    """The whole parser of one subcommand (``"sim"``, ``"bench faults"``), as ``formation NAME`` builds it."""
    words = name.split()
    nested = (words[0], words[1]) if len(words) == 2 else None
    module_name, summary = NESTED[nested] if nested in NESTED else SUBCOMMANDS[name]
    p = Parser(prog=f"formation {name}")
    configure(p, importlib.import_module(module_name), summary)
    return p


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the chosen subcommand's module is imported (others stay unloaded)."""
    parser = Parser(prog="formation", description=DESCRIPTION, epilog=epilog(EXAMPLES, EXIT_CODES),
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {VERSION}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if name == command:
            configure(p, importlib.import_module(module), help_text)
    return parser


def run_module(module: ModuleType, args: argparse.Namespace, prog: str) -> int:
    """``module.run(args)``; Ctrl-C anywhere in it is exit 130."""
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) >= 2 and (argv[0], argv[1]) in NESTED:
        name = f"{argv[0]} {argv[1]}"
        p = subcommand_parser(name)
        return run_module(importlib.import_module(NESTED[(argv[0], argv[1])][0]), p.parse_args(argv[2:]),
                          f"formation {name}")
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    return run_module(importlib.import_module(args._module), args, f"formation {args.command}")


if __name__ == "__main__":
    sys.exit(main())
