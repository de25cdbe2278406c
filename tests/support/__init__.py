"""Test-only support code: the fuzzers' shared generator of hostile MAVLink and their drivers.

Not part of any runtime package (nothing under control/, scenario/, mavio/, rundir/, sim/, gcs/ or
formation/ may import it), so it may import anything: every package of ours, pytest, hypothesis.

Imported as ``support.*``: pytest puts ``tests/`` on ``sys.path`` (rootdir-relative "prepend" import
mode: ``tests/`` has a conftest.py and no ``__init__.py``), and the fuzz benchmarks insert ``tests/``
on ``sys.path`` themselves.

* :mod:`support.hostile` - the one generator: value pools, random fields / messages of any dialect
  class, frames, and every frame mutation, each defined once.
* :mod:`support.fuzz_sim` - the simulator's vehicle ports: frame factory, mutation kinds, an
  in-process ground station, state checks, campaigns.
* :mod:`support.fuzz_gcs` - the ground station's byte-level entry points: input kinds and a target.
"""
