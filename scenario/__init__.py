"""The scenario model: YAML -> typed frozen dataclasses -> the control spec and the vehicle world.

- ``model``  the frozen dataclasses (one per section of a scenario file), ``ConfigError``
- ``load``   YAML -> model, every problem naming the file, the key and what is wrong
- ``world``  the vehicle world the simulator flies in (origin, homes, true obstacles, fault timeline)
- ``adapt``  the only Scenario-to-arrays adapter: control spec, check spec, vehicle world, human input

Below ``sim`` and ``gcs``. May import: ``control`` (whose specs it builds), ``mavio`` (the geodetic
origin), ``rundir`` (the figure spec), the standard library, numpy, yaml. Never imports ``sim``, ``gcs`` or
``formation``.
"""

from scenario.adapt import (
    ScenarioRefused,
    check_scenario,
    check_spec,
    control_spec,
    controller_from_scenario,
    require_flyable,
)
from scenario.load import load_scenario, parse_scenario
from scenario.model import ConfigError, Scenario

__all__ = ["ConfigError", "Scenario", "ScenarioRefused", "check_scenario", "check_spec", "control_spec",
           "controller_from_scenario", "load_scenario", "parse_scenario", "require_flyable"]
