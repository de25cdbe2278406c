"""Formation spec tools: rigidity (eq. 3-6), realizability of the distances, flip ambiguity.

These run once, on a scenario, before anything flies: dense matrices and a few least-squares
solves are fine here (the control law never calls this module).

Conventions: ``p`` is (n, 3) with vertex 0 the leader; ``edges`` is (l, 2) of vertex indices;
``d_star`` is (l,) desired distances in metres, in the order of ``edges``.

Rank of a generic framework in 3D (the "3n - 6" of eq. 6 only holds for n >= 3): with n <= 4
points every pair can be an independent edge, so the rank of the complete graph is n(n-1)/2
(0, 1, 3, 6 for n = 1..4); for n >= 3 it is 3n - 6 (the two formulas agree at n = 3 and 4).
``min(3n - 6, n(n-1)/2)`` would give 0 for n = 2, where one edge has rank 1, so we use
n(n-1)/2 for n <= 4 and 3n - 6 above.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

#: Realizable when every |residual| is below this (metres).
REALIZABLE_TOL_M = 1e-3


def rigid_rank(n: int) -> int:
    """Rank of R for an infinitesimally rigid framework of n points in 3D (see module docstring)."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    return n * (n - 1) // 2 if n <= 4 else 3 * n - 6


def _as_edges(edges: np.ndarray) -> np.ndarray:
    e = np.asarray(edges, dtype=int).reshape(-1, 2)
    if np.any(e[:, 0] == e[:, 1]):
        raise ValueError("an edge joins a vertex to itself")
    return e


def edge_lengths(p: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(l,) |p_i - p_j| for every edge (eq. 3, the rigidity function Phi_G)."""
    p = np.asarray(p, dtype=float)
    e = _as_edges(edges)
    return np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=-1)


def rigidity_matrix(p: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Dense (l, 3n) rigidity matrix R = dPhi_G/dp (eq. 4-5).

    Row k for edge (i, j) holds the unit vector (p_i - p_j)/|p_i - p_j| in the columns of i and
    its negative in those of j. A zero-length edge gives a zero row (its direction is undefined).
    """
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    e = _as_edges(edges)
    n, l = len(p), len(e)
    diff = p[e[:, 0]] - p[e[:, 1]]
    dist = np.linalg.norm(diff, axis=-1, keepdims=True)
    unit = np.divide(diff, dist, out=np.zeros_like(diff), where=dist > 0)
    r = np.zeros((l, n, 3))
    rows = np.arange(l)
    r[rows, e[:, 0]] = unit
    r[rows, e[:, 1]] = -unit
    return r.reshape(l, 3 * n)


def rigidity_rank(p: np.ndarray, edges: np.ndarray, tol: float = 1e-7) -> tuple[int, float]:
    """(rank of R, smallest singular value among the first rigid_rank(n)).

    The rows of R are unit-norm, so an absolute tolerance on the singular values is meaningful:
    the smallest relevant one is of the order of the distance (in edge lengths) to a degenerate
    (collinear / coplanar) configuration.
    """
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    r = rigidity_matrix(p, edges)
    s = np.linalg.svd(r, compute_uv=False) if r.size else np.zeros(0)
    need = rigid_rank(len(p))
    s_min = float(s[need - 1]) if 0 < need <= len(s) else 0.0
    return int(np.sum(s > tol)), s_min


def is_infinitesimally_rigid(p: np.ndarray, edges: np.ndarray, tol: float = 1e-7) -> tuple[bool, int]:
    """(rank R == rigid_rank(n), rank R): eq. 6, rank 3n - 6 for n >= 3 (see module docstring)."""
    rank, _ = rigidity_rank(p, edges, tol)
    return rank == rigid_rank(len(np.asarray(p).reshape(-1, 3))), rank


def is_minimally_rigid(p: np.ndarray, edges: np.ndarray, tol: float = 1e-7) -> bool:
    """|E| == 3n - 6 and infinitesimally rigid (what Lemma 1 needs for R R^T > 0)."""
    n = len(np.asarray(p).reshape(-1, 3))
    return len(_as_edges(edges)) == rigid_rank(n) and is_infinitesimally_rigid(p, edges, tol)[0]


def _solve_lengths(x0: np.ndarray, edges: np.ndarray, d_star: np.ndarray) -> np.ndarray:
    """Least-squares positions (leader pinned at the origin) from the follower start x0 (3(n-1),)."""
    n = len(x0) // 3 + 1

    def fun(x: np.ndarray) -> np.ndarray:
        p = np.vstack([np.zeros(3), x.reshape(n - 1, 3)])
        return edge_lengths(p, edges) - d_star

    def jac(x: np.ndarray) -> np.ndarray:  # eq. 4-5 without the leader's (pinned) columns
        return rigidity_matrix(np.vstack([np.zeros(3), x.reshape(n - 1, 3)]), edges)[:, 3:]

    sol = least_squares(fun, x0, jac=jac, method="trf", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    return np.vstack([np.zeros(3), sol.x.reshape(n - 1, 3)])


def is_complete(n: int, edges: np.ndarray) -> bool:
    """Every pair of the n vertices is an edge (then every pairwise distance is given: the framework is
    globally rigid, no flip exists, and classical scaling realizes it exactly when it can be realized)."""
    e = _as_edges(edges)
    return n >= 2 and len({(min(i, j), max(i, j)) for i, j in e.tolist()}) == n * (n - 1) // 2


def _classical_scaling(n: int, edges: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Positions (n, 3), vertex 0 at the origin, from every pairwise distance (Torgerson's classical
    multidimensional scaling: the top 3 eigenvectors of the double-centred squared distances)."""
    dm = np.zeros((n, n))
    for (i, j), dk in zip(_as_edges(edges).tolist(), d, strict=True):
        dm[i, j] = dm[j, i] = dk * dk
    c = np.eye(n) - np.full((n, n), 1.0 / n)
    w, v = np.linalg.eigh(-0.5 * c @ dm @ c)
    top = np.argsort(w)[::-1][:3]
    x = np.zeros((n, 3))
    x[:, :len(top)] = v[:, top] * np.sqrt(np.maximum(w[top], 0.0))
    return x - x[0]


def best_realization(n: int, edges: np.ndarray, d_star: np.ndarray, seed: int = 0, starts: int = 12
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3), leader at the origin, that best fit the desired distances; and residuals.

    residual_k = |p_i - p_j| - d*_k for edge k (metres). Several random starts; the one with the
    smallest sum of squares wins. The distances are realizable when max |residual| is below
    ``REALIZABLE_TOL_M``. The result is unique only up to a rotation or reflection about the leader.
    """
    e = _as_edges(edges)
    d = np.asarray(d_star, dtype=float).reshape(-1)
    if len(d) != len(e):
        raise ValueError(f"{len(e)} edges but {len(d)} distances")
    if n < 1 or (len(e) and e.max() >= n):
        raise ValueError(f"edges name vertex {int(e.max())} but n = {n}")
    if n == 1:
        return np.zeros((1, 3)), np.zeros(0)
    if is_complete(n, e):  # exact in one step when realizable (the re-planner checks such graphs often)
        p = _classical_scaling(n, e, d)
        if float(np.max(np.abs(edge_lengths(p, e) - d))) <= REALIZABLE_TOL_M / 100:
            return p, edge_lengths(p, e) - d
    rng = np.random.default_rng(seed)
    scale = float(np.mean(d)) if len(d) else 1.0
    best_p, best_cost = None, np.inf
    for _ in range(starts):
        p = _solve_lengths(rng.normal(scale=scale, size=3 * (n - 1)), e, d)
        cost = float(np.sum((edge_lengths(p, e) - d) ** 2))
        if cost < best_cost - 1e-15:
            best_p, best_cost = p, cost
    assert best_p is not None
    return best_p, edge_lengths(best_p, e) - d


def _pairwise(p: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def congruent(p: np.ndarray, q: np.ndarray, tol: float = 1e-4) -> bool:
    """Same shape up to a rigid motion or reflection: every pairwise distance equal within tol (m)."""
    return bool(np.max(np.abs(_pairwise(np.asarray(p, float)) - _pairwise(np.asarray(q, float)))) <= tol)


def _align(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """q moved onto p by the best rotation or reflection about the leader (Kabsch, leader fixed)."""
    a = q - q[0]
    b = p - p[0]
    u, _, vt = np.linalg.svd(a.T @ b)
    return a @ (u @ vt) + p[0]


@dataclass(frozen=True)
class Ambiguity:
    """Another realization with every edge length of ``p`` but a different shape (not congruent)."""

    vertex: int  # the vertex that moves (the reflected one, or the one that moves most)
    moved_m: float  # how far that vertex moves
    plane_distance_m: float  # distance of the vertex from its neighbours' plane (reflections; else nan)
    neighbours: tuple[int, ...]  # the plane's vertices (reflections; else empty)
    max_leader_distance_m: float  # farthest vehicle from the leader in the alternative
    leader_shift_m: float  # max change of a leader-to-vehicle distance (0: leader's view unchanged)
    edge_error_m: float  # max | |q_i - q_j| - |p_i - p_j| | over the edges (~0)
    positions: np.ndarray = field(compare=False, repr=False)  # (n, 3) the alternative


def _ambiguity(p: np.ndarray, q: np.ndarray, edges: np.ndarray, vertex: int, plane: float,
               neighbours: tuple[int, ...]) -> Ambiguity:
    lead_p = np.linalg.norm(p - p[0], axis=-1)
    lead_q = np.linalg.norm(q - q[0], axis=-1)
    return Ambiguity(vertex=vertex, moved_m=float(np.linalg.norm(q[vertex] - p[vertex])),
                     plane_distance_m=plane, neighbours=neighbours,
                     max_leader_distance_m=float(lead_q.max()),
                     leader_shift_m=float(np.max(np.abs(lead_q - lead_p))),
                     edge_error_m=float(np.max(np.abs(edge_lengths(q, edges) - edge_lengths(p, edges)))),
                     positions=q)


def flip_ambiguities(p: np.ndarray, edges: np.ndarray, tol: float = 1e-4, seed: int = 0,
                     starts: int = 24) -> list[Ambiguity]:
    """Non-congruent realizations with the same edge lengths as p (the graph is not globally rigid).

    1. Every vertex with exactly 3 neighbours reflected through their plane: the three edge
       lengths are kept exactly; the result is an ambiguity unless it is congruent to p (for
       instance a tetrahedron's mirror image). This is the flip of ERRATA (leader through face
       1-3-4 of the paper's 9-edge graph).
    2. Least squares on the edge lengths of p from random and perturbed starts; converged
       solutions (max edge error < tol) that are not congruent to p or to one already found.

    Alternatives are compared up to rigid motion and reflection (all pairwise distances); the
    leader's flip is listed first when two flips are mirror images of one another.
    """
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    e = _as_edges(edges)
    n = len(p)
    if is_complete(n, e):  # every pairwise distance is fixed: any realization is congruent to p
        return []
    lengths = edge_lengths(p, e)
    scale = float(np.mean(lengths)) if len(lengths) else 1.0
    found: list[Ambiguity] = []

    def known(q: np.ndarray) -> bool:
        return congruent(q, p, tol) or any(congruent(q, a.positions, tol) for a in found)

    for v in range(n):  # vertex 0 first: the leader's flip is the one that matters
        nb = sorted({int(j) for i, j in e if i == v} | {int(i) for i, j in e if j == v})
        if len(nb) != 3:
            continue
        a, b, c = p[nb]
        normal = np.cross(b - a, c - a)
        norm = float(np.linalg.norm(normal))
        if norm < 1e-9 * scale**2:
            continue  # collinear neighbours: the vertex can rotate freely (flexible, not a flip)
        normal /= norm
        h = float(np.dot(p[v] - a, normal))
        q = p.copy()
        q[v] = p[v] - 2.0 * h * normal
        if abs(h) > tol and not known(q):
            found.append(_ambiguity(p, q, e, v, abs(h), tuple(nb)))

    if n >= 3:
        rng = np.random.default_rng(seed)
        base = (p - p[0])[1:].reshape(-1)
        for s in range(starts):
            # half random, half the known shape perturbed (finds nearby mirror branches)
            sigma = scale if s % 2 == 0 else 0.5 * scale
            x0 = rng.normal(scale=sigma, size=base.shape) + (base if s % 2 else 0.0)
            q = _solve_lengths(x0, e, lengths)
            if np.max(np.abs(edge_lengths(q, e) - lengths)) >= tol:
                continue
            q = _align(q + p[0], p)
            if known(q):
                continue
            v = int(np.argmax(np.linalg.norm(q - p, axis=-1)))
            found.append(_ambiguity(p, q, e, v, float("nan"), ()))
    return found


def triangle_violations(edges: np.ndarray, d_star: np.ndarray, tol: float = 1e-9
                        ) -> list[tuple[tuple[int, int, int], float]]:
    """Triangles of the graph whose desired distances break the triangle inequality.

    Returns ((i, j, k), deficit_m) with deficit = longest side - sum of the other two (> 0). Such
    distances cannot be realized in any dimension (ERRATA: d10 + d30 = 2.45 < d13 = 3).
    """
    e = _as_edges(edges)
    d = {}
    for (i, j), dist in zip(e.tolist(), np.asarray(d_star, float).tolist(), strict=True):
        d[(min(i, j), max(i, j))] = dist
    verts = sorted({v for pair in d for v in pair})
    out = []
    for ai, i in enumerate(verts):
        for aj, j in enumerate(verts[ai + 1:], ai + 1):
            if (i, j) not in d:
                continue
            for k in verts[aj + 1:]:
                if (i, k) in d and (j, k) in d:
                    sides = sorted([d[(i, j)], d[(i, k)], d[(j, k)]])
                    deficit = sides[2] - sides[0] - sides[1]
                    if deficit > tol:
                        out.append(((i, j, k), float(deficit)))
    return out
