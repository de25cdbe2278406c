"""Fly on after a vehicle is lost: re-plan the formation over the rest (issue 15), as pure math.

:func:`replan` takes the :class:`control.checks.CheckSpec` of the formation being flown, the lost
vertices and the current positions, and returns a :class:`Replan`: the remaining vertices (their
original indices, new leader first), the new leader, the new graph and its ``CheckSpec``, and the
findings of :func:`control.checks.check_all` on it. Either the formation flies on (``"kept"``: the
surviving edges are still rigid; ``"resolved"``: a new minimally rigid graph over the rest;
``"reshaped"``: the desired shape of the rest could not fly, so their desired offsets were re-solved,
see :class:`Reshape`) or the answer is ``"land"``, with reasons. A graph that fails any check is
never offered as flyable.

:func:`restart_check` then says whether restarting the prescribed-performance bounds (eq. 16-17)
at a new t = 0 contains every current edge error of the new graph with a margin.

Everything is first computed on the *desired* realization (:func:`control.checks.desired_realization`:
the configured offsets when they realize d*, else the best least-squares realization), re-centred on
the new leader, so the new distances d* are those of one realization by construction. Only when that
shape fails checks that depend on the shape alone (the r_c enclosure, the distance limits of eq.
16-17, the blind-flight spacing; :data:`SHAPE_CHECKS`) is a new shape solved for: the largest uniform
scale about the new leader that fits, else the least-displacement offsets (scipy SLSQP).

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
from scipy.optimize import minimize

from control.checks import CheckSpec, Finding, check_all, desired_realization, physical_findings, rho_up0
from control.ppc import distance_uncertainty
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

#: Default admissibility margin of a re-solved shape (metres): every desired pair distance inside
#: (d_low + rho_inf, d_up - rho_inf) and above the blind-flight spacing by at least this.
LIMIT_MARGIN_M = 0.05
#: A re-solved shape may break its limits by at most this (metres; the margins above absorb it).
RESHAPE_TOL_M = 1e-6
#: The checks whose outcome depends on the desired shape alone and that the reshape constraints
#: encode (reach <= r_c - margin; every pair distance in [L, H], see :class:`Reshape`). Only when every
#: failing check is one of these is a new shape tried: the others either fail whatever the shape
#: (contact distance, detection, the workspace with r_c, navigation) or are the graph's to answer
#: (rigidity, flips; except a flip that keeps every leader distance and fails only by a vehicle beyond
#: r_c, which the shape answers: :func:`_flip_only_beyond_r_c`). position_uncertainty is here for its
#: eq. 16-17 part, which on the flown bounds (d_low + u, d_up - u, rho_inf - u) is the same inequality
#: as on the scenario's.
SHAPE_CHECKS = frozenset({"leader_enclosure", "distance_limits", "eq16_lower_bound", "eq17_upper_bound",
                          "position_uncertainty", "blind_flight_gcs_lost", "blind_flight_vehicle_lost"})

Outcome = Literal["kept", "resolved", "reshaped", "land"]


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
class Reshape:
    """How the desired offsets of the remaining vehicles were re-solved (new numbering, new leader at 0).

    The limits (metres), met by every re-solved shape:

    - every follower within ``reach_limit_m`` R = r_c - enclosure margin of the new leader (default
      margin rho_inf + vehicles.radius_m: the scenario's own rule for r_c, the sphere holds a vehicle's
      body even at the steady-state bound rho_inf of its leader edge);
    - every pair distance, the leader's included, in ``distance_limits_m`` [L, H] with
      L = max(d_low + rho_inf, rho_inf + d_c + u + D) + margin and H = d_up - rho_inf - margin: eq. 16
      decreases and its steady state stays outside d_low, the corrected eq. 17 decreases, and the
      blind-flight spacing S = d* - rho_inf - d_c - u covers the larger drift D of
      ``blind_flight_gcs_lost`` / ``blind_flight_vehicle_lost`` (d_c = 2 radius, u = 3 sqrt(2) sigma).
      Every pair, not only the edges: any pair may then become an edge of the re-solved graph.

    ``"scale"``: offsets s q about the new leader (every distance times s), s the admissible scale
    closest to 1 (the largest s < 1 when shrinking). ``"optimise"``: no single s meets the limits
    (``scale_range`` empty), so the follower offsets minimising sum |x_k - q_k|^2 subject to them (SLSQP
    from the old offsets; a local optimum).
    """

    method: Literal["scale", "optimise"]
    trigger: tuple[str, ...]  # why the desired shape could not fly (failing checks; "re-solve stuck")
    reach_limit_m: float  # R
    distance_limits_m: tuple[float, float]  # (L, H)
    scale_range: tuple[float, float]  # uniform scales meeting the limits; empty (lo > hi) for "optimise"
    scale: float | None  # the uniform scale used (None for "optimise")
    offsets_before: np.ndarray  # (m, 3) the desired offsets re-centred on the new leader
    offsets: np.ndarray  # (m, 3) the re-solved desired offsets (row 0 the new leader, zeros)
    offset_change_m: np.ndarray  # (m,) |new - old| per vertex
    max_offset_change_m: float
    moved_most: int  # original index of the vehicle whose desired offset changed most
    max_offset_m: float  # farthest follower from the new leader on the new shape
    detail: str


@dataclass(frozen=True)
class Replan:
    """What to fly after a loss. ``vertices[k]`` is the original index of new vertex k (leader first)."""

    outcome: Outcome  # "kept" / "resolved" / "reshaped": fly on with ``spec``; "land": see ``reasons``
    lost: tuple[int, ...]  # original indices, sorted
    remaining: tuple[int, ...]  # original indices, sorted
    vertices: tuple[int, ...]  # original indices in the new numbering: the new leader first, then ascending
    leader: int | None  # original index of the new leader (None when nothing remains)
    leader_rule: str  # how it was chosen, with the numbers
    graph: Literal["kept", "resolved"] | None  # how the new graph was obtained (None: no graph)
    induced: InducedRigidity | None  # the surviving edges' rigidity on the shape flown (None: < 2 remaining)
    spec: CheckSpec | None  # the new formation (None when no graph could be built)
    findings: tuple[Finding, ...]  # check_all(spec); empty without a spec
    reasons: tuple[str, ...]  # why "land" (empty otherwise)
    max_offset_m: float  # farthest remaining vehicle from the new leader in the desired realization (before reshaping)
    farthest: int | None  # its original index
    steps: tuple[HennebergStep, ...] = field(default=())  # the re-solved graph's construction
    kept_failed: tuple[str, ...] = field(default=())  # checks the rigid surviving edges failed (then re-solved)
    reshape: Reshape | None = None  # the re-solved shape ("reshaped", or "land" when it still failed a check)
    leader_alternative: int | None = None  # holds every other within r_c when the rule's leader does not
    leader_note: str = ""  # about that alternative (the rule is not overridden); "" when there is nothing to say
    # where the navigation function is evaluated: at the new leader, or ("centroid") at the centroid of the
    # remaining vehicles, a virtual leader in the hole the lost leader left (:func:`_centroid_attempt`)
    nav_point: Literal["leader", "centroid"] = "leader"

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
            successors: Sequence[int], desired: np.ndarray, names: Sequence[int] | None = None) -> tuple[int, str]:
    """(new leader, the rule's text); the text names vertex i as ``names[i]`` (the caller's vehicle indices)."""
    def nm(i: int) -> int:
        return int(names[i]) if names is not None else int(i)

    if leader not in lost:
        return leader, f"leader {nm(leader)} not lost: unchanged"
    for s in successors:
        if s in lost:
            continue
        return s, (f"leader {nm(leader)} lost: first remaining successor {nm(s)} "
                   f"(successors {[nm(x) for x in successors]})")
    last = positions[leader]
    if np.all(np.isfinite(last)):
        d = np.linalg.norm(positions[remaining] - last, axis=1)
        where = f"the lost leader's last known position {np.round(last, 3).tolist()}"
    else:
        centroid = desired[remaining].mean(axis=0)  # desired positions relative to the old leader
        d = np.linalg.norm(desired[remaining] - centroid, axis=1)
        where = "the centroid of the remaining vehicles' desired offsets (the lost leader's position is unknown)"
    k = int(np.flatnonzero(d <= d.min() + TIE_M)[0])  # ties: lowest original index (remaining is sorted)
    why = "" if not successors else f"no successor of {[nm(x) for x in successors]} remains; "
    return remaining[k], (f"leader {nm(leader)} lost: {why}follower {nm(remaining[k])} is closest to {where}, "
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


@dataclass
class _Attempt:
    """One graph choice on one shape q (new numbering): what :func:`replan` would answer with it."""

    outcome: Literal["kept", "resolved", "land"]
    graph: Literal["kept", "resolved"]
    induced: InducedRigidity
    spec: CheckSpec | None
    findings: tuple[Finding, ...]
    reasons: list[str]
    steps: list[HennebergStep]
    kept_failed: tuple[str, ...]
    stuck: bool  # the Henneberg re-solve found no graph


def _attempt(spec: CheckSpec, q: np.ndarray, induced_edges: np.ndarray, kept_d_star: np.ndarray,
             vertices: Sequence[int]) -> _Attempt:
    """Kept edges if rigid on q and passing every check, else a Henneberg graph on q; check_all decides."""
    m = len(q)
    reach = np.linalg.norm(q, axis=1)
    far = int(np.argmax(reach))
    rank, s_min = rigidity_rank(q, induced_edges)
    induced = InducedRigidity(edges=len(induced_edges), rank=rank, required_rank=rigid_rank(m), sigma_min=s_min)
    lo, hi = spec.d_low + spec.rho_inf, spec.d_up - spec.rho_inf
    reasons: list[str] = []
    if reach[far] >= spec.r_c:
        worst_reach = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=-1).max(axis=1)
        c = int(np.argmin(worst_reach))
        hint = (f"; vehicle {vertices[c]} as leader would hold every vehicle within {worst_reach[c]:.3f} m"
                + ("" if worst_reach[c] < spec.r_c else " (not inside r_c either)"))
        reasons.append(f"vehicle {vertices[far]}'s desired offset from the new leader {vertices[0]} is "
                       f"{reach[far]:.3f} m >= r_c = {spec.r_c:g} m (formation.enclosing_radius_m){hint}")
    kept_failed: tuple[str, ...] = ()
    if induced.rigid:
        kept_spec = replace(spec, n=m, edges=induced_edges, d_star=kept_d_star, offsets=q)
        kept_findings = tuple(check_all(kept_spec))
        failing = [f"FAIL {f.name}: {f.detail}" for f in kept_findings if not f.ok]
        if reasons or not failing:  # flyable, or the enclosure fails (no other graph changes that)
            return _Attempt("land" if reasons or failing else "kept", "kept", induced, kept_spec, kept_findings,
                            reasons + failing, [], (), False)
        # rigid but failing a check (a flip that moves the leader, say): a re-solved graph may pass
        kept_failed = tuple(f.name for f in kept_findings if not f.ok)
        new_edges, steps, stuck = _henneberg(q, lo, hi)
        if stuck:
            return _Attempt("land", "kept", induced, kept_spec, kept_findings,
                            failing + [f"re-solving instead is stuck: {stuck}"], steps, (), True)
    else:
        new_edges, steps, stuck = _henneberg(q, lo, hi)
        if stuck:
            return _Attempt("land", "resolved", induced, None, (),
                            [f"the surviving {induced.edges} edge(s) are not rigid (rank {induced.rank} of "
                             f"{induced.required_rank}) and no minimally rigid graph can be built over the "
                             f"{m} remaining vehicles with edges in ({lo:.3f}, {hi:.3f}) m "
                             f"(d_low + rho_inf, d_up - rho_inf): {stuck}", *reasons], steps, (), True)
    edges = np.array(new_edges, dtype=int).reshape(-1, 2)
    new_spec = replace(spec, n=m, edges=edges, d_star=edge_lengths(q, edges), offsets=q)  # the shape's distances
    findings = tuple(check_all(new_spec))
    reasons += [f"FAIL {f.name}: {f.detail}" for f in findings if not f.ok]
    if reasons and kept_failed:
        reasons.insert(0, f"the surviving edges are rigid but fail {', '.join(kept_failed)}; the re-solved graph "
                          f"fails too")
    return _Attempt("land" if reasons else "resolved", "resolved", induced, new_spec, findings, reasons, steps,
                    kept_failed, False)


#: Findings judged on the flown graph itself rather than on the graph with the virtual leader.
_FLOWN_GRAPH_CHECKS = ("infinitesimal_rigidity", "minimal_rigidity", "realizability")


def _centroid_attempt(spec: CheckSpec, q: np.ndarray, induced_edges: np.ndarray, kept_d_star: np.ndarray,
                      vertices: Sequence[int]) -> _Attempt | None:
    """The leader is lost: keep the remaining vehicles' desired shape ``q`` (new numbering, re-centred on
    the new leader) and the surviving edges, and navigate the centroid of the remaining vehicles instead
    of a vehicle (``control.law.ControlSpec.nav_point`` "centroid"). The checks judge the formation with a
    virtual vertex at that centroid joined to every vehicle (the scenario's own check with the lost
    leader replaced by the point the navigation function flies): the r_c enclosure about it, the
    workspace, the physical spacing (the virtual vertex counts as a vehicle there: stricter); rigidity,
    realizability and flips are judged on the flown graph alone, which must have no flip at all. None
    when the surviving edges are not rigid; else an attempt ("kept" or "land" with reasons)."""
    m = len(q)
    if m < 2:
        return None
    rank, s_min = rigidity_rank(q, induced_edges)
    induced = InducedRigidity(edges=len(induced_edges), rank=rank, required_rank=rigid_rank(m), sigma_min=s_min)
    if not induced.rigid:
        return None
    flown = replace(spec, n=m, edges=induced_edges, d_star=kept_d_star, offsets=q)
    c = q.mean(axis=0)
    aug_q = np.vstack([np.zeros(3), q - c])
    virt = np.array([[0, k + 1] for k in range(m)], dtype=int)
    aug_edges = np.vstack([virt, induced_edges + 1])
    aug = replace(spec, n=m + 1, edges=aug_edges, d_star=edge_lengths(aug_q, aug_edges), offsets=aug_q)
    flown_findings = {f.name: f for f in check_all(flown)}
    findings = []
    for f in check_all(aug):
        if f.name in _FLOWN_GRAPH_CHECKS:
            findings.append(flown_findings[f.name])
        elif f.name == "flip_ambiguity":
            amb = flown_findings[f.name].values.get("ambiguities", [])
            findings.append(f if not amb else Finding(
                "flip_ambiguity", "fail", f"the flown graph has {len(amb)} flip(s): with no vehicle at the "
                                          "navigation point, any flip changes the shape", {"ambiguities": amb}))
        else:
            findings.append(f)
    reasons = [f"FAIL {f.name}: {f.detail}" for f in findings if not f.ok]
    return _Attempt("land" if reasons else "kept", "kept", induced, flown, tuple(findings), reasons, [], (), False)


def _flip_only_beyond_r_c(f: Finding) -> bool:
    """A failing flip_ambiguity whose flips keep every leader distance and fail only by a vehicle beyond r_c.

    Such a flip is a shape problem: the leader distances are those of the desired shape, so a shape
    inside R < r_c leaves the flip harmless (a warning).
    """
    if f.name != "flip_ambiguity" or f.ok:
        return False
    return all(a["leader_shift_m"] <= REALIZABLE_TOL_M for a in f.values["ambiguities"])


def _shape_trigger(att: _Attempt, q: np.ndarray, spec: CheckSpec) -> tuple[tuple[str, ...], str]:
    """(why a new shape is worth trying, or (); else why not, or "" when no shape check failed at all)."""
    failing = [f.name for f in att.findings if not f.ok and not _flip_only_beyond_r_c(f)]
    shape = [f.name for f in att.findings if not f.ok and (f.name in SHAPE_CHECKS or _flip_only_beyond_r_c(f))]
    other = [f for f in failing if f not in SHAPE_CHECKS]
    dist = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=-1)[np.triu_indices(len(q), 1)]
    lo, hi = spec.d_low + spec.rho_inf, spec.d_up - spec.rho_inf
    far = bool(np.linalg.norm(q, axis=1).max() >= spec.r_c)
    inadmissible = bool(np.any((dist <= lo) | (dist >= hi)))
    if att.stuck:  # a shape with admissible pair distances may let the re-solve through; collinear ones do not
        shape_bad = far or inadmissible
        if far and "leader_enclosure" not in shape:
            shape.append("leader_enclosure")
        if inadmissible:
            shape.append("re-solve stuck on inadmissible pair distances")
    else:
        shape_bad = bool(shape)
    if not shape_bad:
        return (), ""
    if other:
        return (), (f"no new shape tried: {', '.join(other)} fail(s), which the reshape limits do not address "
                    f"(besides {', '.join(shape)})")
    return tuple(shape), ""


def _limits(spec: CheckSpec, enclosure_margin_m: float, limit_margin_m: float) -> tuple[float, float, float, str]:
    """(R, L, H, how) of :class:`Reshape`."""
    drift = {f.name: float(f.values["drift_m"]) for f in physical_findings(spec)
             if f.name in ("blind_flight_gcs_lost", "blind_flight_vehicle_lost")}
    worst = max(drift, key=lambda k: drift[k])
    d_c, u = 2.0 * float(spec.radius), distance_uncertainty(spec.sigma)
    eq16, spacing = spec.d_low + spec.rho_inf, spec.rho_inf + d_c + u + drift[worst]
    r = spec.r_c - enclosure_margin_m
    lo = max(eq16, spacing) + limit_margin_m
    hi = spec.d_up - spec.rho_inf - limit_margin_m
    how = (f"R = r_c - {enclosure_margin_m:.3f} = {r:.3f} m; L = max(d_low + rho_inf = {eq16:.3f}, rho_inf + d_c + u "
           f"+ D = {spec.rho_inf:g} + {d_c:g} + {u:.3f} + {drift[worst]:.3f} ({worst}) = {spacing:.3f}) + "
           f"{limit_margin_m:g} = {lo:.3f} m; H = d_up - rho_inf - {limit_margin_m:g} = {hi:.3f} m")
    return r, lo, hi, how


def _violation(x: np.ndarray, r: float, lo: float, hi: float) -> tuple[float, str]:
    """Largest breach (metres) of the reshape limits by the shape x (m, 3) with x[0] the leader, and where."""
    m = len(x)
    i, j = np.triu_indices(m, 1)
    d = np.linalg.norm(x[i] - x[j], axis=1)
    reach = np.linalg.norm(x[1:], axis=1)
    cands = [(float(reach.max() - r), f"vertex {int(np.argmax(reach)) + 1} {reach.max():.3f} m from the leader > R")]
    k_lo, k_hi = int(np.argmin(d)), int(np.argmax(d))
    cands.append((float(lo - d[k_lo]), f"pair ({i[k_lo]},{j[k_lo]}) {d[k_lo]:.3f} m < L"))
    cands.append((float(d[k_hi] - hi), f"pair ({i[k_hi]},{j[k_hi]}) {d[k_hi]:.3f} m > H"))
    return max(cands)


def _optimise(q: np.ndarray, r: float, lo: float, hi: float) -> tuple[np.ndarray, str]:
    """Follower offsets nearest q (sum of squared displacements) inside the limits; SLSQP from q itself."""
    m = len(q)
    x0 = q[1:].ravel()
    i, j = np.triu_indices(m, 1)
    # the solver aims a hair inside the limits, so the result meets them despite its own tolerance
    r2, lo2, hi2 = (r - RESHAPE_TOL_M) ** 2, (lo + RESHAPE_TOL_M) ** 2, (hi - RESHAPE_TOL_M) ** 2

    def full(x: np.ndarray) -> np.ndarray:
        return np.vstack([np.zeros((1, 3)), x.reshape(m - 1, 3)])

    def cost(x: np.ndarray) -> tuple[float, np.ndarray]:
        dx = x - x0
        return float(dx @ dx), 2.0 * dx

    def cons(x: np.ndarray) -> np.ndarray:
        p = full(x)
        dd = np.sum((p[i] - p[j]) ** 2, axis=1)
        return np.concatenate([r2 - np.sum(p[1:] ** 2, axis=1), dd - lo2, hi2 - dd])

    def cons_jac(x: np.ndarray) -> np.ndarray:
        p = full(x)
        reach = np.zeros((m - 1, m, 3))
        reach[np.arange(m - 1), np.arange(1, m)] = -2.0 * p[1:]
        pair = np.zeros((len(i), m, 3))
        g = 2.0 * (p[i] - p[j])
        pair[np.arange(len(i)), i] = g
        pair[np.arange(len(i)), j] = -g
        jac = np.concatenate([reach, pair, -pair])[:, 1:, :]  # the leader is fixed at the origin
        return jac.reshape(len(jac), 3 * (m - 1))

    res = minimize(cost, x0, jac=True, method="SLSQP",
                   constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                   options={"maxiter": 500, "ftol": 1e-10})
    return full(np.asarray(res.x, dtype=float)), f"SLSQP: {res.message} after {res.nit} iterations"


def _reshape(q: np.ndarray, r: float, lo: float, hi: float
             ) -> tuple[np.ndarray | None, Literal["scale", "optimise"], float | None, tuple[float, float], str]:
    """(new offsets or None, method, scale, admissible scale range, what was done or why nothing fits)."""
    m = len(q)
    if lo > r:
        return None, "scale", None, (math.inf, -math.inf), (
            f"every follower must be at least L = {lo:.3f} m from the new leader and at most R = {r:.3f} m from "
            f"it: L > R, no follower fits")
    if lo > hi:
        return None, "scale", None, (math.inf, -math.inf), (
            f"the pair distances must be at least L = {lo:.3f} m and at most H = {hi:.3f} m: L > H")
    i, j = np.triu_indices(m, 1)
    d = np.linalg.norm(q[i] - q[j], axis=1)
    reach = float(np.linalg.norm(q[1:], axis=1).max())
    s_lo = lo / float(d.min()) if d.min() > 0 else math.inf
    s_hi = min(r / reach, hi / float(d.max())) if reach > 0 else -math.inf
    span = (s_lo, s_hi)
    if s_lo <= s_hi:
        s = min(max(1.0, s_lo), s_hi)
        if s == 1.0:
            return None, "scale", None, span, "the desired shape already meets the limits: reshaping cannot help"
        return s * q, "scale", s, span, (f"uniform scale s = {s:.4f} of the offsets about the new leader "
                                        f"(admissible s in [{s_lo:.4f}, {s_hi:.4f}], the one closest to 1)")
    x, how = _optimise(q, r, lo, hi)
    breach, where = _violation(x, r, lo, hi)
    if breach > RESHAPE_TOL_M:
        return None, "optimise", None, span, (
            f"no uniform scale fits (s >= {s_lo:.4f} for L, s <= {s_hi:.4f} for R and H) and the least-displacement "
            f"optimisation ({how}) still breaks a limit by {breach:.3f} m: {where}")
    return x, "optimise", None, span, (
        f"no uniform scale fits (s >= {s_lo:.4f} for L, s <= {s_hi:.4f} for R and H): least-displacement offsets "
        f"({how})")


def _leader_note(vertices: Sequence[int], q: np.ndarray, spec: CheckSpec) -> tuple[int | None, str]:
    """Whether a remaining vehicle other than the rule's leader would hold every other within r_c."""
    dist = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=-1)
    worst = dist.max(axis=1)
    if worst[0] < spec.r_c:
        return None, ""
    c = int(np.argmin(worst))  # ties: the lowest new index, i.e. the lowest original index after the leader
    iu = np.triu_indices(len(q), 1)
    lo, hi = spec.d_low + spec.rho_inf, spec.d_up - spec.rho_inf
    pairs = ("" if np.all((dist[iu] > lo) & (dist[iu] < hi)) else
             f"; but some pair distance is outside ({lo:.3f}, {hi:.3f}) m whoever leads")
    if worst[c] < spec.r_c:
        return vertices[c], (f"the rule's leader {vertices[0]} has a vehicle {worst[0]:.3f} m away (>= r_c = "
                             f"{spec.r_c:g} m); vehicle {vertices[c]} as leader would hold every other within "
                             f"{worst[c]:.3f} m < r_c, so the enclosure would need no reshaping with it{pairs}. "
                             f"The rule is kept (pass {vertices[c]} as a successor to choose it)")
    return None, (f"no remaining vehicle holds every other within r_c = {spec.r_c:g} m (the most central, "
                  f"{vertices[c]}, has one {worst[c]:.3f} m away): whoever leads, the shape must change{pairs}")


def replan(spec: CheckSpec, lost: Collection[int], positions_enu: np.ndarray, leader: int,
           successors: Sequence[int] = (), enclosure_margin_m: float | None = None,
           limit_margin_m: float = LIMIT_MARGIN_M, centroid_nav: bool = True,
           names: Sequence[int] | None = None) -> Replan:
    """Re-plan the formation of ``spec`` over the vehicles that remain after ``lost``.

    ``names``: how the leader rule's text names vertex i (``names[i]``, e.g. the vehicles' original
    indices after an earlier re-plan); default i itself.

    ``lost``, ``leader`` and ``successors`` are indices of the current formation (0..n-1);
    ``positions_enu`` (n, 3) the current positions (rows of lost vehicles may be NaN, the others
    must be finite). ``enclosure_margin_m`` (None: rho_inf + vehicles.radius_m) and ``limit_margin_m``
    are the margins of a re-solved shape (:class:`Reshape`). Bad input raises ValueError.

    The new leader:

    - the current leader, if it is not lost;
    - else the first of ``successors`` that is not lost;
    - else the remaining follower closest to the lost leader's last known position
      ``positions_enu[leader]``; if that row is not finite, the remaining follower whose desired
      position is closest to the centroid of the remaining vehicles' desired positions (the most
      central one: the smallest enclosing sphere about it). Ties (within 1e-9 m): lowest index.
      This rule is kept even when another vehicle would hold every other within r_c and the rule's
      would not: ``leader_alternative`` and ``leader_note`` then say so (a caller may pass it as a
      successor). Near the lost leader is where the formation's centre was; the note is advice.

    Centroid navigation (``centroid_nav``, when the leader is lost and no successor remains): first the
    remaining vehicles keep their desired shape and the surviving edges, and the navigation function
    flies their centroid, a virtual leader in the hole the lost one left (``nav_point`` "centroid";
    :func:`_centroid_attempt` says how it is checked). The new leader of the rule above still takes the
    human input. Only when that fails a check do the rules below apply.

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
    - ``"reshaped"``: the desired shape could not fly for shape reasons only (every failing check in
      :data:`SHAPE_CHECKS` or a flip failing only by a vehicle beyond r_c, or the re-solve stuck with
      a pair distance outside the admissible range or a vehicle beyond r_c),
      so the desired offsets are re-solved (:class:`Reshape`: the uniform scale about the new leader
      closest to 1 that meets the limits, else the least-displacement offsets), and the graph is chosen
      again on the new shape as above (kept edges with the new shape's d*, else Henneberg), then
      ``check_all`` judges it. ``graph`` says which graph; ``reshape`` holds the new offsets, the scale
      and the largest offset change. The vehicles must then fly to the new shape: :func:`restart_check`
      says whether the restarted bounds contain their current errors.

    ``"land"`` (``ok`` False, ``reasons`` say why): fewer than 2 vehicles remain; the current desired
    distances are not realizable; the re-solve is stuck (no admissible, non-degenerate neighbours) on a
    shape whose pair distances are all admissible; a check fails that no shape fixes (contact distance,
    detection, the workspace with r_c, ...); no admissible shape exists (the reason gives the limits
    and why, e.g. L > R); or the re-solved shape still fails a check. Workspace, navigation and safety
    fields of the spec are unchanged (``dataclasses.replace``).

    The findings judge the desired realization (``initial_bounds`` on the new offsets is trivially
    met): whether the vehicles, where they are now, may restart the bounds is :func:`restart_check`.
    Cost: one to four ``check_all`` calls (about 0.5 s each for 4-9 vehicles).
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
    enc_margin = float(spec.rho_inf + spec.radius) if enclosure_margin_m is None else float(enclosure_margin_m)
    for name, value in [("enclosure_margin_m", enc_margin), ("limit_margin_m", float(limit_margin_m))]:
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    remaining = [v for v in range(n) if v not in lost_set]
    unknown = [v for v in remaining if not np.all(np.isfinite(p_now[v]))]
    if unknown:
        raise ValueError(f"remaining vehicles {unknown} have no finite position (declare them lost)")

    vertices: list[int] = list(remaining)
    new_leader: int | None = remaining[0] if len(remaining) == 1 else None
    rule = ""
    max_offset, farthest = 0.0, None
    alternative: int | None = None
    note = ""

    def result(outcome: Outcome, reasons: list[str], att: _Attempt | None = None,
               reshape: Reshape | None = None, nav_point: Literal["leader", "centroid"] = "leader") -> Replan:
        return Replan(outcome=outcome, lost=tuple(sorted(lost_set)), remaining=tuple(remaining),
                      vertices=tuple(vertices), leader=new_leader, leader_rule=rule,
                      graph=None if att is None else att.graph, induced=None if att is None else att.induced,
                      spec=None if att is None else att.spec, findings=() if att is None else att.findings,
                      reasons=tuple(reasons), max_offset_m=max_offset, farthest=farthest,
                      steps=() if att is None else tuple(att.steps),
                      kept_failed=() if att is None else att.kept_failed, reshape=reshape,
                      leader_alternative=alternative, leader_note=note, nav_point=nav_point)

    if len(remaining) < 2:
        return result("land", [f"{len(remaining)} vehicle(s) left: no formation to fly"])

    desired, res, where = desired_realization(spec)
    worst = float(np.max(np.abs(res))) if len(res) else 0.0
    if names is not None and len(names) != spec.n:
        raise ValueError(f"names must name the {spec.n} vertices, got {len(names)}")
    new_leader, rule = _leader(lost_set, remaining, p_now, int(leader), successors, desired, names)
    vertices = [new_leader] + [v for v in remaining if v != new_leader]
    if worst > REALIZABLE_TOL_M:
        return result("land", [f"the current desired distances are not realizable (max |residual| {worst:.3f} m > "
                               f"{REALIZABLE_TOL_M:g} m at the {where}): no desired realization to re-plan on"])
    q = desired[vertices] - desired[new_leader]  # re-centred on the new leader
    reach = np.linalg.norm(q, axis=1)
    far = int(np.argmax(reach))
    max_offset, farthest = float(reach[far]), vertices[far]
    if int(leader) in lost_set and not any(s not in lost_set for s in successors):  # the closest-follower rule
        alternative, note = _leader_note(vertices, q, spec)

    new_of = {v: k for k, v in enumerate(vertices)}
    keep = [k for k, (i, j) in enumerate(np.asarray(spec.edges, dtype=int).tolist())
            if i in new_of and j in new_of]
    induced_edges = np.array([[new_of[int(spec.edges[k, 0])], new_of[int(spec.edges[k, 1])]] for k in keep],
                             dtype=int).reshape(-1, 2)
    if centroid_nav and int(leader) in lost_set and not any(v not in lost_set for v in successors):
        # first: keep the shape about the hole the leader left and navigate its centroid
        cent = _centroid_attempt(spec, q, induced_edges, np.asarray(spec.d_star, dtype=float)[keep], vertices)
        if cent is not None and cent.outcome != "land":
            rule += ("; the navigation function flies the centroid of the remaining vehicles (their shape "
                     f"holds within {float(np.linalg.norm(q - q.mean(axis=0), axis=1).max()):.3f} m of it, "
                     f"r_c = {spec.r_c:g} m): no re-shape")
            return result("kept", [], cent, nav_point="centroid")
    att = _attempt(spec, q, induced_edges, np.asarray(spec.d_star, dtype=float)[keep], vertices)
    if att.outcome != "land":
        return result(att.outcome, [], att)

    trigger, why_not = _shape_trigger(att, q, spec)
    if not trigger:
        return result("land", att.reasons + ([why_not] if why_not else []), att)
    r, lo, hi, how = _limits(spec, enc_margin, float(limit_margin_m))
    new_q, method, scale, span, what = _reshape(q, r, lo, hi)
    head = f"the desired shape of the {len(q)} remaining vehicles fails ({', '.join(trigger)})"
    if new_q is None:
        return result("land", [f"{head} and no admissible shape exists: {what} ({how})", *att.reasons], att)
    change = np.linalg.norm(new_q - q, axis=1)
    k = int(np.argmax(change))
    reshape = Reshape(method=method, trigger=trigger, reach_limit_m=r, distance_limits_m=(lo, hi), scale_range=span,
                      scale=scale, offsets_before=q, offsets=new_q, offset_change_m=change,
                      max_offset_change_m=float(change[k]), moved_most=vertices[k],
                      max_offset_m=float(np.linalg.norm(new_q, axis=1).max()),
                      detail=(f"{head}: {what}; largest offset change {change[k]:.3f} m (vehicle {vertices[k]}), "
                              f"farthest follower now {np.linalg.norm(new_q, axis=1).max():.3f} m from the new "
                              f"leader; limits {how}"))
    again = _attempt(spec, new_q, induced_edges, edge_lengths(new_q, induced_edges), vertices)
    if again.outcome == "land":
        return result("land", [f"{reshape.detail}; the re-shaped formation still fails", *again.reasons],
                      again, reshape)
    return result("reshaped", [], again, reshape)


def ready() -> bool:
    """True: importing this module is what a caller warming up a re-planner process wants."""
    return True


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

