"""End to end under faults: ``formation sim`` (scripted faults, link impairments, signing) and
``formation gcs`` as processes over loopback UDP, speed-up 8, figures from the simulator's truth
(ports 36100-36199). The runner is :func:`formation.bench_faults.run_case`; ``formation bench
faults`` flies the same cases several times each.

The cases are flown by one module fixture, two at a time (each on its own ports and core), and
every test asserts on its own case; see ``WORKERS``."""

from __future__ import annotations

import functools
import json
import re

import numpy as np
import pytest
from side_by_side import Runs, wanted

from formation.bench_faults import CASES, FAULT_T_S, GUID_TIMEOUT_S, run_case
from scenario import load_scenario

pytestmark = pytest.mark.slow

SC = load_scenario("configs/scenario1.yaml")
SPEEDUP = 8.0
# The cases fly in lockstep (formation sim/gcs --lockstep): the simulator waits for a late ground station,
# so a busy machine slows a flight down instead of changing it. Two cases run side by side, each pinned to
# a core of its own (side_by_side.Runs(pin=True)). With GPS-grade estimates (the simulator's default) and
# the 5 m formation: loss10 truth bound ratio 0.36-0.53 (the estimate error, inside rho_inf - u), silent
# reactions 0.4-0.5 s, min pair distance 2.0-2.4 m against a contact distance of 0.8 m; the same with
# stress-ng --cpu 1 running.
WORKERS = 2
SILENT = [("follower-silent", 36100, 2), ("leader-silent", 36110, 0)]
HEAVY = [("loss30", 36150), ("outage1s", 36160)]
# case -> base UDP port (a case uses base..base+9)
PORTS = {**{n: p for n, p, _ in SILENT}, "motor": 36120, "mode": 36130, "loss10": 36140,
         **{n: p for n, p in HEAVY}, "gcs-kill": 36170, "signed": 36180}
CASE_OF_TEST = {
    "test_motor_loss_is_detected_and_handled_like_a_lost_vehicle": "motor",
    "test_vehicle_switched_out_of_guided_is_handled_like_a_lost_vehicle": "mode",
    "test_ten_percent_loss_with_delay_completes_within_bounds": "loss10",
    "test_gcs_sigkill_vehicles_hold_by_themselves_and_a_new_gcs_lands_them": "gcs-kill",
    "test_signed_mission_flies_rejects_intruders_and_never_logs_the_key": "signed",
}
# longest first (wall s at speed-up 8: ~20, 12-19, 16, 13, 13, 12, 12, 11, 8), so the two workers end together
ORDER = ("loss10", "loss30", "signed", "gcs-kill", "motor", "follower-silent", "leader-silent", "mode", "outage1s")


def _case_of(item: pytest.Item) -> list[str]:
    callspec = getattr(item, "callspec", None)
    if callspec is not None and "name" in callspec.params:
        return [callspec.params["name"]]
    return [CASE_OF_TEST[item.originalname]] if item.originalname in CASE_OF_TEST else []


@pytest.fixture(scope="module")
def flights(request, tmp_path_factory):
    """Every selected test's case, two at a time, one per core; yields (work directory, runs)."""
    work = tmp_path_factory.mktemp("faults")
    names = wanted(request, __file__, _case_of)
    jobs = {n: functools.partial(run_case, CASES[n], work / n, PORTS[n], SPEEDUP) for n in ORDER if n in names}
    with Runs(jobs, WORKERS, pin=True) as runs:
        yield work, runs


def fly(flights, name):
    _, runs = flights
    r = runs[name]
    printable = {k: v for k, v in r.__dict__.items() if k != "details"}
    print(json.dumps(printable, default=str))  # shown when an assertion fails
    print(json.dumps({k: v for k, v in r.details.items() if k != "traj"}, default=str))
    return r


def events_log(flights, name, run="G"):
    work, _ = flights
    return (work / name / run / "events.log").read_text()


@pytest.mark.parametrize("name,port,k", SILENT)
def test_silent_vehicle_others_hold_within_1s_then_land(flights, name, port, k):
    r = fly(flights, name)
    log = events_log(flights, name)
    assert r.gcs_code == 4, log[-3000:]  # the silent vehicle cannot be confirmed landed
    # the frozen estimate of the silent vehicle may break an estimated edge bound a moment before
    # its position is old enough to call it lost: either reason names it
    reason = r.abort_reason
    assert f"vehicle {k + 1} lost: no position" in reason or f"late positions: vehicle {k + 1}" in reason
    assert r.reaction_s is not None and 0.0 < r.reaction_s <= 1.0  # the others hold within 1 s
    assert "-> abort-hold" in log and "-> land" in log
    assert r.contacts == 0 and r.min_pair_distance_m > SC.formation.d_low_m
    assert r.max_bound_ratio < 1.0
    assert r.details["disarmed_ids"] == sorted(set(range(5)) - {k})
    assert k in r.details["setpoint_timeout_ids"]  # the silent one stopped by its own GUID_TIMEOUT
    traj = r.details["traj"]
    late = traj.t_s > traj.t_s[-1] - 1.0  # it hovers at the end: stopped
    v = np.linalg.norm(np.diff(traj.positions_m[late, k], axis=0), axis=1) / np.diff(traj.t_s[late])
    assert float(v.max()) < 0.3


def test_motor_loss_is_detected_and_handled_like_a_lost_vehicle(flights):
    r = fly(flights, "motor")
    log = events_log(flights, "motor")
    assert r.gcs_code in (1, 4), log[-3000:]
    # the vehicle that cannot follow is named as lost, or the bound it breaks first makes the others hold
    # and the hold names it (the law keeps the others' commands within max_relative_speed_m_s of its own)
    named = "vehicle 4 lost" in r.abort_reason and ("not following" in r.abort_reason or "tilted" in r.abort_reason)
    held = "bound ratio" in r.abort_reason and "vehicle(s) [4] cannot follow the hold" in log
    # or an estimated ratio >= 1 on one of its edges (index 3 = vehicle 4) lands everyone after the 1.5 s hold,
    # too short for the hold to name it (seen once in a full suite: "bound ratio 1.080 on edge (3, 0)")
    breach = re.search(r"abort \(LAND\): bound ratio [0-9.]+ on edge \((3, \d+|\d+, 3)\)", log) is not None
    assert named or held or breach, log[-3000:]
    assert r.reaction_s is not None and r.reaction_s <= 3.0
    assert r.contacts == 0 and r.max_bound_ratio < 1.0
    assert r.min_pair_distance_m > 2 * SC.vehicles.radius_m
    if not breach:
        assert "vehicle(s) [4] cannot fly: landing them first" in log


def test_vehicle_switched_out_of_guided_is_handled_like_a_lost_vehicle(flights):
    r = fly(flights, "mode")
    assert "vehicle 2 lost: left the offboard mode (now LOITER)" in r.abort_reason
    assert r.reaction_s is not None and r.reaction_s <= 1.0
    assert r.gcs_code in (1, 4) and r.contacts == 0 and r.max_bound_ratio < 1.0
    assert set(r.details["disarmed_ids"]) >= {0, 2, 3, 4}


def test_ten_percent_loss_with_delay_completes_within_bounds(flights):
    r = fly(flights, "loss10")
    assert r.gcs_code == 0, events_log(flights, "loss10")[-3000:]
    truth = r.details["truth"]
    assert r.completed and truth["max_bound_ratio"] < 1.0
    assert r.contacts == 0 and truth["min_altitude_m"] >= SC.workspace.floor_z_m
    assert truth["min_pair_distance_m"] > SC.formation.d_low_m


@pytest.mark.parametrize("name,port", HEAVY)
def test_heavy_loss_or_outages_hold_and_land_without_breaking_a_bound(flights, name, port):
    r = fly(flights, name)
    log = events_log(flights, name)
    if r.gcs_code == 3:  # could not even configure the vehicles through the loss: nothing may have flown
        assert r.details["sim_events"].get("armed", 0) == 0 and "nothing to land" in log, log[-3000:]
        return
    assert r.gcs_code in (0, 1), log[-3000:]  # landed and disarmed either way
    if r.details["engaged"]:  # (at 30 % loss the supervisor holds in the hover, before engagement)
        assert r.details["truth"]["max_bound_ratio"] < 1.0  # over the whole flight until landing began
        assert r.details["truth"]["min_altitude_m"] >= SC.workspace.floor_z_m
    else:
        assert "formation never engaged" in json.dumps(r.details["gcs_summary_note"])
    assert r.contacts == 0
    assert r.details["disarmed_ids"] == [0, 1, 2, 3, 4]
    if r.gcs_code == 1:  # what the supervisor did, and why
        assert "-> abort-hold" in log and ("link degraded" in r.abort_reason or "lost: no position" in r.abort_reason
                                           or "bound ratio" in r.abort_reason)


def test_gcs_sigkill_vehicles_hold_by_themselves_and_a_new_gcs_lands_them(flights):
    r = fly(flights, "gcs-kill")
    assert r.details["second"]["reattached"] is True, events_log(flights, "gcs-kill", "G2")[-3000:]
    assert r.gcs_code == 1  # re-attached, held, landed, disarmed
    log2 = events_log(flights, "gcs-kill", "G2")
    assert "re-attach: vehicle(s) [1, 2, 3, 4, 5] already armed" in log2 and "airborne" in log2
    assert "-> arm+takeoff" not in log2 and ": armed\n" not in log2 and "take-off accepted" not in log2
    ev = r.details["sim_events"]
    assert ev["armed"] == 5 and ev["takeoff"] == 5  # never re-armed, never re-took-off
    assert r.details["disarmed_ids"] == [0, 1, 2, 3, 4] and r.contacts == 0
    # every vehicle holds within its autopilot timeout: speed < 0.3 m/s by GUID_TIMEOUT + 2 s
    traj = r.details["traj"]
    t_last = r.details["last_setpoint_s"]
    sel = (traj.t_s >= t_last + GUID_TIMEOUT_S + 2.0) & (traj.t_s <= t_last + GUID_TIMEOUT_S + 3.0)
    p = traj.positions_m[sel]
    speed = np.linalg.norm(np.diff(p, axis=0), axis=-1) / np.diff(traj.t_s[sel])[:, None]
    assert sel.sum() >= 5 and float(speed.max()) < 0.3
    assert r.min_pair_distance_m > SC.formation.d_low_m  # (no bound figure: the killed gcs wrote no summary)


def test_signed_mission_flies_rejects_intruders_and_never_logs_the_key(flights):
    r = fly(flights, "signed")
    s = json.loads((flights[0] / "signed" / "G" / "summary.json").read_text())
    assert r.gcs_code == 0, events_log(flights, "signed")[-3000:]
    assert r.completed and r.details["truth"]["max_bound_ratio"] < 1.0 and r.contacts == 0
    rej = s["rejected"]
    assert rej["signing_unsigned"] > 50 and rej["signing_bad_signature"] > 50  # the intruder's MANUAL_CONTROL
    assert s["human"]["accepted"] == 0
    assert r.rejected_sim > 100  # its commands and setpoints at the vehicles
    assert r.details["key_leaks"] == []
    assert FAULT_T_S > 0
