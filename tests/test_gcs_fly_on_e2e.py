"""End to end, flying on after a loss (issue 15): ``formation sim`` and ``formation gcs`` as processes over
loopback UDP, speed-up 8 in lockstep, ``safety.on_vehicle_loss: continue``, the fault 20 s after engagement
(``formation sim --faults-on-sigusr1``), figures from the simulator's truth judged segment by segment on the
ground station's segments.json (ports 36300-36399). The runner is :func:`formation.bench_faults.run_case`;
``formation bench faults --cases continue-...`` flies the same cases many times.

Two flights side by side, each on a core of its own: a silent follower (the others escort it, hold, re-plan
on K4 and fly on) and a silent leader (the rest keep their tetrahedron and navigate its centroid, the
closest follower takes the joystick)."""

from __future__ import annotations

import functools
import json

import pytest
from side_by_side import Runs, wanted

from formation.bench_faults import CASES, run_case
from rundir import EVENTS_LOG, SEGMENTS_JSON, read_segments
from scenario import load_scenario

pytestmark = pytest.mark.slow

SC = load_scenario("configs/scenario1.yaml")
SPEEDUP = 8.0
FLIGHTS = {"continue-follower-silent": 36300, "continue-leader-silent": 36310}


def _case_of(item: pytest.Item) -> list[str]:
    callspec = getattr(item, "callspec", None)
    return [callspec.params["name"]] if callspec is not None and "name" in callspec.params else list(FLIGHTS)


@pytest.fixture(scope="module")
def flights(request, tmp_path_factory):
    work = tmp_path_factory.mktemp("fly_on")
    names = wanted(request, __file__, _case_of)
    jobs = {n: functools.partial(run_case, CASES[n], work / n, FLIGHTS[n], SPEEDUP, loss_mode="continue")
            for n in FLIGHTS if n in names}
    with Runs(jobs, 2, pin=True) as runs:
        yield work, runs


@pytest.mark.parametrize("name,lost,leader_after", [("continue-follower-silent", 2, 0),
                                                    ("continue-leader-silent", 0, None)])
def test_a_silent_vehicle_is_left_behind_and_the_rest_complete_the_mission(flights, name, lost, leader_after):
    work, runs = flights
    r = runs[name]
    log = (work / name / "G" / EVENTS_LOG).read_text()
    print(json.dumps({k: v for k, v in r.__dict__.items() if k != "details"}, default=str))
    print(log[-4000:])
    # from the truth, segment by segment: every waypoint by the centroid of the four still flying, no contact,
    # no bound broken inside a segment, every pair (the lost one included) clear of contact with a margin
    assert r.completed, log[-3000:]
    assert r.contacts == 0
    assert r.judge_error == "" and r.segment_breaches == 0 and r.replans == 1 and r.vehicles_final == 4
    assert r.min_pair_distance_m > 2 * SC.vehicles.radius_m + SC.safety.contact_margin_m
    # the silent vehicle cannot be confirmed landed: exit 4, every other one landed and disarmed
    assert r.gcs_code == 4
    assert r.details["disarmed_ids"] == sorted(set(range(5)) - {lost})
    doc = read_segments(work / name / "G" / SEGMENTS_JSON)
    assert len(doc["segments"]) == 2 and doc["final"] == "completed"
    seg = doc["segments"][1]
    assert lost not in seg["vehicles"] and len(seg["vehicles"]) == 4 and len(seg["edges"]) == 6  # K4
    assert seg["lost"] == [lost] and doc["losses"][0]["id"] == lost and doc["losses"][0]["landed_t_s"] is None
    assert seg["t0_s"] > doc["segments"][0]["t_end_s"]  # the bounds restart after the hold and re-plan
    assert "re-plan (" in log and "formation check on the new graph" in log and "0 fail" in log
    assert "re-planned formation engaged: t = 0 of its bounds" in log
    if leader_after is None:  # the leader was lost: centroid navigation, the closest follower leads
        assert seg["nav_point"] == "centroid" and seg["leader"] != 0
        assert f"leader: vehicle {seg['leader'] + 1} leads now" in log and "to the old leader 1 steers it" in log
    else:
        assert seg["nav_point"] == "leader" and seg["leader"] == leader_after
