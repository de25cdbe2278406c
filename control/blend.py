"""Mixed-initiative blend of the human velocity into the leader's command (eq. 11-13).

Eq. 12 as printed misses v(.) on the second term of its denominator (ERRATA); the intended
smooth step is r = v(s) / (v(s) + v(1 - s)) with v(t) = exp(-1/t) for t > 0, else 0 (eq. 13).
The switch argument of the paper is beta itself, which spans 1e9..1e13 in the paper's workspace,
far from the unit scale on which exp(-1/t) is smooth. We build ``s`` from the clearance to the
inflated free-space boundary instead (ERRATA's suggestion): r = 0 closer than ``band[0]`` metres
to any obstacle, the wall or the floor, r = 1 beyond ``band[1]``, smooth (C-infinity) between.
"""

from __future__ import annotations

import numpy as np

from control.navigation import SphereWorld, clearance


def v_step(t: np.ndarray) -> np.ndarray:
    """Eq. 13: exp(-1/t) for t > 0, 0 otherwise."""
    t = np.asarray(t, dtype=float)
    pos = t > 0
    return np.where(pos, np.exp(-1.0 / np.where(pos, t, 1.0)), 0.0)


def smooth_step(s: np.ndarray) -> np.ndarray:
    """Eq. 12 corrected: 0 for s <= 0, 1 for s >= 1, smooth and monotone between."""
    a = v_step(s)
    b = v_step(1.0 - np.asarray(s, dtype=float))
    return a / (a + b)  # a + b > 0 for every s


def human_weight(p: np.ndarray, world: SphereWorld, band: tuple[float, float]) -> np.ndarray:
    """r(p) of eq. 12: how much of the human command the leader may take at p."""
    s = (clearance(p, world) - band[0]) / (band[1] - band[0])
    return smooth_step(s)


def mixed_initiative_velocity(v_nav: np.ndarray, u: np.ndarray, r: np.ndarray | float) -> np.ndarray:
    """Eq. 11: v_L_mi = v_L + r(p) u."""
    return np.asarray(v_nav) + np.asarray(r, dtype=float)[..., None] * np.asarray(u)
