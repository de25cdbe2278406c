"""Quadrotor rigid-body physics (sim/physics.py, paper eq. 1-2), vehicle file and wind."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.fleet import Fleet, Mode
from sim.params import VehicleFileError, load_vehicle_params, params_from_dict
from sim.physics import physics_vector, step_vehicle
from sim.wind import WindModel

P = load_vehicle_params()
G = P.gravity_m_s2
DT = 1e-3


class OpenLoop:
    """One vehicle driven by fixed rotor commands, no controller (calls the physics kernel directly)."""

    def __init__(self, params=P, pos=(0.0, 0.0, -100.0), vel=(0.0, 0.0, 0.0), motor=None, ground_z=0.0):
        self.pp = physics_vector(params)
        xy, spin = params.rotor_geometry()
        self.rx, self.ry, self.spin = xy[:, 0].copy(), xy[:, 1].copy(), spin
        self.ground_z = ground_z
        w = params.hover_rad_s if motor is None else motor
        self.pos = np.array([pos], dtype=float)
        self.vel = np.array([vel], dtype=float)
        self.quat = np.array([[1.0, 0.0, 0.0, 0.0]])
        self.rates = np.zeros((1, 3))
        self.motor = np.full((1, 4), float(w))
        self.cmd = self.motor.copy()
        self.acc = np.zeros((1, 3))
        self.landed = np.zeros(1, dtype=np.bool_)
        self.touchdown = np.zeros(1)
        self.health = np.ones((1, 4))

    def step(self, n: int = 1, wind=(0.0, 0.0, 0.0)) -> None:
        for _ in range(n):
            step_vehicle(0, DT, self.pp, self.rx, self.ry, self.spin, self.ground_z, self.pos, self.vel,
                         self.quat, self.rates, self.motor, self.acc, self.landed, self.touchdown, self.cmd,
                         self.health, wind[0], wind[1], wind[2])


def airborne_fleet(n: int = 1, alt_m: float = 20.0, **kw) -> Fleet:
    f = Fleet(P, np.zeros((n, 3)), **kw)
    for i in range(n):
        f.place(i, [3.0 * i, 0.0, -alt_m])
        f.set_mode(i, Mode.POSITION)
    return f


# ------------------------------------------------------------------ hover, free fall, drag


def test_hover_speed_is_weight_over_four_rotors():
    assert P.hover_rad_s == pytest.approx(math.sqrt(P.mass_kg * G / (4 * P.thrust_coeff)))
    assert P.hover_rad_s == pytest.approx(485.2, abs=0.5)  # ERRATA.md: hover near 485 rad/s


def test_open_loop_hover_at_hover_speed_holds_altitude():
    v = OpenLoop()
    v.step(2000)
    assert abs(v.pos[0, 2] + 100.0) < 1e-6
    assert np.allclose(v.vel[0], 0.0, atol=1e-8)
    assert np.allclose(v.acc[0], 0.0, atol=1e-8)
    # 1 % more rotor speed = 2 % more thrust: climbs with a = 0.0201 g
    v = OpenLoop(motor=1.01 * P.hover_rad_s)
    v.step(1)
    assert v.acc[0, 2] == pytest.approx(-(1.01**2 - 1.0) * G, rel=1e-6)


def test_closed_loop_hover_runs_rotors_at_hover_speed():
    f = airborne_fleet(alt_m=10.0)
    f.step(3000)
    z = []
    for _ in range(20):
        f.step(100)
        z.append(f.pos_ned[0, 2])
    assert np.ptp(z) < 1e-3
    assert abs(z[-1] + 10.0) < 0.01
    assert np.allclose(f.motor_rad_s[0], P.hover_rad_s, rtol=2e-3)


def test_free_fall_when_motors_stop():
    f = airborne_fleet(alt_m=100.0)
    f.step(500)
    f.set_mode(0, Mode.OFF)
    f.step(300)  # rotors spin down (tau = 25 ms)
    assert np.all(f.motor_rad_s[0] < 0.01 * P.hover_rad_s)
    vz = f.vel_ned[0, 2]
    assert 0.0 < vz < 3.5
    # a = g - C_z v^2 / m: gravity, minus drag that has barely begun
    assert f.acc_ned[0, 2] == pytest.approx(G - P.drag_coeff_z * vz**2 / P.mass_kg, rel=1e-3)
    assert f.acc_ned[0, 2] > 0.9 * G
    assert np.allclose(f.acc_ned[0, :2], 0.0, atol=1e-9)
    # accelerometer reads ~0 in free fall
    assert np.linalg.norm(f.specific_force_frd[0]) < 0.06 * G


def test_terminal_velocity_matches_sqrt_mg_over_c():
    v_t = math.sqrt(P.mass_kg * G / P.drag_coeff_z)
    assert v_t == pytest.approx(12.03, abs=0.01)
    v = OpenLoop(pos=(0.0, 0.0, -1000.0), motor=0.0)
    v.step(12000)
    assert v.vel[0, 2] == pytest.approx(v_t, rel=2e-3)


def test_coasting_kinetic_energy_decreases_as_quadratic_drag_predicts():
    v0 = 5.0
    v = OpenLoop(vel=(v0, 0.0, 0.0))  # thrust = weight, level: only drag acts horizontally
    energy = []
    for _ in range(30):
        v.step(100)
        energy.append(0.5 * P.mass_kg * float(v.vel[0] @ v.vel[0]))
    assert np.all(np.diff(energy) < 0.0)
    t = 3.0
    expected = v0 / (1.0 + P.drag_coeff_xy * v0 * t / P.mass_kg)  # dv/dt = -C v^2 / m
    assert v.vel[0, 0] == pytest.approx(expected, rel=2e-3)
    assert abs(v.pos[0, 2] + 100.0) < 1e-6


def test_drag_acts_on_air_relative_velocity():
    v = OpenLoop()
    v.step(1, wind=(4.0, 0.0, 0.0))  # still vehicle in a 4 m/s north wind: pushed north
    assert v.acc[0, 0] == pytest.approx(P.drag_coeff_xy * 16.0 / P.mass_kg, rel=1e-6)
    v = OpenLoop(vel=(4.0, 0.0, 0.0))
    v.step(1, wind=(4.0, 0.0, 0.0))  # moving with the air: no drag
    assert v.acc[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_drag_moment_damps_rotation():
    v = OpenLoop()
    v.rates[0] = (0.0, 0.0, 3.0)  # spin about z with balanced rotors
    # balanced rotors give no yaw torque in + frame (-1 +1 -1 +1 spins at equal speed)
    v.step(1000)
    r1 = v.rates[0, 2]
    expected = 3.0 / (1.0 + P.drag_moment_coeff_z * 3.0 * 1.0 / P.inertia_kg_m2[2])  # r' = -C r^2 / J
    assert 0.0 < r1 < 3.0
    assert r1 == pytest.approx(expected, rel=2e-3)


def test_rotor_lag_is_first_order():
    v = OpenLoop(motor=P.hover_rad_s)
    v.cmd[:] = 600.0
    n = int(round(P.motor_time_constant_s / DT))
    v.step(n)  # one time constant: 63.2 % of the step
    frac = (v.motor[0, 0] - P.hover_rad_s) / (600.0 - P.hover_rad_s)
    assert frac == pytest.approx(1.0 - math.exp(-1.0), rel=1e-6)
    v.cmd[:] = 5000.0
    v.step(500)
    assert np.all(v.motor[0] == P.motor_max_rad_s)


def test_motor_mixer_torque_signs():
    """+ frame per paper eq. 2: tau_x = (T4 - T2) l, tau_y = (T1 - T3) l, tau_z = -M1 + M2 - M3 + M4."""
    b = P.allocation_matrix()
    t = P.thrust_coeff * np.array([1.0, 2.0, 3.0, 4.0])
    l_m = P.arm_length_m
    tau = b @ np.array([1.0, 2.0, 3.0, 4.0])
    assert tau[0] == pytest.approx(t.sum())
    assert tau[1] == pytest.approx((t[3] - t[1]) * l_m)
    assert tau[2] == pytest.approx((t[0] - t[2]) * l_m)
    assert tau[3] == pytest.approx(P.torque_coeff * (-1 + 2 - 3 + 4))


@pytest.mark.parametrize("frame", ["+", "x"])
def test_both_mixers_hover_at_the_same_speed(frame):
    p = dataclasses.replace(P, frame=frame)
    b = p.allocation_matrix()
    assert np.allclose(b @ np.full(4, p.hover_rad_s**2), [p.mass_kg * G, 0, 0, 0], atol=1e-9)
    f = Fleet(p, np.zeros((1, 3)))
    f.place(0, [0.0, 0.0, -10.0])
    f.set_mode(0, Mode.POSITION)
    f.step(4000)
    assert np.allclose(f.motor_rad_s[0], p.hover_rad_s, rtol=2e-3)
    assert np.allclose(f.pos_ned[0], [0.0, 0.0, -10.0], atol=0.01)


def test_x_and_plus_frames_fly_the_same_step():
    out = []
    for frame in ("+", "x"):
        f = Fleet(dataclasses.replace(P, frame=frame), np.zeros((1, 3)))
        f.place(0, [0.0, 0.0, -10.0])
        f.set_target(0, vel_ned=[1.0, 1.0, 0.0])
        f.set_mode(0, Mode.VELOCITY)
        f.step(2000)
        out.append(f.pos_ned[0])
    assert np.allclose(out[0], out[1], atol=0.05)


def test_rotor_health_reduces_thrust():
    v = OpenLoop()
    v.health[0] = (0.5, 1.0, 1.0, 1.0)
    v.step(1)
    # 1/8 of the weight lost, and the weak front rotor pitches the nose down (tau_y < 0)
    assert v.acc[0, 2] == pytest.approx(G / 8.0, rel=1e-3)
    assert v.rates[0, 1] < 0.0


# ------------------------------------------------------------------ ground contact


def test_landed_vehicle_rests_and_lifts_off_only_with_thrust_above_weight():
    f = Fleet(P, np.array([[1.0, 2.0, 7.0]]), ground_down_m=3.0)
    assert f.pos_ned[0, 2] == 3.0 and f.landed[0]
    hover_frac = P.weight_n / P.max_thrust_n
    f.set_target(0, roll_rad=0.0, pitch_rad=0.0, thrust_frac=hover_frac - 0.03)
    f.set_mode(0, Mode.ATTITUDE)
    f.step(3000)
    assert f.landed[0] and f.pos_ned[0, 2] == 3.0
    assert np.allclose(f.vel_ned[0], 0.0)
    assert f.thrust_n[0] > 0.9 * P.weight_n  # spinning hard, still on the floor
    f.set_target(0, thrust_frac=hover_frac + 0.05)
    f.step(2000)
    assert not f.landed[0]
    assert f.pos_ned[0, 2] < 3.0 - 0.5


def test_never_below_the_ground_and_lands_after_a_fall():
    f = airborne_fleet(alt_m=20.0)
    f.set_mode(0, Mode.OFF)
    lowest = -np.inf
    for _ in range(400):
        f.step(10)
        lowest = max(lowest, f.pos_ned[0, 2])
    assert lowest == 0.0
    assert f.landed[0]
    assert np.allclose(f.vel_ned[0], 0.0) and np.allclose(f.acc_ned[0], 0.0)
    # touch-down speed of a fall from rest against quadratic drag: v^2 = v_t^2 (1 - exp(-2 g h / v_t^2))
    v_t2 = P.mass_kg * G / P.drag_coeff_z
    assert f.touchdown_speed_m_s[0] == pytest.approx(math.sqrt(v_t2 * (1 - math.exp(-2 * G * 20.0 / v_t2))),
                                                     rel=0.01)
    roll, pitch, _ = f.euler_rad[0]
    assert roll == 0.0 and pitch == 0.0


def test_idle_motors_do_not_lift():
    f = Fleet(P, np.zeros((1, 3)))
    f.set_mode(0, Mode.IDLE)
    f.step(2000)
    assert np.allclose(f.motor_rad_s[0], P.motor_min_rad_s, rtol=1e-6)
    assert f.landed[0] and f.pos_ned[0, 2] == 0.0


# ------------------------------------------------------------------ wind and reproducibility


def test_wind_pushes_a_hovering_vehicle_and_the_controller_returns_it():
    f = airborne_fleet(alt_m=10.0)
    f.step(3000)
    f.set_wind([0.0, 5.0, 0.0])  # 5 m/s from the west
    worst = 0.0
    for _ in range(200):
        f.step(50)
        worst = max(worst, f.pos_ned[0, 1])
    assert worst > 0.1  # pushed east
    assert np.linalg.norm(f.pos_ned[0] - [0.0, 0.0, -10.0]) < 0.02  # and brought back
    roll = f.euler_rad[0, 0]
    assert roll < -0.03  # leaning west, into the wind (negative roll = left side down)


def test_gusts_are_seeded_and_bounded():
    wind = WindModel(mean_ned_m_s=(1.0, 0.0, 0.0), gust_std_m_s=1.5, gust_time_constant_s=1.0)

    def run(seed):
        f = airborne_fleet(n=2, alt_m=10.0, wind=wind, seed=seed)
        winds, pos = [], []
        for _ in range(60):
            f.step(100)
            winds.append(f.wind_ned)
            pos.append(f.pos_ned)
        return np.array(winds), np.array(pos)

    w1, p1 = run(7)
    w2, p2 = run(7)
    w3, _ = run(8)
    assert np.array_equal(w1, w2) and np.array_equal(p1, p2)
    assert not np.allclose(w1, w3)
    assert np.allclose(w1[:, 0], w1[:, 1])  # shared gusts: one air mass
    assert 0.3 < np.std(w1[:, 0, 0]) < 3.0
    home = np.array([[0.0, 0.0, -10.0], [3.0, 0.0, -10.0]])
    assert np.max(np.linalg.norm(p1 - home, axis=2)) < 1.0


def test_wind_model_rejects_bad_values():
    with pytest.raises(ValueError, match="gust_std_m_s"):
        WindModel(gust_std_m_s=-1.0)
    with pytest.raises(ValueError, match="mean_ned_m_s"):
        WindModel(mean_ned_m_s=(1.0, float("nan"), 0.0))


# ------------------------------------------------------------------ vehicle file


def _raw():
    import yaml

    from sim.params import DEFAULT_VEHICLE_FILE

    return yaml.safe_load(DEFAULT_VEHICLE_FILE.read_text())


def test_default_vehicle_file_is_the_papers_hector_quadrotor():
    assert P.mass_kg == 1.477
    assert P.inertia_kg_m2 == (0.01152, 0.01152, 0.0218)
    assert P.arm_length_m == 0.275
    assert P.max_thrust_n == 30.0 and P.max_torque_xy_n_m == 10.0
    assert P.source.endswith("hector_quadrotor.yaml")


@pytest.mark.parametrize("section, key, value, message", [
    ("airframe", "mass_kg", -1.0, "airframe.mass_kg: must be > 0"),
    ("airframe", "mass_kg", "heavy", "airframe.mass_kg: must be a number"),
    ("airframe", "frame", "h", "airframe.frame: must be '\\+' or 'x'"),
    ("airframe", "inertia_kg_m2", [1.0, 2.0], "airframe.inertia_kg_m2: must be a list of 3"),
    ("rotors", "motor_max_rad_s", 300.0, "rotors.motor_max_rad_s: four rotors give"),
    ("aerodynamics", "drag_coeff_z", float("inf"), "aerodynamics.drag_coeff_z: must be finite"),
    ("limits", "max_thrust_n", 10.0, "limits.max_thrust_n: 10.0 N does not exceed the weight"),
])
def test_bad_vehicle_values_are_rejected_naming_the_key(tmp_path, section, key, value, message):
    import yaml

    data = _raw()
    data[section][key] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(VehicleFileError, match=message) as info:
        load_vehicle_params(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, ValueError)


def test_unknown_and_missing_keys_are_errors():
    data = _raw()
    data["rotors"]["thrust_coef"] = 1.0
    with pytest.raises(VehicleFileError, match=r"rotors\.thrust_coef: unknown key"):
        params_from_dict(data, "v.yaml")
    data = _raw()
    del data["limits"]["max_tilt_rad"]
    with pytest.raises(VehicleFileError, match=r"limits\.max_tilt_rad: required key is missing"):
        params_from_dict(data, "v.yaml")
    data = _raw()
    data["sensors"] = {}
    with pytest.raises(VehicleFileError, match="sensors: unknown section"):
        params_from_dict(data, "v.yaml")


def test_unreadable_vehicle_file(tmp_path):
    with pytest.raises(VehicleFileError, match="cannot read"):
        load_vehicle_params(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("airframe: [1, 2\n")
    with pytest.raises(VehicleFileError, match="not valid YAML"):
        load_vehicle_params(bad)


# ------------------------------------------------------------------ independent check of eq. 1-2


def _reference_derivatives(p, q_wxyz, vel, rates, w, wind, health):
    """Eq. 1-2 written out with scipy rotations and numpy vectors (no shared code with the kernel)."""
    from scipy.spatial.transform import Rotation

    r_bw = Rotation.from_quat([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]]).as_matrix()  # body -> world
    xy, spin = p.rotor_geometry()
    thrust = p.thrust_coeff * health * w**2
    f_motor = np.array([0.0, 0.0, -thrust.sum()])
    v_air = vel - wind
    c_f = np.diag([p.drag_coeff_xy, p.drag_coeff_xy, p.drag_coeff_z])
    f_drag = -c_f @ (np.linalg.norm(v_air) * (r_bw.T @ v_air))
    acc = r_bw @ (f_motor + f_drag) / p.mass_kg + np.array([0.0, 0.0, p.gravity_m_s2])
    m_motor = np.zeros(3)
    for k in range(4):
        m_motor += np.cross([xy[k, 0], xy[k, 1], 0.0], [0.0, 0.0, -thrust[k]])
    m_motor[2] = np.sum(spin * p.torque_coeff * health * w**2)
    c_m = np.diag([p.drag_moment_coeff_xy, p.drag_moment_coeff_xy, p.drag_moment_coeff_z])
    m_drag = -c_m @ (np.linalg.norm(rates) * rates)
    j = np.diag(p.inertia_kg_m2)
    rate_dot = np.linalg.solve(j, m_motor + m_drag - np.cross(rates, j @ rates))
    return acc, rate_dot


@pytest.mark.parametrize("frame", ["+", "x"])
def test_kernel_forces_match_an_independent_implementation(frame):
    p = dataclasses.replace(P, frame=frame)
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        vel, rates, wind = rng.normal(0, 3, 3), rng.normal(0, 2, 3), rng.normal(0, 2, 3)
        w = rng.uniform(300, 700, 4)
        health = rng.uniform(0.5, 1.0, 4)
        v = OpenLoop(params=p, motor=0.0)
        v.quat[0], v.vel[0], v.rates[0], v.motor[0], v.cmd[0], v.health[0] = q, vel, rates, w, w, health
        v.step(1, wind=wind)
        acc, rate_dot = _reference_derivatives(p, q, vel, rates, w, wind, health)
        assert np.allclose(v.acc[0], acc, rtol=1e-9, atol=1e-9)
        assert np.allclose((v.rates[0] - rates) / DT, rate_dot, rtol=1e-9, atol=1e-6)


def test_attitude_integration_is_exact_for_a_constant_rate():
    p = dataclasses.replace(P, drag_moment_coeff_xy=0.0, drag_moment_coeff_z=0.0)
    v = OpenLoop(params=p)
    v.rates[0] = (0.0, 0.0, 1.0)  # balanced rotors, no drag moment: the yaw rate stays 1 rad/s
    v.step(1000)
    w, x, y, z = v.quat[0]
    assert math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)) == pytest.approx(1.0, abs=1e-9)
    assert v.rates[0, 2] == pytest.approx(1.0, abs=1e-12)
