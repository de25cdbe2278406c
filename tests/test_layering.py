"""The package graph is a test: every import in every module (top-level, function-local and under
TYPE_CHECKING alike) points down the layers of the README's architecture section.

    formation (app: CLI, demo, simulate, report, bench, joystick)      nothing imports it
        |            \\
       gcs           sim            never each other: they meet only in MAVLink bytes
        |  \\        /  |
        |   view      |             the live 3D view (frames in, a page out): no mavio, gcs, sim
        |    |        |
        | scenario    |
        |  /   \\      |
     control  mavio  rundir         control, mavio, rundir import nothing of ours
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("control", "scenario", "mavio", "rundir", "view", "sim", "gcs", "formation")
#: what each package may import (besides itself, the standard library and third-party packages)
ALLOWED: dict[str, set[str]] = {
    "control": set(),
    "mavio": set(),
    "rundir": set(),
    "scenario": {"control", "mavio", "rundir"},
    # the live view's vocabulary and server: below gcs and sim (both hand it frames, as both write a run
    # directory), above the scenario it draws; it never imports mavio, gcs or sim, so it holds no link
    "view": {"control", "scenario", "rundir"},
    "sim": {"scenario", "mavio", "rundir", "view"},
    "gcs": {"control", "scenario", "mavio", "rundir", "view"},
    "formation": {"control", "scenario", "mavio", "rundir", "view", "sim", "gcs"},
}


def imported_packages(source: str, filename: str = "<string>") -> list[tuple[int, str]]:
    """(line, top-level package of ours) for every import statement in ``source``, wherever it is."""
    out = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: stays inside its own package
                continue
            names = [node.module or ""]
        elif (isinstance(node, ast.Call) and isinstance(node.func, (ast.Name, ast.Attribute))
              and getattr(node.func, "id", getattr(node.func, "attr", "")) in ("import_module", "__import__")
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            names = [node.args[0].value]  # importlib.import_module("gcs.x") counts too
        else:
            continue
        out += [(node.lineno, n.split(".")[0]) for n in names if n.split(".")[0] in OURS]
    return out


def violations(package: str, files: list[Path]) -> list[str]:
    allowed = ALLOWED[package] | {package}
    bad = []
    for f in files:
        for line, pkg in imported_packages(f.read_text(encoding="utf-8"), str(f)):
            if pkg not in allowed:
                bad.append(f"{f.relative_to(ROOT)}:{line}: {package} imports {pkg}")
    return bad


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_every_import_points_down_the_layers(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"{package}/ has no modules"
    assert violations(package, files) == []


def test_every_package_of_ours_is_in_the_graph() -> None:
    found = {p.parent.name for p in ROOT.glob("*/__init__.py")}  # tests/ and benchmarks/ are not packages
    assert found == set(ALLOWED)


def test_every_package_docstring_says_what_it_may_import() -> None:
    for package in ALLOWED:
        doc = ast.get_docstring(ast.parse((ROOT / package / "__init__.py").read_text(encoding="utf-8"))) or ""
        assert "may import" in doc.lower(), f"{package}/__init__.py: the docstring must say what it may import"


def test_the_checker_fails_on_an_upward_import(tmp_path: Path) -> None:
    """A test of the test: a gcs module importing the app layer (function-local, as the old upward
    imports were), a sim module importing gcs under TYPE_CHECKING, and control importing scenario by
    importlib are each caught; a relative import inside a package is not."""
    (tmp_path / "gcs").mkdir()
    bad_gcs = tmp_path / "gcs" / "bad.py"
    bad_gcs.write_text("def f():\n    from formation.metrics import summarize\n    return summarize\n")
    bad_sim = tmp_path / "sim.py"
    bad_sim.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import gcs.links\n")
    bad_control = tmp_path / "control.py"
    bad_control.write_text("import importlib\nm = importlib.import_module('scenario.model')\n")
    fine = tmp_path / "fine.py"
    fine.write_text("from . import sibling\nimport numpy\nfrom scenario import load_scenario\n")
    old_root = globals()["ROOT"]
    try:
        globals()["ROOT"] = tmp_path
        assert violations("gcs", [bad_gcs]) == ["gcs/bad.py:2: gcs imports formation"]
        assert violations("sim", [bad_sim]) == ["sim.py:3: sim imports gcs"]
        assert violations("control", [bad_control]) == ["control.py:2: control imports scenario"]
        assert violations("gcs", [fine]) == []
    finally:
        globals()["ROOT"] = old_root


def test_importing_the_ground_station_compiles_no_kernel() -> None:
    """Kernels load at an explicit warm-up (gcs.telemetry.warm_up, called by GroundStation and the CLI),
    never as a side effect of an import: a fresh interpreter imports every gcs module with no kernel
    compiled, then warm_up compiles (or loads) them."""
    import subprocess
    import sys

    code = ("import importlib, pkgutil, gcs\n"
            "for m in pkgutil.iter_modules(gcs.__path__): importlib.import_module('gcs.' + m.name)\n"
            "from gcs import telemetry\n"
            "ks = [v for v in vars(telemetry).values() if hasattr(v, 'signatures') and hasattr(v, 'py_func')]\n"
            "assert ks, 'no numba kernels found'\n"
            "print(sum(len(k.signatures) for k in ks), end=' ')\n"
            "telemetry.warm_up()\n"
            "print(sum(len(k.signatures) for k in ks))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    before, after = (int(x) for x in out.stdout.split())
    assert before == 0 and after > 0
