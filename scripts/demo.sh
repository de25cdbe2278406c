#!/usr/bin/env bash
# Set up .venv (if needed) and run the main demo: five simulated quadrotors, the ground station and the
# scripted joystick of scenario 2. Extra arguments go to `formation demo` (e.g. `1` for scenario 1).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
.venv/bin/python -m pip install -q -e .
# the ground station's compiled kernels: built once on a new checkout (about 15 s), then cached on disk
.venv/bin/python -c "from gcs.telemetry import warm_up; warm_up()"
exec .venv/bin/formation demo "$@"
