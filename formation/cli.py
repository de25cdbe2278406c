"""The ``formation`` command: one entry point, one module per subcommand.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int`` (the exit code).
Modules are imported lazily so that ``formation check`` does not pay for matplotlib or sockets.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "check": ("formation.check_cmd", "check a scenario config against the paper's assumptions"),
    "simulate": ("formation.simulate", "fly a scenario in-process (no network) and write a run directory"),
    "sim": ("sim.cli", "run simulated MAVLink quadrotors on UDP ports"),
    "gcs": ("gcs.cli", "fly the formation over MAVLink"),
    "netem": ("sim.netem", "UDP relay that impairs a link (loss, outages, delay, jitter, duplicates, reordering)"),
    "report": ("formation.report", "draw the plots of a run directory"),
    "demo": ("formation.demo", "fly the paper's mission with simulated vehicles, the ground station and the joystick"),
    "bench": ("formation.bench", "benchmarks against the tools users would pick instead ('bench faults': fault runs)"),
    "keygen": ("formation.keygen", "create a MAVLink 2 signing key file (32 bytes, mode 0600)"),
    "joystick": ("formation.joystick", "send MANUAL_CONTROL from a gamepad, the keyboard or a script"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the chosen subcommand's module is imported (others stay unloaded)."""
    parser = argparse.ArgumentParser(prog="formation", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if name == command:
            importlib.import_module(module).add_arguments(p)
    return parser


# two-word commands that live in their own module: `formation bench faults ...`
NESTED: dict[tuple[str, str], tuple[str, str]] = {
    ("bench", "faults"): ("formation.bench_faults", "short fault scenarios: missions, bound breaches, contacts"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) >= 2 and (argv[0], argv[1]) in NESTED:
        module_name, help_text = NESTED[(argv[0], argv[1])]
        p = argparse.ArgumentParser(prog=f"formation {argv[0]} {argv[1]}", description=help_text)
        module = importlib.import_module(module_name)
        module.add_arguments(p)
        try:
            return int(module.run(p.parse_args(argv[2:])) or 0)
        except KeyboardInterrupt:
            return 130
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
