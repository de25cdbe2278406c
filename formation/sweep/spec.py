"""What a sweep flies: the grid of ``--set`` values, the seeded ``--perturb`` draws, one :class:`RunSpec` each.

``--set KEY=V1,V2,...`` or ``--set KEY=A:B:N`` (N values from A to B, both included) sweeps one scenario
key (dotted, as in the YAML: ``formation.k_e``); several ``--set`` make a full grid. Every grid point is
parsed by the scenario loader before anything flies, so a bad key or value fails at once, named.

``--perturb KIND:FIELD=RANGE,...`` draws per run; RANGE is ``A:B`` (uniform) or a number (fixed); a field
left out takes the default below. Kinds and fields:

- ``wind``: ``speed`` m/s (default 0), ``dir`` deg, where it blows FROM, clockwise from north
  (default 0:360), ``gust`` gust standard deviation m/s per axis (default 0);
- ``link``: ``loss`` probability per packet (default 0), ``delay`` ms (default 0), ``jitter`` ms (default 0);
- ``start``: ``error`` m, each vehicle's initial hover position moved this far in a random direction;
- ``noise``: ``sigma`` m, white noise per axis on the positions the law sees (in-process) or the
  simulator's reported positions (``formation sim --gps-noise-m``, mavlink);
- ``fault``: ``kind`` one of ``follower-silent``, ``leader-silent``, ``motor`` or several joined by ``|``
  (picked at random), ``t`` s (in-process: after engagement; mavlink: simulator time, take-off included;
  default 20:40), ``thrust`` the motor's thrust factor (default 0.3); the vehicle (a random follower) and
  the rotor are drawn too;
- ``human``: one scripted human segment: ``speed`` m/s (default 1), ``t`` s (default 10:30), ``duration``
  s (default 5), horizontal, in a random direction.

The same seed draws the same perturbations at every grid point (common random numbers: the grid values
are compared under the same disturbances).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from scenario import ConfigError, Scenario, parse_scenario


class SweepSpecError(ValueError):
    """A bad --set or --perturb argument; the message names the key or field."""


FAULT_KINDS = ("follower-silent", "leader-silent", "motor")
PERTURB_FIELDS: dict[str, dict[str, tuple[float, float] | str]] = {
    "wind": {"speed": (0.0, 0.0), "dir": (0.0, 360.0), "gust": (0.0, 0.0)},
    "link": {"loss": (0.0, 0.0), "delay": (0.0, 0.0), "jitter": (0.0, 0.0)},
    "start": {"error": (0.0, 0.0)},
    "noise": {"sigma": (0.0, 0.0)},
    "fault": {"kind": "follower-silent", "t": (20.0, 40.0), "thrust": (0.3, 0.3)},
    "human": {"speed": (1.0, 1.0), "t": (10.0, 30.0), "duration": (5.0, 5.0)},
}
LIMITS = {("link", "loss"): (0.0, 1.0), ("fault", "thrust"): (0.0, 1.0)}


@dataclass(frozen=True)
class Perturbation:
    kind: str
    fields: dict[str, Any]  # field -> (lo, hi) or, for fault.kind, a tuple of names

    def text(self) -> str:
        parts = []
        for k, v in self.fields.items():
            parts.append(f"{k}={'|'.join(v)}" if k == "kind" else f"{k}={_range_text(v)}")
        return f"{self.kind}:" + ",".join(parts)


def _range_text(v: tuple[float, float]) -> str:
    return f"{v[0]:g}" if v[0] == v[1] else f"{v[0]:g}:{v[1]:g}"


def parse_set(text: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2`` or ``KEY=A:B:N`` -> (key, values)."""
    key, eq, rest = text.partition("=")
    key = key.strip()
    if not eq or not key or not rest.strip():
        raise SweepSpecError(f"--set {text!r}: expected KEY=V1,V2,... or KEY=A:B:N")
    if any(not part for part in key.split(".")):
        raise SweepSpecError(f"--set {text!r}: key {key!r} is not a dotted scenario key like formation.k_e")
    items = _split_top(rest)
    if ":" in rest and len(items) == 1 and not rest.lstrip().startswith(("[", "{")):
        parts = rest.split(":")
        if len(parts) != 3:
            raise SweepSpecError(f"--set {key}: a range is A:B:N (N values from A to B), got {rest!r}")
        try:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise SweepSpecError(f"--set {key}: a range is A:B:N with numbers A, B and a count N, got {rest!r}"
                                 ) from None
        if n < 1 or not (math.isfinite(a) and math.isfinite(b)):
            raise SweepSpecError(f"--set {key}: N must be >= 1 and A, B finite, got {rest!r}")
        return key, [float(x) for x in np.linspace(a, b, n)]
    values = []
    for item in items:
        if not item.strip():
            raise SweepSpecError(f"--set {key}: empty value in {rest!r}")
        try:
            values.append(yaml.safe_load(item))
        except yaml.YAMLError:
            raise SweepSpecError(f"--set {key}: {item!r} is not a YAML value") from None
    return key, values


def _split_top(text: str) -> list[str]:
    """Split on commas outside brackets: ``[1, 2],[3, 4]`` -> two values."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return out


def parse_perturb(text: str) -> Perturbation:
    kind, colon, rest = text.partition(":")
    kind = kind.strip()
    if kind not in PERTURB_FIELDS:
        raise SweepSpecError(f"--perturb {text!r}: unknown kind {kind!r}; known: {', '.join(PERTURB_FIELDS)}")
    allowed = PERTURB_FIELDS[kind]
    out: dict[str, Any] = dict(allowed)
    if kind == "fault":
        out["kind"] = ("follower-silent",)
    if not colon or not rest.strip():
        if kind not in ("fault", "human"):
            raise SweepSpecError(f"--perturb {kind}: give at least one field: {kind}:"
                                 + ",".join(f"{f}=A:B" for f in allowed))
        rest = ""
    for item in filter(None, (s.strip() for s in rest.split(","))):
        name, eq, value = item.partition("=")
        name = name.strip()
        if name not in allowed:
            raise SweepSpecError(f"--perturb {kind}: unknown field {name!r}; {kind} takes {', '.join(allowed)}")
        if not eq or not value.strip():
            raise SweepSpecError(f"--perturb {kind}.{name}: expected {name}=A:B or {name}=VALUE")
        if kind == "fault" and name == "kind":
            names = tuple(v.strip() for v in value.split("|"))
            bad = [v for v in names if v not in FAULT_KINDS]
            if bad:
                raise SweepSpecError(f"--perturb fault.kind: unknown {bad}; known: {'|'.join(FAULT_KINDS)}")
            out["kind"] = names
            continue
        out[name] = _parse_range(f"{kind}.{name}", value, LIMITS.get((kind, name)))
    return Perturbation(kind, out)


def _parse_range(where: str, value: str, limits: tuple[float, float] | None) -> tuple[float, float]:
    parts = value.split(":")
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        raise SweepSpecError(f"--perturb {where}: expected a number or A:B, got {value!r}") from None
    if len(nums) not in (1, 2) or not all(math.isfinite(x) for x in nums):
        raise SweepSpecError(f"--perturb {where}: expected a number or A:B, got {value!r}")
    lo, hi = nums[0], nums[-1]
    if hi < lo:
        raise SweepSpecError(f"--perturb {where}: A:B needs A <= B, got {value!r}")
    if lo < 0 and not where.endswith(".dir"):
        raise SweepSpecError(f"--perturb {where}: must be >= 0, got {value!r}")
    if limits is not None and (lo < limits[0] or hi > limits[1]):
        raise SweepSpecError(f"--perturb {where}: must lie within {limits[0]:g}..{limits[1]:g}, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class Drawn:
    """One run's perturbations, as flat named numbers (the Parquet columns ``p.*``)."""

    values: dict[str, Any] = field(default_factory=dict)


def draw(perturbations: list[Perturbation], seed: int, n_vehicles: int) -> dict[str, Any]:
    """The seeded draw of every perturbation for one run: flat {name: value} (floats, ints, strings, and the
    per-vehicle start errors as a list)."""
    rng = np.random.default_rng([int(seed), 0x5EED])
    out: dict[str, Any] = {}

    def u(r: tuple[float, float]) -> float:
        return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])

    for p in perturbations:
        f = p.fields
        if p.kind == "wind":
            out["wind_speed_m_s"], out["wind_from_deg"], out["gust_std_m_s"] = u(f["speed"]), u(f["dir"]), u(f["gust"])
        elif p.kind == "link":
            out["link_loss"], out["link_delay_ms"], out["link_jitter_ms"] = u(f["loss"]), u(f["delay"]), u(f["jitter"])
        elif p.kind == "start":
            err = u(f["error"])
            d = rng.normal(size=(n_vehicles, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            out["start_error_m"] = err
            out["start_offsets_m"] = (err * d).round(6).tolist()
        elif p.kind == "noise":
            out["noise_sigma_m"] = u(f["sigma"])
        elif p.kind == "fault":
            kind = str(f["kind"][int(rng.integers(len(f["kind"])))])
            out["fault_kind"] = kind
            out["fault_t_s"] = round(u(f["t"]), 3)
            out["fault_vehicle"] = 0 if kind == "leader-silent" else int(rng.integers(1, n_vehicles))
            out["fault_motor"] = int(rng.integers(4))
            out["fault_thrust"] = u(f["thrust"])
        elif p.kind == "human":
            ang = float(rng.uniform(0.0, 2.0 * math.pi))
            sp = u(f["speed"])
            out["human_t_s"], out["human_duration_s"] = round(u(f["t"]), 3), u(f["duration"])
            out["human_vx_m_s"], out["human_vy_m_s"] = sp * math.cos(ang), sp * math.sin(ang)
    return out


def set_key(data: dict[str, Any], key: str, value: Any) -> None:
    """data[a][b][c] = value for key 'a.b.c' (sections created when missing; the loader judges them)."""
    parts = key.split(".")
    node = data
    for p in parts[:-1]:
        nxt = node.get(p)
        if nxt is None:
            nxt = node[p] = {}
        if not isinstance(nxt, dict):
            raise SweepSpecError(f"--set {key}: {p} is not a section of the scenario")
        node = nxt
    node[parts[-1]] = value


def scenario_data(base: dict[str, Any], params: dict[str, Any], drawn: dict[str, Any], mode: str
                  ) -> dict[str, Any]:
    """The scenario mapping one run flies: the base file with its --set values and the drawn perturbations
    that are scenario keys (start errors, faults, the human segment)."""
    data = copy.deepcopy(base)
    for key, value in params.items():
        set_key(data, key, value)
    if "start_offsets_m" in drawn:
        offs = data.get("formation", {}).get("offsets_m")
        if offs is None:
            raise SweepSpecError("--perturb start: the scenario has no formation.offsets_m to move")
        data["formation"]["offsets_m"] = [[a + b for a, b in zip(o, e, strict=True)]
                                          for o, e in zip(offs, drawn["start_offsets_m"], strict=True)]
    if "fault_kind" in drawn:
        kind, t, veh = drawn["fault_kind"], drawn["fault_t_s"], drawn["fault_vehicle"]
        fault: dict[str, Any] = {"t_s": t, "vehicle": veh}
        if kind == "motor":
            fault.update(kind="motor", motor=drawn["fault_motor"], thrust_factor=round(drawn["fault_thrust"], 6))
        else:
            fault["kind"] = "silent"
        data["faults"] = list(data.get("faults") or []) + [fault]
    if "human_t_s" in drawn:
        seg = {"t_s": drawn["human_t_s"], "duration_s": drawn["human_duration_s"],
               "velocity_m_s": [drawn["human_vx_m_s"], drawn["human_vy_m_s"], 0.0]}
        data.setdefault("human", {})
        data["human"]["profile"] = list(data["human"].get("profile") or []) + [seg]
    if mode == "mavlink" and "wind_speed_m_s" in drawn and drawn["wind_speed_m_s"] > 0:
        # formation sim has no mean-wind flag: a constant wind is a gust on every vehicle from the start
        data["faults"] = list(data.get("faults") or []) + [{
            "t_s": 0.0, "kind": "gust", "velocity_m_s": list(wind_enu(drawn)),
            "duration_s": float(data.get("simulation", {}).get("max_duration_s", 240)) + 600.0}]
    return data


def wind_enu(drawn: dict[str, Any]) -> tuple[float, float, float]:
    """Mean wind ENU m/s from the drawn speed and the direction it blows FROM (clockwise from north)."""
    sp, frm = drawn.get("wind_speed_m_s", 0.0), math.radians(drawn.get("wind_from_deg", 0.0))
    return (-sp * math.sin(frm), -sp * math.cos(frm), 0.0)


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, reproducible from its row: the grid point, the seed, the draws."""

    run_id: str
    grid_index: int
    params: dict[str, Any]
    seed: int
    drawn: dict[str, Any]
    mode: str


@dataclass(frozen=True)
class Plan:
    config_path: str
    config_text: str
    config_hash: str
    base: dict[str, Any]
    sets: list[tuple[str, list[Any]]]
    perturbations: list[Perturbation]
    seeds: int
    mode: str
    runs: list[RunSpec]

    def scenario_for(self, run: RunSpec) -> tuple[Scenario, str]:
        """The scenario of one run and its YAML text (what a run directory saves)."""
        data = scenario_data(self.base, run.params, run.drawn, run.mode)
        text = yaml.safe_dump(data, sort_keys=False)
        return parse_scenario(data, f"{self.config_path} [{run.run_id}]"), text

    def manifest(self) -> dict[str, Any]:
        return {"config_path": self.config_path, "config_hash": self.config_hash, "config_text": self.config_text,
                "sets": [[k, v] for k, v in self.sets], "perturb": [p.text() for p in self.perturbations],
                "seeds": self.seeds, "mode": self.mode, "runs": len(self.runs)}


def config_hash(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def make_plan(config: str | Path, sets: list[str], perturbs: list[str], seeds: int, mode: str,
              text: str | None = None) -> Plan:
    """Parse every argument and every grid point (raises SweepSpecError or ConfigError naming the key).
    ``text``: the config's YAML (a replay passes the one the sweep saved); default: read ``config``."""
    path = Path(config)
    if text is None:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(path, "", f"cannot read file: {exc.strerror or exc}") from exc
    try:
        base = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(path, "", f"not valid YAML: {exc}") from exc
    if not isinstance(base, dict):
        raise ConfigError(path, "", "must be a YAML mapping at top level")
    if seeds < 1:
        raise SweepSpecError(f"--seeds must be >= 1, got {seeds}")
    parsed_sets = [parse_set(s) for s in sets]
    keys = [k for k, _ in parsed_sets]
    if len(set(keys)) != len(keys):
        raise SweepSpecError(f"--set names a key twice: {keys}")
    perturbations = [parse_perturb(p) for p in perturbs]
    kinds = [p.kind for p in perturbations]
    if len(set(kinds)) != len(kinds):
        raise SweepSpecError(f"--perturb names a kind twice: {kinds}")
    if mode == "mavlink":
        for p in perturbations:
            if p.kind in ("start", "human"):
                raise SweepSpecError(f"--perturb {p.kind}: not in --mode mavlink (the ground station flies the "
                                     "vehicles to their hover positions itself, and human input needs a joystick "
                                     "process); use --mode inprocess")
            if p.kind == "wind" and p.fields["gust"][1] > 0:
                raise SweepSpecError("--perturb wind.gust: formation sim has no turbulence option; in --mode "
                                     "mavlink give wind speed and dir only")
    grid = list(itertools.product(*[v for _, v in parsed_sets])) if parsed_sets else [()]
    n_vehicles = int((base.get("vehicles") or {}).get("count", 0) or 0)
    for values in grid:  # every grid point through the loader before anything flies
        params = dict(zip(keys, values, strict=True))
        try:
            parse_scenario(scenario_data(base, params, {}, mode), str(path))
        except ConfigError as exc:
            where = ", ".join(f"{k}={v}" for k, v in params.items())
            raise SweepSpecError(f"--set {where}: {exc.key or 'scenario'}: {exc.problem}") from None
    runs = []
    for g, values in enumerate(grid):
        params = dict(zip(keys, values, strict=True))
        for s in range(seeds):
            runs.append(RunSpec(f"g{g:03d}-s{s:04d}", g, params, s, draw(perturbations, s, n_vehicles), mode))
    return Plan(str(path), text, config_hash(text), base, parsed_sets, perturbations, seeds, mode, runs)
