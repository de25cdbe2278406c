"""The autopilot's small owned parts on their own: land detector, battery, stream scheduler, enums."""

from __future__ import annotations

import json

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from sim.autopilot.battery import BATTERY_CAPACITY_MAH, Battery, motor_current_a
from sim.autopilot.common import Behaviour, Phase, SetpointKind, VehicleState
from sim.autopilot.land_detector import LandDetector, LandedState, LandEvent, landed_state


def state(z: float, vz: float = 0.0, landed: bool = False) -> VehicleState:
    return VehicleState(0.0, [0.0, 0.0, z], [0.0, 0.0, vz], [0.0] * 3, [0.0] * 3, [1.0, 0.0, 0.0, 0.0], landed, 0.0)


def test_land_detector_needs_armed_to_fly_and_detect_s_on_the_ground_to_land():
    d = LandDetector(0.5, 0.0)
    assert d.update(state(-1.0), 0.0, armed=False, in_air=False) == ()  # disarmed and falling: not "in the air"
    assert d.update(state(-1.0), 0.1, armed=True, in_air=False) == (LandEvent.AIRBORNE,)
    assert d.update(state(-0.5), 0.2, armed=True, in_air=True) == ()
    assert d.update(state(0.0, landed=True), 1.0, armed=True, in_air=True) == (LandEvent.TOUCHDOWN,)
    assert d.update(state(0.0, landed=True), 1.4, armed=True, in_air=True) == ()
    assert d.update(state(0.0, landed=True), 1.5, armed=True, in_air=True) == (LandEvent.LANDED,)
    # slow within the band above the floor counts as ground contact, fast does not
    d = LandDetector(0.0, 0.0)
    assert d.update(state(-0.5), 0.0, armed=True, in_air=True) == ()
    assert d.update(state(-0.04, vz=0.1), 0.1, armed=True, in_air=True) == (LandEvent.TOUCHDOWN, LandEvent.LANDED)
    assert d.update(state(-0.5), 0.2, armed=True, in_air=True) == ()
    assert d.update(state(-0.04, vz=1.0), 0.3, armed=True, in_air=True) == ()


def test_landed_state_values_are_the_wire_values():
    assert [int(v) for v in (LandedState.ON_GROUND, LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING)] \
        == [m2.MAV_LANDED_STATE_ON_GROUND, m2.MAV_LANDED_STATE_IN_AIR, m2.MAV_LANDED_STATE_TAKEOFF,
            m2.MAV_LANDED_STATE_LANDING]
    assert landed_state(False, Phase.TAKEOFF) == m2.MAV_LANDED_STATE_ON_GROUND
    assert landed_state(True, Phase.TAKEOFF) == m2.MAV_LANDED_STATE_TAKEOFF
    assert landed_state(True, Phase.LAND) == m2.MAV_LANDED_STATE_LANDING
    assert landed_state(True, Phase.RTL_RETURN) == m2.MAV_LANDED_STATE_IN_AIR


def test_battery_drains_with_the_motor_current():
    b = Battery()
    volt, cur, rem = b.reading(0.3)
    assert rem == 100 and volt == pytest.approx(4 * 4.2 - 0.003)
    hover = motor_current_a(485.0)
    assert hover == pytest.approx(14.5)
    b.drain(hover, 3600.0 * (BATTERY_CAPACITY_MAH / 2) / 1000.0 / hover)  # half the capacity
    assert b.energy_mah == pytest.approx(BATTERY_CAPACITY_MAH / 2)
    assert b.reading(hover)[2] == 50


def test_state_enums_equal_the_strings_they_replaced():
    assert Behaviour.SETPOINT == "setpoint" and "hold" == Behaviour.HOLD
    assert SetpointKind.VEL in {"vel", "acc"} and "vel" in {SetpointKind.VEL}
    assert json.dumps({"b": Behaviour.GROUND, "k": SetpointKind.POSVEL}) == '{"b": "ground", "k": "posvel"}'
    assert Phase.NONE.value == "" and Phase("takeoff") is Phase.TAKEOFF


def test_stream_scheduler_sends_in_activation_order_when_due():
    from sim.autopilot.telemetry import StreamScheduler

    sent: list[tuple[float, str]] = []
    now = [0.0]
    senders = {n: (lambda n=n: sent.append((now[0], n))) for n in ("A", "B", "C")}
    s = StreamScheduler(senders, spread_s=0.0)
    s.set("B", 0.5, 0.0)
    s.set("A", 0.001, 0.0)  # clamped to 1 / MAX_STREAM_HZ
    assert s.interval("A") == 0.01 and s.interval("C") == 0.0
    for k in range(101):
        now[0] = t = k * 0.01
        if t + 1e-9 >= s.first_due:
            s.run(t)
    assert [n for t, n in sent if t == 0.0] == ["B", "A"]  # activation order
    assert sum(n == "A" for _, n in sent) == 101 and [t for t, n in sent if n == "B"] == [0.0, 0.5, 1.0]
    s.set("B", 0.0, 1.0)
    assert s.interval("B") == 0.0 and "B" not in s.next_due


def test_every_handled_message_is_an_on_method_of_the_autopilot_and_dispatch_skips_forwarders():
    from scenario.world import default_world
    from sim.autopilot import ArduCopter, Autopilot
    from sim.autopilot.base import _handler_names
    from sim.autopilot.services import MavlinkServices
    from sim.server import SimServer

    assert set(_handler_names(MavlinkServices)) <= set(dir(Autopilot))  # a forwarder for each

    class Quirky(ArduCopter):
        def on_TIMESYNC(self, msg, src):  # a flavour overriding a service message
            super().on_TIMESYNC(msg, src)

    srv = SimServer(default_world(1), quiet=True)
    ap = srv.autopilots[0]
    table = ap._handler_table()
    assert table["PARAM_SET"] == ap.services.on_PARAM_SET  # straight to the services, no forwarding call
    assert table["SET_MODE"] == ap.on_SET_MODE and table["MANUAL_CONTROL"] == ap.on_MANUAL_CONTROL
    q = Quirky(0, 1, srv.fleet, srv.world.home_ned_m()[0], srv.world.origin, ap.params, lambda *a: None,
               boot_unix_s=0.0)
    assert q._handler_table()["TIMESYNC"] == q.on_TIMESYNC
    srv.close()
