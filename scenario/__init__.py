"""The scenario model: YAML -> typed frozen dataclasses -> the control spec and the vehicle world.

The only Scenario-to-arrays adapter in the tree. Below ``sim`` and ``gcs``.
May import: ``control`` (for the control spec it builds), the standard library, numpy, yaml.
Never imports ``sim``, ``gcs``, ``mavio``, ``rundir`` or ``formation``.
"""
