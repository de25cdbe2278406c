"""Cascaded low-level control (sim/lowlevel.py) and the Fleet API (sim/fleet.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.fleet import Fleet, Mode
from sim.params import load_vehicle_params
from sim.wind import WindModel

P = load_vehicle_params()
HZ = 1000


def hovering(n: int = 1, alt_m: float = 10.0, yaw_rad: float = 0.0, **kw) -> Fleet:
    f = Fleet(P, np.zeros((n, 3)), **kw)
    for i in range(n):
        f.place(i, [3.0 * i, 0.0, -alt_m], yaw_rad=yaw_rad)
        f.set_mode(i, Mode.POSITION)
    f.step(1000)
    return f


def step_metrics(trace: np.ndarray, target: float) -> tuple[float, float, float]:
    """Overshoot (fraction of the step), 5 % settling time [s], mean error over the last second."""
    y = trace / target
    overshoot = max(float(y.max()) - 1.0, 0.0)
    outside = np.nonzero(np.abs(y - 1.0) > 0.05)[0]
    settle = (outside[-1] + 1) / HZ if len(outside) else 0.0
    return overshoot, settle, float(np.mean(trace[-HZ:] - target))


@pytest.mark.parametrize("axis, v", [(0, 1.0), (1, -1.0), (2, -1.0), (2, 1.0)])
def test_one_metre_per_second_velocity_step(axis, v):
    f = hovering(alt_m=20.0)
    target = np.zeros(3)
    target[axis] = v
    f.set_target(0, vel_ned=target)
    f.set_mode(0, Mode.VELOCITY)
    trace = np.empty(4 * HZ)
    for k in range(trace.size):
        f.step(1)
        trace[k] = f.vel_ned[0, axis]
    overshoot, settle, err = step_metrics(trace, v)
    assert overshoot < 0.20
    assert settle < 2.0
    assert abs(err) < 0.01
    others = [a for a in range(3) if a != axis]
    assert np.all(np.abs(f.vel_ned[0, others]) < 0.02)


def test_position_hold_and_move():
    f = hovering()
    f.set_target(0, pos_ned=[5.0, -3.0, -12.0])
    f.step(10 * HZ)
    assert np.allclose(f.pos_ned[0], [5.0, -3.0, -12.0], atol=0.02)
    assert np.linalg.norm(f.vel_ned[0]) < 0.02


@pytest.mark.parametrize("axis", [0, 2])
def test_long_moves_stop_without_overshoot(axis):
    f = hovering(alt_m=40.0)
    target = np.array([0.0, 0.0, -40.0])
    target[axis] -= 30.0  # 30 m south, or 30 m up
    f.set_target(0, pos_ned=target)
    beyond = 0.0
    for _ in range(120):
        f.step(100)
        beyond = max(beyond, target[axis] - f.pos_ned[0, axis])
    assert beyond < 0.05
    assert np.allclose(f.pos_ned[0], target, atol=0.02)


def test_take_off_to_five_metres_within_ten_seconds():
    f = Fleet(P, np.array([[0.0, 0.0, 0.0]]))
    f.set_target(0, pos_ned=[0.0, 0.0, -5.0])
    f.set_mode(0, Mode.POSITION)
    f.step(HZ // 10)
    highest = 0.0
    for _ in range(100):
        f.step(HZ // 10)
        highest = min(highest, f.pos_ned[0, 2])
    assert not f.landed[0]
    assert abs(f.pos_ned[0, 2] + 5.0) < 0.05
    assert highest > -5.3  # no overshoot beyond 0.3 m


def test_speed_tilt_and_climb_limits():
    f = hovering(alt_m=30.0)
    f.set_target(0, vel_ned=[20.0, 0.0, -20.0])
    f.set_mode(0, Mode.VELOCITY)
    max_tilt = 0.0
    for _ in range(60):
        f.step(100)
        roll, pitch, _ = f.euler_rad[0]
        max_tilt = max(max_tilt, math.acos(math.cos(roll) * math.cos(pitch)))
    v = f.vel_ned[0]
    assert np.hypot(v[0], v[1]) == pytest.approx(P.max_horizontal_speed_m_s, abs=0.1)
    assert -v[2] == pytest.approx(P.max_climb_m_s, abs=0.1)
    assert max_tilt < P.max_tilt_rad + 0.03
    assert np.all(f.thrust_cmd_n <= P.max_thrust_n)
    f.set_target(0, vel_ned=[0.0, 0.0, 20.0])
    f.step(4 * HZ)
    assert f.vel_ned[0, 2] == pytest.approx(P.max_descent_m_s, abs=0.05)


def test_yaw_hold_takes_the_short_way_round():
    f = hovering(yaw_rad=3.0)
    f.set_target(0, yaw_rad=-3.0)  # 0.28 rad clockwise through +-pi, not 6 rad back
    smallest = np.inf
    for _ in range(40):
        f.step(100)
        smallest = min(smallest, abs(f.euler_rad[0, 2]))
    assert smallest > 2.9
    assert f.euler_rad[0, 2] == pytest.approx(-3.0, abs=0.01)
    assert np.allclose(f.pos_ned[0], [0.0, 0.0, -10.0], atol=0.02)


def test_yaw_step_settles_and_holds():
    f = hovering()
    f.set_target(0, yaw_rad=1.5)
    f.step(4 * HZ)
    assert f.euler_rad[0, 2] == pytest.approx(1.5, abs=0.01)
    assert abs(f.rates_frd[0, 2]) < 0.01


def test_yaw_rate_is_followed_and_then_held():
    f = hovering()
    f.set_target(0, yaw_rate_rad_s=0.5)
    f.step(2 * HZ)
    yaws = []
    for _ in range(10):
        f.step(100)
        yaws.append(f.euler_rad[0, 2])
    rate = np.diff(np.unwrap(yaws)).mean() / 0.1
    assert rate == pytest.approx(0.5, rel=0.02)
    f.set_target(0, yaw_rad=float(f.euler_rad[0, 2]))
    f.step(2 * HZ)
    assert abs(f.rates_frd[0, 2]) < 0.01
    assert np.allclose(f.pos_ned[0], [0.0, 0.0, -10.0], atol=0.05)


def test_unreachable_yaw_rate_is_limited_without_windup():
    f = hovering()
    f.set_target(0, yaw_rate_rad_s=50.0)
    f.step(3 * HZ)
    r = f.rates_frd[0, 2]
    # clipped at max_yaw_rate; the yaw drag moment C_mz r^2 caps it lower, where the rotors' reaction
    # torque runs out (hector's C_mz = 0.0506 N m s^2: about 2 rad/s)
    assert 1.5 < r <= P.max_yaw_rate_rad_s
    lead = (f.yaw_setpoint_rad[0] - f.euler_rad[0, 2] + math.pi) % (2 * math.pi) - math.pi
    assert 0.0 < lead <= 0.5 + 1e-9  # the setpoint does not run away from the heading
    f.set_target(0, yaw_rad=0.0)
    f.step(4 * HZ)
    assert abs(f.euler_rad[0, 2]) < 0.01 and abs(f.rates_frd[0, 2]) < 0.01


def test_hold_brakes_smoothly_and_stays():
    f = hovering()
    f.set_target(0, vel_ned=[3.0, 0.0, 0.0])
    f.set_mode(0, Mode.VELOCITY)
    f.step(3 * HZ)
    f.hold(0)
    x0 = f.pos_ned[0, 0]
    xs = []
    for _ in range(50):
        f.step(100)
        xs.append(f.pos_ned[0, 0])
    xs = np.array(xs)
    assert f.mode[0] == Mode.POSITION
    # stopping distance from 3 m/s at <= 5 m/s^2 shaping: about 1-2 m, no run back
    assert 0.5 < xs.max() - x0 < 2.5
    assert xs.max() - xs[-1] < 0.1
    assert np.linalg.norm(f.vel_ned[0]) < 0.02


def test_acceleration_mode_gives_the_commanded_acceleration():
    f = hovering(alt_m=30.0)
    f.set_target(0, acc_ned=[1.0, 0.0, 0.0])
    f.set_mode(0, Mode.ACCELERATION)
    f.step(500)
    v0 = f.vel_ned[0, 0]
    f.step(1000)
    # drag C v^2 / m eats a little of it
    assert (f.vel_ned[0, 0] - v0) == pytest.approx(1.0, abs=0.08)
    assert abs(f.vel_ned[0, 2]) < 0.2


def test_attitude_mode_angles_and_climb_rate():
    f = hovering(alt_m=30.0)
    f.set_target(0, roll_rad=0.2, pitch_rad=-0.1, climb_rate_m_s=1.0)
    f.set_mode(0, Mode.ATTITUDE)
    f.step(2 * HZ)
    roll, pitch, yaw = f.euler_rad[0]
    assert roll == pytest.approx(0.2, abs=0.01)
    assert pitch == pytest.approx(-0.1, abs=0.01)
    assert abs(yaw) < 0.01
    assert -f.vel_ned[0, 2] == pytest.approx(1.0, abs=0.05)
    assert f.vel_ned[0, 1] > 1.0  # rolled right: accelerating east
    # STABILIZE: direct thrust fraction, no altitude hold
    f.set_target(0, roll_rad=0.0, pitch_rad=0.0, thrust_frac=0.3)
    f.step(HZ)
    assert f.thrust_cmd_n[0] == pytest.approx(0.3 * P.max_thrust_n)
    assert f.vel_ned[0, 2] > 2.0  # less than the weight: sinking


def test_attitude_setpoints_are_limited_to_max_tilt():
    f = hovering(alt_m=30.0)
    f.set_target(0, roll_rad=1.2, pitch_rad=0.0, climb_rate_m_s=0.0)
    f.set_mode(0, Mode.ATTITUDE)
    f.step(HZ)
    assert f.euler_rad[0, 0] == pytest.approx(P.max_tilt_rad, abs=0.01)


def test_recovers_after_motors_were_cut_in_the_air():
    f = hovering(alt_m=30.0)
    f.set_mode(0, Mode.OFF)
    f.step(HZ // 2)
    assert f.vel_ned[0, 2] > 3.0
    f.hold(0)
    lowest = -np.inf
    for _ in range(80):
        f.step(100)
        lowest = max(lowest, f.pos_ned[0, 2])
    assert lowest < -20.0  # caught well above the ground
    assert np.linalg.norm(f.vel_ned[0]) < 0.05 and not f.landed[0]


def test_motor_failure_partly_compensated():
    f = hovering()
    f.set_motor_health(0, [0.8, 1.0, 1.0, 1.0])
    f.step(6 * HZ)
    assert np.allclose(f.pos_ned[0], [0.0, 0.0, -10.0], atol=0.05)
    m = f.motor_rad_s[0]
    assert m[0] > m[2]  # the weak rotor is driven harder than its opposite
    with pytest.raises(ValueError, match="health"):
        f.set_motor_health(0, [1.5, 1.0, 1.0, 1.0])


def test_landing_with_descent_velocity_ends_landed():
    f = hovering(alt_m=3.0)
    f.set_target(0, vel_ned=[0.0, 0.0, 0.7])
    f.set_mode(0, Mode.VELOCITY)
    f.step(8 * HZ)
    assert f.landed[0]
    assert f.pos_ned[0, 2] == 0.0
    assert f.touchdown_speed_m_s[0] < 1.0
    # disarm: rotors spin down
    f.set_mode(0, Mode.OFF)
    f.step(HZ)
    assert np.all(f.motor_rad_s[0] < 1.0)


def test_integrators_do_not_wind_up_on_the_ground():
    f = Fleet(P, np.zeros((1, 3)))
    f.set_target(0, vel_ned=[0.0, 0.0, 1.0])  # push into the floor for a long time
    f.set_mode(0, Mode.VELOCITY)
    f.step(10 * HZ)
    assert f.landed[0]
    f.set_target(0, pos_ned=[0.0, 0.0, -2.0])
    f.set_mode(0, Mode.POSITION)
    f.step(6 * HZ)
    assert abs(f.pos_ned[0, 2] + 2.0) < 0.02


# ------------------------------------------------------------------ Fleet API


def test_start_on_the_ground_disarmed():
    f = Fleet(P, np.array([[1.0, 2.0, -5.0], [3.0, 4.0, 9.0]]), yaw_rad=np.array([0.5, -1.0]), ground_down_m=2.0)
    assert np.allclose(f.pos_ned, [[1.0, 2.0, 2.0], [3.0, 4.0, 2.0]])
    assert np.all(f.landed) and np.all(f.mode == Mode.OFF)
    assert np.allclose(f.euler_rad[:, 2], [0.5, -1.0])
    assert np.allclose(np.linalg.norm(f.quat_wxyz, axis=1), 1.0)
    assert f.t_s == 0.0
    f.step(10)
    assert f.t_s == pytest.approx(0.01)
    assert np.allclose(f.specific_force_frd, [[0.0, 0.0, -P.gravity_m_s2]] * 2)


def test_entering_position_drops_a_stale_velocity_but_keeps_a_fresh_feed_forward():
    ff = np.array([0.5, 0.0, 0.0])
    for order in ("stale", "target_then_mode", "mode_then_target"):
        f = hovering()
        f.set_target(0, vel_ned=[1.0, 0.0, 0.0])
        f.set_mode(0, Mode.VELOCITY)
        f.step(HZ)
        x = f.pos_ned[0]
        if order == "stale":
            f.set_target(0, pos_ned=x)
            f.set_mode(0, Mode.POSITION)
        elif order == "target_then_mode":
            f.set_target(0, pos_ned=x, vel_ned=ff)
            f.set_mode(0, Mode.POSITION)
        else:
            f.set_mode(0, Mode.POSITION)
            f.set_target(0, pos_ned=x, vel_ned=ff)
        expected = np.zeros(3) if order == "stale" else ff
        assert np.array_equal(f._tgt[0, 3:6], expected), order


def test_advance_keeps_the_remainder():
    f = Fleet(P, np.zeros((1, 3)))
    assert f.advance(0.0015) == 1
    assert f.advance(0.0015) == 2
    for _ in range(1000):
        f.advance(1.0 / 60.0)
    assert f.steps == 3 + round(1000 * 1000 / 60.0 - 0.5)
    assert abs(f.t_s - (0.003 + 1000 / 60.0)) < 1e-3


def test_bad_commands_are_refused_and_change_nothing():
    f = Fleet(P, np.zeros((2, 3)))
    before = f._tgt.copy()
    with pytest.raises(ValueError, match="exclusive"):
        f.set_target(0, yaw_rad=1.0, yaw_rate_rad_s=1.0)
    with pytest.raises(ValueError, match="exclusive"):
        f.set_target(0, climb_rate_m_s=1.0, thrust_frac=0.5)
    with pytest.raises(ValueError, match="pos_ned must have shape"):
        f.set_target(0, pos_ned=[1.0, 2.0])
    with pytest.raises(ValueError, match="vel_ned must be finite"):
        f.set_target(0, pos_ned=[1.0, 2.0, 3.0], vel_ned=[np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="thrust_frac"):
        f.set_target(0, thrust_frac=1.5)
    assert np.array_equal(before, f._tgt, equal_nan=True)
    with pytest.raises(IndexError):
        f.set_mode(2, Mode.IDLE)
    with pytest.raises(ValueError, match="unknown mode"):
        f.set_mode(0, 17)
    with pytest.raises(ValueError, match="physics_hz"):
        Fleet(P, np.zeros((1, 3)), physics_hz=200.0)
    with pytest.raises(ValueError, match="start_ned"):
        Fleet(P, np.zeros(3))
    with pytest.raises(ValueError, match="n_steps"):
        f.step(-1)


def test_contacts_between_vehicles_and_with_obstacles():
    r = P.radius_m
    f = Fleet(P, np.array([[0.0, 0.0, 0.0], [1.5 * r, 0.0, 0.0], [10.0, 0.0, 0.0]]))
    obstacles = np.array([[10.0, 0.0, -1.0], [50.0, 0.0, 0.0]])
    radii = np.array([1.0, 1.0])
    assert f.contacts(obstacles, radii) == [(0, "vehicle 1"), (2, "obstacle 0")]
    assert f.contacts(np.zeros((0, 3)), np.zeros(0)) == [(0, "vehicle 1")]
    with pytest.raises(ValueError, match="radii"):
        f.contacts(obstacles, radii[:1])


def test_contacts_match_brute_force_distances_for_a_crowd():
    rng = np.random.default_rng(7)
    r = P.radius_m
    f = Fleet(P, rng.uniform([-4.0, -4.0, -8.0], [4.0, 4.0, -0.5], (200, 3)))  # NED, above the floor
    pos = f.pos_ned
    obstacles, radii = rng.uniform([-5.0, -5.0, -8.0], [5.0, 5.0, 0.0], (6, 3)), rng.uniform(0.3, 1.5, 6)
    d_obs = np.linalg.norm(pos[:, None] - obstacles[None], axis=2)
    close = np.triu(np.linalg.norm(pos[:, None] - pos[None], axis=2) < 2 * r, 1)
    want = sorted([(int(i), f"obstacle {int(k)}") for i, k in zip(*np.nonzero(d_obs < radii + r), strict=True)]
                  + [(int(i), f"vehicle {int(j)}") for i, j in zip(*np.nonzero(close), strict=True)])
    got = f.contacts(obstacles, radii)
    assert got == want and sum(w.startswith("vehicle") for _, w in got) > 10 and len(got) > 30


def test_same_seed_same_flight():
    wind = WindModel(mean_ned_m_s=(2.0, 1.0, 0.0), gust_std_m_s=1.0, shared_gusts=False)

    def fly(seed):
        f = Fleet(P, np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]), wind=wind, seed=seed)
        for i in range(2):
            f.set_target(i, pos_ned=[5.0 * i, 2.0, -4.0], yaw_rate_rad_s=0.3)
            f.set_mode(i, Mode.POSITION)
        f.step(5 * HZ)
        return np.concatenate([f.pos_ned.ravel(), f.quat_wxyz.ravel(), f.motor_rad_s.ravel()])

    a, b, c = fly(3), fly(3), fly(4)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


# ------------------------------------------------------------------ robustness under any command sequence

_finite = {"allow_nan": False, "allow_infinity": False}


def _segment():
    from hypothesis import strategies as st

    vec = st.tuples(*[st.floats(-15.0, 15.0, **_finite)] * 3)
    return st.fixed_dictionaries({
        "mode": st.sampled_from(list(Mode)),
        "pos_ned": st.tuples(st.floats(-20.0, 20.0, **_finite), st.floats(-20.0, 20.0, **_finite),
                             st.floats(-30.0, 2.0, **_finite)),
        "vel_ned": vec,
        "acc_ned": st.tuples(*[st.floats(-8.0, 8.0, **_finite)] * 3),
        "yaw": st.one_of(st.floats(-4.0, 4.0, **_finite).map(lambda y: ("yaw_rad", y)),
                         st.floats(-6.0, 6.0, **_finite).map(lambda r: ("yaw_rate_rad_s", r))),
        "roll_rad": st.floats(-1.5, 1.5, **_finite),
        "pitch_rad": st.floats(-1.5, 1.5, **_finite),
        "lift": st.one_of(st.floats(-8.0, 8.0, **_finite).map(lambda c: ("climb_rate_m_s", c)),
                          st.floats(0.0, 1.0, **_finite).map(lambda t: ("thrust_frac", t))),
        "steps": st.integers(1, 1500),
        "hold": st.booleans(),
    })


def test_state_stays_physical_under_any_command_sequence():
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    @settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(st.lists(_segment(), min_size=1, max_size=6), st.floats(-5.0, 5.0, **_finite))
    def check(segments, ground):
        f = Fleet(P, np.zeros((1, 3)), ground_down_m=ground)
        for s in segments:
            if s["hold"]:
                f.hold(0)
            else:
                f.set_target(0, pos_ned=s["pos_ned"], vel_ned=s["vel_ned"], acc_ned=s["acc_ned"],
                             roll_rad=s["roll_rad"], pitch_rad=s["pitch_rad"],
                             **{s["yaw"][0]: s["yaw"][1]}, **{s["lift"][0]: s["lift"][1]})
                f.set_mode(0, s["mode"])
            f.step(s["steps"])
            state = np.concatenate([f.pos_ned[0], f.vel_ned[0], f.quat_wxyz[0], f.rates_frd[0], f.motor_rad_s[0]])
            assert np.all(np.isfinite(state))
            assert f.pos_ned[0, 2] <= ground
            assert abs(np.linalg.norm(f.quat_wxyz[0]) - 1.0) < 1e-9
            assert np.all(f.motor_rad_s[0] >= 0.0) and np.all(f.motor_rad_s[0] <= P.motor_max_rad_s)
            assert 0.0 <= f.thrust_cmd_n[0] <= P.max_thrust_n
            if f.landed[0] and f._landed[0]:
                assert np.allclose(f.vel_ned[0], 0.0)

    check()
