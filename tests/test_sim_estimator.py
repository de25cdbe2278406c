"""The simulator's position error model (sim/estimator.py) and what the vehicles report with it.

In-process and fast: the model is evaluated vectorized over long simulated runs; the MAVLink round trip
uses the autopilot's real encoders and pymavlink's parser, no sockets.
"""

from __future__ import annotations

import argparse
import functools
import math
import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from scenario.world import default_world  # noqa: E402
from sim import cli  # noqa: E402
from sim.autopilot import TelemetryNoise, VehicleState  # noqa: E402
from sim.estimator import (  # noqa: E402
    BLOCK_STEPS,
    DEFAULT_POSITION_NOISE,
    GRID_S,
    POSITION_NOISE_PRESETS,
    PositionErrorLevel,
    PositionErrorModel,
    position_noise_level,
)
from sim.server import SimServer  # noqa: E402

TELEMETRY_DT_S = 0.05  # LOCAL_POSITION_NED's default 20 Hz
RUN_S = 2000.0
VEHICLES = 16


@functools.lru_cache(maxsize=4)
def _runs(name: str, seed: int = 0, n: int = VEHICLES, run_s: float = RUN_S,
          dt: float = TELEMETRY_DT_S) -> tuple[np.ndarray, np.ndarray]:
    """(wander, white), each (vehicles, samples, 3), sampled at the telemetry rate (cached: read only)."""
    t = np.arange(0.0, run_s, dt)
    parts = [PositionErrorModel(name, seed, i).components(t) for i in range(n)]
    return np.array([p[0] for p in parts]), np.array([p[1] for p in parts])


def _acf(x: np.ndarray, lag: int) -> float:
    """Autocorrelation at ``lag`` samples of zero-mean series (last axis = time), pooled."""
    return float((x[..., lag:] * x[..., :-lag]).mean() / (x * x).mean())


@pytest.mark.parametrize("name", ["gps", "rtk"])
def test_stationary_sigma_matches_the_preset(name):
    lv = POSITION_NOISE_PRESETS[name]
    wander, white = _runs(name)
    total = wander + white
    assert wander[..., :2].std() == pytest.approx(lv.sigma_h_m, rel=0.1)
    assert wander[..., 2].std() == pytest.approx(lv.sigma_v_m, rel=0.1)
    assert white[..., :2].std() == pytest.approx(lv.white_h_m, rel=0.05)
    assert white[..., 2].std() == pytest.approx(lv.white_v_m, rel=0.05)
    assert total[..., :2].std() == pytest.approx(lv.total_sigma_h_m, rel=0.1)
    assert total[..., 2].std() == pytest.approx(lv.total_sigma_v_m, rel=0.1)
    assert abs(total.mean()) < 0.1 * lv.total_sigma_h_m
    # every single vehicle too, a little looser (fewer samples)
    for v in range(VEHICLES):
        assert total[v, :, :2].std() == pytest.approx(lv.total_sigma_h_m, rel=0.25)


@pytest.mark.parametrize("name", ["gps", "rtk"])
def test_autocorrelation_at_tau_is_one_over_e(name):
    lv = POSITION_NOISE_PRESETS[name]
    wander, white = _runs(name)
    taus = np.array([lv.tau_h_s, lv.tau_h_s, lv.tau_v_s])
    scale = np.array([lv.sigma_h_m, lv.sigma_h_m, lv.sigma_v_m])
    for tau in sorted(set(taus)):  # the axes with the same tau pooled (each scaled by its sigma)
        w = np.moveaxis(wander[..., taus == tau] / scale[taus == tau], 1, -1)  # time last
        lag = int(round(tau / TELEMETRY_DT_S))
        assert _acf(w, lag) == pytest.approx(math.exp(-1.0), abs=0.05)
        assert _acf(w, 2 * lag) == pytest.approx(math.exp(-2.0), abs=0.05)
        assert _acf(w, 1) == pytest.approx(math.exp(-TELEMETRY_DT_S / tau), abs=0.01)
    assert abs(_acf(np.moveaxis(white, 1, -1), 1)) < 0.02  # the white part is white


def test_edge_length_error_of_the_gps_preset_matches_px4_sitl():
    # the preset's purpose: edge-length errors of 0.1-0.25 m RMS between independent vehicles
    wander, white = _runs("gps", n=6)
    e = wander + white
    rng = np.random.default_rng(5)
    for i, j in ((0, 1), (2, 3), (4, 5)):
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        rms = math.sqrt(float(((e[i] - e[j]) @ u).var()))
        assert 0.1 <= rms <= 0.25
    for axis in range(3):
        rms = float((e[0, :, axis] - e[1, :, axis]).std())
        lv = POSITION_NOISE_PRESETS["gps"]
        expect = math.sqrt(2.0) * (lv.total_sigma_h_m if axis < 2 else lv.total_sigma_v_m)
        assert rms == pytest.approx(expect, rel=0.15)


def test_same_seed_is_identical_and_the_seed_matters():
    t = np.arange(0.0, 300.0, TELEMETRY_DT_S)
    a = PositionErrorModel("gps", 42, 3).errors(t)
    b = PositionErrorModel("gps", 42, 3).errors(t)
    assert np.array_equal(a, b)
    assert not np.allclose(a, PositionErrorModel("gps", 43, 3).errors(t))
    assert not np.allclose(a, PositionErrorModel("gps", 42, 4).errors(t))


def test_vehicles_and_axes_are_uncorrelated():
    wander, white = _runs("gps", seed=1, n=5, run_s=10_000.0, dt=0.1)
    e = wander + white
    for axis in range(3):
        c = np.corrcoef(e[:, :, axis])
        off = c[~np.eye(len(c), dtype=bool)]
        assert np.abs(off).max() < 0.1, (axis, off)
    for v in range(5):
        c = np.corrcoef(e[v].T)
        assert np.abs(c[~np.eye(3, dtype=bool)]).max() < 0.1


def test_none_is_exactly_the_truth():
    none = position_noise_level("none")
    assert not none.active
    assert np.array_equal(PositionErrorModel("none", 3, 1).errors(np.arange(0.0, 100.0, 0.05)), np.zeros((2000, 3)))
    srv = SimServer(default_world(2), seed=3, noise=TelemetryNoise(position="none"), quiet=True)
    truth = [12.345678, -7.654321, -4.321]
    for ap in srv.autopilots:
        assert ap.position_error is None
        ap.update(VehicleState(12.34, list(truth), [0.5, -0.25, 0.1], [0.0] * 3, [0.0] * 3, [1, 0, 0, 0], False, 0.0))
        pos, vel, _ = ap._reported()
        assert pos == truth and vel == [0.5, -0.25, 0.1]
        assert ap.position_error_ned() == [0.0, 0.0, 0.0]


def test_the_error_is_a_function_of_simulated_time_alone():
    """Any query pattern (every grid step, the telemetry rate, irregular times, backwards, vectorized)
    gives the same error at the same simulated time: so does any chunking or speedup."""
    t_fine = np.arange(0, 6 * BLOCK_STEPS) * GRID_S  # 61 s, every grid step
    ref = PositionErrorModel("gps", 9, 2).errors(t_fine)
    # one scalar query per 10 ms tick (a 100 Hz stream), the way the autopilot asks
    m = PositionErrorModel("gps", 9, 2)
    ticks = np.array([m.error_ned(k * GRID_S) for k in range(len(t_fine))])
    assert np.array_equal(ticks, ref)
    # sparse, irregular, in 20 ms chunks of a 1 kHz clock (float sums of 0.001), with a long gap
    m = PositionErrorModel("gps", 9, 2)
    steps = np.cumsum(np.random.default_rng(0).integers(1, 150, 200)) * 20
    steps = steps[steps < len(t_fine) * 10]
    for s in steps:
        t = s * 0.001
        assert m.error_ned(t) == ref[int(round(s / 10))].tolist()
    # backwards (regenerates from t = 0) and vectorized in shuffled order
    assert m.error_ned(0.5) == ref[50].tolist()
    idx = np.random.default_rng(1).permutation(len(t_fine))[:500]
    assert np.array_equal(PositionErrorModel("gps", 9, 2).errors(t_fine[idx]), ref[idx])
    # held between grid points
    assert m.error_ned(1.004) == m.error_ned(1.0) != m.error_ned(1.01)


def test_closed_form_blocks_equal_the_step_by_step_recursion():
    for lv in (POSITION_NOISE_PRESETS["gps"], PositionErrorLevel("fast", 0.1, 0.2, 0.003, 0.05, 0.01, 0.02)):
        m = PositionErrorModel(lv, 4, 0)
        wander, white = m.components(np.arange(0, 2 * BLOCK_STEPS) * GRID_S)
        # the recursion x[k] = a x[k-1] + sigma sqrt(1 - a^2) w[k] with the same draws
        rng = np.random.default_rng([4, 0x45535431, 0])
        sigma = np.array([lv.sigma_h_m, lv.sigma_h_m, lv.sigma_v_m])
        a = np.exp(-GRID_S / np.array([lv.tau_h_s, lv.tau_h_s, lv.tau_v_s]))
        x = sigma * rng.standard_normal(3)
        for b in range(2):
            w = rng.standard_normal((BLOCK_STEPS, 6))
            for k in range(BLOCK_STEPS):
                x = a * x + sigma * np.sqrt(1.0 - a * a) * w[k, :3]
                assert wander[b * BLOCK_STEPS + k] == pytest.approx(x, abs=1e-12)
            assert np.array_equal(white[b * BLOCK_STEPS:(b + 1) * BLOCK_STEPS],
                                  w[:, 3:] * [lv.white_h_m, lv.white_h_m, lv.white_v_m])


def _messages(ap) -> list:
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    out = []
    for pkt in ap.drain():
        out.extend(m for m in (parser.parse_buffer(pkt) or []) if m.get_type() != "BAD_DATA")
    return out


def test_reported_position_round_trips_through_mavlink():
    """GLOBAL_POSITION_INT / LOCAL_POSITION_NED / GPS_RAW_INT as encoded minus the truth is the model's
    error (seeded by the server's seed and the vehicle index) within each message's quantization."""
    seed = 7
    srv = SimServer(default_world(3), autopilot="px4", seed=seed, noise=TelemetryNoise(position="gps"), quiet=True)
    lv = POSITION_NOISE_PRESETS["gps"]
    for ap in srv.autopilots:
        model = PositionErrorModel("gps", seed, ap.index)  # an independent copy of what the vehicle uses
        m_per_rad, n_cos = ap._m_per_rad
        lat_q, lon_q = math.radians(1e-7) * m_per_rad, math.radians(1e-7) * n_cos  # metres per 1e-7 degree
        h = ap.home_ned
        errs = []
        for k in range(1, 400):
            t = k * 0.1 + 0.003 * ap.index
            truth = [h[0] + 10.0 * math.sin(0.05 * t), h[1] + 5.0 * math.cos(0.07 * t), h[2] - 3.0 - 0.01 * t]
            vel = [0.5 * math.cos(0.05 * t), -0.35 * math.sin(0.07 * t), -0.01]
            ap.update(VehicleState(t, list(truth), vel, [0.0] * 3, [0.0] * 3, [1, 0, 0, 0], False, 0.0))
            _messages(ap)  # whatever the streams sent in update()
            ap.send_GLOBAL_POSITION_INT()
            ap.send_LOCAL_POSITION_NED()
            ap.send_GPS_RAW_INT()
            got = {m.get_type(): m for m in _messages(ap)}
            e = model.error_ned(t)
            assert ap.position_error_ned() == e
            g = got["GLOBAL_POSITION_INT"]
            assert g.time_boot_ms == int(t * 1000.0)
            dn = math.radians(g.lat * 1e-7 - ap.origin.latitude_deg) * m_per_rad - truth[0]
            de = math.radians(g.lon * 1e-7 - ap.origin.longitude_deg) * n_cos - truth[1]
            dd = (ap.origin.altitude_m - g.alt * 1e-3) - truth[2]
            assert abs(dn - e[0]) <= 0.5 * lat_q + 1e-6
            assert abs(de - e[1]) <= 0.5 * lon_q + 1e-6
            assert abs(dd - e[2]) <= 0.0005 + 1e-9
            assert abs((h[2] - g.relative_alt * 1e-3) - truth[2] - e[2]) <= 0.0005 + 1e-9
            # velocities stay the truth (cm/s)
            assert (g.vx, g.vy, g.vz) == tuple(int(round(v * 100.0)) for v in vel)
            lp = got["LOCAL_POSITION_NED"]
            for reported, tr, err, hm in zip((lp.x, lp.y, lp.z), truth, e, h, strict=True):
                assert reported == pytest.approx(tr + err - hm, abs=1e-5)
            assert (lp.vx, lp.vy, lp.vz) == pytest.approx(vel, abs=1e-6)
            r = got["GPS_RAW_INT"]
            assert (r.lat, r.lon, r.alt) == (g.lat, g.lon, g.alt)
            assert (r.eph, r.epv) == (80, 120)  # HDOP / VDOP x 100, as ArduPilot and PX4 send them
            assert r.h_acc == round(1000 * math.sqrt(2.0) * lv.total_sigma_h_m)
            assert r.v_acc == round(1000 * lv.total_sigma_v_m)
            assert ap.pos == truth  # the vehicle's own controllers see the truth
            errs.append(e)
        assert np.abs(np.array(errs)).max() > 0.05  # the error is really there


def test_simulated_time_determinism_across_chunking_and_speedup():
    """Two servers with different chunk sizes and speedups report the same positions at the same
    vehicle times (parked vehicles: the truth is the same; the error is a function of time)."""
    def reported(chunk_s: float, speedup: float) -> dict[int, tuple[float, ...]]:
        srv = SimServer(default_world(2), autopilot="px4", seed=11, speedup=speedup, chunk_s=chunk_s,
                        noise=TelemetryNoise(position="gps"), quiet=True)
        srv.step_offline(int(round(12.0 / srv.chunk_s)))
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        out = {}
        for i in range(srv.n):
            for pkt in srv.take_offline(i):
                for m in parser.parse_buffer(pkt) or []:
                    if m.get_type() == "LOCAL_POSITION_NED":
                        out[(i, m.time_boot_ms)] = (m.x, m.y, m.z)
        return out

    a, b = reported(0.01, 1.0), reported(0.02, 25.0)
    common = sorted(set(a) & set(b))
    assert len(common) > 100
    assert all(a[k] == b[k] for k in common)
    z = np.array([a[k][2] for k in common if k[0] == 0])
    assert z.std() > 0.01  # the error moves


def test_cli_position_noise_and_the_default():
    def server(*argv: str) -> SimServer:
        p = argparse.ArgumentParser()
        cli.add_arguments(p)
        return cli.build_server(p.parse_args(list(argv)))

    default = server("--count", "2")
    assert all(ap.position_level.name == DEFAULT_POSITION_NOISE for ap in default.autopilots)
    assert SimServer(default_world(1), quiet=True).autopilots[0].position_level.name == DEFAULT_POSITION_NOISE
    srv = server("--count", "2", "--position-noise", "gps", "--seed", "5", "--gps-quantum-m", "0.25")
    ap = srv.autopilots[1]
    assert ap.position_level is POSITION_NOISE_PRESETS["gps"]
    assert ap.position_error is not None and (ap.position_error.seed, ap.position_error.index) == (5, 1)
    ap.update(VehicleState(3.21, [1.0, 2.0, -3.0], [0.0] * 3, [0.0] * 3, [0.0] * 3, [1, 0, 0, 0], False, 0.0))
    pos = ap._reported()[0]
    assert all(abs(p / 0.25 - round(p / 0.25)) < 1e-9 for p in pos)  # the older extras still apply on top
    assert server("--position-noise", "rtk").autopilots[0].position_level.name == "rtk"
    assert server("--gps-noise-m", "0.3").autopilots[0].noise.position_sigma_m == 0.3
    with pytest.raises(SystemExit):
        server("--position-noise", "bogus")


def test_levels_are_validated():
    with pytest.raises(ValueError, match="position noise must be one of none, rtk, gps"):
        TelemetryNoise(position="bogus")
    with pytest.raises(ValueError, match="tau_h_s"):
        PositionErrorLevel("x", 0.1, 0.1, 0.0, 1.0)
    with pytest.raises(ValueError, match="sigma_v_m"):
        PositionErrorLevel("x", 0.1, -0.1, 1.0, 1.0)
    custom = PositionErrorLevel("custom", 0.5, 0.5, 5.0, 5.0)
    assert TelemetryNoise(position=custom).level is custom
    assert TelemetryNoise(position="gps").active and not TelemetryNoise(position="none").active
