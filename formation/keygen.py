"""``formation keygen FILE [--force]``: a MAVLink 2 signing key for ``formation sim/gcs/joystick --key``.

Writes 32 random bytes (``os.urandom``) to FILE, created with mode 0600 and ``O_EXCL`` (never through
a symlink or over an existing file; ``--force`` removes the old file first and then creates a new one
the same way). Prints a short fingerprint (the first 8 bytes of SHA-256 over the key, as 16 hex
digits) so two machines can compare keys without showing them; the key itself is never printed.

Exit codes: 0 written; 1 the file exists (without --force) or cannot be written.
"""

from __future__ import annotations

import argparse
import os
import sys

from mavio.keys import KEY_LEN, fingerprint


def write_key(path: str, force: bool = False) -> str:
    """Create the key file; returns its fingerprint. Raises FileExistsError / OSError."""
    if force:
        try:
            if os.path.islink(path) or os.path.isfile(path):
                os.unlink(path)
        except FileNotFoundError:
            pass
    key = os.urandom(KEY_LEN)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        view = memoryview(key)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        os.fsync(fd)
    except BaseException:
        os.close(fd)
        os.unlink(path)
        raise
    os.close(fd)
    return fingerprint(key)


DESCRIPTION = """\
Writes 32 random bytes to FILE with mode 0600, never through a symlink or over an existing file
(--force removes the old one first), and prints a short fingerprint so two machines can compare
keys without showing them. Give the same FILE to formation sim, gcs and joystick --key."""

EXAMPLES = (
    ("formation keygen swarm.key", "a new key"),
    ("formation keygen swarm.key --force", "replace it (every side needs the new one)"),
)

EXIT_CODES = (
    (0, "written"),
    (1, "the file exists (without --force) or cannot be written"),
    (2, "bad arguments"),
    (130, "Ctrl-C"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="where to write the 32-byte key (mode 0600)")
    p.add_argument("--force", action="store_true", help="replace an existing file")


def run(args: argparse.Namespace) -> int:
    try:
        fp = write_key(args.file, args.force)
    except FileExistsError:
        print(f"formation keygen: {args.file} exists; not overwritten (use --force to replace it)", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"formation keygen: cannot create {args.file}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"wrote a 32-byte MAVLink 2 signing key to {args.file} (mode 0600); fingerprint {fp}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``formation keygen ARGS`` in-process; returns the exit code."""
    from formation.cli import main as formation_main

    return formation_main(["keygen", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
