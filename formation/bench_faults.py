"""``formation bench faults``: fly short fault scenarios (``formation sim`` + ``formation gcs`` as
processes over loopback UDP) a few times each and print a table from the simulator's truth.

Cases (scenario 1; faults at simulated t = ``FAULT_T_S``, while the formation is engaged):

- ``follower-silent`` / ``leader-silent``: the vehicle's radio dies for good;
- ``motor``: a follower's rotor 0 drops to 30 % thrust;
- ``mode``: a pilot switches a follower to LOITER;
- ``loss10``: 10 % loss, 50 +- 20 ms delay on every vehicle link (must complete);
- ``loss30``: 30 % loss, same delay; ``outage1s``: 1 s outages every 10 s on average;
- ``gcs-kill``: the ground station is SIGKILLed mid-flight and a new one started (re-attach);
- ``gcs-stall`` / ``gcs-stall-px4``: the ground station is SIGSTOPped right after the first waypoint for
  ``safety.setpoint_timeout_s`` + 1 s of vehicle time, then SIGCONTed (always flown without lockstep):
  the vehicles stop by their own setpoint timeout, the ground station's timing watchdog holds and lands;
- ``signed``: signing on (``formation keygen``, ``sim/gcs --key``), an intruder sends unsigned and
  wrongly signed commands, setpoints and MANUAL_CONTROL.

These cases fly ``safety.on_vehicle_loss: land_all`` (written into the run's scenario copy): they measure
the hold and the landing.
- ``continue-*`` (issue 15, flown with ``safety.on_vehicle_loss`` from ``--loss-mode``; faults 20 s after
  ENGAGEMENT, ``formation sim --faults-on-sigusr1``): ``follower-silent``, ``leader-silent``, ``motor``,
  ``mode``, ``two-followers`` (silent 15 s apart), ``follower-then-leader`` (the 7-vehicle case of
  configs/scenario7.yaml). Their table (:func:`format_loss_table`) prints each continue row beside the
  land_all row of the same fault; continue rows come from the truth per segment (:func:`_judge_segments`).

Columns: runs, missions completed (every waypoint reached, from truth), bound breaches (runs whose
truth ``max_bound_ratio`` >= 1 over the engaged window up to the ground station's first safety action
or the start of landing: after that the formation is deliberately dissolved), contacts (runs with a
contact or ground impact event), packets rejected (the ground station's ``rejected.total``, plus the
simulator's rejected input), and the ground station's reaction (mean vehicle seconds from the fault
to its hold) and outcome.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rundir import EVENTS_JSONL, EVENTS_LOG, SCENARIO_YAML, SEGMENTS_JSON, SUMMARY_JSON, TELEMETRY_TLOG, TRAJECTORY

FORMATION = str(Path(sys.executable).with_name("formation"))
ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "configs" / "scenario1.yaml"
FAULT_T_S = 45.0
GUID_TIMEOUT_S = 3.0
# issue 15's fault flights: the (first) loss 20 s after engagement, a second one 15 s later
AFTER_ENGAGE_S = 20.0
SECOND_LOSS_S = 15.0


# gcs-stall: where to stall. Right after the first waypoint switch: there the leader's command swings
# towards the next waypoint (scenario 1 as shipped: a ~60 degree turn) while it accelerates back out of
# the slow-down radius at navigation.max_accel_m_s2, so the commands change fastest and every vehicle's
# velocity lags its command most; the stall freezes the fleet mid-manoeuvre, each vehicle flying a
# setpoint it has not reached yet, on top of the spread of those last setpoints (the law keeps it within
# safety.max_relative_speed_m_s). Measured in speed-up 8 flights of scenario 1: with noise-free positions
# the truth relative velocity between vehicles peaked at the waypoint switches (0.03-0.04 m/s against
# <= 0.025 cruising); with GPS-grade position noise the relative commands sit at max_relative_speed_m_s
# all along and the relative velocity is as high cruising, so the turn is what is left to choose by.
# Cruising at top speed lengthens each vehicle's own braking distance, but that part is common to all of
# them; the blind flight can only close their difference. It is also the earliest such moment, which
# keeps a speed-up 1 flight short (the ground station holds and lands right after the stall).
STALL_AT = "waypoint 1/"


@dataclass(frozen=True)
class Case:
    name: str
    faults: tuple[dict, ...] = ()
    sim_args: tuple[str, ...] = ()
    must_complete: bool = False
    kill_gcs: bool = False
    signed: bool = False
    faulty: int | None = None  # vehicle index with the fault
    # SIGSTOP the ground station for the scenario's safety.setpoint_timeout_s + this many VEHICLE seconds
    # (read from the scenario at run time), starting when its events.log first shows ``stall_at`` after
    # the formation engaged; then SIGCONT. Such a case is always flown without lockstep (see run_case).
    stall_gcs_extra_s: float | None = None
    stall_at: str = STALL_AT
    # a lost-vehicle case of issue 15: its faults' t_s count from ENGAGEMENT, not from the simulator's start
    # (formation sim --faults-on-sigusr1, signalled when the ground station's events.log shows the engagement),
    # and it flies with safety.on_vehicle_loss set in the run's scenario copy (--loss-mode: continue, land_all
    # or both)
    loss: bool = False


CASES = {c.name: c for c in (
    Case("follower-silent", ({"t_s": FAULT_T_S, "kind": "silent", "vehicle": 2},), faulty=2),
    Case("leader-silent", ({"t_s": FAULT_T_S, "kind": "silent", "vehicle": 0},), faulty=0),
    Case("motor", ({"t_s": FAULT_T_S, "kind": "motor", "vehicle": 3, "motor": 0, "thrust_factor": 0.3},), faulty=3),
    Case("mode", ({"t_s": FAULT_T_S, "kind": "mode", "vehicle": 1, "mode": "LOITER"},), faulty=1),
    Case("loss10", sim_args=("--loss", "0.1", "--delay-ms", "50", "--jitter-ms", "20"), must_complete=True),
    Case("loss30", sim_args=("--loss", "0.3", "--delay-ms", "50", "--jitter-ms", "20")),
    Case("outage1s", sim_args=("--burst-loss-s", "1.0", "--burst-every-s", "10")),
    Case("gcs-kill", kill_gcs=True),
    Case("gcs-stall", stall_gcs_extra_s=1.0),
    Case("gcs-stall-px4", sim_args=("--autopilot", "px4"), stall_gcs_extra_s=1.0),
    Case("signed", signed=True, must_complete=True),
    # issue 15, flown with safety.on_vehicle_loss from --loss-mode; t_s = seconds after engagement
    Case("continue-follower-silent", ({"t_s": AFTER_ENGAGE_S, "kind": "silent", "vehicle": 2},), faulty=2, loss=True),
    Case("continue-leader-silent", ({"t_s": AFTER_ENGAGE_S, "kind": "silent", "vehicle": 0},), faulty=0, loss=True),
    Case("continue-motor", ({"t_s": AFTER_ENGAGE_S, "kind": "motor", "vehicle": 3, "motor": 0,
                             "thrust_factor": 0.3},), faulty=3, loss=True),
    Case("continue-mode", ({"t_s": AFTER_ENGAGE_S, "kind": "mode", "vehicle": 1, "mode": "LOITER"},), faulty=1,
         loss=True),
    Case("continue-two-followers", ({"t_s": AFTER_ENGAGE_S, "kind": "silent", "vehicle": 2},
                                    {"t_s": AFTER_ENGAGE_S + SECOND_LOSS_S, "kind": "silent", "vehicle": 4}),
         faulty=2, loss=True),
    # the 7-vehicle case of the issue (configs/scenario7.yaml): one follower, then the leader
    Case("continue-follower-then-leader", ({"t_s": AFTER_ENGAGE_S, "kind": "silent", "vehicle": 3},
                                           {"t_s": AFTER_ENGAGE_S + SECOND_LOSS_S, "kind": "silent", "vehicle": 0}),
         faulty=3, loss=True),
)}
LOSS_MODES = ("continue", "land_all")


@dataclass
class Result:
    case: str
    gcs_code: int | None = None
    completed: bool = False
    max_bound_ratio: float = float("nan")
    contacts: int = 0
    min_altitude_m: float = float("nan")
    min_pair_distance_m: float = float("nan")
    rejected_gcs: int = 0
    rejected_sim: int = 0
    reaction_s: float | None = None  # vehicle seconds from the fault to the ground station's hold
    abort_reason: str = ""
    exit_reason: str = ""
    # lost-vehicle cases (issue 15)
    loss_mode: str | None = None  # safety.on_vehicle_loss flown
    fault_after_engage_s: float | None = None  # the first fault's simulated time minus this run's engagement
    segment_breaches: int | None = None  # continue: segments whose truth max bound ratio >= 1 (restarted bounds)
    replans: int | None = None  # continue: segments - 1 (segments.json)
    vehicles_final: int | None = None  # continue: vehicles flying the last segment, less those lost after it
    min_pair_margin_m: float = float("nan")  # min pair distance - contact distance 2 x vehicles.radius_m
    judge_error: str = ""  # why the truth could not be judged per segment (e.g. no segments.json)
    details: dict[str, Any] = field(default_factory=dict)


def write_scenario(path: Path, faults: tuple[dict, ...], scenario: Path = SCENARIO,
                   loss_mode: str | None = None) -> Path:
    """The run's scenario copy: ``scenario`` byte for byte, with ``faults`` appended (simulated t_s) and,
    when ``loss_mode`` is given, ``safety.on_vehicle_loss`` set to it (the line replaced, or added first
    under ``safety:``). Raises ValueError when the scenario already scripts faults or the edit did not take."""
    text = scenario.read_text()
    if faults and re.search(r"^faults\s*:", text, flags=re.M):
        raise ValueError(f"{scenario}: already scripts faults; the bench scripts its own")
    if loss_mode is not None:
        if loss_mode not in LOSS_MODES:
            raise ValueError(f"loss_mode must be one of {LOSS_MODES}, got {loss_mode!r}")
        line = re.compile(r"^(\s+)on_vehicle_loss\s*:.*$", flags=re.M)
        if line.search(text):
            text = line.sub(lambda m: f"{m.group(1)}on_vehicle_loss: {loss_mode}", text, count=1)
        elif re.search(r"^safety\s*:\s*$", text, flags=re.M):
            text = re.sub(r"^safety\s*:\s*$", f"safety:\n  on_vehicle_loss: {loss_mode}", text, count=1, flags=re.M)
        else:
            raise ValueError(f"{scenario}: no block 'safety:' to set on_vehicle_loss in")
    if faults:
        text += ("" if text.endswith("\n") else "\n") + "faults:\n" + "".join("  - " + json.dumps(f) + "\n"
                                                                            for f in faults)
    path.write_text(text)
    if loss_mode is not None:
        from scenario import load_scenario

        got = load_scenario(path).safety.on_vehicle_loss
        if got != loss_mode:
            raise ValueError(f"{path}: safety.on_vehicle_loss reads {got!r} after setting it to {loss_mode!r}")
    return path


def _wait_text(path: Path, needle: str, timeout_s: float, proc: subprocess.Popen | None = None) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and needle in path.read_text():
            return True
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def _stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


class Intruder(threading.Thread):
    """Unsigned and wrongly signed traffic: arm/land commands and setpoints to every vehicle port,
    MANUAL_CONTROL to the joystick port, at 25 Hz."""

    def __init__(self, vehicle_ports: list[int], joystick_port: int | None) -> None:
        super().__init__(daemon=True)
        self.vehicle_ports = vehicle_ports
        self.joystick_port = joystick_port
        self.stop_flag = threading.Event()
        self.sent = 0

    def run(self) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as m2

        from mavio.signing import signing_timestamp

        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        plain = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        forged = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        forged.signing.secret_key = bytes(32)
        forged.signing.sign_outgoing = True
        forged.signing.timestamp = signing_timestamp()
        k = 0
        while not self.stop_flag.wait(0.04):
            mav = plain if k % 2 == 0 else forged
            k += 1
            for i, port in enumerate(self.vehicle_ports):
                for msg in (m2.MAVLink_command_long_message(i + 1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0),  # LAND
                            m2.MAVLink_set_position_target_local_ned_message(0, i + 1, 1, 8, 1479, 0, 0, 0,
                                                                             5.0, 0, 0, 0, 0, 0, 0, 0)):
                    s.sendto(msg.pack(mav), ("127.0.0.1", port))
                    self.sent += 1
            if self.joystick_port is not None:
                s.sendto(m2.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0).pack(mav),
                         ("127.0.0.1", self.joystick_port))
                self.sent += 1
        s.close()


def _events_t(text: str, needle: str) -> float | None:
    """Mission time (s) of the first events.log line containing ``needle``."""
    for line in text.splitlines():
        if needle in line:
            m = re.search(r" t=([+-][0-9.]+)s ", line)
            if m:
                return float(m.group(1))
    return None


def _last_setpoint_vehicle_s(tlog: Path) -> float | None:
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(tlog))
    last = None
    while (m := mlog.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        last = m.time_boot_ms / 1000.0
    return last


def _setpoint_stamps(tlog: Path, target: int = 1) -> np.ndarray:
    """Vehicle-time stamps (s) of every setpoint the ground station sent to system ``target``."""
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(tlog))
    out = []
    while (m := mlog.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        if m.target_system == target:
            out.append(m.time_boot_ms / 1000.0)
    return np.array(out)


def _stall_gcs(gcs: subprocess.Popen, events: Path, needle: str, stall_vehicle_s: float, speedup: float,
               timeout_s: float) -> dict[str, Any]:
    """Once ``events`` shows the formation engaged and then ``needle``: SIGSTOP ``gcs``, sleep the stall
    (vehicle seconds / speed-up: no lockstep, so the simulator's clock runs on), SIGCONT."""
    info: dict[str, Any] = {"stall_at": needle, "stall_planned_vehicle_s": stall_vehicle_s}
    if not (_wait_text(events, "-> engaged", timeout_s, gcs) and _wait_text(events, needle, timeout_s, gcs)):
        info["stall_skipped"] = f"the ground station ended or timed out before {needle!r}"
        return info
    t0 = time.monotonic()
    os.kill(gcs.pid, signal.SIGSTOP)
    try:
        time.sleep(stall_vehicle_s / speedup)
    finally:
        os.kill(gcs.pid, signal.SIGCONT)
    info["stall_wall_s"] = time.monotonic() - t0
    info["stall_wall_x_speedup_s"] = info["stall_wall_s"] * speedup
    return info


def _stall_figures(res: Result, g_dir: Path, traj: Any, events: list[dict], sc: Any, t_engage: float | None,
                   t_abort: float | None) -> None:
    """gcs-stall: the blind gap as the vehicles saw it (the setpoint stamps either side of the stall), the
    vehicles' own setpoint timeouts (truth), and the relative displacement of every pair over the gap.
    ``t_engage``: vehicle time of engagement; ``t_abort``: mission time of the abort (the watchdog's)."""
    from control.checks import physical_findings
    from scenario import check_spec

    d = res.details
    d["setpoint_timeouts"] = [{"id": e["id"], "t_s": e["t_s"], **e.get("detail", {})}
                              for e in events if e["kind"] == "setpoint_timeout"]
    bound = next(f for f in physical_findings(check_spec(sc)) if f.name == "blind_flight_gcs_lost").values
    d["blind_flight_bound_m"] = bound.get("drift_m")
    d["blind_flight_spacing_m"] = bound.get("spacing_m")
    if "stall_wall_s" not in d or t_engage is None or not (g_dir / TELEMETRY_TLOG).exists():
        return
    stamps = _setpoint_stamps(g_dir / TELEMETRY_TLOG)
    # engaged up to just past the abort (no setpoints while landing: that gap is not the stall)
    end = t_engage + (t_abort if t_abort is not None else float("inf")) + 0.5
    stamps = stamps[(stamps >= t_engage) & (stamps <= end)]
    if len(stamps) < 2:
        return
    k = int(np.argmax(np.diff(stamps)))  # the stall: the longest gap between two setpoints in flight
    t_a, t_b = float(stamps[k]), float(stamps[k + 1])
    d["stall_start_vehicle_s"] = t_a
    d["stall_vehicle_s"] = t_b - t_a  # measured: last setpoint before the stall to the first after it
    sel = (traj.t_s >= t_a) & (traj.t_s <= t_b)
    if sel.sum() >= 2:
        p = traj.positions_m[sel]
        a, b = np.triu_indices(p.shape[1], 1)
        rel = (p[:, a] - p[:, b]) - (p[0, a] - p[0, b])  # each pair's displacement since the stall began
        dist = np.linalg.norm(p[:, a] - p[:, b], axis=-1)
        d["stall_max_relative_displacement_m"] = float(np.linalg.norm(rel, axis=-1).max())
        d["stall_max_closing_m"] = float((dist[0] - dist.min(axis=0)).max())
        d["stall_min_pair_distance_m"] = float(dist.min())


MAX_VEHICLES = 9  # vehicle ports base..base+8, the joystick on base+9: each run owns 10 ports


def _fleet(sc_path: Path, count: int, work: Path, base_port: int, speedup: float, seed: int, lockstep: bool,
           sim_args: tuple[str, ...] = (), key_args: tuple[str, ...] = ()
           ) -> tuple[list[str], Any, list[int], int]:
    """(simulator command, ground station command for a run-dir name, vehicle ports, joystick port)."""
    if not 1 <= count <= MAX_VEHICLES:
        raise ValueError(f"{count} vehicles: a run has 10 UDP ports (vehicles base..base+8, joystick base+9), "
                         f"so 1..{MAX_VEHICLES} vehicles")
    sim_cmd = [FORMATION, "sim", str(sc_path), "--count", str(count), "--speedup", str(speedup),
               "--ports", "base", "--base-port", str(base_port), "--seed", str(seed), "--run-dir", str(work / "T"),
               *sim_args, *key_args, *(["--lockstep"] if lockstep else [])]
    joy_port = base_port + 9
    ports = [base_port + k for k in range(count)]

    def gcs_cmd(out: str) -> list[str]:
        cmd = [FORMATION, "gcs", str(sc_path), "--run-dir", str(work / out), "--joystick",
               f"udpin:127.0.0.1:{joy_port}"]
        for p in ports:
            cmd += ["--vehicle", f"udpout:127.0.0.1:{p}"]
        return cmd + list(key_args) + (["--lockstep"] if lockstep else [])

    return sim_cmd, gcs_cmd, ports, joy_port


def run_case(case: Case, work: Path, base_port: int, speedup: float = 8.0, seed: int = 1,
             timeout_s: float = 150.0, lockstep: bool = True, *, scenario: Path = SCENARIO,
             loss_mode: str = "continue") -> Result:
    """Fly one case in ``work`` (created) on UDP ports base_port..base_port+9; returns the figures.

    ``scenario`` is flown with its own vehicle count (at most :data:`MAX_VEHICLES`). A ``loss`` case flies
    with ``safety.on_vehicle_loss: loss_mode`` in the run's scenario copy and its faults' t_s counted from
    the engagement: the simulator runs with ``--faults-on-sigusr1`` (it never sees the engagement; scripted
    fault times count from its start, and take-off plus the flight to the hover positions take 15-23 s of
    simulated time at speed-up 8 in lockstep, varying run to run) and gets SIGUSR1 as soon as the ground
    station's events.log shows "-> engaged" (a poll every 50 ms wall: at speed-up 8 up to about 0.4 s of
    vehicle time late; each run reports where its first fault fell). ``continue`` runs are judged from the
    truth segment by segment (:func:`_judge_segments`, on the ground station's segments.json).

    A ``stall_gcs_extra_s`` case always flies WITHOUT lockstep, whatever ``lockstep`` says: in lockstep the
    simulator's clock waits for a silent ground station, so a stopped one would stop the vehicles' time
    too and the vehicles would never fly blind. Free-running, its vehicle-time stall is wall x speed-up."""
    from formation.metrics import summarize
    from rundir import load_trajectory, read_events
    from scenario import load_scenario

    if case.stall_gcs_extra_s is not None:
        lockstep = False
    faults = case.faults
    work.mkdir(parents=True, exist_ok=True)
    # the safety issue's cases fly land_all (its figures: hold and land), whatever the scenario's default
    sc_path = write_scenario(work / SCENARIO_YAML, faults, scenario, loss_mode if case.loss else "land_all")
    sc = load_scenario(sc_path)
    n = sc.vehicles.count
    res = Result(case.name, loss_mode=loss_mode if case.loss else None)
    res.details["lockstep"] = lockstep
    res.details["faults"] = list(faults)
    key_args: list[str] = []
    key_file = work / "signing.key"
    if case.signed:
        from formation.keygen import write_key

        write_key(str(key_file), force=True)
        key_args = ["--key", str(key_file)]
    sim_args = (*case.sim_args, "--faults-on-sigusr1") if case.loss else case.sim_args
    sim_cmd, gcs_cmd, ports, joy_port = _fleet(sc_path, n, work, base_port, speedup, seed, lockstep,
                                               sim_args, tuple(key_args))

    sim_out = open(work / "sim.out", "w")  # noqa: SIM115 - closed below
    sim = subprocess.Popen(sim_cmd, stdout=sim_out, stderr=subprocess.STDOUT)
    intruder = Intruder(ports, joy_port) if case.signed else None
    gcs_procs: list[subprocess.Popen] = []
    try:
        _wait_text(work / "sim.out", "Ctrl-C to stop", 60.0, sim)
        gcs_out = open(work / "gcs.out", "w")  # noqa: SIM115
        gcs = subprocess.Popen(gcs_cmd("G"), stdout=gcs_out, stderr=subprocess.STDOUT)
        gcs_procs.append(gcs)
        if intruder is not None:
            intruder.start()
        if case.kill_gcs:
            _wait_text(work / "G" / EVENTS_LOG, "waypoint 1/3 reached", timeout_s, gcs)
            os.kill(gcs.pid, signal.SIGKILL)
            gcs.wait(10)
            res.details["killed_at_wall"] = time.time()
            time.sleep(1.0)  # the vehicles are on their own: GUID_TIMEOUT stops them
            gcs2_out = open(work / "gcs2.out", "w")  # noqa: SIM115
            gcs = subprocess.Popen(gcs_cmd("G2"), stdout=gcs2_out, stderr=subprocess.STDOUT)
            gcs_procs.append(gcs)
        elif case.stall_gcs_extra_s is not None:
            stall_s = sc.safety.setpoint_timeout_s + case.stall_gcs_extra_s  # vehicle seconds
            res.details.update(_stall_gcs(gcs, work / "G" / EVENTS_LOG, case.stall_at, stall_s, speedup,
                                          timeout_s))
        elif case.loss and _wait_text(work / "G" / EVENTS_LOG, "-> engaged", timeout_s, gcs) and sim.poll() is None:
            os.kill(sim.pid, signal.SIGUSR1)  # the faults' clock starts now (formation sim --faults-on-sigusr1)
        try:
            res.gcs_code = gcs.wait(timeout_s)
        except subprocess.TimeoutExpired:
            res.gcs_code = None
        time.sleep(max(1.0, 2 * GUID_TIMEOUT_S / speedup))  # let a lost vehicle's own timeout act
    finally:
        if intruder is not None:
            intruder.stop_flag.set()
        for p in gcs_procs:
            _stop(p)
        _stop(sim)
        sim_out.close()
    # -- figures from the truth ------------------------------------------------------------------
    g_dir = work / "G"
    summary = json.loads((g_dir / SUMMARY_JSON).read_text()) if (g_dir / SUMMARY_JSON).exists() else {}
    events_log = (g_dir / EVENTS_LOG).read_text() if (g_dir / EVENTS_LOG).exists() else ""
    res.exit_reason = summary.get("exit_reason", "")
    res.rejected_gcs = int(summary.get("rejected", {}).get("total", 0))
    if case.kill_gcs and (work / "G2" / SUMMARY_JSON).exists():
        s2 = json.loads((work / "G2" / SUMMARY_JSON).read_text())
        res.details["second"] = {"exit_reason": s2.get("exit_reason"), "reattached": s2.get("reattached")}
        res.rejected_gcs += int(s2.get("rejected", {}).get("total", 0))
        res.exit_reason = s2.get("exit_reason", "")
    events = read_events(work / "T" / EVENTS_JSONL)
    res.contacts = sum(e["kind"] in ("contact", "ground_impact") for e in events)
    for e in events:
        if e["kind"] == "link_stats":
            res.rejected_sim += sum(int(v) for v in e.get("detail", {}).get("rejected", {}).values())
    res.details["sim_events"] = {k: sum(e["kind"] == k for e in events)
                                 for k in sorted({e["kind"] for e in events})}
    res.details["setpoint_timeout_ids"] = sorted({e["id"] for e in events if e["kind"] == "setpoint_timeout"})
    res.details["disarmed_ids"] = sorted({e["id"] for e in events if e["kind"] == "disarmed"})
    traj = load_trajectory(work / "T" / TRAJECTORY.name, n)
    res.details["traj"] = traj
    pos = traj.positions_m
    a, b = np.triu_indices(n, 1)
    res.min_pair_distance_m = float(np.linalg.norm(pos[:, a] - pos[:, b], axis=-1).min())
    res.min_pair_margin_m = res.min_pair_distance_m - 2 * sc.vehicles.radius_m
    te = summary.get("t_engage_vehicle_s")
    res.details["engaged"] = te is not None or "-> engaged" in events_log
    res.details["gcs_summary_note"] = summary.get("note", "")
    abort_t = _events_t(events_log, "abort (")
    m = re.search(r"abort \([A-Z]+\): (.*)", events_log)
    res.abort_reason = m.group(1) if m else ""
    if case.stall_gcs_extra_s is not None:
        _stall_figures(res, g_dir, traj, events, sc, te, abort_t)
    if case.kill_gcs:  # the killed ground station wrote no summary: its tlog tells when it stopped
        res.details["last_setpoint_s"] = _last_setpoint_vehicle_s(g_dir / TELEMETRY_TLOG)
    if te is not None:
        tl = summary.get("t_land_s")
        end = abort_t if abort_t is not None else tl
        try:
            truth = summarize(traj, sc, t_engage_s=te, t_end_s=None if end is None else te + end, source="truth")
            res.max_bound_ratio = truth["max_bound_ratio"]
            full = summarize(traj, sc, t_engage_s=te, t_end_s=None if tl is None else te + tl, source="truth")
            res.completed = bool(full["mission_complete"])
            res.min_altitude_m = full["min_altitude_m"]
            res.details["truth"] = full
        except ValueError as exc:
            res.details["truth_error"] = str(exc)
        fault_t = _first_fault_t(events) if case.loss else (faults[0]["t_s"] if faults else None)
        if fault_t is not None and abort_t is not None:
            res.reaction_s = te + abort_t - fault_t
        if "stall_start_vehicle_s" in res.details and abort_t is not None:  # from the stall's start: it includes
            res.reaction_s = te + abort_t - res.details["stall_start_vehicle_s"]  # the stall itself
            res.details["reaction_after_sigcont_s"] = res.reaction_s - res.details["stall_vehicle_s"]
        if case.loss and fault_t is not None:
            res.fault_after_engage_s = fault_t - float(te)
            armed = [e["t_s"] for e in events if e["kind"] == "faults_armed"]
            res.details["armed_after_engage_s"] = armed[0] - float(te) if armed else None
    if case.loss and loss_mode == "continue":
        _judge_segments(res, g_dir, traj, sc, te, summary)
    if case.signed:
        blobs = [key_file.read_bytes(), key_file.read_bytes().hex().encode()]
        leaks = [str(f) for f in list(g_dir.rglob("*")) + list((work / "T").rglob("*"))
                 + [work / "gcs.out", work / "sim.out"] if f.is_file() and any(x in f.read_bytes() for x in blobs)]
        res.details["key_leaks"] = leaks
        res.details["intruder_sent"] = intruder.sent if intruder is not None else 0
    return res


def _first_fault_t(events: list[dict]) -> float | None:
    """Simulated time of the first fault that started (the truth's events.jsonl); None: none did."""
    starts = [float(e["t_s"]) for e in events if e["kind"] == "fault" and e.get("detail", {}).get("phase") == "start"]
    return min(starts) if starts else None


def _judge_segments(res: Result, g_dir: Path, traj: Any, sc: Any, te: float | None, summary: dict[str, Any]) -> None:
    """A ``continue`` run from the truth, segment by segment (:func:`rundir.summarize_segments` on the
    ground station's segments.json, its mission times shifted by ``t_engage_vehicle_s``), up to the start
    of the final landing (``t_land_s``): completed (every waypoint reached by the centroid of the vehicles
    still flying), bound breaches within segments (each against its own restarted bounds), re-plans and the
    final vehicle count. What cannot be judged leaves ``judge_error`` and ``completed`` False: a run
    without segments.json is never counted as a success."""
    from rundir import read_segments, summarize_segments
    from scenario.adapt import figure_spec

    res.completed = False  # the all-vehicle centroid of summarize does not count here
    res.max_bound_ratio = float("nan")
    seg_path = g_dir / SEGMENTS_JSON
    if te is None:
        res.judge_error = "the formation never engaged"
        return
    if not seg_path.exists():
        res.judge_error = f"no {SEGMENTS_JSON}: the ground station wrote none (with on_vehicle_loss continue it must)"
        return
    try:
        doc = read_segments(seg_path)
        tl = summary.get("t_land_s")
        fig = summarize_segments(traj, figure_spec(sc), doc, t_engage_s=float(te),
                                 t_end_s=None if tl is None else float(te) + float(tl), source="truth",
                                 contact_distance_m=2 * sc.vehicles.radius_m)
    except ValueError as exc:  # RunDataError included
        res.judge_error = str(exc)
        return
    res.details["segments_truth"] = fig
    res.completed = bool(fig["mission_complete"])
    res.segment_breaches = int(fig["bound_breaches"])
    res.replans = int(fig["replans"])
    res.vehicles_final = int(fig["vehicles_final"])
    if fig["max_bound_ratio"] is not None:
        res.max_bound_ratio = float(fig["max_bound_ratio"])
    res.details["final"] = fig["final"]


def _category(reason: str) -> str:
    return re.sub(r"[0-9]+(\.[0-9]+)?", "#", reason.split(" (")[0])[:48]


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else float("nan")


def format_table(rows: list[tuple[str, float, list[Result]]], contact_m: float) -> str:
    """One row per (case, speed-up): runs, missions completed, truth contacts, truth bound breaches,
    min pair distance (min and median over runs) beside the contact distance, reaction (vehicle s
    from the fault to the hold: median and max), outcomes."""
    head = (f"{'fault':<16} {'speed-up':>8} {'runs':>4} {'completed':>9} {'contacts':>8} {'breaches':>8} "
            f"{'min pair (min/med)':>18} {'contact':>7} {'max ratio':>9} {'reaction (med/max)':>18}  outcome")
    lines = [head, "-" * len(head)]
    for name, speedup, rs in rows:
        ratios = [r.max_bound_ratio for r in rs if np.isfinite(r.max_bound_ratio)]
        reacts = [r.reaction_s for r in rs if r.reaction_s is not None]
        pairs = [r.min_pair_distance_m for r in rs if np.isfinite(r.min_pair_distance_m)]
        outcome = "; ".join(sorted({_category(r.abort_reason or r.exit_reason) for r in rs}))
        pair = f"{min(pairs):.2f}/{_pct(pairs, 50):.2f} m" if pairs else "-"
        react = f"{_pct(reacts, 50):.2f}/{max(reacts):.2f} s" if reacts else "-"
        lines.append(f"{name:<16} {speedup:>8g} {len(rs):>4} {sum(r.completed for r in rs):>9} "
                     f"{sum(r.contacts for r in rs):>8} {sum(r.max_bound_ratio >= 1.0 for r in rs):>8} "
                     f"{pair:>18} {contact_m:>5.2f} m {(f'{max(ratios):.3f}') if ratios else '-':>9} "
                     f"{react:>18}  {outcome}")
    lines.append("contacts = contact and ground-impact events in the truth log (all runs); breaches = runs whose truth "
                 "max bound ratio >= 1 over the engaged window up to the first safety action; min pair = truth, "
                 "whole flight; contact = 2 x vehicles.radius_m")
    return "\n".join(lines)


def loss_label(name: str, mode: str) -> str:
    """The row name of a lost-vehicle case flown in ``mode``: ``continue-X`` or ``land_all-X``."""
    return name if mode == "continue" else "land_all-" + name.removeprefix("continue-")


def format_loss_table(rows: list[tuple[str, str, float, list[Result]]], contact_m: float) -> str:
    """The lost-vehicle cases (issue 15), one row per (case, loss mode, speed-up), the continue row beside
    the land_all row of the same fault: runs, completed, contacts, breaches, min pair distance and its
    margin over the contact distance, re-plans and final vehicle count (continue), where the fault fell
    after engagement, outcomes."""
    head = (f"{'fault':<32} {'speed-up':>8} {'runs':>4} {'completed':>9} {'contacts':>8} {'breaches':>8} "
            f"{'min pair (min/med)':>18} {'margin':>7} {'re-plans':>8} {'final n':>7} {'fault@engage+':>13}  outcome")
    lines = [head, "-" * len(head)]
    for label, mode, speedup, rs in rows:
        pairs = [r.min_pair_distance_m for r in rs if np.isfinite(r.min_pair_distance_m)]
        pair = f"{min(pairs):.2f}/{_pct(pairs, 50):.2f} m" if pairs else "-"
        margin = f"{min(pairs) - contact_m:+.2f}" if pairs else "-"
        offs = [r.fault_after_engage_s for r in rs if r.fault_after_engage_s is not None]
        off = f"{min(offs):.1f}-{max(offs):.1f} s" if offs else "-"
        if mode == "continue":
            judged = [r for r in rs if not r.judge_error]
            breaches = str(sum(r.segment_breaches or 0 for r in judged)) if judged else "-"
            rp = sorted({r.replans for r in judged if r.replans is not None})
            fn = sorted({r.vehicles_final for r in judged if r.vehicles_final is not None})
            replans = "/".join(map(str, rp)) if rp else "-"
            final = "/".join(map(str, fn)) if fn else "-"
            errors = sorted({_category(r.judge_error) for r in rs if r.judge_error})
            outcome = "; ".join(sorted({str(r.details.get("final", "")) for r in judged} - {""}) or [])
            if errors:
                outcome = "; ".join([x for x in [outcome] if x] + [f"NOT JUDGED ({len(rs) - len(judged)}): "
                                                                   + "; ".join(errors)])
        else:
            breaches = str(sum(r.max_bound_ratio >= 1.0 for r in rs))
            replans = final = "-"
            outcome = "; ".join(sorted({_category(r.abort_reason or r.exit_reason) for r in rs}))
        lines.append(f"{label:<32} {speedup:>8g} {len(rs):>4} {sum(r.completed for r in rs):>9} "
                     f"{sum(r.contacts for r in rs):>8} {breaches:>8} {pair:>18} {margin:>7} {replans:>8} "
                     f"{final:>7} {off:>13}  {outcome}")
    lines.append(f"continue rows: completed = every waypoint reached by the centroid of the vehicles still flying "
                 f"(truth); breaches = segments whose truth max bound ratio >= 1 against that segment's bounds, "
                 f"restarted at its t0 (G/{SEGMENTS_JSON}); land_all rows: runs whose truth max bound ratio >= 1 "
                 f"up to the first safety action, completed by the centroid of all vehicles. contacts = contact "
                 f"and ground-impact events; min pair = truth, whole flight, every pair (lost vehicles "
                 f"included); margin = min pair - contact distance {contact_m:.2f} m (2 x vehicles.radius_m); "
                 f"fault@engage+ = the first fault's simulated time minus the run's engagement")
    return "\n".join(lines)


DESCRIPTION = """\
Each case flies SCENARIO (default scenario 1) with formation sim and formation gcs as
processes over loopback UDP, a fault at simulated t = 45 s (a silent vehicle, a weak motor, a mode
switch, link loss and outages, a killed or stalled ground station, unsigned intruders), a few seeds
each; the table comes from the simulator's truth: missions completed, bound breaches, contacts,
packets rejected, reaction times.

The continue-* cases (issue 15) lose vehicles 20 s after engagement (and a second one 15 s later) and
fly with safety.on_vehicle_loss from --loss-mode written into the run's scenario copy; their fault
times count from the engagement (formation sim --faults-on-sigusr1, signalled when the ground station
logs it). Their rows come from the truth judged segment by segment on the ground station's segments.json."""

EXAMPLES = (
    ("formation bench faults", "every case, 3 runs each at speed-up 8"),
    ("formation bench faults --cases motor,loss30 --runs 5 --run-dir runs/faults --json-file faults.json",
     "two cases, the runs kept, the figures as JSON"),
    ("formation bench faults --cases continue-follower-silent,continue-two-followers --loss-mode both --runs 20 "
     "--real-time-runs 3", "issue 15's flights: continue beside land_all, 20 runs at speed-up 8 and 3 at 1"),
    ("formation bench faults configs/scenario7.yaml --cases continue-follower-then-leader --loss-mode both",
     "seven vehicles: a follower, then the leader lost"),
)

EXIT_CODES = (
    (0, "no run had a contact or a bound breach, and every continue run was judged"),
    (1, "some run had a contact or a bound breach, or a continue run could not be judged (no segments.json)"),
    (2, "bad arguments (an unknown case, a scenario with too many vehicles or that scripts faults)"),
    (130, "Ctrl-C"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", default=",".join(CASES), help=f"comma-separated subset of {', '.join(CASES)}")
    # the project's convention (tests/test_cli_conventions.py): the scenario is the positional, never --scenario
    p.add_argument("scenario", nargs="?", default=str(SCENARIO), metavar="SCENARIO",
                   help=f"scenario flown, with its own vehicle count (1..{MAX_VEHICLES}; default "
                        f"configs/{SCENARIO.name}); it must not script faults")
    p.add_argument("--loss-mode", choices=(*LOSS_MODES, "both"), default="continue",
                   help="safety.on_vehicle_loss for the continue-* cases; both: each flown in both modes, the rows "
                        "side by side (default continue)")
    p.add_argument("--runs", type=int, default=3, help="runs per case at --speedup (seeds 1..N)")
    p.add_argument("--speedup", type=float, default=8.0, metavar="K", help="simulator speed-up (the tests use 8)")
    p.add_argument("--real-time-runs", type=int, default=0, metavar="N",
                   help="also fly the first N seeds of each case at speed-up 1 (same outcome expected)")
    p.add_argument("--jobs", type=int, default=2, help="runs side by side, each pinned to a core of its own")
    p.add_argument("--free-run", action="store_true",
                   help="fly without lockstep (the simulator does not wait for a late ground station); the "
                        "gcs-stall cases always fly without it")
    # below Linux's ephemeral range (32768-60999): a port there may be taken as the local port of some other
    # socket of the run (a loss10 run under load once found its joystick port 37019 already in use)
    p.add_argument("--base-port", type=int, default=27000, help="UDP ports base.. (10 per job)")
    p.add_argument("--run-dir", default=None, metavar="DIR", help="keep every run's directory here (DIR/CASE-xK-N)")
    p.add_argument("--json-file", default=None, metavar="FILE", help="also write the figures as JSON")


def _bad_usage(msg: str) -> int:
    print(f"formation bench faults: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from concurrent.futures import ThreadPoolExecutor

    from scenario import ConfigError, load_scenario

    names = [n.strip() for n in args.cases.split(",") if n.strip()]
    bad = [n for n in names if n not in CASES]
    if bad:
        return _bad_usage(f"unknown case(s) {bad}; choose from {list(CASES)}")
    if args.runs < 1 or args.real_time_runs < 0 or args.jobs < 1:
        return _bad_usage("--runs and --jobs must be >= 1, --real-time-runs >= 0")
    scenario = Path(args.scenario)
    try:
        sc = load_scenario(scenario)
    except (ConfigError, OSError) as exc:
        return _bad_usage(f"{scenario}: {exc}")
    if re.search(r"^faults\s*:", scenario.read_text(), flags=re.M):
        return _bad_usage(f"{scenario} scripts faults; the bench scripts its own")
    n = sc.vehicles.count
    if n > MAX_VEHICLES:
        return _bad_usage(f"{scenario} has {n} vehicles; a run has ports for 1..{MAX_VEHICLES}")
    too_few = [(c, f["vehicle"]) for c in names for f in CASES[c].faults
               if f.get("vehicle") is not None and f["vehicle"] >= n]
    if too_few:
        return _bad_usage(f"case {too_few[0][0]} faults vehicle {too_few[0][1]}, the scenario has {n} vehicles")
    modes = LOSS_MODES if args.loss_mode == "both" else (args.loss_mode,)
    root = Path(args.run_dir) if args.run_dir else Path(tempfile.mkdtemp(prefix="bench-faults-"))
    # a stalled ground station cannot be flown in lockstep, and free-running at a high speed-up the watchdog
    # holds on ordinary hiccups before the stall: those cases fly at speed-up 1 only (at least one run)
    stall = {n_ for n_ in names if CASES[n_].stall_gcs_extra_s is not None}
    Item = tuple[str, str, float, int]  # (case, loss mode, speed-up, run index)
    plan: list[Item] = []
    for name in names:
        for mode in (modes if CASES[name].loss else ("",)):
            if name not in stall:
                plan += [(name, mode, args.speedup, k) for k in range(args.runs)]
            real = max(1, args.real_time_runs) if name in stall else min(args.real_time_runs, args.runs)
            plan += [(name, mode, 1.0, k) for k in range(real)]
    plan.sort(key=lambda x: x[2])  # the real-time runs (longest) first
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    free: list[int] = list(range(args.jobs))
    lock = threading.Lock()

    def one(item: Item) -> tuple[str, str, float, Result]:
        name, mode, speedup, k = item
        with lock:
            slot = free.pop()
        try:
            if len(cores) >= args.jobs > 1:
                os.sched_setaffinity(0, {cores[slot]})  # this thread; the processes it starts inherit it
            label = loss_label(name, mode) if mode else name
            r = run_case(CASES[name], root / f"{label}-x{speedup:g}-{k + 1}", args.base_port + 10 * slot, speedup,
                         seed=k + 1, lockstep=not args.free_run, scenario=scenario, loss_mode=mode or "continue")
        finally:
            if cores:
                os.sched_setaffinity(0, set(cores))
            with lock:
                free.append(slot)
        extra = (f", segments breached {r.segment_breaches}, re-plans {r.replans}, final vehicles {r.vehicles_final}"
                 f"{', NOT JUDGED: ' + r.judge_error if r.judge_error else ''}" if mode == "continue" else "")
        print(f"{label} x{speedup:g} run {k + 1}: gcs exit {r.gcs_code}, completed {r.completed}, max ratio "
              f"{r.max_bound_ratio:.3f}, contacts {r.contacts}, min pair {r.min_pair_distance_m:.2f} m, "
              f"reaction {r.reaction_s}, {r.abort_reason or r.exit_reason}{extra}", file=sys.stderr, flush=True)
        return name, mode, speedup, r

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        done = list(pool.map(one, plan))
    speeds = sorted({x[2] for x in plan}, reverse=True)
    rows = [(name, sp, [r for n_, _, s_, r in done if n_ == name and s_ == sp])
            for sp in speeds for name in names if not CASES[name].loss]
    loss_rows = [(loss_label(name, mode), mode, sp, [r for n_, m_, s_, r in done if n_ == name and m_ == mode
                                                     and s_ == sp])
                 for sp in speeds for name in names if CASES[name].loss for mode in modes]
    contact_m = 2 * sc.vehicles.radius_m
    if any(rs for _, _, rs in rows):
        print(format_table([row for row in rows if row[2]], contact_m))
    if any(rs for *_, rs in loss_rows):
        print(format_loss_table([row for row in loss_rows if row[3]], contact_m))
    if args.json_file:
        Path(args.json_file).write_text(json.dumps(
            {"scenario": str(scenario),
             "cases": [{"case": label, "speedup": sp, "loss_mode": mode or None, "runs": [
                 {k: v for k, v in r.__dict__.items() if k != "details"} for r in rs]}
                 for label, mode, sp, rs in [(n_, "", sp, rs) for n_, sp, rs in rows] + loss_rows]},
            indent=1, default=str))
    worst = [label for label, _, rs in rows if any(r.contacts or r.max_bound_ratio >= 1.0 for r in rs)]
    for label, mode, _, rs in loss_rows:
        if mode == "continue":
            if any(r.contacts or r.judge_error or (r.segment_breaches or 0) > 0 for r in rs):
                worst.append(label)
        elif any(r.contacts or r.max_bound_ratio >= 1.0 for r in rs):
            worst.append(label)
    return 1 if worst else 0


def main(argv: list[str] | None = None) -> int:
    """``formation bench faults ARGS`` in-process; returns the exit code."""
    from formation.cli import main as formation_main

    return formation_main(["bench", "faults", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
