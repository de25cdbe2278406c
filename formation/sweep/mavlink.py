"""``--mode mavlink``: one run = ``formation sim`` + ``formation gcs`` as processes on loopback UDP, the real
ground-station code path (as ``formation bench faults`` flies its cases), figures from the simulator's truth.

Ports: every run takes a slot, a block of ``SLOT_PORTS`` UDP ports from ``BASE_PORT + SLOT_PORTS * k``,
held by an exclusive lock file (``fcntl``) in the temp directory for as long as it flies, so concurrent runs
on one machine, from any worker process, never share a port; a slot whose ports are taken by something
else is skipped. Processes are stopped by their PID. Faults are the scenario's ``faults:`` (simulator time),
wind a gust fault on every vehicle from t = 0, link impairments ``formation sim --loss/--delay-ms/
--jitter-ms``, position noise ``--gps-noise-m``; the ground station reads its reaction from the scenario.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

# the process helpers formation bench faults flies its runs with
from formation.bench_faults import _events_t, _stop, _wait_text
from formation.sweep.spec import Plan, RunSpec

BASE_PORT = 33000
SLOT_PORTS = 16  # vehicles (up to 15) + the joystick port
MAX_SLOTS = 64
SPEEDUP = 10.0  # vehicle seconds per wall second, in lockstep with the ground station
LOCK_DIR = Path(tempfile.gettempdir()) / "formation-sweep-ports"


def _ports_free(base: int, count: int) -> bool:
    socks = []
    try:
        for p in range(base, base + count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", p))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


@contextmanager
def port_slot(count: int) -> Iterator[int]:
    """The base port of a free, locked block of ``count`` UDP ports on 127.0.0.1 (released on exit)."""
    if count > SLOT_PORTS:
        raise ValueError(f"{count} ports needed, a slot has {SLOT_PORTS}")
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for k in range(MAX_SLOTS):
        f = open(LOCK_DIR / f"slot-{k}.lock", "w")  # noqa: SIM115 - held for the whole run
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        base = BASE_PORT + SLOT_PORTS * k
        if not _ports_free(base, count):
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
            continue
        try:
            yield base
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
        return
    raise RuntimeError(f"no free port slot of {SLOT_PORTS} UDP ports from {BASE_PORT} ({MAX_SLOTS} slots busy)")


def _formation() -> list[str]:
    exe = Path(sys.executable).with_name("formation")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "formation.cli"]


def fly_mavlink(plan: Plan, run: RunSpec, ports: Any = None, keep_dir: Path | None = None,
                timeout_s: float = 300.0) -> dict[str, Any]:
    """Fly one run over MAVLink; the summary figures (from truth) plus the ground station's outcome."""
    from scenario import require_flyable

    scenario, text = plan.scenario_for(run)
    require_flyable(scenario)
    if keep_dir is not None:
        keep_dir.mkdir(parents=True, exist_ok=True)
        return _fly(scenario, text, run, keep_dir, timeout_s)
    with tempfile.TemporaryDirectory(prefix=f"sweep-{run.run_id}-") as tmp:
        return _fly(scenario, text, run, Path(tmp), timeout_s)


def _fly(scenario: Any, text: str, run: RunSpec, work: Path, timeout_s: float) -> dict[str, Any]:
    from formation.metrics import summarize
    from rundir import EVENTS_JSONL, EVENTS_LOG, SUMMARY_JSON, TRAJECTORY, load_trajectory, read_events

    n = scenario.n_vehicles
    sc_path = work / "scenario.yaml"
    sc_path.write_text(text)
    d = run.drawn
    extra: list[str] = []
    if d.get("link_loss", 0) > 0:
        extra += ["--loss", f"{d['link_loss']!r}"]
    if d.get("link_delay_ms", 0) > 0:
        extra += ["--delay-ms", f"{d['link_delay_ms']!r}"]
    if d.get("link_jitter_ms", 0) > 0:
        extra += ["--jitter-ms", f"{d['link_jitter_ms']!r}"]
    if d.get("noise_sigma_m", 0) > 0:
        extra += ["--gps-noise-m", f"{d['noise_sigma_m']!r}"]
    with port_slot(n + 1) as base:
        ports = [base + k for k in range(n)]
        joy = base + n
        sim_cmd = _formation() + ["sim", str(sc_path), "--count", str(n), "--speedup", f"{SPEEDUP:g}", "--ports",
                                  "base", "--base-port", str(base), "--seed", str(run.seed), "--run-dir",
                                  str(work / "T"), "--lockstep", *extra]
        gcs_cmd = _formation() + ["gcs", str(sc_path), "--run-dir", str(work / "G"), "--joystick",
                                  f"udpin:127.0.0.1:{joy}", "--lockstep"]
        for p in ports:
            gcs_cmd += ["--vehicle", f"udpout:127.0.0.1:{p}"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(work / "sim.out", "w") as sim_out, open(work / "gcs.out", "w") as gcs_out:
            sim = subprocess.Popen(sim_cmd, stdout=sim_out, stderr=subprocess.STDOUT, env=env,
                                   start_new_session=True)
            gcs = None
            try:
                if not _wait_text(work / "sim.out", "Ctrl-C to stop", 60.0, sim):
                    raise RuntimeError("formation sim did not start: " + (work / "sim.out").read_text()[-500:])
                gcs = subprocess.Popen(gcs_cmd, stdout=gcs_out, stderr=subprocess.STDOUT, env=env,
                                       start_new_session=True)
                try:
                    gcs_code: int | None = gcs.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    gcs_code = None
            finally:
                if gcs is not None:
                    _stop(gcs)
                _stop(sim)
    g_summary = json.loads((work / "G" / SUMMARY_JSON).read_text()) if (work / "G" / SUMMARY_JSON).exists() else {}
    events_log = (work / "G" / EVENTS_LOG).read_text() if (work / "G" / EVENTS_LOG).exists() else ""
    events = read_events(work / "T" / EVENTS_JSONL) if (work / "T" / EVENTS_JSONL).exists() else []
    contacts = sum(e["kind"] == "contact" for e in events)
    impacts = sum(e["kind"] == "ground_impact" for e in events)
    te = g_summary.get("t_engage_vehicle_s")
    if te is None:
        raise RuntimeError(f"the formation never engaged (ground station exit {gcs_code}): "
                           + (work / "gcs.out").read_text()[-500:])
    abort_t = _events_t(events_log, "abort (")
    m = re.search(r"abort \([A-Z]+\): (.*)", events_log)
    traj = load_trajectory(work / "T" / TRAJECTORY.name, n)
    tl = g_summary.get("t_land_s")
    end = abort_t if abort_t is not None else tl
    s = summarize(traj, scenario, t_engage_s=te, t_end_s=None if end is None else te + end, source="truth")
    if abort_t is not None:
        s["mission_complete"] = False
    s.update(contacts=contacts, ground_impacts=impacts, abort_t_s=abort_t, abort_reason=m.group(1) if m else "",
             bound_violations=int(s["max_bound_ratio"] >= 1.0), gcs_exit=gcs_code,
             exit_reason=g_summary.get("exit_reason", ""), base_port=base)
    if contacts or impacts:
        s["outcome"] = "contact"
    elif abort_t is not None:
        s["outcome"] = "aborted_safely"
    else:
        s["outcome"] = "complete" if s["mission_complete"] else "incomplete"
    (work / "summary_truth.json").write_text(json.dumps(s, indent=1, default=str))
    return s


