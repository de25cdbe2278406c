"""The run directory: its schema (file names, CSV columns), its writers and its readers.

Used by the simulator's truth log, the ground station, the in-process runs and the report.
May import: the standard library, numpy. Never imports anything else of ours.
"""
