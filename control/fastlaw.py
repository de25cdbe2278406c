"""The small-team route of the control law: :class:`control.law.FormationController`'s step in one
compiled kernel, the same numbers to rounding (``tests/test_fastlaw.py`` holds it to 1e-12).

Why: at 5 vehicles the reference step is ~40 numpy calls of ~1-4 us each (0.2-0.5 ms a step), which
caps an in-process closed loop at 100 Hz near 30x real time. The kernel does the same arithmetic in
scalar loops (navigation direction of eq. 10, blend of eq. 11-13, rate limit, PPC of eq. 14-20 as a
scatter-add, feed-forward of eq. 18, speed and relative-speed limits) in a few microseconds. The large
team keeps the vectorized reference (its cost is in the arrays, not in the calls).

Covered: the normalized, saturated leader law (``normalize=True``, the one every flown scenario
uses). ``normalize=False`` (eq. 10 as printed) is refused by name: fly it with the reference class.
Pure math like the rest of ``control``: no I/O, time is passed in.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from control.law import ControlOutput, ControlSpec, FormationController
from control.ppc import CLIP_FRACTION

_FF_ALL = 0
_FF_LEADER = 1


@numba.njit(cache=True, error_model="numpy")
def _clearance(x: float, y: float, z: float, center: np.ndarray, wall_r: float, floor_z: float,
               oc: np.ndarray, orad: np.ndarray) -> float:
    dx, dy, dz = x - center[0], y - center[1], z - center[2]
    c = min(wall_r - math.sqrt(dx * dx + dy * dy + dz * dz), z - floor_z)
    if orad.shape[0]:
        best = np.inf
        for m in range(orad.shape[0]):
            ox, oy, oz = x - oc[m, 0], y - oc[m, 1], z - oc[m, 2]
            best = min(best, math.sqrt(ox * ox + oy * oy + oz * oz) - orad[m])
        c = min(c, best)
    return c


@numba.njit(cache=True, error_model="numpy")
def _v_step(t: float) -> float:
    return math.exp(-1.0 / t) if t > 0 else 0.0


@numba.njit(cache=True, error_model="numpy")
def _step(p: np.ndarray, t: float, u: np.ndarray, dt: float, command: np.ndarray, goal_reached: np.ndarray,
          reached: np.ndarray, waypoints: np.ndarray, tol: float, leader: int,
          center: np.ndarray, wall_r: float, floor_z: float, floor_scale: float, oc: np.ndarray, orad: np.ndarray,
          k: float, max_speed: float, slow_radius: float, band0: float, band1: float, max_accel: float,
          ei: np.ndarray, ej: np.ndarray, d_star: np.ndarray, d_low: float, d_up: float, rho_inf: float,
          lam: float, k_e: float, ff: int, vmax: float, max_rel: float,
          v: np.ndarray, dist: np.ndarray, err: np.ndarray, rl: np.ndarray, ru: np.ndarray, ratio: np.ndarray,
          scratch: np.ndarray) -> tuple[int, float, float, bool, bool]:
    """One step in place. ``goal_reached[0]`` is the goal index; ``reached`` holds NaN until a waypoint
    is reached. ``scratch`` (7,): v_nav (3), human r*u (3), r. Returns (violations, clearance, r,
    saturated, relative_limited)."""
    n = p.shape[0]
    # waypoint rule of section 4.2 on the centroid of all vehicles
    cx, cy, cz = 0.0, 0.0, 0.0
    for a in range(n):
        cx += p[a, 0]
        cy += p[a, 1]
        cz += p[a, 2]
    cx /= n
    cy /= n
    cz /= n
    n_wp = waypoints.shape[0]
    while goal_reached[0] < n_wp:
        g = goal_reached[0]
        gx, gy, gz = cx - waypoints[g, 0], cy - waypoints[g, 1], cz - waypoints[g, 2]
        if math.sqrt(gx * gx + gy * gy + gz * gz) > tol:
            break
        reached[g] = t
        goal_reached[0] = g + 1
    g = min(goal_reached[0], n_wp - 1)
    px, py, pz = p[leader, 0], p[leader, 1], p[leader, 2]
    # eq. 10 normalized: direction of -grad phi without phi's scale (control.navigation.descent_direction)
    dx, dy, dz = px - waypoints[g, 0], py - waypoints[g, 1], pz - waypoints[g, 2]
    gamma = dx * dx + dy * dy + dz * dz
    m_obs = orad.shape[0]
    wx, wy, wz = px - center[0], py - center[1], pz - center[2]
    f_wall = wall_r * wall_r - (wx * wx + wy * wy + wz * wz)
    f_floor = floor_scale * (pz - floor_z)
    inside = f_wall > 0 and f_floor > 0
    for m in range(m_obs):
        ox, oy, oz = px - oc[m, 0], py - oc[m, 1], pz - oc[m, 2]
        if ox * ox + oy * oy + oz * oz - orad[m] * orad[m] <= 0:
            inside = False
    if inside:
        # grad log beta = sum grad beta_i / beta_i, in the reference's factor order: wall, floor, obstacles
        lbx = -2.0 * wx / f_wall + 0.0 / f_floor
        lby = -2.0 * wy / f_wall + 0.0 / f_floor
        lbz = -2.0 * wz / f_wall + floor_scale / f_floor
        for m in range(m_obs):
            ox, oy, oz = px - oc[m, 0], py - oc[m, 1], pz - oc[m, 2]
            f = ox * ox + oy * oy + oz * oz - orad[m] * orad[m]
            lbx += 2.0 * ox / f
            lby += 2.0 * oy / f
            lbz += 2.0 * oz / f
        q = gamma / k
        ddx = -(2.0 * dx - q * lbx)
        ddy = -(2.0 * dy - q * lby)
        ddz = -(2.0 * dz - q * lbz)
    else:
        # climb the most violated factor, normalized by its gradient (metres)
        best = (f_wall / (math.sqrt(4.0 * (wx * wx + wy * wy + wz * wz)) + 1e-12))
        ddx, ddy, ddz = -2.0 * wx, -2.0 * wy, -2.0 * wz
        s_floor = f_floor / (floor_scale + 1e-12)
        if s_floor < best:
            best = s_floor
            ddx, ddy, ddz = 0.0, 0.0, floor_scale
        for m in range(m_obs):
            ox, oy, oz = px - oc[m, 0], py - oc[m, 1], pz - oc[m, 2]
            f = ox * ox + oy * oy + oz * oz - orad[m] * orad[m]
            s = f / (math.sqrt(4.0 * (ox * ox + oy * oy + oz * oz)) + 1e-12)
            if s < best:
                best = s
                ddx, ddy, ddz = 2.0 * ox, 2.0 * oy, 2.0 * oz
    nd = math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz)
    if nd > 0:
        ddx, ddy, ddz = ddx / nd, ddy / nd, ddz / nd
    else:
        ddx, ddy, ddz = 0.0, 0.0, 0.0
    speed = max_speed * min(1.0, math.sqrt(gamma) / slow_radius)
    vnx, vny, vnz = speed * ddx, speed * ddy, speed * ddz
    # eq. 12 on the clearance to the inflated boundary
    clr = _clearance(px, py, pz, center, wall_r, floor_z, oc, orad)
    s_band = (clr - band0) / (band1 - band0)
    a_s = _v_step(s_band)
    b_s = _v_step(1.0 - s_band)
    r = a_s / (a_s + b_s)
    hx, hy, hz = r * u[0], r * u[1], r * u[2]
    mx, my, mz = vnx + hx, vny + hy, vnz + hz  # eq. 11
    nm = math.sqrt(mx * mx + my * my + mz * mz)
    if nm > max_speed:
        mx, my, mz = mx * (max_speed / nm), my * (max_speed / nm), mz * (max_speed / nm)
    # rate limit of the leader command
    jx, jy, jz = mx - command[0], my - command[1], mz - command[2]
    lim = max_accel * max(dt, 0.0)
    nj = math.sqrt(jx * jx + jy * jy + jz * jz)
    if nj > lim:
        jx, jy, jz = jx * (lim / nj), jy * (lim / nj), jz * (lim / nj)
    command[0] += jx
    command[1] += jy
    command[2] += jz
    # PPC (eq. 14-20): -k_E R^T Xi E as a scatter-add over edges (sums at i and at j kept apart as in
    # control.ppc.rigidity_transpose_times)
    decay = math.exp(-lam * t)
    pos_acc = scratch[7:7 + 3 * n]
    neg_acc = scratch[7 + 3 * n:7 + 6 * n]
    pos_acc[:] = 0.0
    neg_acc[:] = 0.0
    violations = 0
    for q in range(ei.shape[0]):
        i, j = ei[q], ej[q]
        ux, uy, uz = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1], p[i, 2] - p[j, 2]
        d = math.sqrt(ux * ux + uy * uy + uz * uz)
        inv = 1.0 / max(d, 1e-12)
        ux, uy, uz = ux * inv, uy * inv, uz * inv
        e = d - d_star[q]
        lo = (d_star[q] - d_low - rho_inf) * decay + rho_inf
        hi = (d_up - d_star[q] - rho_inf) * decay + rho_inf
        dist[q], err[q], rl[q], ru[q] = d, e, lo, hi
        if e <= -lo or e >= hi:
            violations += 1
        ratio[q] = e / hi if e >= 0 else -e / lo
        ec = min(max(e, -lo * (1.0 - CLIP_FRACTION)), hi * (1.0 - CLIP_FRACTION))
        w = ((lo + hi) / ((lo + ec) * (hi - ec))) * (math.log1p(ec / lo) - math.log1p(-ec / hi))
        pos_acc[3 * i] += w * ux
        pos_acc[3 * i + 1] += w * uy
        pos_acc[3 * i + 2] += w * uz
        neg_acc[3 * j] += w * ux
        neg_acc[3 * j + 1] += w * uy
        neg_acc[3 * j + 2] += w * uz
    saturated = False
    for a in range(n):
        for b in range(3):
            v[a, b] = -k_e * (pos_acc[3 * a + b] - neg_acc[3 * a + b])
        if ff == _FF_ALL or a == leader:  # eq. 18: "all" or I_L (leader only)
            v[a, 0] += command[0]
            v[a, 1] += command[1]
            v[a, 2] += command[2]
    for a in range(n):
        sp = math.sqrt(v[a, 0] * v[a, 0] + v[a, 1] * v[a, 1] + v[a, 2] * v[a, 2])
        if sp > vmax:
            saturated = True
    if saturated:
        for a in range(n):
            sp = math.sqrt(v[a, 0] * v[a, 0] + v[a, 1] * v[a, 1] + v[a, 2] * v[a, 2])
            f = min(1.0, vmax / max(sp, 1e-12))
            v[a, 0] *= f
            v[a, 1] *= f
            v[a, 2] *= f
    limited = False
    if math.isfinite(max_rel) and n >= 2:
        mean = scratch[7 + 6 * n:7 + 6 * n + 3]
        for b in range(3):
            acc = 0.0
            for a in range(n):
                acc += v[a, b]
            mean[b] = acc / n
        half = 0.5 * max_rel
        for a in range(n):
            ox, oy, oz = v[a, 0] - mean[0], v[a, 1] - mean[1], v[a, 2] - mean[2]
            if math.sqrt(ox * ox + oy * oy + oz * oz) > half:
                limited = True
        if limited:
            for a in range(n):
                ox, oy, oz = v[a, 0] - mean[0], v[a, 1] - mean[1], v[a, 2] - mean[2]
                nrm = math.sqrt(ox * ox + oy * oy + oz * oz)
                f = 1.0 - min(1.0, half / max(nrm, 1e-12))
                v[a, 0] -= ox * f
                v[a, 1] -= oy * f
                v[a, 2] -= oz * f
    scratch[0], scratch[1], scratch[2] = vnx, vny, vnz
    scratch[3], scratch[4], scratch[5] = hx, hy, hz
    scratch[6] = r
    return violations, clr, r, saturated, limited


class CompiledFormationController(FormationController):
    """:class:`control.law.FormationController` with :meth:`step` in one compiled kernel (same numbers).

    For the normalized leader law only (``spec.normalize``); a spec with ``normalize=False`` is refused.
    The output arrays of a step are fresh arrays, as the reference's are.
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        s = self.spec
        if not s.normalize:
            raise ValueError("CompiledFormationController flies the normalized leader law only "
                             "(navigation.normalize: true); use control.law.FormationController for eq. 10 as printed")
        if s.nav_point != "leader" or s.goal_offset is not None:
            raise ValueError("CompiledFormationController navigates the leader to the waypoint only (nav_point "
                             "'leader', no goal_offset: a formation re-planned after a loss); use "
                             "control.law.FormationController")
        w = s.world
        self._ei = np.ascontiguousarray(s.edge_i, dtype=np.int64)
        self._ej = np.ascontiguousarray(s.edge_j, dtype=np.int64)
        self._d_star = np.ascontiguousarray(s.bounds.d_star, dtype=float)
        self._center = np.ascontiguousarray(w.center, dtype=float)
        self._oc = np.ascontiguousarray(w.obstacle_centers, dtype=float).reshape(-1, 3)
        self._orad = np.ascontiguousarray(w.obstacle_radii, dtype=float).reshape(-1)
        self._wp = np.ascontiguousarray(s.waypoints, dtype=float)
        self._goal_arr = np.zeros(1, dtype=np.int64)
        self._reached_arr = np.full(len(s.waypoints), np.nan)
        self._scratch = np.zeros(7 + 6 * s.n + 3)
        self._max_rel = math.inf if s.max_relative_speed is None else float(s.max_relative_speed)
        self._ff = _FF_ALL if s.feedforward == "all" else _FF_LEADER

    def engage(self, t_s: float = 0.0) -> None:
        super().engage(t_s)
        self._goal_arr[0] = 0
        self._reached_arr[:] = np.nan

    def resume(self, t_s: float, goal: int, reached: list[float | None]) -> None:
        super().resume(t_s, goal, reached)
        self._goal_arr[0] = int(goal)
        self._reached_arr[:] = [np.nan if x is None else float(x) for x in reached]

    def step(self, t_s: float, positions_enu: np.ndarray, human_u_enu: np.ndarray | None, dt_s: float
             ) -> ControlOutput:
        if self._t0 is None:
            raise RuntimeError("engage() the controller before stepping it")
        s = self.spec
        p = np.asarray(positions_enu, dtype=float)
        if p.shape != (s.n, 3):
            raise ValueError(f"positions must have shape ({s.n}, 3), got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("positions contain NaN or infinity")
        p = np.ascontiguousarray(p)
        u = np.zeros(3) if human_u_enu is None else np.asarray(human_u_enu, dtype=float)
        t = float(t_s) - self._t0
        n_e = len(self._ei)
        v = np.empty((s.n, 3))
        block = np.empty((5, n_e))  # one allocation for the five per-edge outputs (fresh every step)
        dist, err, rl, ru, ratio = block[0], block[1], block[2], block[3], block[4]
        w = s.world
        b = s.bounds
        viol, clr, r, sat, lim = _step(
            p, t, u, float(dt_s), self._command, self._goal_arr, self._reached_arr, self._wp, s.waypoint_tolerance,
            s.leader, self._center, w.wall_radius, w.floor_z, w.floor_scale, self._oc, self._orad, s.k,
            s.max_speed, s.slow_radius, s.human_band[0], s.human_band[1], s.max_accel, self._ei, self._ej,
            self._d_star, b.d_low, b.d_up, b.rho_inf, b.lam, s.k_e, self._ff, s.vehicle_max_speed, self._max_rel,
            v, dist, err, rl, ru, ratio, self._scratch)
        goal = int(self._goal_arr[0])
        if goal != self._goal or len(self._reached) != len(self._wp):  # the list changes only when a goal is reached
            self._reached = [None if math.isnan(x) else float(x) for x in self._reached_arr]
        self._goal = goal
        reached = self._reached
        sc = self._scratch
        return ControlOutput(
            velocity_enu=v, leader_nav_enu=sc[0:3].copy(), human_weight=float(r), human_enu=sc[3:6].copy(),
            leader_command_enu=self._command.copy(), waypoint_index=self._goal,
            waypoints_reached_s=list(reached), mission_complete=self._goal >= len(self._wp),
            edge_i=s.edge_i, edge_j=s.edge_j, distance_m=dist, error_m=err, rho_low_m=rl, rho_up_m=ru,
            bound_ratio=ratio, violations=int(viol), leader_clearance_m=float(clr), saturated=bool(sat),
            relative_limited=bool(lim))


def fast_controller(spec: ControlSpec) -> FormationController:
    """The compiled route for a normalized spec navigating its leader, the reference class otherwise (eq. 10
    as printed, or a formation re-planned to navigate its centroid or an offset goal)."""
    compiled = spec.normalize and spec.nav_point == "leader" and spec.goal_offset is None
    return CompiledFormationController(spec) if compiled else FormationController(spec)
