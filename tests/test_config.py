"""Scenario files: every bad input names the file, the key and the problem."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from scenario import ConfigError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["scenario1", "scenario2", "obstacle_push", "paper_as_printed"])
def test_shipped_configs_load(name: str) -> None:
    s = load_scenario(ROOT / "configs" / f"{name}.yaml")
    assert s.n_vehicles == 5 and len(s.navigation.waypoints_m) == 3


def _raw() -> dict:
    return yaml.safe_load((ROOT / "configs" / "scenario1.yaml").read_text())


def _mutate(path: list, value) -> dict:
    raw = copy.deepcopy(_raw())
    node = raw
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return raw


@pytest.mark.parametrize("path,value,key,problem", [
    (["workspace", "radius_m"], -1, "workspace.radius_m", "must be > 0"),
    (["workspace", "radius_m"], "big", "workspace.radius_m", "must be a number"),
    (["workspace", "colour"], "red", "workspace.colour", "unknown key"),
    (["navigation", "waypoints_m"], [[1, 2]], "navigation.waypoints_m[0]", "list of 3"),
    (["navigation", "k"], 1.0, "navigation.k", "must be > 1"),
    (["navigation", "start_m"], KeyError, "navigation.start_m", "required key is missing"),
    (["formation", "edges"], [[0, 0, 1.0]], "formation.edges[0]", "two different"),
    (["formation", "edges"], [[0, 1, 1.0], [1, 0, 2.0]], "formation.edges[1]", "listed twice"),
    (["formation", "feedforward"], "none", "formation.feedforward", "must be one of"),
    (["vehicles", "count"], 4, "vehicles.count", "formation.edges name 5"),
    (["vehicles", "system_ids"], [1, 1, 2, 3, 4], "vehicles.system_ids", "unique"),
    (["origin", "latitude_deg"], 95.0, "origin.latitude_deg", "within"),
    (["human", "profile"], [{"t_s": 0, "duration_s": 5, "velocity_m_s": [9, 0, 0]}], "human.profile[0].velocity_m_s",
     "exceeds"),
    (["human", "clearance_band_m"], [2.0, 1.0], "human.clearance_band_m", "low < high"),
])
def test_bad_values_are_named(path, value, key, problem) -> None:
    with pytest.raises(ConfigError, match=problem) as info:
        parse_scenario(_mutate(path, value), "bad.yaml")
    assert info.value.key == key
    assert str(info.value).startswith("bad.yaml: ")


def test_unreadable_and_invalid_yaml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML at line"):
        load_scenario(bad)
    bad.write_text("- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_scenario(bad)


def test_config_objects_are_frozen(scenario1) -> None:
    with pytest.raises(AttributeError):
        scenario1.navigation.k = 3  # type: ignore[misc]


def test_nested_bench_faults_command_is_routed(capsys) -> None:
    from formation.cli import main

    with pytest.raises(SystemExit) as info:
        main(["bench", "faults", "--help"])
    assert info.value.code == 0
    assert "formation bench faults" in capsys.readouterr().out


@pytest.mark.parametrize("fault,key,problem", [
    ({"t_s": 1.0, "kind": "motor", "vehicle": 0, "motor": 4}, "faults[0].motor", "must be a rotor index 0..3, got 4"),
    ({"t_s": 1.0, "kind": "motor", "vehicle": 0, "motor": 1, "thrust_factor": 1.5}, "faults[0].thrust_factor",
     "must be within 0..1"),
    ({"t_s": 1.0, "kind": "mode", "vehicle": 0}, "faults[0].mode", "must be a mode name"),
    ({"t_s": 1.0, "kind": "gust", "duration_s": 2.0}, "faults[0].velocity_m_s", "is required for a gust"),
    ({"t_s": 1.0, "kind": "gust", "velocity_m_s": [1, 0, 0]}, "faults[0].duration_s", "is required for a gust"),
    ({"t_s": 1.0, "kind": "silent"}, "faults[0].vehicle", "is required for a silent fault"),
    ({"t_s": 1.0, "kind": "silent", "vehicle": 5}, "faults[0].vehicle", "must be a vehicle index 0..4, got 5"),
    ({"t_s": -1.0, "kind": "silent", "vehicle": 1}, "faults[0].t_s", "must be >= 0"),
    ({"t_s": 1.0, "kind": "melt", "vehicle": 1}, "faults[0].kind", "must be one of silent, motor, mode, gust"),
])
def test_bad_faults_name_their_key(fault: dict, key: str, problem: str) -> None:
    raw = _raw()
    raw["faults"] = [fault]
    with pytest.raises(ConfigError, match=problem) as exc:
        parse_scenario(raw, "f.yaml")
    assert exc.value.key == key


def test_a_fault_built_in_code_is_checked_like_one_from_a_file() -> None:
    from scenario.model import Fault, FaultError

    with pytest.raises(FaultError, match=r"fault at t = 2.0 s: motor must be a rotor index 0..3, got 7"):
        Fault(2.0, "motor", 0, motor=7)
    with pytest.raises(ValueError, match="velocity_m_s is required for a gust"):
        Fault(2.0, "gust", None, 1.0)
    assert Fault(2.0, "mode", 1, mode="loiter").mode == "LOITER"
    assert Fault(2.0, "motor", 1, motor=2).thrust_factor == 0.0
