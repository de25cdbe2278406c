"""mavio: errors, signing policy, key files, framing and the geodetic projection."""

import math
import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as m2  # noqa: E402

from mavio import framing  # noqa: E402
from mavio.errors import KeyFileError, LinkError, MavioError, UrlError  # noqa: E402
from mavio.geo import (  # noqa: E402
    GeoOrigin,
    TangentPlane,
    enu_to_geodetic,
    enu_to_ned,
    geodetic_to_enu,
    ned_to_enu,
)
from mavio.keys import fingerprint, key_file_warning, load_key  # noqa: E402
from mavio.signing import (  # noqa: E402
    ACCEPT_UNSIGNED_POLICY,
    GROUND_STATION_POLICY,
    NEW_STREAM_WINDOW_10US,
    VEHICLE_POLICY,
    SignedMAVLink,
    check_signature,
    signing_timestamp,
)

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


# -- URLs: tests/test_urls.py ---------------------------------------------------------------------

def test_errors_keep_their_builtin_bases():
    for cls in (UrlError, KeyFileError):
        assert issubclass(cls, LinkError) and issubclass(cls, ValueError) and issubclass(cls, OSError)
    assert issubclass(LinkError, OSError) and issubclass(LinkError, MavioError)
    assert not issubclass(LinkError, ValueError)
    assert str(UrlError("'x': y")) == "'x': y"


# -- signing ----------------------------------------------------------------------------------------

def _sender(key=KEY, sysid=1, link_id=0, ts=None):
    mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing_timestamp() if ts is None else ts
    return mav


def _receiver(policy):
    rx = SignedMAVLink(None, srcSystem=255, srcComponent=190, policy=policy)
    rx.robust_parsing = True
    rx.enable_signing(KEY)
    return rx


def _types(rx, data):
    return [m.get_type() for m in rx.parse_buffer(data) or []]


def heartbeat():
    return m2.MAVLink_heartbeat_message(2, 3, 0, 4, 3, 3)


def radio_status():
    return m2.MAVLink_radio_status_message(200, 190, 80, 10, 20, 0, 0)


@pytest.mark.parametrize("policy", [VEHICLE_POLICY, GROUND_STATION_POLICY])
def test_signed_ok_bad_signature_and_replay(policy):
    rx = _receiver(policy)
    tx = _sender()
    first = bytes(heartbeat().pack(tx))
    assert _types(rx, first) == ["HEARTBEAT"]
    assert _types(rx, bytes(heartbeat().pack(tx))) == ["HEARTBEAT"]
    assert _types(rx, first) == ["BAD_DATA"]  # replayed timestamp
    assert _types(rx, bytes(heartbeat().pack(_sender(key=OTHER)))) == ["BAD_DATA"]
    assert _types(rx, bytes(heartbeat().pack(_sender(key=None)))) == ["BAD_DATA"]
    old = _sender(sysid=2, ts=signing_timestamp() - NEW_STREAM_WINDOW_10US - 100_000)  # a new stream, too old
    assert _types(rx, bytes(heartbeat().pack(old))) == ["BAD_DATA"]
    assert rx.reject_reasons == {"unsigned": 1, "bad_signature": 1, "replay": 2}


def test_unsigned_radio_status_per_policy():
    vehicle, gcs = _receiver(VEHICLE_POLICY), _receiver(GROUND_STATION_POLICY)
    unsigned = bytes(radio_status().pack(_sender(key=None)))
    wrongly_signed = bytes(radio_status().pack(_sender(key=OTHER)))
    assert _types(vehicle, unsigned) == ["RADIO_STATUS"]  # a radio cannot sign (ArduPilot accepts it)
    assert _types(vehicle, wrongly_signed) == ["RADIO_STATUS"]
    assert vehicle.reject_reasons == {"unsigned": 0, "bad_signature": 0, "replay": 0}
    assert _types(gcs, unsigned) == ["BAD_DATA"] and _types(gcs, wrongly_signed) == ["BAD_DATA"]
    assert gcs.reject_reasons == {"unsigned": 1, "bad_signature": 1, "replay": 0}
    # anything else unsigned: refused by both
    assert _types(vehicle, bytes(heartbeat().pack(_sender(key=None)))) == ["BAD_DATA"]
    assert vehicle.reject_reasons["unsigned"] == 1
    joystick = _receiver(ACCEPT_UNSIGNED_POLICY)
    assert _types(joystick, bytes(heartbeat().pack(_sender(key=None)))) == ["HEARTBEAT"]


def test_reasons_are_counted_per_frame_in_one_datagram():
    rx = _receiver(VEHICLE_POLICY)
    data = bytes(heartbeat().pack(_sender(key=None))) + bytes(heartbeat().pack(_sender(key=OTHER)))
    assert _types(rx, data) == ["BAD_DATA", "BAD_DATA"]
    assert rx.reject_reasons == {"unsigned": 1, "bad_signature": 1, "replay": 0}


def test_a_forged_future_timestamp_does_not_block_the_stream():
    rx = _receiver(GROUND_STATION_POLICY)
    forged = _sender(key=OTHER, ts=signing_timestamp() + 10**12)
    assert _types(rx, bytes(heartbeat().pack(forged))) == ["BAD_DATA"]
    assert _types(rx, bytes(heartbeat().pack(_sender()))) == ["HEARTBEAT"]


def test_check_signature_function_moves_the_stream_only_when_correct():
    sg = m2.MAVLinkSigning()
    sg.secret_key = KEY
    sg.timestamp = 1000
    frame = bytes(heartbeat().pack(_sender(ts=5000, link_id=7)))
    ts = framing.signature_timestamp(frame)
    assert check_signature(sg, frame, 1, 1) is None
    assert sg.stream_timestamps == {(7, 1, 1): ts} and sg.timestamp == ts
    assert check_signature(sg, frame, 1, 1) == "replay"
    sg2 = m2.MAVLinkSigning()
    sg2.secret_key = OTHER
    assert check_signature(sg2, frame, 1, 1) == "bad_signature" and sg2.stream_timestamps == {}


def test_enable_signing_refuses_a_short_key_and_clock_only_grows():
    rx = SignedMAVLink(None, srcSystem=1, srcComponent=1)
    with pytest.raises(KeyFileError, match="32 bytes, got 5"):
        rx.enable_signing(b"short")
    rx.enable_signing(KEY, link_id=258)
    assert rx.signing_enabled and rx.signing.link_id == 2
    assert abs(rx.signing.timestamp - signing_timestamp()) < 100_000
    t = rx.signing.timestamp
    rx.tick_signing_clock(t - 5)
    assert rx.signing.timestamp == t
    rx.disable_signing()
    assert not rx.signing_enabled and rx.signing.allow_unsigned_callback is None


def test_signing_clock_epoch():
    assert signing_timestamp(1420070400.0) == 0
    assert signing_timestamp(1420070400.0 + 1.5) == 150_000
    assert signing_timestamp(0.0) == 0


# -- framing ----------------------------------------------------------------------------------------

def test_framing_matches_pymavlink():
    mav = m2.MAVLink(None, srcSystem=7, srcComponent=1)
    msg = m2.MAVLink_global_position_int_message(1000, 473977420, 85455940, 498000, 10000, 0, 0, 0, 0)
    want = bytes(msg.pack(mav))
    cls = m2.MAVLink_global_position_int_message
    payload = cls.unpacker.pack(*[getattr(msg, n) for n in cls.ordered_fieldnames])
    assert framing.pack_v2(payload, 0, 7, 1, cls.id, cls.crc_extra) == want
    assert framing.frame_length_v2(want[1], want[2]) == len(want)
    signed = bytes(msg.pack(_sender(link_id=3)))
    assert framing.frame_length_v2(signed[1], signed[2]) == len(signed)
    ts = framing.signature_timestamp(signed)
    assert framing.signature_block(signed[:-13], KEY, 3, ts) == signed[-13:]
    assert framing.signature_link_id(signed) == 3
    v1 = m2.MAVLink(None, srcSystem=7, srcComponent=1)
    assert framing.pack_v1(payload, 0, 7, 1, cls.id, cls.crc_extra) == bytes(msg.pack(v1, force_mavlink1=True))
    assert framing.trim_payload(b"\x01\x00\x00") == b"\x01" and framing.trim_payload(b"\x00\x00") == b"\x00"


# -- key files --------------------------------------------------------------------------------------

def _key_file(tmp_path, data, mode=0o600, name="k"):
    p = tmp_path / name
    p.write_bytes(data)
    p.chmod(mode)
    return p


def test_key_file_raw_hex_and_wrong_length(tmp_path):
    assert load_key(_key_file(tmp_path, KEY)) == KEY
    assert load_key(str(_key_file(tmp_path, b"  " + KEY.hex().upper().encode() + b"\n"))) == KEY
    for data in (b"secret-passphrase-31-bytes-long", KEY + b"\0", KEY.hex()[:-1].encode() + b"g"):
        with pytest.raises(KeyFileError, match=r"must hold exactly 32 bytes \(expected 32 raw bytes or 64 hex "
                                                 rf"digits; {len(data)} bytes found\)") as exc:
            load_key(_key_file(tmp_path, data))
        assert "secret" not in str(exc.value) and KEY.hex()[:8] not in str(exc.value)
    with pytest.raises(KeyFileError, match="cannot read key file .*missing"):
        load_key(tmp_path / "missing")


def test_key_file_permissions_and_fingerprint(tmp_path):
    assert key_file_warning(_key_file(tmp_path, KEY, 0o600)) is None
    warn = key_file_warning(_key_file(tmp_path, KEY, 0o640))
    assert warn is not None and "mode 640" in warn and "chmod 600" in warn
    assert key_file_warning(tmp_path / "missing") is None
    assert fingerprint(KEY) == fingerprint(bytearray(KEY)) and len(fingerprint(KEY)) == 16
    assert fingerprint(KEY) != fingerprint(OTHER) and KEY.hex()[:16] not in fingerprint(KEY)


# -- frames -----------------------------------------------------------------------------------------

def test_enu_ned_swap():
    v = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    np.testing.assert_array_equal(enu_to_ned(v), [[2.0, 1.0, -3.0], [5.0, -4.0, 6.0]])
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)


@pytest.mark.parametrize("lat", [-75.0, -33.9, 0.0, 47.397742, 78.2])
def test_geo_round_trip_at_1_km(lat):
    origin = GeoOrigin(lat, 8.545594, 488.0)
    rng = np.random.default_rng(int(lat * 10) + 1000)
    d = rng.normal(size=(200, 3))
    enu = 1000.0 * d / np.linalg.norm(d, axis=1, keepdims=True)  # 1 km from the origin, every direction
    back = geodetic_to_enu(enu_to_geodetic(enu, origin), origin)
    assert np.abs(back - enu).max() < 1e-6
    plane = TangentPlane(lat, 8.545594, 488.0)
    for p in enu[:10]:
        geo = plane.to_geodetic(p)
        np.testing.assert_array_equal(geo, enu_to_geodetic(p, origin))
        np.testing.assert_array_equal(plane.to_enu(*geo), geodetic_to_enu(np.array(geo), origin))
        east_per_deg, north_per_deg = plane.metres_per_degree  # the gcs kernel's folded form
        folded = ((geo[1] - plane.lon0_deg) * east_per_deg, (geo[0] - plane.lat0_deg) * north_per_deg)
        assert np.abs(np.array(folded) - plane.to_enu(*geo)[:2]).max() < 1e-11
    m, n = plane.radii_m
    assert origin.radii_m() == (m, n * math.cos(math.radians(lat)))
