from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture(scope="session")
def scenario1():
    from formation.config import load_scenario

    return load_scenario(CONFIGS / "scenario1.yaml")
