from __future__ import annotations

import functools
from pathlib import Path

import pytest
from side_by_side import Runs

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture(scope="session")
def scenario1():
    from scenario import load_scenario

    return load_scenario(CONFIGS / "scenario1.yaml")


# -- background runs ----------------------------------------------------------------------------
# A test marked ``@pytest.mark.background("fn")`` reads the result of ``fn(directory)``, a function of
# its own module given a new temporary directory: a run that is long in wall time but needs little CPU
# (a flight at speed-up 1). Every such run starts in a thread when the session starts, and the tests
# that read one run last, so the run overlaps the rest of the session instead of adding its wall time
# to it. (The directory is made here, in the main thread: pytest's TempPathFactory is not thread-safe.)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    late = [item for item in items if item.get_closest_marker("background")]
    if late:
        items[:] = [item for item in items if not item.get_closest_marker("background")] + late


def _background_fn(item: pytest.Item) -> str:
    return item.get_closest_marker("background").args[0]


def _background_key(item: pytest.Item) -> str:
    return f"{item.module.__name__}.{_background_fn(item)}"


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels() -> None:
    """The ground station's numba kernels, compiled (or loaded from the on-disk cache) once, before any
    test or background run starts ground stations of its own in parallel: on a fresh checkout that
    takes about 15 s, which several processes compiling at once would multiply."""
    from gcs.telemetry import warm_up

    warm_up()


@pytest.fixture(scope="session", autouse=True)
def _background_runs(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
                     _compiled_kernels: None):
    jobs = {}
    for item in request.session.items:
        if item.get_closest_marker("background"):
            key = _background_key(item)
            if key not in jobs:
                fn = getattr(item.module, _background_fn(item))
                jobs[key] = functools.partial(fn, tmp_path_factory.mktemp(_background_fn(item)))
    with Runs(jobs, workers=len(jobs)) as runs:  # (waits for them at the end of the session)
        yield runs


@pytest.fixture
def background(request: pytest.FixtureRequest, _background_runs: Runs):
    """The result of the background run named by this test's ``background`` marker (waits for it)."""
    return _background_runs[_background_key(request.node)]
