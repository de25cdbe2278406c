"""The ground station stalled (SIGSTOP) for safety.setpoint_timeout_s + 1 s at the worst moment of scenario 1
(right after the first waypoint switch: formation.bench_faults.STALL_AT says why), at speed-up 1: every
vehicle flies its last setpoint until its own setpoint timeout, then brakes and holds; after SIGCONT the
ground station's timing watchdog (gcs/mission.py ``_watch_timing``) holds and lands them. 0 contacts.

ONE flight (the ArduPilot flavour; ``formation bench faults --cases gcs-stall-px4`` flies PX4), ports
36600-36609, flown by :func:`formation.bench_faults.run_case`, which flies a stall case WITHOUT lockstep
whatever it is asked (in lockstep the simulator's clock would wait for the stopped ground station and the
vehicles would never fly blind): the stall is vehicle time = wall time at speed-up 1. About 60 s of wall
time on little CPU, so it flies in the background from the start of the session (tests/conftest.py).
Every number is read from the scenario."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from formation.bench_faults import CASES, Result, run_case
from scenario import load_scenario

pytestmark = pytest.mark.slow

CASE = CASES["gcs-stall"]
PORT = 36600  # .. 36609
SPEEDUP = 1.0


def stall_flight(out: Path) -> tuple[Path, Result]:
    return out, run_case(CASE, out, PORT, SPEEDUP, timeout_s=150.0)


def _result(background: tuple[Path, Result]) -> tuple[Result, Any]:
    """The run's figures and the scenario it flew (configs/scenario1.yaml as it was when the run began)."""
    out, r = background  # shown when an assertion fails:
    print(json.dumps({k: v for k, v in r.__dict__.items() if k != "details"}, default=str))
    print(json.dumps({k: v for k, v in r.details.items() if k not in ("traj", "truth")}, default=str))
    return r, load_scenario(out / "scenario.yaml")


@pytest.mark.background("stall_flight")
def test_stall_past_the_setpoint_timeout_leaves_no_contact(background) -> None:
    r, sc = _result(background)
    d = r.details
    assert d["lockstep"] is False and "stall_wall_s" in d, "the stall did not happen"
    stall_s = sc.safety.setpoint_timeout_s + CASE.stall_gcs_extra_s
    # the vehicles saw no setpoint for at least the planned stall (vehicle time, from the setpoint stamps)
    assert d["stall_vehicle_s"] >= stall_s - 0.02, d["stall_vehicle_s"]
    assert r.contacts == 0 and d["sim_events"].get("ground_impact", 0) == 0 and d["sim_events"].get("contact", 0) == 0
    contact_m = 2 * sc.vehicles.radius_m
    assert r.min_pair_distance_m > contact_m  # truth, the whole flight
    assert d["stall_min_pair_distance_m"] > contact_m
    # blind_flight_gcs_lost: no pair moves relative to another by more than D = v_rel (T_sp + v_max / a_b)
    assert d["stall_max_relative_displacement_m"] <= d["blind_flight_bound_m"]
    assert r.max_bound_ratio < 1.0  # truth, engaged up to the watchdog's hold


@pytest.mark.background("stall_flight")
def test_every_vehicle_stops_by_its_own_setpoint_timeout(background) -> None:
    r, sc = _result(background)
    d = r.details
    assert d["setpoint_timeout_ids"] == list(range(sc.vehicles.count))
    t0, t_sp = d["stall_start_vehicle_s"], sc.safety.setpoint_timeout_s
    for e in d["setpoint_timeouts"]:  # once each, during the stall, setpoint_timeout_s after the last setpoint
        assert t_sp <= e["age_s"] <= t_sp + 0.2, e
        assert t0 + t_sp <= e["t_s"] + 0.05 and e["t_s"] <= t0 + d["stall_vehicle_s"], e
    assert len(d["setpoint_timeouts"]) == sc.vehicles.count


@pytest.mark.background("stall_flight")
def test_after_sigcont_the_watchdog_holds_and_lands_all(background) -> None:
    r, sc = _result(background)
    d = r.details
    assert r.gcs_code == 1, r.exit_reason  # aborted; every vehicle landed and disarmed
    m = re.search(r"ground station late: a control tick came ([0-9.]+) s late \(vehicle time; budget "
                  r"safety.max_tick_late_s", r.abort_reason)
    assert m is not None, r.abort_reason
    late_s = float(m.group(1))  # the tick after SIGCONT came about the whole stall late
    assert late_s > sc.safety.max_tick_late_s and late_s >= d["stall_vehicle_s"] - 2.0 / sc.gcs.rate_hz
    # the hold: at the first tick after SIGCONT (the abort's stamp is rounded to 0.01 s)
    assert -0.01 <= d["reaction_after_sigcont_s"] <= 2.0 / sc.gcs.rate_hz
    assert r.reaction_s is not None and r.reaction_s <= d["stall_vehicle_s"] + 2.0 / sc.gcs.rate_hz
    assert d["disarmed_ids"] == list(range(sc.vehicles.count))
    log = (background[0] / "G" / "events.log").read_text()
    assert "-> abort-hold" in log and log.index("-> abort-hold") < log.index("-> land"), log[-3000:]
