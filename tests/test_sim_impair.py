"""Link impairments: the pure Impairment model, its wiring in the simulator, and the netem relay.

Ports 34000-34499.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import time

import numpy as np
import pytest

from scenario.world import default_world
from sim import cli
from sim.impair import REORDER_MAX_HOLD_S, Impairment, ImpairmentSpec, OutageChain, link_pair, spec_from_args
from sim.netem import NetemRelay, parse_endpoint
from sim.server import SimError, SimServer


def _feed(imp: Impairment, n: int, dt: float = 0.01) -> list[tuple[float, int]]:
    """Push packets 0..n-1 every dt, pop each step: (release time, packet) in release order."""
    out = []
    t = 0.0
    for k in range(n):
        t = k * dt
        imp.push(t, k)
        out.extend((t, p) for p in imp.pop_due(t))
    for j in range(1, 2000):
        tt = t + j * dt
        out.extend((tt, p) for p in imp.pop_due(tt))
        if len(imp) == 0:
            break
    return out


def test_no_impairment_is_transparent():
    imp = Impairment(ImpairmentSpec(), seed=1)
    out = _feed(imp, 100)
    assert [p for _, p in out] == list(range(100))
    assert all(abs(t - p * 0.01) < 1e-12 for t, p in out)
    c = imp.counters
    assert c["packets"] == c["delivered"] == 100 and c["dropped"] == c["delayed"] == 0


def test_independent_loss_rate_and_seed():
    spec = ImpairmentSpec(loss=0.1)
    a = Impairment(spec, seed=[3, 0])
    out = _feed(a, 20_000)
    rate = a.counters["dropped"] / 20_000
    # binomial: sd = sqrt(0.1 * 0.9 / 20000) = 0.0021; 4 sd
    assert abs(rate - 0.1) < 0.0085
    assert a.counters["dropped_loss"] == a.counters["dropped"] and a.counters["dropped_outage"] == 0
    b = Impairment(spec, seed=[3, 0])
    assert [p for _, p in _feed(b, 20_000)] == [p for _, p in out]  # same seed, same losses
    c = Impairment(spec, seed=[4, 0])
    assert [p for _, p in _feed(c, 20_000)] != [p for _, p in out]


def test_delay_and_jitter_keep_order_within_bounds():
    imp = Impairment(ImpairmentSpec(delay_ms=50.0, jitter_ms=20.0), seed=2)
    sent = {}
    t = 0.0
    out = []
    for k in range(2000):
        t = k * 0.001  # 1 kHz, finer than the jitter: FIFO must hold packets back
        sent[k] = t
        imp.push(t, k)
        out.extend((t, p) for p in imp.pop_due(t))
    for j in range(1, 200):
        out.extend((t + j * 0.001, p) for p in imp.pop_due(t + j * 0.001))
    assert [p for _, p in out] == list(range(2000))  # jitter never reorders
    lat = np.array([tr - sent[p] for tr, p in out])
    assert lat.min() >= 0.030 - 1e-9 and lat.max() <= 0.070 + 0.001 + 1e-9
    assert 0.045 < lat.mean() < 0.070  # FIFO holds early packets behind late ones: mean above 50 ms
    assert imp.counters["delayed"] == 2000


def test_duplicate_and_reorder_counts():
    imp = Impairment(ImpairmentSpec(duplicate=0.05, reorder=0.05), seed=5)
    out = [p for _, p in _feed(imp, 10_000)]
    c = imp.counters
    assert c["delivered"] == 10_000 + c["duplicated"] == len(out)
    assert 380 < c["duplicated"] < 620 and 380 < c["reordered"] < 620  # 500 +- 5 sd
    assert sorted(set(out)) == list(range(10_000))  # nothing lost
    inversions = sum(1 for a, b in zip(out, out[1:], strict=False) if b < a)
    assert inversions == c["reordered"]


def test_reorder_without_follower_is_released_in_time():
    imp = Impairment(ImpairmentSpec(reorder=1.0), seed=0)
    imp.push(0.0, "a")
    assert imp.pop_due(REORDER_MAX_HOLD_S - 0.01) == []
    assert imp.pop_due(REORDER_MAX_HOLD_S) == ["a"]
    assert imp.counters["reordered"] == 0


def test_outage_chain_statistics():
    chain = OutageChain(1.0, 9.0, np.random.default_rng(0))
    t = np.arange(0.0, 20_000.0, 0.01)
    bad = np.array([chain.in_outage(x) for x in t])
    frac = bad.mean()
    assert abs(frac - 0.1) < 0.02  # stationary outage share = 1 / (1 + 9)
    edges = np.flatnonzero(np.diff(bad.astype(int)) == 1)
    assert 1700 < len(edges) < 2300  # about 20000 s / 10 s per cycle
    assert abs(chain.outage_s / chain.outages - 1.0) < 0.1  # mean outage length


def test_burst_loss_is_shared_by_both_directions():
    up, down = link_pair(ImpairmentSpec(burst_loss_mean_s=0.5, burst_every_s=2.0), [9, 0])
    assert up.outages is down.outages
    lost_up, lost_down = [], []
    for k in range(20_000):
        t = k * 0.01
        up.push(t, k)
        down.push(t, k)
        lost_up.append(not up.pop_due(t))
        lost_down.append(not down.pop_due(t))
    assert lost_up == lost_down  # a dead radio is dead both ways
    frac = up.counters["dropped_outage"] / 20_000
    assert abs(frac - 0.2) < 0.06  # 0.5 / (0.5 + 2)


@pytest.mark.parametrize("flags, message", [
    (["--loss", "1.5"], "--loss"), (["--delay-ms", "-1"], "--delay-ms"), (["--reorder", "nan"], "--reorder"),
    (["--burst-loss-s", "1", "--burst-every-s", "0"], "--burst-every-s"),
])
def test_bad_impairment_flags(flags, message):
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    with pytest.raises(ValueError, match=message):
        spec_from_args(parser.parse_args(flags))


def test_cli_impair_vehicle_out_of_range_exits_2(capsys):
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    assert cli.run(parser.parse_args(["--count", "2", "--loss", "0.1", "--impair-vehicle", "2"])) == 2
    assert "--impair-vehicle 2" in capsys.readouterr().err


# ------------------------------------------------------------------------------ in the simulator
def _offline(spec: ImpairmentSpec | None, count: int = 1, vehicles=None, seed: int = 0, **kw) -> SimServer:
    return SimServer(default_world(count), quiet=True, ready_delay_s=0.5, impairment=spec,
                     impair_vehicles=vehicles, seed=seed, stream_on_boot=True, **kw)


def test_server_uplink_delay_in_simulated_time_and_counters():
    from pymavlink.dialects.v20 import ardupilotmega as m2

    srv = _offline(ImpairmentSpec(delay_ms=100.0))
    srv.step_offline(10)
    mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
    sent_t = srv.t_s
    srv.receive(0, mav.command_long_encode(1, 1, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
                ("127.0.0.1", 1))
    assert srv.autopilots[0].counters["commands"] == 0  # still in the link
    srv.step_offline(9)
    assert srv.autopilots[0].counters["commands"] == 0
    srv.step_offline(1)
    assert srv.autopilots[0].counters["commands"] == 1
    assert srv.t_s - sent_t == pytest.approx(0.1, abs=1e-9)
    c = srv.impairment_counters(0)
    assert c["up"]["packets"] == 1 and c["up"]["delayed"] == 1
    assert c["down"]["packets"] > 0 and c["down"]["delayed"] == c["down"]["packets"]


def test_server_loss_only_on_chosen_vehicles_and_logged(tmp_path):
    srv = None
    for k in range(20):
        srv = SimServer(default_world(3), quiet=True, ready_delay_s=0.5, impairment=ImpairmentSpec(loss=0.3),
                        impair_vehicles=[1], seed=4, stream_on_boot=True,
                        base_port=34000 + (os.getpid() % 30 + k) * 5, log_dir=tmp_path)
        try:
            srv.open()
            break
        except SimError:
            srv.close()
    else:
        pytest.skip("ports taken")
    srv.step_chunks(3000)  # 30 s of telemetry
    assert srv.impairment_counters(0) is None and srv.impairment_counters(2) is None
    down = srv.impairment_counters(1)["down"]
    assert down["packets"] > 450  # one datagram per chunk with telemetry in it (about 21 per second)
    assert abs(down["dropped"] / down["packets"] - 0.3) < 0.075  # 4 sd of a binomial with n = 630
    assert down["dropped"] == down["dropped_loss"] and down["delayed"] == 0
    srv.close()
    events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    stats = [e for e in events if e["kind"] == "link_stats"]
    assert [e["id"] for e in stats] == [0, 1, 2]
    assert stats[0]["detail"]["impairment"] is None
    assert stats[1]["detail"]["impairment"]["down"] == down
    assert any(e["kind"] == "impairment" and e["detail"]["vehicles"] == [1] for e in events)


def test_same_seed_same_losses_at_any_speedup():
    """The impairment only sees simulated time: two servers with one seed drop the same datagrams."""
    runs = []
    for _ in range(2):
        srv = _offline(ImpairmentSpec(loss=0.2, burst_loss_mean_s=0.3, burst_every_s=1.0, delay_ms=30,
                                      jitter_ms=10), seed=11)
        srv.step_offline(500)
        runs.append(srv.impairment_counters(0))
    assert runs[0] == runs[1]
    assert runs[0]["down"]["dropped_outage"] > 0


# ------------------------------------------------------------------------------ netem relay
def test_parse_endpoint():
    assert parse_endpoint("udpin:127.0.0.1:34010", "udpin") == ("127.0.0.1", 34010)
    assert parse_endpoint("udp://:34010", "udpin") == ("0.0.0.0", 34010)
    assert parse_endpoint("127.0.0.1:34011", "udpout") == ("127.0.0.1", 34011)  # an output, as MAVProxy's --out
    with pytest.raises(ValueError, match="udpout:HOST:PORT"):
        parse_endpoint("tcp:1:2", "udpout")


def _free_pair(base: int) -> tuple[socket.socket, int, int]:
    for k in range(40):
        far, listen = base + 2 * k, base + 2 * k + 1
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", far))
        except OSError:
            s.close()
            continue
        return s, far, listen
    pytest.skip("no free ports")


def test_netem_relays_both_ways_with_loss_and_delay():
    far, far_port, listen_port = _free_pair(34200 + os.getpid() % 20 * 4)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    far.settimeout(2.0)
    client.settimeout(2.0)
    try:
        relay = NetemRelay(("127.0.0.1", listen_port), ("127.0.0.1", far_port),
                           ImpairmentSpec(loss=0.25, delay_ms=200.0), seed=3, speedup=4.0)
    except OSError:
        far.close()
        client.close()
        pytest.skip("listen port taken")
    with relay:
        client.sendto(b"first", ("127.0.0.1", listen_port))
        # 200 ms of simulated delay at speedup 4 is 50 ms of wall time; loss may eat it: retry
        got = None
        for _ in range(20):
            try:
                got, addr = far.recvfrom(100)
                break
            except TimeoutError:
                client.sendto(b"first", ("127.0.0.1", listen_port))
        assert got == b"first"
        for k in range(400):
            client.sendto(b"%d" % k, ("127.0.0.1", listen_port))
            if k % 50 == 49:
                time.sleep(0.01)  # stay within the socket buffers
        far.settimeout(0.5)
        received = []
        try:
            while True:
                received.append(far.recvfrom(100)[0])
        except TimeoutError:
            pass
        far.sendto(b"reply", addr)
        reply = None
        for _ in range(20):
            try:
                reply = client.recvfrom(100)[0]
                break
            except TimeoutError:
                far.sendto(b"reply", addr)
        assert reply == b"reply"  # back to the last sender
    c = relay.counters()
    assert c["forward"]["packets"] >= 401
    assert c["forward"]["dropped"] == c["forward"]["packets"] - c["forward"]["delivered"]
    frac = c["forward"]["dropped"] / c["forward"]["packets"]
    assert 0.15 < frac < 0.35
    nums = [int(x) for x in received if x.isdigit()]
    assert nums == sorted(nums)  # delay without jitter keeps order
    assert c["forward"]["delayed"] == c["forward"]["delivered"] + len(relay.forward)
    far.close()
    client.close()


def test_netem_process_sigterm_writes_counters(tmp_path):
    import signal
    import subprocess
    import sys

    log = tmp_path / "netem.jsonl"
    far, far_port, listen_port = _free_pair(34400 + os.getpid() % 20 * 4)
    proc = subprocess.Popen([sys.executable, "-m", "formation.cli", "netem", "--listen",
                             f"udpin:127.0.0.1:{listen_port}", "--to", f"udpout:127.0.0.1:{far_port}", "--loss", "0.5",
                             "--seed", "2", "--speedup", "3", "--counters-file", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    far.settimeout(0.2)
    try:
        got = 0
        end = time.monotonic() + 10.0
        while got < 20 and time.monotonic() < end and proc.poll() is None:
            client.sendto(b"x", ("127.0.0.1", listen_port))
            try:
                far.recvfrom(10)
                got += 1
            except TimeoutError:
                pass
    finally:
        client.close()
        far.close()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 130, err  # stopped by a signal, as every command
    assert got == 20
    rec = json.loads(log.read_text().splitlines()[-1])
    assert rec["forward"]["delivered"] >= 20 and rec["forward"]["dropped"] > 0
    assert rec["forward"]["packets"] == rec["forward"]["dropped"] + rec["forward"]["delivered"]
    assert "forward:" in out and "loss 0.5" in out


def test_cli_flags_build_an_impaired_server():
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(["--count", "3", "--loss", "0.1", "--delay-ms", "50", "--jitter-ms", "20",
                              "--burst-loss-s", "1", "--burst-every-s", "10", "--duplicate", "0.01",
                              "--reorder", "0.02",
                              "--impair-vehicle", "0", "--impair-vehicle", "2", "--seed", "7"])
    srv = cli.build_server(args)
    assert srv.impairment == ImpairmentSpec(0.1, 1.0, 10.0, 50.0, 20.0, 0.01, 0.02)
    assert [srv.impairment_counters(i) is not None for i in range(3)] == [True, False, True]
    assert srv._links[0][0].outages is srv._links[0][1].outages
    assert "loss 0.1" in srv.impairment.describe() and "50 ms +- 20" in srv.impairment.describe()
