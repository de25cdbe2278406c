"""sim.world frames and projection, and the MAVLink parameter table (no sockets)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavio.geo import ENU_TO_NED, GeoOrigin, enu_to_geodetic, enu_to_ned, geodetic_to_enu, ned_to_enu
from scenario.adapt import world_from_scenario
from scenario.world import World, default_world
from sim.params_mav import ParamError, ardupilot_params, px4_params


def test_enu_ned_swap_axes_and_flip_z():
    v = np.array([1.0, 2.0, 3.0])  # east, north, up
    np.testing.assert_array_equal(enu_to_ned(v), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)
    np.testing.assert_array_equal(ENU_TO_NED @ v, enu_to_ned(v))


@settings(max_examples=200, deadline=None)
@given(lat=st.floats(-80, 80), lon=st.floats(-179, 179), e=st.floats(-100, 100), n=st.floats(-100, 100),
       u=st.floats(-50, 100))
def test_projection_round_trip_through_global_position_int_under_1cm(lat, lon, e, n, u):
    origin = GeoOrigin(lat, lon, 400.0)
    enu = np.array([e, n, u])
    geo = enu_to_geodetic(enu, origin)
    # what GLOBAL_POSITION_INT carries: 1e-7 deg and mm, rounded
    wire = np.array([round(geo[0] * 1e7) * 1e-7, round(geo[1] * 1e7) * 1e-7, round(geo[2] * 1000) / 1000])
    back = geodetic_to_enu(wire, origin)
    assert np.linalg.norm(back - enu) < 0.01
    np.testing.assert_allclose(geodetic_to_enu(geo, origin), enu, atol=1e-6)


def test_projection_radii_match_wgs84_at_45_degrees():
    # textbook values at 45 deg: M = 6367381.8 m, N = 6388838.3 m
    m, n_cos = GeoOrigin(45.0, 0.0, 0.0).radii_m()
    assert m == pytest.approx(6367381.8, abs=0.5)
    assert n_cos / math.cos(math.radians(45.0)) == pytest.approx(6388838.3, abs=0.5)
    # 100 m north is 100 / M rad of latitude
    geo = enu_to_geodetic(np.array([0.0, 100.0, 0.0]), GeoOrigin(45.0, 0.0, 0.0))
    assert geo[0] - 45.0 == pytest.approx(math.degrees(100.0 / m), rel=1e-9)


def test_default_world_and_validation():
    w = default_world(3)
    np.testing.assert_array_equal(w.ground_enu_m[:, 0], [0.0, 2.0, 4.0])
    np.testing.assert_array_equal(w.home_ned_m()[2], [0.0, 4.0, -0.0])
    assert w.count == 3 and w.obstacles_enu_m.shape == (0, 3)
    with pytest.raises(ValueError, match="count"):
        default_world(0)
    with pytest.raises(ValueError, match="below the floor"):
        World(0, 0, 0, np.array([[0.0, 0.0, -1.0]]), np.zeros((0, 3)), np.zeros(0), 0.0)
    with pytest.raises(ValueError, match="radii"):
        World(0, 0, 0, np.zeros((1, 3)), np.zeros((2, 3)), np.ones(1), 0.0)
    with pytest.raises(ValueError, match="lat/lon"):
        World(95, 0, 0, np.zeros((1, 3)), np.zeros((0, 3)), np.zeros(0), 0.0)
    with pytest.raises(ValueError):
        w.ground_enu_m[0, 0] = 1.0  # read-only


def test_world_from_scenario(scenario1):
    w = world_from_scenario(scenario1)
    assert w.count == 5
    assert (w.origin_lat_deg, w.origin_lon_deg, w.origin_alt_m) == (47.397742, 8.545594, 488.0)
    np.testing.assert_allclose(w.ground_enu_m[:, 2], 0.0)
    np.testing.assert_allclose(w.ground_enu_m[1, :2], [1.767767, 1.767767])  # start [0, 0] + offsets_m[1] (edge 5 m)
    np.testing.assert_allclose(w.obstacles_enu_m[2], [30.0, 0.0, 12.0])
    np.testing.assert_allclose(w.obstacle_radii_m, [2.0, 2.0, 2.0])
    np.testing.assert_allclose(w.obstacles_ned_m()[2], [0.0, 30.0, -12.0])


def test_param_table_set_checks_and_links():
    t = ardupilot_params(3)
    assert t.get("SYSID_THISMAV") == 3 and t.count == len(set(t.names))
    assert t.set("SYSID_MYGCS", 200) == ["SYSID_MYGCS", "MAV_GCS_SYSID"]
    assert t.get("MAV_GCS_SYSID") == 200
    assert t.set("GUID_TIMEOUT", 2.0) == ["GUID_TIMEOUT"]
    with pytest.raises(ParamError, match="outside range"):
        t.set("GUID_TIMEOUT", 100.0)
    with pytest.raises(ParamError, match="finite"):
        t.set("GUID_TIMEOUT", math.nan)
    with pytest.raises(ParamError, match="integer"):
        t.set("WP_YAW_BEHAVIOR", 1.5)
    with pytest.raises(ParamError, match="unknown"):
        t.set("NO_SUCH_PARAM", 1)
    assert t.get("GUID_TIMEOUT") == 2.0
    assert t.encode("SYSID_THISMAV") == 3.0  # C cast


def test_px4_int_params_are_bytewise():
    t = px4_params(5)
    wire = t.encode("MAV_SYS_ID")
    assert struct.unpack("<i", struct.pack("<f", wire))[0] == 5
    assert t.decode("MAV_SYS_ID", wire) == 5.0
    assert t.encode("COM_OF_LOSS_T") == 1.0  # floats as they are
