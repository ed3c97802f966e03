"""Issue 5: the global search built on eq. (5)'s climb (NOTES: "nothing stops us from doing
better"). Deterministic for a ``seed``; never below the paper climb.

1. the paper climb from the given start (NOTES P7), and the climb from ``starts``
   stratified starts (:func:`attachment_starts`), all kept in a pool (with 24 or more
   phantoms, issue 12's large fleets, a climb of a stack stops early when, at a multiple
   of 25 iterations, its measure is below 90 % of the stack's best, when it is not among
   the stack's 8 best after 25 iterations, and after 250 iterations: the sweeps and the
   climbs after them, not the starts' slow creep, make the winner);
2. up to ``rounds`` times, the ``refine`` best distinct pool entries not yet refined get
   *coordinate sweeps*: each phantom in turn jumps to the candidate pose that raises the
   measure most with the others fixed and sigma kept (P10) -- a boundary grid (every
   corner with both faces' cones, ``grid_points`` points along the edges, ``grid_thetas``
   angles across each cone; NOTES P9) and the points sigma either side of every other
   phantom; a swept state that changed is climbed again and joins the pool. Sweeps and
   climbs never lower the measure.
3. when the best entries are all refined, up to ``kicks`` times: ``kick_starts`` perturbed
   copies of the two best (every phantom jiggled, or one moved anywhere) are climbed and
   join the pool, whose new best entries step 2 refines in turn.

The pool's best wins. Phantoms are interchangeable for V and alpha (both depend on J J^T
only), so a winner other than the paper climb has its poses assigned to the vessels by
least total distance from their initial phantoms (vessel i gets row i).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.attachment.boundary import DEFAULT_ACHIEVABLE_CONE_RAD, _Boundary
from controllers.attachment.climb import _Climber
from controllers.attachment.generator import _check_corner_rule, generate_attachment_poses
from controllers.attachment.measure import CapabilityMeasure
from controllers.attachment.pairs import _DENSE_BELOW
from controllers.attachment.phantoms import (
    _pairwise,
    _spread_many,
    attachment_starts,
)
from controllers.attachment.prune import Prune
from controllers.attachment.results import AttachmentResult, _ClimbStack
from controllers.attachment.sweep import _sweep
from controllers.hull import ConvexHull

# large fleets: every 25 iterations a climb below 90 % of the stack's best stops; at the
# first check the 8 best go on; and no climb of the search goes past 250 iterations
_PRUNE = Prune(25, 0.9, keep=8, cap=250)


def generate_attachment_poses_global(
    hull: ConvexHull,
    initial_s_m: np.ndarray,
    initial_theta_rad: np.ndarray,
    mass_kg: float,
    inertia_kg_m2: float,
    *,
    measure: CapabilityMeasure | None = None,
    cone_half_angle_rad: float = DEFAULT_ACHIEVABLE_CONE_RAD,
    min_separation_m: float = 0.5,
    starts: int = 64,
    seed: int = 0,
    max_iterations: int = 2000,
    initial_step: float = 0.05,
    tolerance: float = 1e-9,
    corner_rule: str = "transfer",
    refine: int = 8,
    rounds: int = 12,
    grid_points: int = 96,
    grid_thetas: int = 9,
    kicks: int = 2,
    kick_starts: int = 24,
) -> AttachmentResult:
    """Issue 5: the global search on eq. (5)'s climb (the steps are in the module
    docstring): the best pose set found, ``method="global"``, with the pool's measures.

    >>> from controllers.attachment.phantoms import initial_phantoms
    >>> hull = ConvexHull.rectangle(3.0, 2.0)
    >>> s0, th0 = initial_phantoms(hull, np.array([[10, -0.1], [15, 0], [13, 0.1], [7, 0.5]]),
    ...                            np.array([np.pi, np.pi, np.pi, np.pi + 0.1]),
    ...                            DEFAULT_ACHIEVABLE_CONE_RAD)
    >>> g = generate_attachment_poses_global(hull, s0, th0, 1000.0, 1083.0, starts=16)
    >>> g.monotone, round(g.measure_final * 1e9, 2), g.method
    (True, 6.56, 'global')
    """
    _check_corner_rule(corner_rule)
    measure = measure or CapabilityMeasure()
    paper = generate_attachment_poses(
        hull, initial_s_m, initial_theta_rad, mass_kg, inertia_kg_m2, measure=measure,
        cone_half_angle_rad=cone_half_angle_rad, min_separation_m=min_separation_m,
        max_iterations=max_iterations, initial_step=initial_step, tolerance=tolerance,
        corner_rule=corner_rule)
    n = len(paper.poses_body)
    rng = np.random.default_rng(seed)
    climber = _Climber(hull, mass_kg, inertia_kg_m2, measure, cone_half_angle_rad,
                       min_separation_m, max_iterations, initial_step, tolerance, corner_rule)
    pool = _Pool([paper.measure_final], [paper.arc_positions_m], [paper.poses_body[:, 2]],
                 [None])
    S, TH = attachment_starts(hull, n, starts, cone_half_angle_rad, min_separation_m, rng)
    # large fleets: a climb far below the stack's best after 25-iteration blocks stops
    prune = _PRUNE if n >= _DENSE_BELOW else None
    if len(S):
        pool.add(climber.climb(S, TH, prune))
    grid = climber.boundary.grid(grid_points, grid_thetas)
    refined: set[int] = set()
    for _ in range(rounds if refine > 0 else 0):
        tops = pool.tops(refine)
        todo = [q for q in tops if q not in refined]
        if not todo:
            if kicks <= 0 or kick_starts <= 0:
                break
            kicks -= 1
            _kick(climber, pool, tops[:2], kick_starts, min_separation_m, rng, prune)
            continue
        refined.update(todo)
        s_sw, th_sw, changed = _sweep(climber, np.array([pool.arcs[q] for q in todo]),
                                      np.array([pool.thetas[q] for q in todo]), grid,
                                      grid_thetas)
        if changed.any():
            pool.add(climber.climb(s_sw[changed], th_sw[changed], prune))
    return _pool_result(pool, paper)


@dataclass
class _Pool:
    """The global search's end states: measure, arc lengths, thrust angles, and where each
    climb is (None = the paper climb, entry 0)."""

    values: list[float]
    arcs: list[np.ndarray]
    thetas: list[np.ndarray]
    source: list[tuple[_ClimbStack, int] | None]

    def add(self, stack: _ClimbStack) -> None:
        fv = stack.final_values
        for r in range(len(fv)):
            self.values.append(float(fv[r]))
            self.arcs.append(stack.s[r])
            self.thetas.append(stack.poses[r, :, 2])
            self.source.append((stack, r))

    def tops(self, count: int) -> list[int]:
        """The ``count`` best entries with distinct measures (relative 1e-9), best first."""
        tops: list[int] = []
        values = self.values
        for q in np.argsort(-np.array(values), kind="stable"):
            if all(abs(values[q] - values[p]) > 1e-9 * abs(values[p]) for p in tops):
                tops.append(int(q))
            if len(tops) == count:
                break
        return tops


def _kick(climber: _Climber, pool: _Pool, best: list[int], count: int, sigma: float,
          rng: np.random.Generator, prune: Prune | None) -> None:
    """Step 3: climb ``count`` perturbed copies of the ``best`` entries into the pool."""
    bd = climber.boundary
    kicked = _kicked_starts(bd, [pool.arcs[q] for q in best], [pool.thetas[q] for q in best],
                            count, rng)
    S_k, ok = _spread_many(bd.hull, kicked[0], sigma)
    if ok.any():
        s_k, e_k, v_k = bd.locate(S_k[ok])
        pool.add(climber.climb(s_k, bd.project(e_k, v_k, kicked[1][ok]), prune))


def _pool_result(pool: _Pool, paper: AttachmentResult) -> AttachmentResult:
    """The pool's best as the global result; a winner other than the paper climb has its
    poses assigned to the vessels by least total distance from their initial phantoms."""
    final_measures = np.array(pool.values)
    best = int(np.argmax(final_measures))
    starts = len(final_measures)
    source = pool.source[best]
    if source is None:
        return AttachmentResult(paper.poses_body, paper.arc_positions_m, paper.measure_history,
                                paper.iterations, paper.converged, paper.restarted_spread,
                                paper.initial_poses_body, method="global", starts=starts,
                                best_start=best, final_measures=final_measures)
    stack, r = source
    n = len(paper.poses_body)
    start_pts = paper.initial_poses_body[:, :2]
    cost = _pairwise(np.concatenate([start_pts, stack.poses[r, :, :2]]))[:n, n:]
    res = stack.result(r, _assignment(cost))
    return AttachmentResult(res.poses_body, res.arc_positions_m, res.measure_history,
                            res.iterations, res.converged, False, res.initial_poses_body,
                            method="global", starts=starts, best_start=best,
                            final_measures=final_measures)


def _kicked_starts(b: _Boundary, arcs: list[np.ndarray], thetas: list[np.ndarray],
                   count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Perturbed copies of end states (global method, step 3): alternately every phantom
    jiggled (arc ~ N(0, 0.1 P/n), angle ~ N(0, 0.3 cone)) or one phantom moved anywhere
    with any angle in its cone."""
    n = len(arcs[0])
    S = np.empty((count, n))
    TH = np.empty((count, n))
    for r in range(count):
        q = r % len(arcs)
        s, th = arcs[q].copy(), thetas[q].copy()
        if (r // len(arcs)) % 2 == 0:
            s += rng.normal(0.0, 0.1 * b.perimeter / n, n)
            th += rng.normal(0.0, 0.3 * b.cone, n)
        else:
            j = int(rng.integers(n))
            s[j] = rng.random() * b.perimeter
            _, e_j, _ = b.locate(s[j:j + 1])
            th[j] = b.phi[e_j[0]] + b.cone * (2.0 * rng.random() - 1.0)
        S[r], TH[r] = s, th
    return S, TH


def _assignment(cost: np.ndarray) -> np.ndarray:
    """Least-total-cost assignment of rows to columns (Hungarian method, O(n^3)); returns
    the column of each row.

    >>> _assignment(np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])).tolist()
    [1, 0, 2]
    """
    n = len(cost)
    INF = math.inf
    u, v = [0.0] * (n + 1), [0.0] * (n + 1)
    p, way = [0] * (n + 1), [0] * (n + 1)  # p[j]: row (1-based) assigned to column j
    for i in range(1, n + 1):
        p[0], j0 = i, 0
        minv, used = [INF] * (n + 1), [False] * (n + 1)
        while True:
            used[j0] = True
            i0, delta, j1 = p[j0], INF, 0
            for j in range(1, n + 1):
                if not used[j]:
                    cur = float(cost[i0 - 1, j - 1]) - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j], way[j] = cur, j0
                    if minv[j] < delta:
                        delta, j1 = minv[j], j
            for j in range(n + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
    col = np.zeros(n, dtype=int)
    for j in range(1, n + 1):
        col[p[j] - 1] = j - 1
    return col
