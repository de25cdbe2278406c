"""Fly on after a vehicle is lost: re-plan the formation over the rest (issue 15), as pure math.

:func:`replan` takes the :class:`control.checks.CheckSpec` of the formation being flown, the lost
vertices and the current positions, and returns a :class:`Replan`: the remaining vertices (their
original indices, new leader first), the new leader, the new graph and its ``CheckSpec``, and the
findings of :func:`control.checks.check_all` on it. Either the formation flies on (``"kept"``: the
surviving edges are still rigid; ``"resolved"``: a new minimally rigid graph over the rest) or the
answer is ``"land"``, with reasons. A graph that fails any check is never offered as flyable.

:func:`restart_check` then says whether restarting the prescribed-performance bounds (eq. 16-17)
at a new t = 0 contains every current edge error of the new graph with a margin.

Everything is computed on the *desired* realization (:func:`control.checks.desired_realization`:
the configured offsets when they realize d*, else the best least-squares realization), re-centred on
the new leader, so the new distances d* are those of one realization by construction (no new shape).

Not here: the clock. The caller decides when the re-planned formation starts; see
:func:`restart_check`.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field, replace
from itertools import combinations
from typing import Literal

import numpy as np

from control.checks import CheckSpec, Finding, check_all, desired_realization, rho_up0
from control.rigidity import REALIZABLE_TOL_M, edge_lengths, rigid_rank, rigidity_rank

#: A re-solved vertex is joined to neighbours whose unit vectors towards it have a smallest singular
#: value of at least this (about sin 3 degrees): rejects collinear / coplanar, and near-degenerate,
#: choices whose rigidity matrix would be nearly singular (Lemma 1 barely holding).
NEAR_DEGENERATE = 0.05
#: At most this many nearest admissible placed vertices are tried as neighbours of a new vertex
#: (plus the leader): keeps the Henneberg search O(m * C(8, 3)) per step for large teams.
NEIGHBOUR_CANDIDATES = 8
#: Distances within this of each other are a tie in the leader rule (metres).
TIE_M = 1e-9

Outcome = Literal["kept", "resolved", "land"]


@dataclass(frozen=True)
class InducedRigidity:
    """Rigidity (eq. 6) of the surviving edges on the desired realization of the remaining vertices."""

    edges: int  # surviving edges
    rank: int  # rank of R (eq. 4-5)
    required_rank: int  # rigid_rank(m): 3m - 6 for m >= 3, m(m-1)/2 below
    sigma_min: float  # smallest of the first required_rank singular values (0 when rank-deficient)

    @property
    def rank_deficit(self) -> int:
        """How many independent first-order motions besides rigid ones (0: infinitesimally rigid)."""
        return self.required_rank - self.rank

    @property
    def rigid(self) -> bool:
        return self.rank_deficit == 0

    @property
    def minimal(self) -> bool:
        """Minimally rigid (Lemma 1): rigid with exactly rigid_rank(m) edges."""
        return self.rigid and self.edges == self.required_rank


@dataclass(frozen=True)
class HennebergStep:
    """One vertex addition of the re-solved graph (new numbering; vertex 0 is the new leader)."""

    vertex: int
    neighbours: tuple[int, ...]
    sigma: float  # smallest singular value of the unit vectors neighbour -> vertex (1 for one edge)


@dataclass(frozen=True)
class Replan:
    """What to fly after a loss. ``vertices[k]`` is the original index of new vertex k (leader first)."""

    outcome: Outcome  # "kept" / "resolved": fly on with ``spec``; "land": no formation, see ``reasons``
    lost: tuple[int, ...]  # original indices, sorted
    remaining: tuple[int, ...]  # original indices, sorted
    vertices: tuple[int, ...]  # original indices in the new numbering: the new leader first, then ascending
    leader: int | None  # original index of the new leader (None when nothing remains)
    leader_rule: str  # how it was chosen, with the numbers
    graph: Literal["kept", "resolved"] | None  # how the new graph was obtained (None: no graph)
    induced: InducedRigidity | None  # the surviving edges' rigidity (None with fewer than 2 remaining)
    spec: CheckSpec | None  # the new formation (None when no graph could be built)
    findings: tuple[Finding, ...]  # check_all(spec); empty without a spec
    reasons: tuple[str, ...]  # why "land" (empty otherwise)
    max_offset_m: float  # farthest remaining vehicle from the new leader in the desired realization
    farthest: int | None  # its original index
    steps: tuple[HennebergStep, ...] = field(default=())  # the re-solved graph's construction
    kept_failed: tuple[str, ...] = field(default=())  # checks the rigid surviving edges failed (then re-solved)

    @property
    def ok(self) -> bool:
        """True when the formation may fly on: a graph was built and every finding passes (warn is ok)."""
        return self.outcome != "land"

    @property
    def failed(self) -> tuple[Finding, ...]:
        """The findings that fail (every one must pass before anyone moves)."""
        return tuple(f for f in self.findings if not f.ok)

    def take(self, rows: np.ndarray) -> np.ndarray:
        """Rows of an (n, ...) array of the old formation in the new numbering, e.g. current positions."""
        return np.asarray(rows)[list(self.vertices)]


def _leader(lost: set[int], remaining: list[int], positions: np.ndarray, leader: int,
            successors: Sequence[int], desired: np.ndarray) -> tuple[int, str]:
    if leader not in lost:
        return leader, f"leader {leader} not lost: unchanged"
    for s in successors:
        if s in lost:
            continue
        return s, f"leader {leader} lost: first remaining successor {s} (successors {list(successors)})"
    last = positions[leader]
    if np.all(np.isfinite(last)):
        d = np.linalg.norm(positions[remaining] - last, axis=1)
        where = f"the lost leader's last known position {np.round(last, 3).tolist()}"
    else:
        centroid = desired[remaining].mean(axis=0)  # desired positions relative to the old leader
        d = np.linalg.norm(desired[remaining] - centroid, axis=1)
        where = "the centroid of the remaining vehicles' desired offsets (the lost leader's position is unknown)"
    k = int(np.flatnonzero(d <= d.min() + TIE_M)[0])  # ties: lowest original index (remaining is sorted)
    why = "" if not successors else f"no successor of {list(successors)} remains; "
    return remaining[k], (f"leader {leader} lost: {why}follower {remaining[k]} is closest to {where}, "
                          f"{d[k]:.3f} m")


def _henneberg(p: np.ndarray, lo: float, hi: float) -> tuple[list[tuple[int, int]], list[HennebergStep], str]:
    """A minimally rigid graph on p (m, 3) by Henneberg type-1 vertex additions from vertex 0 (the leader).

    Each new vertex joins min(3, placed) placed vertices (1 edge, then a triangle, then 3 per vertex:
    |E| = 3m - 6 for m >= 3) at admissible distances lo < d < hi, with the unit vectors neighbour ->
    vertex linearly independent (smallest singular value >= NEAR_DEGENERATE): then the addition keeps
    the framework infinitesimally rigid. Greedy, deterministic: of all (vertex, neighbours) choices,
    those that include the leader first (every flip then keeps the leader's distances), then the
    largest singular value, then the shortest edges. Returns (edges, steps, "" or why it is stuck).
    """
    m = len(p)
    dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    admissible = (dist > lo) & (dist < hi)
    placed = [0]
    edges: list[tuple[int, int]] = []
    steps: list[HennebergStep] = []
    unplaced = list(range(1, m))
    while unplaced:
        need = min(3, len(placed))
        best: tuple[tuple[bool, float, float], int, tuple[int, ...]] | None = None
        stuck: list[str] = []
        for v in unplaced:
            near = sorted((a for a in placed if admissible[v, a]), key=lambda a: (dist[v, a], a))
            cand = near[:NEIGHBOUR_CANDIDATES]
            if 0 in near and 0 not in cand:
                cand = [0, *cand[:-1]]
            top = 0.0
            for combo in combinations(cand, need):
                nb = list(combo)
                u = (p[v] - p[nb]) / dist[v, nb][:, None]
                sigma = float(np.linalg.svd(u, compute_uv=False)[-1])
                top = max(top, sigma)
                key = (0 in combo, sigma, -float(dist[v, nb].sum()))
                if sigma >= NEAR_DEGENERATE and (best is None or key > best[0]):
                    best = (key, v, combo)
            if len(near) < need:
                stuck.append(f"vertex {v}: {len(near)} placed vertices at an admissible distance, needs {need}")
            else:
                stuck.append(f"vertex {v}: best choice of {need} neighbours has sigma = {top:.3g} < "
                             f"{NEAR_DEGENERATE:g} (collinear / coplanar)")
        if best is None:
            return edges, steps, "; ".join(stuck)
        _, v, combo = best
        edges.extend((v, c) for c in combo)
        steps.append(HennebergStep(v, tuple(combo), best[0][1]))
        placed.append(v)
        unplaced.remove(v)
    return edges, steps, ""


def replan(spec: CheckSpec, lost: Collection[int], positions_enu: np.ndarray, leader: int,
           successors: Sequence[int] = ()) -> Replan:
    """Re-plan the formation of ``spec`` over the vehicles that remain after ``lost``.

    ``lost``, ``leader`` and ``successors`` are indices of the current formation (0..n-1);
    ``positions_enu`` (n, 3) the current positions (rows of lost vehicles may be NaN, the others
    must be finite). Bad input raises ValueError.

    The new leader:

    - the current leader, if it is not lost;
    - else the first of ``successors`` that is not lost;
    - else the remaining follower closest to the lost leader's last known position
      ``positions_enu[leader]``; if that row is not finite, the remaining follower whose desired
      position is closest to the centroid of the remaining vehicles' desired positions (the most
      central one: the smallest enclosing sphere about it). Ties (within 1e-9 m): lowest index.

    The new numbering puts the new leader first (vertex 0: what :mod:`control.checks` and the
    default ``ControlSpec.leader = 0`` of :mod:`control.law` expect), then the other remaining
    vertices in ascending original order (``Replan.vertices`` maps back). Offsets become the desired
    realization restricted to them, re-centred on the new leader.

    The new graph:

    - ``"kept"``: the surviving edges (both ends remaining) with their configured d*, when they are
      infinitesimally rigid (eq. 6) on the desired realization of the remaining vertices and pass every
      check. The desired realization realizes every configured d* (else "land"), so the kept d* are
      those of one realization. A minimally rigid graph leaves a minimally rigid one; a graph with
      redundant edges (like the complete graph that removes the flip, ERRATA) keeps its redundancy
      rather than being thinned into a graph that may flip.
    - ``"resolved"``: otherwise (not rigid, or rigid but failing a check such as a flip that moves
      the leader: ``kept_failed`` names those checks), a new minimally rigid graph (3m - 6 edges; 1
      edge for 2 vehicles, a triangle for 3) by Henneberg type-1 additions from the new leader
      (:func:`_henneberg`), with d* the desired realization's distances and only admissible edges,
      d_low + rho_inf < d* < d_up - rho_inf (eq. 16-17 decrease and stay outside d_low, ERRATA).
      The new leader is joined to every vehicle whenever that is admissible and non-degenerate, so
      no flip can change a leader-to-vehicle distance.

    ``"land"`` (``ok`` False, ``reasons`` say why): fewer than 2 vehicles remain; the current desired
    distances are not realizable; the re-solve is stuck (no admissible, non-degenerate neighbours);
    a remaining vehicle's desired offset from the new leader is not inside r_c (the enclosing sphere
    of eq. 8 that obstacle avoidance relies on; the reason also names the most central vehicle and
    whether it would fit as leader: the rule above is not overridden, a caller may pass it as a
    successor); or any finding of ``check_all`` on the new spec fails. Workspace, navigation and
    safety fields of the spec are unchanged (``dataclasses.replace``).

    The findings judge the desired realization (``initial_bounds`` on the new offsets is trivially
    met): whether the vehicles, where they are now, may restart the bounds is :func:`restart_check`.
    Cost: one or two ``check_all`` calls (about 0.5 s each for 4-9 vehicles).
    """
    n = int(spec.n)
    p_now = np.asarray(positions_enu, dtype=float)
    if p_now.shape != (n, 3):
        raise ValueError(f"positions_enu must have shape ({n}, 3), got {p_now.shape}")
    lost_set = {int(v) for v in lost}
    for name, idx in [("lost", sorted(lost_set)), ("successors", [int(s) for s in successors]),
                      ("leader", [int(leader)])]:
        bad = [v for v in idx if not 0 <= v < n]
        if bad:
            raise ValueError(f"{name} names vertices {bad} outside 0..{n - 1}")
    remaining = [v for v in range(n) if v not in lost_set]
    unknown = [v for v in remaining if not np.all(np.isfinite(p_now[v]))]
    if unknown:
        raise ValueError(f"remaining vehicles {unknown} have no finite position (declare them lost)")

    # filled in as the re-plan goes; result() builds the answer from what is known when it stops
    vertices: list[int] = list(remaining)
    new_leader: int | None = remaining[0] if len(remaining) == 1 else None
    rule = ""
    graph: Literal["kept", "resolved"] | None = None
    induced: InducedRigidity | None = None
    max_offset, farthest = 0.0, None
    steps: list[HennebergStep] = []
    kept_failed: tuple[str, ...] = ()

    def result(outcome: Outcome, reasons: list[str], new_spec: CheckSpec | None = None,
               findings: tuple[Finding, ...] = ()) -> Replan:
        return Replan(outcome=outcome, lost=tuple(sorted(lost_set)), remaining=tuple(remaining),
                      vertices=tuple(vertices), leader=new_leader, leader_rule=rule, graph=graph,
                      induced=induced, spec=new_spec, findings=findings, reasons=tuple(reasons),
                      max_offset_m=max_offset, farthest=farthest, steps=tuple(steps), kept_failed=kept_failed)

    if len(remaining) < 2:
        return result("land", [f"{len(remaining)} vehicle(s) left: no formation to fly"])

    desired, res, where = desired_realization(spec)
    worst = float(np.max(np.abs(res))) if len(res) else 0.0
    new_leader, rule = _leader(lost_set, remaining, p_now, int(leader), successors, desired)
    vertices = [new_leader] + [v for v in remaining if v != new_leader]
    m = len(vertices)
    if worst > REALIZABLE_TOL_M:
        return result("land", [f"the current desired distances are not realizable (max |residual| {worst:.3f} m > "
                               f"{REALIZABLE_TOL_M:g} m at the {where}): no desired realization to re-plan on"])
    q = desired[vertices] - desired[new_leader]  # re-centred on the new leader
    reach = np.linalg.norm(q, axis=1)
    far = int(np.argmax(reach))
    max_offset, farthest = float(reach[far]), vertices[far]

    new_of = {v: k for k, v in enumerate(vertices)}
    keep = [k for k, (i, j) in enumerate(np.asarray(spec.edges, dtype=int).tolist())
            if i in new_of and j in new_of]
    induced_edges = np.array([[new_of[int(spec.edges[k, 0])], new_of[int(spec.edges[k, 1])]] for k in keep],
                             dtype=int).reshape(-1, 2)
    rank, s_min = rigidity_rank(q, induced_edges)
    induced = InducedRigidity(edges=len(keep), rank=rank, required_rank=rigid_rank(m), sigma_min=s_min)

    reasons: list[str] = []
    if reach[far] >= spec.r_c:
        worst_reach = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=-1).max(axis=1)
        c = int(np.argmin(worst_reach))
        hint = (f"; vehicle {vertices[c]} as leader would hold every vehicle within {worst_reach[c]:.3f} m"
                + ("" if worst_reach[c] < spec.r_c else " (not inside r_c either)"))
        reasons.append(f"vehicle {vertices[far]}'s desired offset from the new leader {new_leader} is "
                       f"{reach[far]:.3f} m >= r_c = {spec.r_c:g} m (formation.enclosing_radius_m){hint}")

    lo, hi = spec.d_low + spec.rho_inf, spec.d_up - spec.rho_inf
    if induced.rigid:
        graph = "kept"
        kept_spec = replace(spec, n=m, edges=induced_edges, d_star=np.asarray(spec.d_star, dtype=float)[keep],
                            offsets=q)
        kept_findings = tuple(check_all(kept_spec))
        failing = [f"FAIL {f.name}: {f.detail}" for f in kept_findings if not f.ok]
        if reasons or not failing:  # flyable, or the enclosure fails (no other graph changes that)
            return result("land" if reasons or failing else "kept", reasons + failing, kept_spec, kept_findings)
        # rigid but failing a check (a flip that moves the leader, say): a re-solved graph may pass
        kept_failed = tuple(f.name for f in kept_findings if not f.ok)
        graph = "resolved"
        new_edges, steps, stuck = _henneberg(q, lo, hi)
        if stuck:
            graph = "kept"
            return result("land", failing + [f"re-solving instead is stuck: {stuck}"], kept_spec, kept_findings)
    else:
        graph = "resolved"
        new_edges, steps, stuck = _henneberg(q, lo, hi)
        if stuck:
            return result("land", [f"the surviving {induced.edges} edge(s) are not rigid (rank {induced.rank} of "
                                   f"{induced.required_rank}) and no minimally rigid graph can be built over the "
                                   f"{m} remaining vehicles with edges in ({lo:.3f}, {hi:.3f}) m "
                                   f"(d_low + rho_inf, d_up - rho_inf): {stuck}", *reasons])
    edges = np.array(new_edges, dtype=int).reshape(-1, 2)
    new_spec = replace(spec, n=m, edges=edges, d_star=edge_lengths(q, edges), offsets=q)  # desired distances
    findings = tuple(check_all(new_spec))
    reasons += [f"FAIL {f.name}: {f.detail}" for f in findings if not f.ok]
    if reasons and kept_failed:
        reasons.insert(0, f"the surviving edges are rigid but fail {', '.join(kept_failed)}; the re-solved graph "
                          f"fails too")
    return result("land" if reasons else "resolved", reasons, new_spec, findings)


_SIDE = {"low": "lower-bound (e + rho_low(0))", "up": "upper-bound (rho_up(0) - e)"}


@dataclass(frozen=True)
class RestartCheck:
    """Eq. 15 at a restarted t = 0 for the current edge errors of the new graph (new numbering)."""

    ok: bool  # every edge inside its t = 0 bounds by at least margin_m on both sides
    margin_m: float  # the margin asked for
    worst_edge: int  # index into spec.edges of the edge with the smallest margin
    worst_pair: tuple[int, int]  # its (i, j)
    worst_side: Literal["low", "up"]  # which bound it is closest to
    worst_margin_m: float  # e + rho_low(0) or rho_up(0) - e, whichever is smaller, on that edge
    error_m: np.ndarray  # (l,) e = |p_i - p_j| - d* (eq. 14)
    margin_low_m: np.ndarray  # (l,) e + rho_low(0)
    margin_up_m: np.ndarray  # (l,) rho_up(0) - e
    detail: str


def restart_check(spec: CheckSpec, positions_enu: np.ndarray, margin_m: float) -> RestartCheck:
    """May the prescribed-performance bounds restart at t = 0 with the vehicles where they are now?

    ``positions_enu`` (spec.n, 3) in the spec's numbering (``Replan.take`` maps the old rows). With
    e = |p_i - p_j| - d* (eq. 14), rho_low(0) = d* - d_low (eq. 16) and rho_up(0) from
    :func:`control.checks.rho_up0` with ``spec.upper_bound`` (d_up - d*, eq. 17 corrected; as
    printed it is negative and nothing fits), every edge needs e + rho_low(0) >= margin_m and
    rho_up(0) - e >= margin_m. Returns the worst edge and its margin.

    The bounds here are the spec's own. The controller flies them tightened by the distance
    uncertainty u = 3 sqrt(2) sigma (``control.ppc.Bounds.tightened``): to check against those, add u
    to ``margin_m`` (both sides shrink by u).

    The clock is the caller's: restarting means a new ``control.law.FormationController`` on the new
    graph, engaged (``engage(t)``) at the time the re-planned formation takes over, so rho(t) of
    eq. 16-17 counts from then. ``engage`` also resets the waypoint index and the rate-limited leader
    command; a mid-mission restart must carry those over itself.
    """
    p = np.asarray(positions_enu, dtype=float)
    if p.shape != (spec.n, 3) or not np.all(np.isfinite(p)):
        raise ValueError(f"positions_enu must be finite with shape ({spec.n}, 3), got {p.shape}")
    if not math.isfinite(margin_m) or margin_m < 0:
        raise ValueError(f"margin_m must be finite and >= 0, got {margin_m!r}")
    edges = np.asarray(spec.edges, dtype=int).reshape(-1, 2)
    if len(edges) == 0:
        raise ValueError("the spec has no edges: nothing to restart")
    d_star = np.asarray(spec.d_star, dtype=float)
    e = edge_lengths(p, edges) - d_star  # eq. 14
    lo = e + (d_star - spec.d_low)  # rho_low(0) > -e, eq. 16 at t = 0
    up = rho_up0(d_star, spec.d_low, spec.d_up, spec.rho_inf, spec.upper_bound) - e  # e < rho_up(0), eq. 17
    both = np.minimum(lo, up)
    k = int(np.argmin(both))
    side: Literal["low", "up"] = "low" if lo[k] <= up[k] else "up"
    ok = bool(np.all(both >= margin_m))
    i, j = int(edges[k, 0]), int(edges[k, 1])
    dist = float(e[k] + d_star[k])
    detail = (f"{'every edge inside' if ok else 'not every edge inside'} the t = 0 bounds by {margin_m:g} m "
              f"(eq. 15-17, {spec.upper_bound} eq. 17); worst edge ({i},{j}): distance {dist:.3f} m, "
              f"e = {e[k]:+.3f} m, {_SIDE[side]} margin {both[k]:.3f} m")
    return RestartCheck(ok=ok, margin_m=float(margin_m), worst_edge=k, worst_pair=(i, j), worst_side=side,
                        worst_margin_m=float(both[k]), error_m=e, margin_low_m=lo, margin_up_m=up, detail=detail)

