"""Wind: a constant mean plus seeded gusts, in world NED [m/s].

Gusts are a first-order Gauss-Markov (Ornstein-Uhlenbeck) process per axis, the simplest
form of a Dryden-like turbulence model: ``g' = -g / tau + sigma sqrt(2 / tau) w(t)``,
discretized exactly, ``g[k+1] = a g[k] + sigma sqrt(1 - a^2) n[k]`` with ``a = exp(-dt / tau)``,
so the stationary standard deviation is ``sigma`` at any physics rate.

The random numbers come from a small counter-free generator (splitmix64 + Box-Muller) whose
state lives in a per-vehicle ``uint64`` array: a run is reproducible from its seed and does not
depend on (or disturb) numpy's or numba's global random state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class WindModel:
    """Wind seen by every vehicle: ``mean_ned + gust``.

    ``shared_gusts=True`` (default): one gust process for the whole fleet (one air mass; the
    formation spans a few metres). ``False``: independent gusts per vehicle.
    """

    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0  # stationary standard deviation per axis
    gust_time_constant_s: float = 2.0
    vertical_gust_scale: float = 0.5  # vertical gusts are weaker near the ground
    shared_gusts: bool = True

    def __post_init__(self) -> None:
        mean = tuple(float(x) for x in self.mean_ned_m_s)
        if len(mean) != 3 or not all(math.isfinite(x) for x in mean):
            raise ValueError(f"WindModel.mean_ned_m_s must be 3 finite numbers, got {self.mean_ned_m_s!r}")
        object.__setattr__(self, "mean_ned_m_s", mean)
        if not (math.isfinite(self.gust_std_m_s) and self.gust_std_m_s >= 0.0):
            raise ValueError(f"WindModel.gust_std_m_s must be >= 0, got {self.gust_std_m_s}")
        if not (math.isfinite(self.gust_time_constant_s) and self.gust_time_constant_s > 0.0):
            raise ValueError(f"WindModel.gust_time_constant_s must be > 0, got {self.gust_time_constant_s}")
        if not (math.isfinite(self.vertical_gust_scale) and self.vertical_gust_scale >= 0.0):
            raise ValueError(f"WindModel.vertical_gust_scale must be >= 0, got {self.vertical_gust_scale}")

    @property
    def has_gusts(self) -> bool:
        return self.gust_std_m_s > 0.0


def seed_states(seed: int, n: int) -> np.ndarray:
    """(n,) uint64 generator states derived from ``seed`` (independent streams per vehicle)."""
    ss = np.random.SeedSequence(int(seed))
    return ss.generate_state(n, dtype=np.uint64)


@numba.njit(error_model="numpy")
def _splitmix64(state: np.ndarray, i: int) -> np.uint64:
    z = state[i] + np.uint64(0x9E3779B97F4A7C15)
    state[i] = z
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(error_model="numpy")
def _uniform(state: np.ndarray, i: int) -> float:
    # 53 random bits -> (0, 1], never 0 so log() below is finite
    return (float(_splitmix64(state, i) >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)


@numba.njit(error_model="numpy")
def normal_pair(state: np.ndarray, i: int) -> tuple[float, float]:
    """Two independent standard normals (Box-Muller) from stream ``i``."""
    u1 = _uniform(state, i)
    u2 = _uniform(state, i)
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


@numba.njit(error_model="numpy")
def gust_step(gust: np.ndarray, state: np.ndarray, i: int, a: float, b_xy: float, b_z: float) -> None:
    """Advance gust row ``i`` by one step: g = a g + b n (exact OU discretization)."""
    n0, n1 = normal_pair(state, i)
    n2, _ = normal_pair(state, i)
    gust[i, 0] = a * gust[i, 0] + b_xy * n0
    gust[i, 1] = a * gust[i, 1] + b_xy * n1
    gust[i, 2] = a * gust[i, 2] + b_z * n2
