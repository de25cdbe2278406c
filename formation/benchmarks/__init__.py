"""The benchmarks behind ``formation bench``: each module measures one area and returns rows of figures.

Part of the app layer: may import everything below it (control, scenario, mavio, rundir, sim, gcs) and
``formation``; nothing imports it but ``formation.bench``. Each module also runs on its own:
``python -m formation.benchmarks.<name>``. The long fuzz runs, which need the test support code, stay
scripts in the repository's ``benchmarks/`` folder.
"""
