"""Rigid formation graphs of any size, for large teams and benchmarks.

A Henneberg (vertex-addition) construction: start from a tetrahedron and add every new vertex with
edges to three earlier vertices that are not collinear. Each step adds one vertex and three edges,
so |E| = 3n - 6 and the framework is minimally rigid for generic positions (Laman-type argument
in 3D for type-I additions).
"""

from __future__ import annotations

import numpy as np


def henneberg_formation(n: int, spacing_m: float = 3.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) on a jittered cubic lattice and edges (3n - 6, 2): each new vertex joins its 3 nearest
    earlier vertices (non-collinear). Vertex 0 is the leader, near the lattice centre."""
    if n < 4:
        raise ValueError(f"a rigid 3D formation needs at least 4 vehicles, got {n}")
    rng = np.random.default_rng(seed)
    side = int(np.ceil(n ** (1 / 3)))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), axis=-1).reshape(-1, 3).astype(float)
    # grow outwards from the centre so that every new vertex has close earlier neighbours
    centre = grid.mean(axis=0)
    grid = grid[np.argsort(np.linalg.norm(grid - centre, axis=1), kind="stable")][:n]
    p = (grid + rng.uniform(-0.2, 0.2, grid.shape)) * spacing_m
    edges = [(1, 0), (2, 0), (3, 0), (2, 1), (3, 1), (3, 2)]
    for v in range(4, n):
        d = np.linalg.norm(p[:v] - p[v], axis=1)
        order = np.argsort(d)
        chosen = [int(order[0]), int(order[1])]
        for c in order[2:]:
            a, b = p[chosen[0]], p[chosen[1]]
            if np.linalg.norm(np.cross(b - a, p[c] - a)) > 1e-3 * spacing_m**2:
                chosen.append(int(c))
                break
        edges.extend((v, c) for c in chosen)
    return p, np.array(edges, dtype=np.intp)
