"""The app layer: the ``formation`` command, and the Python API on top of everything else.

The Python API (:mod:`formation.api`; the README's "Using it from Python"), as top-level names:
``load_scenario`` and ``check_scenario`` (``formation check``), ``simulate_scenario`` (``formation
simulate``), ``simulated_vehicles`` and ``vehicle_urls`` (``formation sim``), ``fly_formation`` and
``fly_formation_async`` (``formation gcs``), ``RunDir`` (a run directory's readers)::

    import formation
    result = formation.simulate_scenario("configs/scenario1.yaml", "runs/s1")
    print(formation.RunDir("runs/s1").summary()["mission_complete"])

They load on first use (PEP 562), so ``import formation`` (and ``formation check``) pays for no sockets,
numba kernels or matplotlib; the simulator and the ground station are imported by the calls that need them.

The modules: ``api`` (the Python API), ``cli`` (the subcommands), ``check_cmd`` (``formation check``),
``simulate`` (in-process closed loop), ``demo`` (simulator + ground station + report), ``report``,
``metrics``, ``bench`` / ``bench_faults``, ``joystick*`` (the joystick tool), ``keygen``, ``progress``.

May import every package of ours; nothing of ours imports it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__all__ = ["RunDir", "check_scenario", "fly_formation", "fly_formation_async", "load_scenario",
           "simulate_scenario", "simulated_vehicles", "vehicle_urls"]

if TYPE_CHECKING:
    from formation.api import (
        RunDir,
        check_scenario,
        fly_formation,
        fly_formation_async,
        load_scenario,
        simulate_scenario,
        simulated_vehicles,
        vehicle_urls,
    )


def __getattr__(name: str) -> Any:
    # PEP 562: the API module (and what it imports: scenario, rundir, numpy) loads at the first use of a name
    if name in __all__:
        value = getattr(importlib.import_module("formation.api"), name)
        globals()[name] = value  # once loaded, a plain attribute
        return value
    raise AttributeError(f"module 'formation' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
