"""Reading a YAML file at the edge, with errors that name the file, the key and the problem.

One reader and one error shape for every file the project reads: scenarios (:mod:`scenario.load`),
vehicle models (:mod:`sim.params`) and joystick mappings (:mod:`formation.joystick_mapping`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


class KeyedFileError(ValueError):
    """A file that cannot be read or does not match its schema: ``path``, ``key`` ("" for the whole
    file) and ``problem``."""

    def __init__(self, path: str | Path, key: str, problem: str) -> None:
        self.path = str(path)
        self.key = key
        self.problem = problem
        super().__init__(f"{self.path}: {key}: {problem}" if key else f"{self.path}: {problem}")


def read_yaml(path: str | Path, error: type[KeyedFileError]) -> Any:
    """The parsed content of a YAML file; ``error`` (path, "", problem) when it cannot be read or parsed."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(p, "", f"cannot read file: {exc.strerror or exc}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise error(p, "", f"not valid YAML{at}: {getattr(exc, 'problem', exc)}") from exc
