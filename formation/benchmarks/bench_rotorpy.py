"""Baseline for the simulator table: RotorPy flying one quadrotor with its own controller (issue 7).

RotorPy (spencerfolk/rotorpy, the ``rotorpy`` package) is what a Python user would pick for a
quadrotor simulation. The loop here is RotorPy's own simulation loop stripped of sensors and
logging, i.e. the part that corresponds to our ``Fleet.step`` (physics + low-level control):
``SE3Control.update`` (its geometric controller) tracking a hover point, then ``Multirotor.step``
(rigid body, rotor dynamics and aerodynamic drag integrated with scipy's ``solve_ivp``) at 1 kHz,
the same step rate as ours. Figures are vehicle-steps per wall second and the real-time factor,
median of repeats with the spread (min..max).

    .venv/bin/python -m benchmarks.bench_rotorpy [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

PHYSICS_HZ = 1000.0


def available() -> bool:
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        return False
    return True


def _setup():
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.trajectories.hover_traj import HoverTraj
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    x0 = {"x": np.array([0.0, 0.0, 0.0]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
          "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, 1788.53)}
    vehicle = Multirotor(quad_params, initial_state=x0)
    controller = SE3Control(quad_params)
    trajectory = HoverTraj(x0=np.array([0.0, 0.0, 1.0]))  # climb 1 m and hold: the whole cascade works
    return vehicle, controller, trajectory, x0


def fly(steps: int, dt: float = 1.0 / PHYSICS_HZ) -> tuple[float, np.ndarray]:
    """RotorPy's loop for ``steps`` steps; returns (wall seconds, final position)."""
    vehicle, controller, trajectory, state = _setup()
    t = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        control = controller.update(t, state, trajectory.update(t))
        state = vehicle.step(state, control, dt)
        t += dt
    return time.perf_counter() - t0, state["x"]


def run(quick: bool = False, sim_s: float | None = None) -> list[dict]:
    """One row: RotorPy vehicle-steps/s for one quadrotor (empty list when rotorpy is missing)."""
    if not available():
        return []
    repeats = 3 if quick else 5
    sim_s = sim_s if sim_s is not None else (0.5 if quick else 2.0)
    steps = int(round(sim_s * PHYSICS_HZ))
    fly(20)  # imports and first-call costs out of the timing
    rates, final = [], None
    for _ in range(repeats):
        wall, final = fly(steps)
        rates.append(steps / wall)
    med = statistics.median(rates)
    return [{"area": "simulator", "impl": "rotorpy", "vehicles": 1, "physics_hz": PHYSICS_HZ, "sim_s": sim_s,
             "repeats": repeats, "vehicle_steps_per_s": med, "vehicle_steps_per_s_min": min(rates),
             "vehicle_steps_per_s_max": max(rates), "realtime_factor": med / PHYSICS_HZ,
             "realtime_factor_min": min(rates) / PHYSICS_HZ, "realtime_factor_max": max(rates) / PHYSICS_HZ,
             "final_height_m": float(final[2])}]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    rows = run(ap.parse_args().quick)
    if not rows:
        print("RotorPy baseline skipped: rotorpy not installed (pip install rotorpy)")
        return 0
    r = rows[0]
    print(f"RotorPy, 1 quadrotor at {r['physics_hz']:.0f} Hz for {r['sim_s']:g} s simulated: "
          f"{r['vehicle_steps_per_s']:.0f} vehicle-steps/s [{r['vehicle_steps_per_s_min']:.0f}.."
          f"{r['vehicle_steps_per_s_max']:.0f}], {r['realtime_factor']:.2f}x real time, "
          f"height after climb {r['final_height_m']:.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
