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
    assert len(lines) == 20 and all(LINE.match(x) for x in lines[:-1])
    assert lines[-1].startswith("ok: 18 passed, 1 warning(s), 0 failed")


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
    assert isinstance(data, list) and len(data) == 19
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


# ---------------------------------------------------------------------------------------------
# physical consistency, and the commands that fly refuse what `formation check` fails

SHIPPED = ["scenario1", "scenario2", "obstacle_push"]


def _shipped_with(tmp_path: Path, name: str, section: str, key: str, value: object) -> Path:
    raw = yaml.safe_load((ROOT / "configs" / f"{name}.yaml").read_text())
    raw.setdefault(section, {})[key] = value
    path = tmp_path / f"{name}-{key}.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    return path


@pytest.fixture
def touching(tmp_path: Path) -> Path:
    """Scenario 1 with the old d_low 0.5: below the contact distance 0.8 m."""
    return _shipped_with(tmp_path, "scenario1", "formation", "d_low_m", 0.5)


@pytest.fixture
def drifting(tmp_path: Path) -> Path:
    """Scenario 1 with a 3 s setpoint timeout: flying blind, vehicles drift farther than the spacing."""
    return _shipped_with(tmp_path, "scenario1", "safety", "setpoint_timeout_s", 3.0)


def _fails(out: str) -> dict[str, str]:
    return {line.split(":")[0].split()[1]: line for line in out.splitlines() if line.startswith("FAIL ")}


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_configs_pass_the_physical_checks(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(ROOT / "configs" / f"{name}.yaml")]) == 0
    out = capsys.readouterr().out
    for check in ("contact_distance", "position_uncertainty", "detection_before_timeout", "blind_flight_gcs_lost",
                  "blind_flight_vehicle_lost"):
        assert f"PASS {check}: " in out
    # S = 3.062 - 1.1 - 0.8 - 0.679 (d* - rho_inf - d_c - u on a leader edge of the 5 m tetrahedron)
    assert "0.460 m <= S = 0.483 m" in out and "0.285 m <= S = 0.483 m" in out


def test_paper_as_printed_fails_the_contact_check(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(PAPER)]) == 1
    assert "d_low - u = 0.5 - 0.000 = 0.500 m < d_c + m = 0.8 + 0.1 = 0.900 m" in \
        _fails(capsys.readouterr().out)["contact_distance"]


def test_check_fails_d_low_below_contact(touching: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(touching)]) == 1
    fails = _fails(capsys.readouterr().out)
    assert set(fails) == {"contact_distance"}
    assert "d_low - u = 0.5 - 0.679 = -0.179 m < d_c + m = 0.8 + 0.1 = 0.900 m" in fails["contact_distance"]


def test_check_fails_blind_flight_beyond_spacing(drifting: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(drifting)]) == 1
    fails = _fails(capsys.readouterr().out)
    assert set(fails) == {"blind_flight_gcs_lost"}
    assert "D = v_rel (T_sp + v_max/a_b) = 0.2 x (3 + 3/2.5) = 0.840 m > S = 0.483 m" in fails["blind_flight_gcs_lost"]


def test_simulate_refuses_a_failing_scenario(touching: Path, drifting: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    for path, check in ((touching, "contact_distance"), (drifting, "blind_flight_gcs_lost")):
        out = tmp_path / f"sim-{check}"
        assert main(["simulate", str(path), "--run-dir", str(out), "--no-plots", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert f"fails formation check ({check})" in err and "nothing was started" in err
        assert not out.exists()


def test_demo_refuses_a_failing_scenario(touching: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    assert main(["demo", str(touching), "--run-dir", str(out), "--quiet", "--timeout-s", "5"]) == 2
    err = capsys.readouterr().err
    assert "fails formation check (contact_distance)" in err and "0.900 m" in err
    assert not out.exists()  # nothing started: no run directory, no simulator log


def test_gcs_refuses_a_failing_scenario(touching: Path, drifting: Path, tmp_path: Path) -> None:
    import subprocess
    import sys

    formation = str(Path(sys.executable).with_name("formation"))
    for path, check in ((touching, "contact_distance"), (drifting, "blind_flight_gcs_lost")):
        out = tmp_path / f"gcs-{check}"
        r = subprocess.run([formation, "gcs", str(path), "--run-dir", str(out), "--joystick", "none",
                            "--discover-timeout-s", "1", "--vehicle", "udpout:127.0.0.1:26399"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr  # ExitCode.USAGE: bad scenario, nothing opened
        assert f"fails formation check ({check})" in r.stderr and "nothing was started" in r.stderr
        assert not out.exists()
