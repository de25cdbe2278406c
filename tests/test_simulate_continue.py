"""``safety.on_vehicle_loss: continue`` in the in-process loop (formation.reactions.Continue): the
fault flights of issue 15 complete with the rest, from the truth segment by segment, reproducibly;
what cannot be explained lands; land_all, stated, still lands; a sweep flies it."""

from __future__ import annotations

import dataclasses

import pytest

from formation.simulate import Outcome, run_simulation
from rundir import read_edges, read_segments, read_summary
from scenario import load_scenario
from scenario.model import Fault

SC = load_scenario("configs/scenario1.yaml")
CONTACT_M = 2 * SC.vehicles.radius_m
MARGIN_M = SC.safety.contact_margin_m

CASES = {  # the fault flights of the issue, 20 s after engagement
    "follower-silent": (Fault(20.0, "silent", 2),),
    "leader-silent": (Fault(20.0, "silent", 0),),
    "motor": (Fault(20.0, "motor", 3, motor=0, thrust_factor=0.3),),
    "mode": (Fault(20.0, "mode", 1, mode="LOITER"),),
    "two-followers": (Fault(20.0, "silent", 2), Fault(35.0, "silent", 4)),
}


def _fly(faults, mode: str | None = None, out=None, **kw):
    sc = dataclasses.replace(SC, faults=faults)
    if mode is not None:
        sc = dataclasses.replace(sc, safety=dataclasses.replace(sc.safety, on_vehicle_loss=mode))
    return run_simulation(sc, out, model="quadrotor", plots=False, progress=False, write=out is not None, **kw)


def test_continue_is_the_default() -> None:
    assert SC.safety.on_vehicle_loss == "continue"


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """Each fault flight once, its run directory written (the tests below read them)."""
    root = tmp_path_factory.mktemp("continue")
    return {case: _fly(faults, out=root / case) for case, faults in CASES.items()}


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_fault_flight_completes_with_the_rest(flights, case: str) -> None:
    s = flights[case].summary
    lost = {f.vehicle for f in CASES[case]}
    assert s["reaction"] == "continue"
    assert s["outcome"] == Outcome.COMPLETE, s["reaction_events"]
    assert s["contacts"] == 0 and s["ground_impacts"] == 0
    assert s["replans"] == len(lost) and s["bound_breaches"] == 0
    assert all(seg["max_bound_ratio"] is None or seg["max_bound_ratio"] < 1.0 for seg in s["segments"])
    assert s["min_pair_distance_m"] > CONTACT_M + MARGIN_M
    assert all(x is not None for x in s["waypoints_reached_s"])  # by the centroid of those still flying
    assert {x["id"] for x in s["losses"]} == lost
    assert set(s["flying_at_end"]) == set(range(SC.n_vehicles)) - lost
    if case == "leader-silent":
        assert s["flying_at_end"][0] != 0  # a new leader


def test_a_replanned_run_directory_has_segments_and_segment_edges(flights) -> None:
    r = flights["two-followers"]
    run = r.out_dir
    doc = read_segments(run / "segments.json")  # validated
    assert [len(s["vehicles"]) for s in doc["segments"]] == [5, 4, 3]
    assert doc["final"] == "completed"
    e = read_edges(run / "edges.csv")
    assert sorted(set(e["segment"].astype(int).tolist())) == [0, 1, 2]
    late = e["t_s"] > doc["segments"][2]["t0_s"]
    used = {(int(i), int(j)) for i, j in zip(e["i"][late], e["j"][late], strict=True)}
    assert used and all(2 not in p and 4 not in p for p in used)  # the lost vehicles' edges are gone
    assert read_summary(run / "summary.json")["replans"] == 2 == r.summary["replans"]


def test_the_same_seed_flies_the_same_recovery(flights) -> None:
    a, b = flights["leader-silent"].summary, _fly(CASES["leader-silent"]).summary  # seed 0 both, one written
    assert a["reaction_events"] == b["reaction_events"]
    assert a["min_pair_distance_m"] == b["min_pair_distance_m"]
    assert a["waypoints_reached_s"] == b["waypoints_reached_s"]


def test_a_breach_no_loss_explains_lands_everyone() -> None:
    """A gust on one vehicle breaks a bound; nobody is lost after the hold: everyone lands (as land_all)."""
    gust = (Fault(20.0, "gust", 2, 3.0, velocity_m_s=(8.0, 0.0, 0.0)),)  # 8 m/s for 3 s: a breach, no loss
    s = _fly(gust).summary
    assert s["outcome"] == Outcome.ABORTED_SAFELY and s["contacts"] == 0
    assert "no vehicle found lost after the 3 s hold" in s["abort_reason"]
    assert s["losses"] == [] and s["segments"] == 1


def test_land_all_stated_still_lands_everyone() -> None:
    s = _fly(CASES["follower-silent"], mode="land_all").summary
    assert s["reaction"] == "land_all" and s["outcome"] == Outcome.ABORTED_SAFELY and s["contacts"] == 0
    assert "segments" not in s or isinstance(s["segments"], int)


def test_down_to_two_the_mission_goes_on_and_the_last_one_lands() -> None:
    """Four followers silent 12 s apart: re-plans down to a pair (any two points are rigid), then one left:
    it lands."""
    faults = tuple(Fault(t, "silent", k + 1) for k, t in enumerate((20.0, 32.0, 44.0, 56.0)))
    s = _fly(faults).summary
    assert s["replans"] == 3 and [seg["vehicles"] for seg in s["segments"]][-1] == [0, 4]
    assert s["outcome"] == Outcome.ABORTED_SAFELY and s["contacts"] == 0 and s["ground_impacts"] == 0
    assert "1 vehicle(s) left" in s["abort_reason"] and "no formation to fly" in s["abort_reason"]
    assert s["min_pair_distance_m"] > CONTACT_M + MARGIN_M
