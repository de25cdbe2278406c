"""The scenario model: YAML -> typed frozen dataclasses -> the control spec and the vehicle world.

- ``model``  the frozen dataclasses (one per section of a scenario file), ``ConfigError``
- ``load``   YAML -> model, every problem naming the file, the key and what is wrong
- ``adapt``  the only Scenario-to-arrays adapter: control spec, check spec, scripted human input

Below ``sim`` and ``gcs``. May import: ``control`` (whose specs it builds), the standard library,
numpy, yaml. Never imports ``sim``, ``gcs``, ``rundir`` or ``formation``.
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
