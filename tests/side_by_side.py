"""Independent end-to-end runs side by side, for module- and session-scoped fixtures.

The runs are flights paced by a simulated clock (simulator and ground station as processes, or
fake vehicles that mostly sleep), so they wait far more than they compute: a few of them share the
two cores without changing their figures. Each run keeps its own ports and directory; each test
still asserts on the outcome of its own run, and a run's exception is raised in the test that reads
it (not in the fixture, so one failed run fails only the tests that use it).

With ``pin=True`` (Linux) each run gets a core of its own for its duration: the worker thread binds
itself to a free core before it starts the run, so every process and thread the run starts inherits
that core. A flight at speed-up K turns a wall-clock hiccup of its ground station or simulator into
K times as much vehicle time, and a ground station that stalls for ~1/K s declares its vehicles lost
(stale_telemetry_s = 1 s); on its own core a run never waits for the other run's processes (the next
run's start-up on the other core included), only for what else runs on the machine.

Runs must not print: the output of a worker thread would land in whichever test pytest is capturing
at the time. Return what the test should print instead.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import queue
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest


class Runs:
    """Start ``jobs`` (name -> no-argument callable) on ``workers`` threads, in the order given
    (give the longest first); ``runs[name]`` waits for that run and returns its result.

    ``processes=True``: on worker processes instead (spawned: no fork of a threaded pytest), for runs
    that compute in this interpreter (an asyncio ground station with fake vehicles), which threads
    would make share one GIL. The jobs must then pickle (``functools.partial`` of a module-level
    function of a test module, picklable arguments) and so must their results."""

    def __init__(self, jobs: dict[str, Callable[[], Any]], workers: int, processes: bool = False,
                 pin: bool = False) -> None:
        n = max(1, min(workers, len(jobs)))
        if processes:
            self._pool: Executor = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
        else:
            self._pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="side-by-side")
        self._cores: queue.Queue[int] | None = None
        if pin and not processes and hasattr(os, "sched_setaffinity"):
            cores = sorted(os.sched_getaffinity(0))
            if len(cores) >= n:  # one core per worker, or no pinning
                self._all = set(cores)
                self._cores = queue.Queue()
                for c in cores[:n]:
                    self._cores.put(c)
        run = (lambda fn: fn) if processes else (lambda fn: functools.partial(self._run, fn))
        self._futures: dict[str, Future] = {name: self._pool.submit(run(fn)) for name, fn in jobs.items()}

    def _run(self, fn: Callable[[], Any]) -> Any:
        if self._cores is None:
            return fn()
        core = self._cores.get()
        os.sched_setaffinity(0, {core})  # this thread only (Linux); what it starts inherits it
        try:
            return fn()
        finally:
            os.sched_setaffinity(0, self._all)
            self._cores.put(core)

    def __getitem__(self, name: str) -> Any:
        if name not in self._futures:
            raise KeyError(f"run {name!r} was not started (its test was not selected?)")
        return self._futures[name].result()

    def close(self) -> None:
        """Wait for every run: each one stops the processes it started (and has its own timeout)."""
        self._pool.shutdown(wait=True)

    def __enter__(self) -> Runs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wanted(request: pytest.FixtureRequest, test_file: str, run_of: Callable[[pytest.Item], Iterable[str]]) -> set[str]:
    """Names of the runs that the session's selected tests in ``test_file`` (pass ``__file__``) read,
    ``run_of(item)`` each: a fixture starts only those, so ``-k one_test`` does not fly the whole module."""
    path = Path(test_file).resolve()
    return {name for item in request.session.items if Path(item.path).resolve() == path for name in run_of(item)}
