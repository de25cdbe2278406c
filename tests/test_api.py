"""The Python API (``import formation``, :mod:`formation.api`): every name's docstring example runs here
(a real in-process run, real simulated vehicles on 127.0.0.1 UDP flown by the ground station), the
package import stays cheap, and bad arguments are refused before anything opens."""

from __future__ import annotations

import asyncio
import doctest
import subprocess
import sys
from pathlib import Path

import pytest

import formation
import formation.api

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("gcs", "sim", "matplotlib", "numba")


def _loaded_after(code: str) -> list[str]:
    probe = (f"import sys\n{code}\n"
             f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r}))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return eval(out.stdout.splitlines()[-1])  # the printed list of module names


def test_import_formation_loads_no_simulator_ground_station_plots_or_numba() -> None:
    assert _loaded_after("import formation") == []
    # the readers and the scenario loader of the API do not pull them in either
    assert _loaded_after("import formation\nformation.load_scenario\nformation.RunDir\nformation.check_scenario") == []
    # `formation check` through the CLI neither
    assert _loaded_after("from formation.cli import main\nassert main(['check', 'configs/scenario1.yaml']) == 0") == []
    # ... while the ground station does (the probe itself works)
    assert "gcs" in _loaded_after("import formation.api\nimport gcs.cli")


def test_top_level_names_are_the_api_lazily() -> None:
    assert formation.__all__ == formation.api.__all__
    assert set(formation.__all__) <= set(dir(formation))
    for name in formation.__all__:
        assert getattr(formation, name) is getattr(formation.api, name)
    with pytest.raises(AttributeError, match="no attribute 'fly'"):
        formation.fly  # noqa: B018
    # no API name hides a module of the package (formation.simulate is the command's module)
    modules = {p.stem for p in (ROOT / "formation").glob("*.py")} | {p.name for p in (ROOT / "formation").iterdir()
                                                                     if (p / "__init__.py").exists()}
    assert not set(formation.__all__) & modules


def _doctests(name: str) -> list[doctest.DocTest]:
    obj = getattr(formation.api, name)
    tests = doctest.DocTestFinder(recurse=False).find(obj, f"formation.api.{name}", module=formation.api)
    return [t for t in tests if t.examples]


FLIGHT = {"fly_formation"}  # the example that flies simulated vehicles (a few seconds to tens of seconds)


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in FLIGHT else n
                                  for n in formation.__all__])
def test_docstring_example_runs(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each API name has an example in its docstring, and it does what it shows (paths relative to the
    repository root, as in the README)."""
    monkeypatch.chdir(ROOT)
    tests = _doctests(name)
    assert tests, f"formation.{name} has no docstring example"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for t in tests:
        runner.run(t)
    result = runner.summarize(verbose=False)
    assert result.failed == 0 and result.attempted >= 2


def test_readme_shows_the_docstring_examples() -> None:
    """The README's "Using it from Python" holds every line of every example (the same examples)."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Using it from Python", 1)[1].split("\n## ", 1)[0]
    for name in formation.__all__:
        for t in _doctests(name):
            for ex in t.examples:
                for line in ex.source.strip().splitlines():
                    assert line.strip() in section, f"formation.{name}: {line.strip()!r} is not in the README"


def test_flight_arguments_are_refused_before_anything_opens(tmp_path: Path) -> None:
    sc = formation.load_scenario(ROOT / "configs/scenario1.yaml")
    links = [f"udpout:127.0.0.1:{14540 + i}" for i in range(5)]
    with pytest.raises(ValueError, match="port 'x' is not an integer"):
        formation.fly_formation(sc, links[:4] + ["udpout:127.0.0.1:x"])
    with pytest.raises(ValueError, match="the same link is given twice"):
        formation.fly_formation(sc, links[:4] + links[:1])
    with pytest.raises(ValueError, match="no link for the 5 vehicles"):
        formation.fly_formation(sc, [])
    with pytest.raises(ValueError, match="list of link URLs"):
        formation.fly_formation(sc, "udpout:127.0.0.1:14540")
    with pytest.raises(ValueError, match="not a loopback address"):
        formation.fly_formation(sc, links, joystick="udpin:0.0.0.0:14600")
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(ValueError, match=r"already holds a run \(summary.json\)"):
        asyncio.run(formation.fly_formation_async(sc, links, run_dir=tmp_path))
    assert (tmp_path / "summary.json").read_text() == "{}"

    async def inside_a_loop() -> None:
        formation.fly_formation(sc, links)

    with pytest.raises(RuntimeError, match="await fly_formation_async"):
        asyncio.run(inside_a_loop())
    with pytest.raises(ValueError, match="model must be"):
        formation.simulate_scenario(sc, tmp_path / "s", model="rigid")
    assert not (tmp_path / "s").exists()


def test_run_dir_readers_name_the_missing_or_bad_file(tmp_path: Path) -> None:
    from rundir import RunDataError

    run = formation.RunDir(tmp_path)
    with pytest.raises(RunDataError, match="summary.json: file not found"):
        run.summary()
    (tmp_path / "trajectory.csv").write_text("t,id\n")
    with pytest.raises(RunDataError, match="trajectory.csv: line 1: expected header"):
        run.trajectory()
    (tmp_path / "events.jsonl").write_text('{"t_s": 1.0, "id": 0, "kind": "contact", "detail": {}}\n{oops\n')
    with pytest.raises(RunDataError, match="events.jsonl: not valid JSON lines"):
        run.events()
    (tmp_path / "events.log").write_text("a\nb\n")
    assert run.event_log() == ["a", "b"]
