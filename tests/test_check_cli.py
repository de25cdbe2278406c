"""``formation check``: exit codes 0 / 1 / 2, one line per finding, --json."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from test_checks import BASE  # tests/ is on sys.path (pytest rootdir-relative import)

from formation.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper_as_printed.yaml"
LINE = re.compile(r"^(PASS|WARN|FAIL) [a-z0-9_]+: .+$")


@pytest.fixture
def good_file(tmp_path: Path) -> Path:
    path = tmp_path / "good.yaml"
    path.write_text(yaml.safe_dump(BASE), encoding="utf-8")
    return path


def test_consistent_config_exits_0(good_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(good_file)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 15 and all(LINE.match(x) for x in lines[:-1])
    assert lines[-1].startswith("ok: 13 passed, 1 warning(s), 0 failed")


def test_scenario1_passes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(ROOT / "configs" / "scenario1.yaml")]) == 0, capsys.readouterr().out


def test_paper_as_printed_fails_naming_its_problems(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(PAPER)]) == 1
    out = capsys.readouterr().out
    fails = {line.split(":")[0].split()[1]: line for line in out.splitlines() if line.startswith("FAIL ")}
    assert {"realizability", "eq17_upper_bound", "obstacle_wall", "eq16_lower_bound", "obstacle_floor",
            "navigation_speed", "initial_bounds", "infinitesimal_rigidity"} <= set(fails)
    assert "(1,0) d*=0.817 residual +0.346 m" in fails["realizability"]
    assert "rho_up(0) = d_low - d* <= 0" in fails["eq17_upper_bound"] and "-2.500 m" in fails["eq17_upper_bound"]
    assert "obstacle 3 at [30, 0, 12] reaches 37.811 m >= 36.500 m" in fails["obstacle_wall"]
    assert out.strip().splitlines()[-1].startswith("FAILED:")


def test_json_output_parses(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(PAPER), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert isinstance(data, list) and len(data) == 14
    assert all(set(d) == {"name", "severity", "detail", "values"} for d in data)
    by_name = {d["name"]: d for d in data}
    assert by_name["realizability"]["values"]["max_residual_m"] == pytest.approx(0.346, abs=0.005)
    edges = by_name["eq17_upper_bound"]["values"]["edges"]
    assert all(e["rho_up0_as_printed_m"] < 0 < e["rho_up0_corrected_m"] for e in edges)


def test_missing_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(tmp_path / "nope.yaml")]) == 2
    err = capsys.readouterr()
    assert "nope.yaml" in err.err and "cannot read file" in err.err and err.out == ""


def test_invalid_config_exits_2_naming_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = dict(BASE, formation=dict(BASE["formation"], rho_inf=0.5))  # misspelled key
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(bad), encoding="utf-8")
    assert main(["check", str(path)]) == 2
    assert "formation.rho_inf: unknown key" in capsys.readouterr().err
    path.write_text("name: [unclosed\n", encoding="utf-8")
    assert main(["check", str(path)]) == 2
    assert "not valid YAML" in capsys.readouterr().err
