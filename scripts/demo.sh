#!/usr/bin/env bash
# Set up .venv (if needed) and run the main demo. Extra arguments go to the demo command.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
.venv/bin/python -m pip install -q -e .
if .venv/bin/formation demo --help >/dev/null 2>&1; then
    exec .venv/bin/formation demo "$@"
fi
# until the multi-process demo exists: the in-process closed loop of scenario 1
exec .venv/bin/formation simulate configs/scenario1.yaml --out runs/simulate-scenario1 "$@"
