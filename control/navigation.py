"""Sphere-world navigation function for the leader (eq. 8-10), in a form that does not overflow.

The leader stands for the whole formation, so the world it navigates is inflated by the
enclosing radius r_c (ERRATA, eq. 8 domain): the wall shrinks to ``r_w - r_c``, every obstacle
grows to ``r_m + r_c``, and the floor rises to ``floor_z + r_c``. The paper has no ground; we
model it as one more boundary factor, a half-space ``z > floor_z + r_c`` (a sphere of infinite
radius), scaled to metres squared so that it weighs like the other factors.

    phi = gamma / (gamma^k + beta)^(1/k) = (1 + beta / gamma^k)^(-1/k)          (eq. 8, log form)
    gamma = |p - goal|^2,   beta = prod_i beta_i

Only logarithms of gamma and beta are formed, so k of 100 or more is fine. The gradient is

    grad phi = (gamma^k + beta)^(-1/k) * w * (grad gamma - gamma/k * sum_i grad beta_i / beta_i),
    w = beta / (gamma^k + beta)  (a logistic function of log beta - k log gamma),

whose direction is that of ``grad gamma / gamma - (1/k) * grad log beta``: what the normalized
leader law of ERRATA uses, since raw ``K_NF * grad phi`` is 1e-5 m/s far from the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SphereWorld:
    """The leader's free space: inside ``wall_radius`` of ``center``, outside every obstacle, above ``floor_z``.

    All radii here are already inflated by r_c (use :meth:`inflated`).
    """

    center: np.ndarray  # (3,)
    wall_radius: float
    obstacle_centers: np.ndarray  # (M, 3)
    obstacle_radii: np.ndarray  # (M,)
    floor_z: float

    @classmethod
    def inflated(cls, center, wall_radius: float, obstacle_centers, obstacle_radii, floor_z: float,
                 r_c: float) -> SphereWorld:
        """Shrink the wall and raise the floor by r_c, grow every obstacle by r_c (eq. 8 domain)."""
        oc = np.asarray(obstacle_centers, dtype=float).reshape(-1, 3)
        orad = np.asarray(obstacle_radii, dtype=float).reshape(-1)
        return cls(np.asarray(center, dtype=float), float(wall_radius) - r_c, oc, orad + r_c,
                   float(floor_z) + r_c)

    @property
    def floor_scale(self) -> float:
        # metres -> metres^2 for the floor factor, so that it is of the size of the sphere factors
        return 2.0 * self.wall_radius

    @property
    def n_factors(self) -> int:
        return 2 + len(self.obstacle_radii)


def beta_factors(p: np.ndarray, world: SphereWorld) -> tuple[np.ndarray, np.ndarray]:
    """Each factor of beta (eq. 9) and its gradient: ((..., F), (..., F, 3)).

    Order: wall, floor, obstacles. Positive inside the free space; a factor <= 0 means that
    constraint is violated. Checked factor by factor (ERRATA): two negative factors make a
    positive product.
    """
    p = np.asarray(p, dtype=float)
    d_wall = p - world.center
    d_obs = p[..., None, :] - world.obstacle_centers  # (..., M, 3)
    wall = world.wall_radius**2 - np.sum(d_wall**2, axis=-1)
    floor = world.floor_scale * (p[..., 2] - world.floor_z)
    obs = np.sum(d_obs**2, axis=-1) - world.obstacle_radii**2
    values = np.concatenate([wall[..., None], floor[..., None], obs], axis=-1)
    g_wall = -2.0 * d_wall
    g_floor = np.zeros_like(p)
    g_floor[..., 2] = world.floor_scale
    grads = np.concatenate([g_wall[..., None, :], g_floor[..., None, :], 2.0 * d_obs], axis=-2)
    return values, grads


def clearance(p: np.ndarray, world: SphereWorld) -> np.ndarray:
    """Distance in metres from p to the nearest boundary of the (inflated) free space; negative outside."""
    p = np.asarray(p, dtype=float)
    wall = world.wall_radius - np.linalg.norm(p - world.center, axis=-1)
    floor = p[..., 2] - world.floor_z
    c = np.minimum(wall, floor)
    if len(world.obstacle_radii):
        obs = np.linalg.norm(p[..., None, :] - world.obstacle_centers, axis=-1) - world.obstacle_radii
        c = np.minimum(c, obs.min(axis=-1))
    return c


def in_free_space(p: np.ndarray, world: SphereWorld) -> np.ndarray:
    values, _ = beta_factors(p, world)
    return np.all(values > 0, axis=-1)


def log_navigation_function(p: np.ndarray, goal: np.ndarray, world: SphereWorld, k: float) -> np.ndarray:
    """log phi, accurate even where phi rounds to 1 (far from the goal phi = 1 - 1e-14 is common)."""
    values, _ = beta_factors(p, world)
    gamma = np.sum((np.asarray(p, dtype=float) - goal) ** 2, axis=-1)
    inside = np.all(values > 0, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_beta = np.sum(np.log(np.where(values > 0, values, 1.0)), axis=-1)
        # phi = (1 + exp(log beta - k log gamma))^(-1/k); at the goal log gamma = -inf -> log phi = -inf
        log_phi = -np.logaddexp(0.0, log_beta - k * np.log(gamma)) / k
    return np.where(inside, log_phi, 0.0)


def navigation_function(p: np.ndarray, goal: np.ndarray, world: SphereWorld, k: float) -> np.ndarray:
    """phi(p) of eq. 8 in [0, 1]; exactly 1 on and outside the boundary of the free space."""
    return np.exp(log_navigation_function(p, goal, world, k))


def navigation_gradient(p: np.ndarray, goal: np.ndarray, world: SphereWorld, k: float
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(phi, grad phi) of eq. 8 at p (..., 3). Outside the free space grad is NaN (not defined)."""
    p = np.asarray(p, dtype=float)
    values, grads = beta_factors(p, world)
    inside = np.all(values > 0, axis=-1)
    safe = np.where(values > 0, values, 1.0)
    diff = p - goal
    gamma = np.sum(diff**2, axis=-1)
    log_beta = np.sum(np.log(safe), axis=-1)
    with np.errstate(divide="ignore"):
        log_gamma = np.log(gamma)
    dlog_beta = np.sum(grads / safe[..., None], axis=-2)  # grad log beta = sum grad beta_i / beta_i
    x = log_beta - k * log_gamma
    log_phi = -np.logaddexp(0.0, x) / k
    # (gamma^k + beta)^(-1/k) = phi / gamma, finite at the goal
    log_scale = -np.logaddexp(k * log_gamma, log_beta) / k
    w = np.exp(-np.logaddexp(0.0, -x))  # logistic(x), accurate for very negative x too
    bracket = 2.0 * diff - (gamma / k)[..., None] * dlog_beta
    grad = (np.exp(log_scale) * w)[..., None] * bracket
    phi = np.where(inside, np.exp(log_phi), 1.0)
    grad = np.where(inside[..., None], grad, np.nan)
    return phi, grad


def descent_direction(p: np.ndarray, goal: np.ndarray, world: SphereWorld, k: float) -> np.ndarray:
    """Unit vector along -grad phi (eq. 10's direction), computed without phi's tiny scale.

    Outside the free space it points along the gradient of the most violated factor, out of the
    forbidden set (a recovery direction; the caller should also report the violation).
    """
    p = np.asarray(p, dtype=float)
    values, grads = beta_factors(p, world)
    diff = p - goal
    gamma = np.sum(diff**2, axis=-1, keepdims=True)
    inside = np.all(values > 0, axis=-1)
    safe = np.where(values > 0, values, 1.0)
    dlog_beta = np.sum(grads / safe[..., None], axis=-2)
    d = -(2.0 * diff - (gamma / k) * dlog_beta)
    # outside: climb the worst factor (normalized by its gradient so factors compare in metres)
    gnorm = np.linalg.norm(grads, axis=-1) + 1e-12
    worst = np.argmin(values / gnorm, axis=-1)
    g_worst = np.take_along_axis(grads, worst[..., None, None], axis=-2)[..., 0, :]
    d = np.where(inside[..., None], d, g_worst)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return np.where(n > 0, d / np.where(n > 0, n, 1.0), 0.0)


def leader_velocity(p: np.ndarray, goal: np.ndarray, world: SphereWorld, k: float, max_speed: float,
                    slow_radius: float) -> np.ndarray:
    """Normalized, saturated eq. 10: v = -v_max * sat(|p - goal| / slow_radius) * grad phi / |grad phi|.

    Raw ``-K_NF * grad phi`` stalls (ERRATA: 4e-5 to 0.1 m/s in the paper's workspace); the
    direction of the gradient is kept, so the paths are the navigation function's.
    """
    dist = np.linalg.norm(np.asarray(p, dtype=float) - goal, axis=-1, keepdims=True)
    speed = max_speed * np.minimum(1.0, dist / slow_radius)
    return speed * descent_direction(p, goal, world, k)


def raw_leader_velocity(p: np.ndarray, goal: np.ndarray, world: SphereWorld, k: float, k_nf: float
                        ) -> np.ndarray:
    """Eq. 10 exactly as printed: -K_NF * grad phi (kept to show, and check, that it stalls)."""
    _, grad = navigation_gradient(p, goal, world, k)
    return -k_nf * grad
