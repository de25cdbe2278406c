"""The command-line conventions, checked on every subcommand's parser (formation/cli.py's docstring):
one meaning per flag name, units in the names of physical quantities, a description, two examples and
the exit codes in every --help, --version, one-line exit-2 errors for malformed URLs on every CLI that
takes one, and exit 130 on Ctrl-C."""

from __future__ import annotations

import argparse
import os
import re
import select
import signal
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path

import pytest

from formation import cli

ROOT = Path(__file__).resolve().parents[1]
FORMATION = str(Path(sys.executable).with_name("formation"))
NAMES = [*cli.SUBCOMMANDS, *(" ".join(k) for k in cli.NESTED)]

#: numeric flags with no physical unit (counts, ids, indices, ports, seeds, ratios, probabilities)
UNITLESS = {"--count", "--seed", "--speedup", "--runs", "--real-time-runs", "--jobs", "--base-port",
            "--joystick-port", "--sysid", "--target", "--allow-sender", "--impair-vehicle", "--device",
            "--loss", "--duplicate", "--reorder", "--seeds", "--workers"}
UNIT_SUFFIX = re.compile(r"-(s|ms|m|hz|m-s|deg|rad|rad-s|deg-s)\Z")


def parsers() -> dict[str, argparse.ArgumentParser]:
    return {name: cli.subcommand_parser(name) for name in NAMES}


def options(p: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in p._actions for s in a.option_strings if s.startswith("--") and s not in ("--help",)}


def meaning(a: argparse.Action) -> tuple:
    """What a flag is: a switch, or a value of some type (URL, number, text) with its metavar."""
    if a.nargs == 0:
        return ("switch", type(a).__name__)
    kind = getattr(a.type, "__name__", None) if a.type is not None else "str"
    return ("value", kind, a.metavar, isinstance(a, argparse._AppendAction))


def test_no_flag_name_means_two_things_across_subcommands():
    seen: dict[str, dict[tuple, list[str]]] = {}
    for name, p in parsers().items():
        for flag, a in options(p).items():
            seen.setdefault(flag, {}).setdefault(meaning(a), []).append(name)
    clashes = {flag: m for flag, m in seen.items() if len(m) > 1 and flag != "--version"}
    assert clashes == {}
    # the names the issue fixed: --out is always a MAVLink output URL, --run-dir always a directory
    out = seen["--out"]
    assert list(out) == [("value", "URL", "URL", True)] and out[("value", "URL", "URL", True)] == ["sim"]
    assert list(seen["--run-dir"]) == [("value", "str", "DIR", False)]
    assert sorted(next(iter(seen["--run-dir"].values()))) == ["bench faults", "demo", "gcs", "sim", "simulate", "sweep"]


def test_every_url_flag_goes_through_the_url_parser():
    for name, p in parsers().items():
        for flag, a in options(p).items():
            if a.metavar == "URL":
                assert getattr(a.type, "__name__", "") == "URL", f"{name} {flag}"


def test_numeric_flags_carry_their_unit_in_the_name():
    missing, used = [], set()
    for name, p in parsers().items():
        for flag, a in options(p).items():
            if a.type not in (int, float) or a.choices is not None:
                continue
            if flag in UNITLESS:
                used.add(flag)
            elif not UNIT_SUFFIX.search(flag):
                missing.append(f"{name} {flag}")
    assert missing == []
    assert {"--count", "--seed", "--speedup", "--runs"} <= used  # the allow-list is in use (it may name more)


def test_the_scenario_is_the_positional_everywhere():
    for name, p in parsers().items():
        flags = options(p)
        assert not {"--world", "--config", "--script", "--scenario"} & set(flags), name
        positional = [a for a in p._actions if not a.option_strings and a.metavar == "SCENARIO"]
        if name in ("check", "simulate", "gcs", "sim", "demo", "joystick"):
            assert len(positional) == 1, name


@pytest.mark.parametrize("name", ["", *NAMES])
def test_every_help_has_a_description_two_examples_and_the_exit_codes(name):
    p = cli.build_parser() if not name else cli.subcommand_parser(name)
    text = p.format_help()
    assert "``" not in text and ":mod:" not in text and ":func:" not in text  # no docstring markup
    assert p.description and len(p.description) > 20
    examples = text.split("examples:\n", 1)[1].split("\n\n", 1)[0]
    commands = [ln for ln in examples.splitlines() if ln.startswith("  formation")]
    assert len(commands) >= 2
    assert all(c.strip().startswith(f"formation {name}".strip()) for c in commands) or not name
    codes = text.split("exit codes:\n", 1)[1]
    listed = {int(ln.split()[0]) for ln in codes.splitlines() if ln.strip() and ln.strip()[0].isdigit()}
    assert {2, 130} <= listed


@pytest.mark.parametrize("argv", [["--version"], ["sim", "--version"], ["gcs", "--version"],
                                  ["bench", "faults", "--version"], ["joystick", "--version"]])
def test_version_prints_the_package_version(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 0
    want = f"formation {' '.join(a for a in argv if a != '--version')} {version('formation')}".replace("  ", " ")
    assert capsys.readouterr().out.strip() == want


# -- malformed URLs: exit 2, one line naming the URL and what was expected ----------------------

@pytest.mark.parametrize("argv, url, expected", [
    (["sim", "--out", "tcpin:0.0.0.0:5760"], "tcpin:0.0.0.0:5760", "expected udpout:HOST:PORT"),
    (["sim", "--out", "udpout:127.0.0.1:x"], "udpout:127.0.0.1:x", "port 'x' is not an integer"),
    (["gcs", "configs/scenario1.yaml", "--vehicle", "udp://[::1]:14540"], "udp://[::1]:14540", "IPv6"),
    (["gcs", "configs/scenario1.yaml", "--joystick", "ftp:nowhere"], "ftp:nowhere", "unknown link type"),
    (["gcs", "configs/scenario1.yaml", "--forward", "udpout://0.0.0.0:14550"], "udpout://0.0.0.0:14550",
     "not send to it"),
    (["netem", "--listen", "udpout:127.0.0.1:1", "--to", "udpout:127.0.0.1:2"], "udpout:127.0.0.1:1",
     "expected udpin:HOST:PORT"),
    (["netem", "--listen", "udpin:127.0.0.1:1", "--to", "tcp:127.0.0.1:2"], "tcp:127.0.0.1:2",
     "expected udpout:HOST:PORT"),
    (["joystick", "--keyboard", "--to", "udpin://0.0.0.0:14600"], "udpin://0.0.0.0:14600",
     "expected udpout:HOST:PORT"),
])
def test_malformed_url_is_exit_2_with_one_line(argv, url, expected, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"formation {argv[0]}: error: " in err and repr(url) in err and expected in err


@pytest.mark.parametrize("argv", [["sim", "--out", "udpbcast:1.2.3.4"],
                                  ["gcs", "configs/scenario1.yaml", "--vehicle", "serial:///dev/ttyUSB0"],
                                  ["netem", "--listen", "udpin:127.0.0.1", "--to", "udpout:127.0.0.1:2"],
                                  ["joystick", "--to", "udpout:h:99999"]])
def test_malformed_url_in_a_process_is_exit_2_and_one_line(argv):
    r = subprocess.run([FORMATION, *argv], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and r.stderr.startswith(f"formation {argv[0]}: error: argument ")
    assert r.stdout == ""


# -- Ctrl-C: 130 ------------------------------------------------------------------------------

def _wait_for(proc: subprocess.Popen, stream, text: str, timeout_s: float = 60.0) -> str:
    seen = ""
    end = time.monotonic() + timeout_s
    fd = stream.fileno()
    while time.monotonic() < end and text not in seen:
        if proc.poll() is not None:
            break
        r, _, _ = select.select([fd], [], [], 0.5)
        if r:
            chunk = os.read(fd, 65536).decode(errors="replace")
            if not chunk:
                break
            seen += chunk
    return seen


def _sigint(argv: list[str], ready: str, stream_name: str) -> tuple[int, str]:
    proc = subprocess.Popen([FORMATION, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        seen = _wait_for(proc, getattr(proc, stream_name), ready)
        assert ready in seen, seen
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        for s in (proc.stdout, proc.stderr):
            if s is not None:
                s.close()
    return proc.returncode, seen


@pytest.mark.slow
def test_ctrl_c_exits_130_in_sim():
    code, _ = _sigint(["sim", "--count", "1", "--ports", "base", "--base-port", "27640"], "Ctrl-C to stop", "stdout")
    assert code == 130


@pytest.mark.slow
def test_ctrl_c_exits_130_in_gcs():
    # no vehicle answers: Ctrl-C while it waits for their heartbeats
    code, _ = _sigint(["gcs", "configs/scenario1.yaml", "--joystick", "none", "--discover-timeout-s", "60",
                       *[a for i in range(5) for a in ("--vehicle", f"udpout:127.0.0.1:{27650 + i}")]],
                      "connecting to 5 vehicles", "stderr")
    assert code == 130


@pytest.mark.slow
def test_ctrl_c_exits_130_in_netem():
    code, _ = _sigint(["netem", "--listen", "udp://:27660", "--to", "127.0.0.1:27661"], "Ctrl-C to stop", "stdout")
    assert code == 130


# -- the README shows only command lines that parse ------------------------------------------------

def readme_command_lines() -> list[list[str]]:
    """Every ``formation ...`` command in README.md's indented code blocks (continuations joined, comments
    and ``;``-separated commands split; lines with ``...`` placeholders skipped)."""
    import shlex

    lines, buf = [], ""
    for raw in (ROOT / "README.md").read_text(encoding="utf-8").splitlines():
        if not raw.startswith("    "):
            buf = ""
            continue
        text = buf + raw.strip()
        if text.endswith("\\"):
            buf = text[:-1] + " "
            continue
        buf = ""
        for part in text.split(" # ")[0].split(";"):
            part = part.strip().replace(".venv/bin/", "")
            if part.split()[:1] == ["formation"] and "..." not in part:
                lines.append(shlex.split(part)[1:])
    return lines


def test_every_command_line_in_the_readme_parses():
    cmds = readme_command_lines()
    assert len(cmds) >= 15
    for argv in cmds:
        if not argv or argv[0].startswith("-") or "--help" in argv or "--version" in argv:
            continue
        name = " ".join(argv[:2]) if tuple(argv[:2]) in cli.NESTED else argv[0]
        p = cli.subcommand_parser(name)
        p.parse_args(argv[len(name.split()):])  # exits 2 (failing the test) on a stale flag
