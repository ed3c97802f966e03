"""Exact thrust allocation: the largest achievable fraction of the demand, then least norm.

This is an exact allocator (beyond the paper; compare eq. 8). Eq. (8) shrinks one
pseudo-inverse thrust vector uniformly until it fits (NOTES P16), and the null-space
redistribution (NOTES P15) only tries to get there first. Here we solve the problem they
approximate: for a body-frame demand A, among all thrusts inside every vessel's own limits
``tau_i in [-reverse_limit_n[i], +forward_limit_n[i]]`` find

1. the largest s in [0, 1] such that J q = s A (the direction of the demand is kept), and
2. among those thrusts the one of least 2-norm.

How (pure numpy, nothing from scipy in the control path):

* Rows of J are normalised and whitened (inline 3x3 Cholesky of the Gram matrix; an SVD
  when J is rank deficient or not well conditioned), so the constraints read M q = s a
  with M having orthonormal rows. J+ A = M^T a; if it fits the box, s = 1 and q = J+ A.
* The reachable accelerations form a zonotope Z = {M q : q in box}. The largest s with
  s a in Z (ignoring s <= 1) is, by LP duality, min h(y) over the plane y . a = 1, where
  h(y) = sum_i max(hi_i y.g_i, lo_i y.g_i) is the support function of Z (g_i = column i).
  h is convex, piecewise linear, with kinks on the lines y . g_i = 0. We walk the vertices
  of that line arrangement: a dual simplex on the 3-row LP, a vertex being the basis
  {s, i, j}, whose two basic thrusts and s come from three dot products. If a basic thrust
  is outside its box we move along the other basic line to the exact minimiser of h on
  it (a long step: every breakpoint crossed flips a thrust to its other bound). Every step
  strictly lowers h, so the walk stops, exactly, at the optimum; degenerate vertices (more
  than two lines through them, e.g. identical vessels) switch to a walk that tests every
  line through the vertex. Where it starts: with up to 18 vessels h is evaluated at every
  vertex of the arrangement at once (one vectorised pass, max(hi b, lo b) as
  ((hi + lo) b + (hi - lo) |b|) / 2, two matrix products), which *is* the optimum, so the
  walk only confirms it; with more, at the 153 vertices of the 18 lines nearest to
  y = a / |a|^2 (where beta = J+ A / |a|^2, already computed), whose best is the optimum
  in most cases and otherwise 1-2 steps from it. Before that (more than 18 vessels),
  h(a / |a|^2) < 1 (three numpy calls) shows most saturated demands to be saturated; the
  others are tried as reachable first (a few Newton steps of the least-norm solve below).
* Thrusts whose line misses the optimal vertex sit at the bound given by sign(y . g_i) in
  every solution reaching s*; at a non-degenerate vertex the other two are then fixed
  too, otherwise they solve a small least-norm problem on the facet. If s* >= 1 (or the
  candidate vertices say the demand is probably reachable, tried first) the least-norm problem
  min |q|^2, M q = a, box is solved: a semismooth Newton method on its dual
  (q = clip(M^T lambda), lambda in 3 dimensions) with an exact line search, checked to the
  KKT conditions, and an exact primal active-set method as the fallback.
* Many demands for one swarm: :func:`allocate_optimal_batch` computes Z's facets once
  (one per pair of vessels and sign) and every demand's s_free as the gauge of Z, then the
  facet thrusts and a batched Newton solve for the reachable ones (demands it cannot
  settle that way go through :func:`allocate_optimal`).

>>> J = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 0.0]]) / 100.0
>>> r = allocate_optimal(J, np.array([10.0, 0.0, 0.0]), np.full(3, 400.0), np.full(3, 400.0))
>>> (r.thrust_n.round(6) + 0.0).tolist(), round(r.scale, 12), r.method
([400.0, 400.0, 0.0], 0.8, 'optimal')
>>> r = allocate_optimal(J, np.array([4.0, 0.0, 0.0]), np.full(3, 400.0), np.full(3, 400.0))
>>> r.thrust_n.round(6).tolist(), r.scale
([200.0, 200.0, 0.0], 1.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.allocation import AllocationResult

__all__ = ["BatchAllocation", "allocate_optimal", "allocate_optimal_batch"]

_RANK_TOL = 1e-10  # singular values of the row-normalised J below this (relative) are zero
_RANGE_TOL = 1e-9  # demand component outside range(J) (relative) that makes s = 0
_ON_LINE_TOL = 1e-11  # |cos(y, g_i)| below this: vessel i lies on the facet
_SLOPE_TOL = 1e-12  # relative directional-derivative tolerance at a vertex
_KKT_TOL = 1e-12  # relative residual of M q = s a accepted as exact
_ALL_PAIRS_MAX = 18  # up to this many vessels every vertex of the LP is evaluated at once
_CANDIDATE_LINES = 18  # otherwise the vertices of this many lines near the guess are


def allocate_optimal(
    J: np.ndarray,
    demand_body: np.ndarray,
    forward_limit_n: np.ndarray,
    reverse_limit_n: np.ndarray,
) -> AllocationResult:
    """Largest s in [0, 1] with J q = s A inside the thrust box, then the least-norm such q.

    Exact allocator (beyond the paper; compare eq. 8). Returns ``AllocationResult`` with
    ``method="optimal"``, ``scale`` = s, ``raw_thrust_n`` = J+ A (unconstrained), and
    ``iterations`` = vertex-walk steps + least-norm iterations. ``extra`` holds
    ``unscaled_limit`` (the largest s ignoring the cap s <= 1; ``inf`` when the demand was
    shown reachable without computing it), ``path`` (which branch produced the answer) and
    ``converged`` (False only if a least-norm solve fell back to a merely feasible thrust).
    Never raises for finite inputs: a rank-deficient J gives the best achievable s (0 if A
    leaves the range of J), A = 0 gives q = 0, s = 1.

    >>> J = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 0.0]]) / 100.0
    >>> r = allocate_optimal(J, np.array([0.0, 0.0, 0.0]), np.full(3, 400.0), np.full(3, 300.0))
    >>> r.thrust_n.tolist(), r.scale
    ([0.0, 0.0, 0.0], 1.0)
    """
    J = np.asarray(J, dtype=float)
    A = np.asarray(demand_body, dtype=float).reshape(-1)
    hi = np.asarray(forward_limit_n, dtype=float).reshape(-1)
    lo = -np.asarray(reverse_limit_n, dtype=float).reshape(-1)
    if J.ndim != 2 or A.shape[0] != J.shape[0] or hi.shape != lo.shape or hi.shape[0] != J.shape[1]:
        raise ValueError("J must be (k, n), demand (k,), limits (n,)")
    span = hi - lo
    # The fast path: 3 rows, a well-conditioned J, finite inputs, limits that contain 0.
    white = None
    if (
        J.shape[0] == 3
        and math.isfinite(float(span.sum()))
        and float(hi.min()) >= 0.0
        and float(lo.max()) <= 0.0
    ):
        white = _whiten3(J, A)
    if white is None or not any(white[1]):
        return _allocate_checked(J, A, lo, hi)
    return _fast3(white[0], white[1], lo, hi, span)


def _fast3(
    M: np.ndarray, a: list[float], lo: np.ndarray, hi: np.ndarray, span: np.ndarray
) -> AllocationResult:
    """3 rows, whitened (M orthonormal rows, a = the whitened demand, not 0), 0 in the box."""
    n = M.shape[1]
    a_np = np.array(a)
    raw = a_np @ M  # = J+ A (row scaling does not change the least-norm solution)

    # --- s = 1 with the plain pseudo-inverse -------------------------------------------
    if (raw <= hi).all() and (raw >= lo).all():
        return AllocationResult(raw.copy(), 1.0, raw, 0, "optimal", {"path": "pinv"})

    hl = hi + lo
    aa = float(a_np @ a_np)
    it = 0
    lam = a_np
    tried = False
    # Many vessels: h(a / |a|^2) (beta there is J+ A / |a|^2) bounds s_free from above:
    # below 1 the demand is certainly saturated (most saturated demands show it); otherwise
    # it is probably reachable, and a few Newton steps for the least-norm thrust with
    # M q = a settle it without the LP (if A is outside they cannot converge). Few vessels:
    # all the vertices below decide it exactly, for less than those Newton steps.
    if n > _ALL_PAIRS_MAX and 0.5 * (float(raw @ hl) + float(np.abs(raw) @ span)) >= aa:
        tried = True
        q, it, ok, lam = _least_norm(M, a_np, lo, hi, a_np.copy(), max_iter=8)
        if ok:
            return _result(q, 1.0, raw, it, math.inf, "inside", True, lo, hi)
    if n <= _ALL_PAIRS_MAX:
        # Few vessels: every vertex of the LP at once gives s_free and its basis directly.
        best = _best_vertex(M, a_np, M, hl, span)
    else:
        # The vertices of the lines nearest to y = a / |a|^2: their lowest h bounds s_free
        # from above and usually is it.
        cn2 = np.einsum("ij,ij->j", M, M)
        r2 = raw * raw
        dist2 = r2 / np.maximum(cn2 * aa - r2, 1e-300 * aa)
        near = np.argpartition(dist2, _CANDIDATE_LINES - 1)[:_CANDIDATE_LINES]
        best = _best_vertex(M[:, near], a_np, M, hl, span)
        if best is not None:
            best = (int(near[best[0]]), int(near[best[1]]), best[2])
    if best is None:  # no two lines make a vertex (cannot happen at rank 3): the old way
        y0, _, along = _ellipsoid_guess3(M, a, lo, hi, span)
        walk = _walk3(M, a, lo, hi, span, y0, along)
        return _from_walk(M, a_np, lo, hi, raw, walk, it, lam)
    if best[2] >= 1.0 and not tried:
        q, it, ok, lam = _least_norm(M, a_np, lo, hi, a_np.copy())
        if ok:
            return _result(q, 1.0, raw, it, best[2], "inside", True, lo, hi)
    cn2 = np.einsum("ij,ij->j", M, M)
    walk = _walk3_from(M, a, lo, hi, span, cn2, best[0], best[1])
    return _from_walk(M, a_np, lo, hi, raw, walk, it, lam)


def _from_walk(
    M: np.ndarray,
    a_np: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    raw: np.ndarray,
    walk: _Walk,
    iters: int,
    lam: np.ndarray,
) -> AllocationResult:
    """The answer once the LP walk has found s_free (facet if < 1, else least norm)."""
    iters += walk.steps
    if walk.s_free < 1.0 and not walk.degenerate:
        return _result(walk.q, walk.s_free, raw, iters, walk.s_free, "facet", True, lo, hi)
    if walk.s_free < 1.0:
        q_start = walk.q if walk.feasible else None
        q, it, ok = _facet_solution(
            M, a_np, lo, hi, walk.y, walk.beta, walk.on, walk.s_free, q_start
        )
        return _result(q, walk.s_free, raw, iters + it, walk.s_free, "facet", ok, lo, hi)
    return _inside(M, a_np, lo, hi, raw, walk, iters, lam)


def _result(
    q: np.ndarray,
    s: float,
    raw: np.ndarray,
    iters: int,
    s_free: float,
    path: str,
    ok: bool,
    lo: np.ndarray,
    hi: np.ndarray,
) -> AllocationResult:
    q = np.minimum(np.maximum(q, lo), hi)
    extra = {"unscaled_limit": s_free, "path": path, "converged": ok}
    return AllocationResult(q, float(min(max(s, 0.0), 1.0)), raw, iters, "optimal", extra)


def _inside(
    M: np.ndarray,
    a: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    raw: np.ndarray,
    walk: _Walk,
    iters: int,
    lam: np.ndarray,
) -> AllocationResult:
    """s = 1 is achievable (s_free >= 1): least-norm q with M q = a (Newton from lam)."""
    q, it, ok, _ = _least_norm(M, a, lo, hi, lam.copy())
    iters += it
    if ok:
        return _result(q, 1.0, raw, iters, walk.s_free, "inside", True, lo, hi)
    # a is (numerically) on the boundary, or Newton stalled: the LP point at s_free,
    # shrunk to s = 1, is a feasible start for the exact primal active-set method.
    qf, ok_f = walk.q, True
    if walk.degenerate:
        q_start = walk.q if walk.feasible else None
        qf, it, ok_f = _facet_solution(
            M, a, lo, hi, walk.y, walk.beta, walk.on, walk.s_free, q_start
        )
        iters += it
    q, it, ok = _primal_active_set(M, a, lo, hi, qf / walk.s_free)
    return _result(q, 1.0, raw, iters + it, walk.s_free, "inside (active set)", ok and ok_f, lo, hi)


def _allocate_checked(
    J: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> AllocationResult:
    """Inputs the fast path does not take: non-finite values, zero demand, limits that
    exclude 0, rank-deficient or ill-conditioned J, other than 3 rows."""
    n = J.shape[1]
    zeros = np.zeros(n)
    total = float(J.sum()) + float(A.sum()) + float(hi.sum()) + float(lo.sum())
    if not math.isfinite(total):
        return AllocationResult(zeros, 0.0, zeros, 0, "optimal", {"path": "non-finite input"})
    if not A.any():
        return AllocationResult(zeros, 1.0, zeros, 0, "optimal", {"path": "zero demand"})
    if (hi < 0.0).any() or (lo > 0.0).any():
        hi = np.maximum(hi, 0.0)
        lo = np.minimum(lo, 0.0)
    white = _whiten3(J, A) if J.shape[0] == 3 else None
    if white is None or not any(white[1]):
        return _allocate_general(J, A, lo, hi)
    return _fast3(white[0], white[1], lo, hi, hi - lo)


def _allocate_general(
    J: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> AllocationResult:
    """Any number of rows, any rank (SVD whitening); the robust, slower path."""
    n = J.shape[1]
    zeros = np.zeros(n)
    row_norm = np.sqrt(np.einsum("ij,ij->i", J, J))
    row_norm[row_norm == 0.0] = 1.0
    Jr = J / row_norm[:, None]
    Ar = A / row_norm
    norm_Ar = float(np.sqrt(Ar @ Ar))
    U, sv, M = np.linalg.svd(Jr, full_matrices=False)
    r = int(np.count_nonzero(sv > _RANK_TOL * sv[0])) if sv.size and sv[0] > 0 else 0
    if r == 0:
        return AllocationResult(zeros, 0.0, zeros, 0, "optimal", {"path": "J is zero"})
    U, sv, M = U[:, :r], sv[:r], M[:r]
    Ua = U.T @ Ar
    a = Ua / sv
    raw = M.T @ a
    if r < J.shape[0]:
        outside = Ar - U @ Ua
        if float(np.sqrt(outside @ outside)) > _RANGE_TOL * norm_Ar:
            # A has a component J cannot produce at all: only s = 0 keeps its direction.
            return AllocationResult(zeros, 0.0, raw, 0, "optimal", {"path": "outside range"})
    if (raw <= hi).all() and (raw >= lo).all():
        return AllocationResult(raw.copy(), 1.0, raw, 0, "optimal", {"path": "pinv"})
    y, beta, on, s_free, steps = _max_scale(M, a, lo, hi)
    q_lp = np.where(beta > 0.0, hi, lo)
    if s_free < 1.0:
        q, it, ok = _facet_solution(M, a, lo, hi, y, beta, on, max(s_free, 0.0))
        return _result(q, s_free, raw, steps + it, s_free, "facet (general)", ok, lo, hi)
    walk = _Walk(q_lp, s_free, y, beta, on, True, steps, False)
    return _inside(M, a, lo, hi, raw, walk, 0, a.copy())


# --------------------------------------------------------------------------------------
# Whitening and the starting guess (3 rows, full rank: the fast path)
# --------------------------------------------------------------------------------------


def _whiten3(J: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, list[float]] | None:
    """M = L^-1 D J, a = L^-1 D A with D the row normalisation and L L^T = D J J^T D.

    M has orthonormal rows. None if J is rank deficient or not well conditioned (pivot of the
    unit-diagonal Gram matrix <= 1e-4, i.e. cond(D J) >~ 100: squaring the condition number
    would cost accuracy),
    which the SVD path handles.
    """
    (r0, g01, g02), (_, r1, g12), (_, _, r2) = (J @ J.T).tolist()
    if not (r0 > 0.0 and r1 > 0.0 and r2 > 0.0 and math.isfinite(r0 + r1 + r2)):
        return None
    s0, s1, s2 = 1.0 / math.sqrt(r0), 1.0 / math.sqrt(r1), 1.0 / math.sqrt(r2)
    g01, g02, g12 = g01 * s0 * s1, g02 * s0 * s2, g12 * s1 * s2  # Gram of D J (unit diagonal)
    l10 = g01
    l20 = g02
    d1 = 1.0 - l10 * l10
    if not d1 > 1e-4:
        return None
    l11 = math.sqrt(d1)
    l21 = (g12 - l20 * l10) / l11
    d2 = 1.0 - l20 * l20 - l21 * l21
    if not d2 > 1e-4:
        return None
    l22 = math.sqrt(d2)
    i11 = 1.0 / l11
    i22 = 1.0 / l22
    i10 = -l10 / l11
    i21 = -l21 * i11 / l22
    i20 = -(l20 + l21 * i10) / l22
    # W = L^-1 D, M = W J
    w10, w11 = i10 * s0, i11 * s1
    w20, w21, w22 = i20 * s0, i21 * s1, i22 * s2
    M = np.array([[s0, 0.0, 0.0], [w10, w11, 0.0], [w20, w21, w22]]) @ J
    A0, A1, A2 = A.tolist()
    a = [s0 * A0, w10 * A0 + w11 * A1, w20 * A0 + w21 * A1 + w22 * A2]
    if not math.isfinite(a[0] + a[1] + a[2]):
        return None
    return M, a


def _ellipsoid_guess3(
    M: np.ndarray, a: list[float], lo: np.ndarray, hi: np.ndarray, span: np.ndarray
) -> tuple[list[float], float, np.ndarray]:
    """Fit an ellipsoid to the zonotope (centre, second moments, width along a), intersect
    the ray s a with it: returns (outward normal y with y.a = 1, exit s, ahat M)."""
    a0, a1, a2 = a
    an = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    h0, h1, h2 = a0 / an, a1 / an, a2 / an
    along = np.array([h0, h1, h2]) @ M
    w = 0.5 * span
    c0, c1, c2 = (M @ (0.5 * (hi + lo))).tolist()
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = ((M * (w * w)) @ M.T).tolist()
    zeta = float(np.abs(along) @ w)
    quad = (
        h0 * (p00 * h0 + p01 * h1 + p02 * h2)
        + h1 * (p01 * h0 + p11 * h1 + p12 * h2)
        + h2 * (p02 * h0 + p12 * h1 + p22 * h2)
    )
    fallback = ([a0 / (an * an), a1 / (an * an), a2 / (an * an)], 0.0, along)
    if not (zeta > 0.0 and quad > 0.0):
        return fallback
    # Q = (kappa P)^-1 by cofactors (P symmetric positive definite).
    m00 = p11 * p22 - p12 * p12
    m01 = p02 * p12 - p01 * p22
    m02 = p01 * p12 - p02 * p11
    m11 = p00 * p22 - p02 * p02
    m12 = p01 * p02 - p00 * p12
    m22 = p00 * p11 - p01 * p01
    det = p00 * m00 + p01 * m01 + p02 * m02
    if not det > 0.0:
        return fallback
    f = quad / (zeta * zeta * det)
    q00, q01, q02, q11, q12, q22 = m00 * f, m01 * f, m02 * f, m11 * f, m12 * f, m22 * f
    Qa0 = q00 * a0 + q01 * a1 + q02 * a2
    Qa1 = q01 * a0 + q11 * a1 + q12 * a2
    Qa2 = q02 * a0 + q12 * a1 + q22 * a2
    Qc0 = q00 * c0 + q01 * c1 + q02 * c2
    Qc1 = q01 * c0 + q11 * c1 + q12 * c2
    Qc2 = q02 * c0 + q12 * c1 + q22 * c2
    aQa = a0 * Qa0 + a1 * Qa1 + a2 * Qa2
    aQc = a0 * Qc0 + a1 * Qc1 + a2 * Qc2
    cQc = c0 * Qc0 + c1 * Qc1 + c2 * Qc2
    disc = aQc * aQc - aQa * (cQc - 1.0)
    s = (aQc + math.sqrt(disc)) / aQa if disc > 0.0 else aQc / aQa
    y0, y1, y2 = s * Qa0 - Qc0, s * Qa1 - Qc1, s * Qa2 - Qc2
    ya = y0 * a0 + y1 * a1 + y2 * a2
    if not ya > 0.0:
        return fallback
    return [y0 / ya, y1 / ya, y2 / ya], s, along


# --------------------------------------------------------------------------------------
# LP: max s s.t. M q = s a, lo <= q <= hi (s uncapped), via min_{y.a=1} h(y)
# --------------------------------------------------------------------------------------


@dataclass
class _Walk:
    q: np.ndarray  # primal LP solution at s_free (off-facet thrusts at bang-bang bounds)
    s_free: float
    y: np.ndarray
    beta: np.ndarray
    on: np.ndarray  # thrusts whose line passes through the optimal vertex
    degenerate: bool  # more than the two basic lines through the vertex: use the QP
    steps: int
    feasible: bool  # q is a feasible LP solution (fast walk) rather than bang-bang only


def _cross(u: list[float], v: list[float]) -> list[float]:
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _dot(u: list[float], v: list[float]) -> float:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _walk3(
    M: np.ndarray,
    a: list[float],
    lo: np.ndarray,
    hi: np.ndarray,
    span: np.ndarray,
    y0: list[float],
    along: np.ndarray,
) -> _Walk:
    """Dual simplex on the 3-row LP: walk vertices {y.g_i = y.g_j = 0, y.a = 1}.

    At a vertex the two basic thrusts and s follow from 3 dot products (the others sit at
    the bound picked by sign(y.g_k)); if a basic thrust is out of its box, move along the
    other basic line, in the direction that drives it to that bound, to the exact
    minimiser of h on that line (long step: every breakpoint crossed flips a thrust).
    """
    n = M.shape[1]
    cn2 = np.einsum("ij,ij->j", M, M)
    beta = np.array(y0) @ M
    ip2 = np.maximum(cn2 - along * along, 1e-300)
    dist2 = beta * beta / ip2
    if n > _CANDIDATE_LINES:
        # The pair of lines with the lowest h among the vertices made by the lines nearest
        # to the guess: one vectorised evaluation that usually lands on the optimum.
        near = np.argpartition(dist2, _CANDIDATE_LINES - 1)[:_CANDIDATE_LINES]
        best = _best_vertex(M[:, near], np.array(a), M, hi + lo, span)
        if best is not None:
            i, j = int(near[best[0]]), int(near[best[1]])
            return _walk3_from(M, a, lo, hi, span, cn2, i, j)
    i, j = (int(v) for v in np.argpartition(dist2, 1)[:2])
    gi, gj = M[:, i].tolist(), M[:, j].tolist()
    if not _good_vertex(gi, gj, a):
        order = np.argsort(dist2).tolist()
        i, gi = order[0], M[:, order[0]].tolist()
        for jj in order[1:]:
            gj = M[:, jj].tolist()
            if _good_vertex(gi, gj, a):
                j = jj
                break
        else:
            return _walk_general(M, a, lo, hi, None, 0)
    return _walk3_from(M, a, lo, hi, span, cn2, i, j)


def _pairs(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All index pairs i < j below k and the flat indices that gather, from a C-ordered
    (3, k) matrix G, the four factors of the cross products g_i x g_j (cached)."""
    p = _PAIRS.get(k)
    if p is None:
        I, Jp = np.triu_indices(k, 1)
        r = np.arange(3)[:, None]
        r1, r2 = (r + 1) % 3, (r + 2) % 3
        take = np.stack([r1 * k + I, r2 * k + Jp, r2 * k + I, r1 * k + Jp])
        p = _PAIRS[k] = (I, Jp, take)
    return p


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _best_vertex(
    G: np.ndarray, a: np.ndarray, M: np.ndarray, hl: np.ndarray, span: np.ndarray
) -> tuple[int, int, float] | None:
    """Of the vertices {y.g_i = y.g_j = 0, y.a = 1} for every pair of columns of G (a C-ordered
    subset of M's columns), the one with the lowest h(y), vectorised: returns (i, j, h)
    with i, j indices into G's columns, or None if no pair makes a vertex. ``hl`` = hi + lo.

    Over all of M's columns this is the LP optimum itself (h is convex and piecewise linear,
    so its minimum over the plane y.a = 1 is at a vertex of the line arrangement). h uses
    max(hi b, lo b) = ((hi + lo) b + (hi - lo) |b|) / 2, two matrix products.
    """
    I, Jp, take = _pairs(G.shape[1])
    X = G.take(take)
    C = X[0] * X[1] - X[2] * X[3]  # g_i x g_j, (3, pairs)
    ca = a @ C
    ok = ca * ca > (1e-24 * float(a @ a)) * np.einsum("ij,ij->j", C, C)  # as _good_vertex
    if not ok.all():
        if not ok.any():
            return None
        C, ca, I, Jp = C[:, ok], ca[ok], I[ok], Jp[ok]
    B = (C / ca).T @ M
    H = B @ hl + np.abs(B) @ span
    k = int(H.argmin())
    return int(I[k]), int(Jp[k]), 0.5 * float(H[k])


def _walk3_from(
    M: np.ndarray,
    a: list[float],
    lo: np.ndarray,
    hi: np.ndarray,
    span: np.ndarray,
    cn2: np.ndarray,
    i: int,
    j: int,
) -> _Walk:
    """The vertex walk of :func:`_walk3` from the vertex of lines i and j."""
    n = M.shape[1]
    gi, gj = M[:, i].tolist(), M[:, j].tolist()
    s_prev = math.inf
    stalls = 0
    steps = 0
    while True:
        cij = _cross(gi, gj)
        ca = _dot(cij, a)
        y = [cij[0] / ca, cij[1] / ca, cij[2] / ca]
        beta = np.array(y) @ M
        beta[i] = 0.0
        beta[j] = 0.0
        q = np.where(beta > 0.0, hi, lo)
        q[i] = 0.0
        q[j] = 0.0
        rhs = (M @ q).tolist()
        s = _dot(y, rhs)
        cja = _cross(gj, a)
        cia = _cross(gi, a)
        qi = -_dot(rhs, cja) / _dot(gi, cja)
        qj = -_dot(rhs, cia) / _dot(gj, cia)
        lo_i, hi_i, lo_j, hi_j = float(lo[i]), float(hi[i]), float(lo[j]), float(hi[j])
        tol_i, tol_j = 1e-12 * (hi_i - lo_i), 1e-12 * (hi_j - lo_j)
        vi = max(qi - hi_i, lo_i - qi, 0.0) / (hi_i - lo_i + 1e-300)
        vj = max(qj - hi_j, lo_j - qj, 0.0) / (hi_j - lo_j + 1e-300)
        if vi * (hi_i - lo_i) <= tol_i and vj * (hi_j - lo_j) <= tol_j:
            q[i] = min(max(qi, lo_i), hi_i)
            q[j] = min(max(qj, lo_j), hi_j)
            # |beta_k| <= tol |y| |g_k|, squared (the same test as _on_lines)
            on = beta * beta <= (_ON_LINE_TOL * _ON_LINE_TOL * _dot(y, y)) * cn2
            on[i] = on[j] = True
            degenerate = int(np.count_nonzero(on)) > 2
            return _Walk(q, s, np.array(y), beta, on, degenerate, steps, True)
        if s >= s_prev * (1.0 - 1e-14):
            stalls += 1
        else:
            stalls = 0
        if stalls >= 2 or steps > 4 * n + 20:
            # Degenerate vertex (several lines through it): the careful walk takes over.
            on = _on_lines(beta, np.array(y), np.sqrt(cn2))
            on[i] = on[j] = True
            return _walk_general(M, a, lo, hi, (np.array(y), beta, on), steps)
        s_prev = s
        # Leaving thrust p (the more violated), staying on the line of o.
        if vi >= vj:
            qp, gp, o, go, d = qi, gi, j, gj, cja
            bound = hi_i if qi > hi_i else lo_i
        else:
            qp, gp, o, go, d = qj, gj, i, gi, cia
            bound = hi_j if qj > hi_j else lo_j
        gam_p = _dot(d, gp)
        if (gam_p > 0.0) != (qp > bound):
            d = [-d[0], -d[1], -d[2]]
            gam_p = -gam_p
        slope0 = (bound - qp) * gam_p  # < 0: h decreases along d
        gamma = np.array(d) @ M
        gamma[o] = 0.0
        bg = beta * gamma
        idx = np.flatnonzero(bg < 0.0)
        if idx.size == 0:
            return _walk_general(M, a, lo, hi, None, steps)
        gk = gamma[idx]
        t = beta[idx] / gk  # minus the crossing points: sort descending
        order = np.argsort(-t)
        cum = np.cumsum((span[idx] * np.abs(gk))[order])
        m = int(cum.searchsorted(-slope0))
        if m >= idx.size:
            return _walk_general(M, a, lo, hi, None, steps)
        enter = int(idx[order[m]])
        steps += 1
        i, gi = o, go
        j, gj = enter, M[:, enter].tolist()
        if not _good_vertex(gi, gj, a):
            return _walk_general(M, a, lo, hi, None, steps)


def _good_vertex(g1: list[float], g2: list[float], a: list[float]) -> bool:
    c = _cross(g1, g2)
    cn = math.sqrt(_dot(c, c))
    return cn > 0.0 and abs(_dot(c, a)) > 1e-12 * cn * math.sqrt(_dot(a, a))


def _walk_general(
    M: np.ndarray,
    a: list[float] | np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    steps: int,
) -> _Walk:
    a_np = np.asarray(a, dtype=float)
    y, beta, on, s_free, more = _max_scale(M, a_np, lo, hi, start)
    q = np.where(beta > 0.0, hi, lo)
    q[on] = 0.0
    return _Walk(q, s_free, y, beta, on, True, steps + more, False)


def _max_scale(
    M: np.ndarray,
    a: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
    """Robust walk for any rank and degenerate vertices.

    Returns (y, beta = y M, on-facet mask, s_free = h(y), steps) at the optimal dual y.
    """
    r, n = M.shape
    span = hi - lo
    col_norm = np.sqrt(np.einsum("ij,ij->j", M, M))
    aa = float(a @ a)
    if r == 1:
        y = a / aa
        beta = y @ M
        on = np.abs(beta) <= _ON_LINE_TOL * abs(y[0]) * col_norm
        return y, beta, on, _support(beta, on, lo, hi), 0

    steps = 0
    if r == 2:
        # The plane y.a = 1 is a line: one exact line search (both directions) is enough.
        y = a / aa
        beta = y @ M
        d = np.array([-a[1], a[0]]) / math.sqrt(aa)
        res = None
        for sign in (1.0, -1.0):
            res = _line_search(beta, sign * (d @ M), lo, hi, span, np.zeros(n, dtype=bool))
            if res is not None:
                t, enter = res
                y = y + sign * t * d
                beta = y @ M
                steps += 1
                break
        on = _on_lines(beta, y, col_norm)
        if res is not None:
            on[enter] = True
            beta[on] = 0.0
        return y, beta, on, _support(beta, on, lo, hi), steps

    if start is None:
        y0, _, along = _ellipsoid_guess3(M, a.tolist(), lo, hi, span)
        y = np.array(y0)
        y, beta, on = _nearest_vertex(M, a, y, y @ M, col_norm)
    else:
        y, beta, on = start
        beta = beta.copy()
        beta[on] = 0.0
    max_steps = 4 * n + 20
    while steps < max_steps:
        Z = np.flatnonzero(on)
        GZ = M[:, Z]
        # Directions along each line through the vertex: +-(g_k x a), unit, inside y.a = 0.
        D = np.empty((Z.size, 3))
        D[:, 0] = GZ[1] * a[2] - GZ[2] * a[1]
        D[:, 1] = GZ[2] * a[0] - GZ[0] * a[2]
        D[:, 2] = GZ[0] * a[1] - GZ[1] * a[0]
        dn = np.sqrt(np.einsum("ij,ij->i", D, D))
        keep = dn > 1e-300
        D = D[keep] / dn[keep, None]
        Zk = Z[keep]
        D = np.vstack([D, -D])
        Zk = np.concatenate([Zk, Zk])
        Gam = D @ M  # (2|Z|, n): d(beta)/dt along each direction
        # Directional derivative of h: off-facet thrusts stay at their bang-bang bound,
        # on-facet thrusts take the bound that the direction pushes them to.
        qbang = np.where(beta > 0.0, hi, lo)
        Qp = np.where(on[None, :], np.where(Gam > 0.0, hi, lo), qbang[None, :])
        slope = np.einsum("ij,ij->i", Qp, Gam)
        scale = np.abs(Gam) @ span
        rel = slope / np.maximum(scale, 1e-300)
        k = int(np.argmin(rel))
        if rel[k] >= -_SLOPE_TOL:
            break  # no descent direction along any line: optimal vertex
        res = _line_search(beta, Gam[k], lo, hi, span, on)
        if res is None:  # cannot happen for a bounded problem; stop with what we have
            break
        _, enter = res
        steps += 1
        y_new = _vertex(M[:, Zk[k]], M[:, enter], a)
        y = y + res[0] * D[k] if y_new is None else y_new
        beta = y @ M
        on = _on_lines(beta, y, col_norm)
        on[Zk[k]] = True
        on[enter] = True
        beta[on] = 0.0
    return y, beta, on, _support(beta, on, lo, hi), steps


def _support(beta: np.ndarray, on: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    b = np.where(on, 0.0, beta)
    return float(np.maximum(hi * b, lo * b).sum())


def _on_lines(beta: np.ndarray, y: np.ndarray, col_norm: np.ndarray) -> np.ndarray:
    return np.abs(beta) <= _ON_LINE_TOL * float(np.sqrt(y @ y)) * col_norm


def _vertex(g1: np.ndarray, g2: np.ndarray, a: np.ndarray) -> np.ndarray | None:
    """The point y with y.g1 = y.g2 = 0, y.a = 1 (None if the lines are parallel)."""
    c = np.array(_cross(g1.tolist(), g2.tolist()))
    ca = float(c @ a)
    cn = float(np.sqrt(c @ c))
    if cn == 0.0 or abs(ca) <= 1e-13 * cn * float(np.sqrt(a @ a)):
        return None
    return c / ca


def _nearest_vertex(
    M: np.ndarray, a: np.ndarray, y: np.ndarray, beta: np.ndarray, col_norm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex of the arrangement made by the two lines nearest to y (within y.a = 1)."""
    ahat = a / math.sqrt(float(a @ a))
    along = ahat @ M
    in_plane = np.sqrt(np.maximum(col_norm * col_norm - along * along, 0.0))
    dist = np.where(
        in_plane > 1e-12 * col_norm, np.abs(beta) / np.maximum(in_plane, 1e-300), np.inf
    )
    order = np.argsort(dist)
    i = int(order[0])
    for j in order[1:]:
        v = _vertex(M[:, i], M[:, j], a)
        if v is not None:
            beta_v = v @ M
            on = _on_lines(beta_v, v, col_norm)
            on[i] = on[j] = True
            beta_v[on] = 0.0
            return v, beta_v, on
    # All lines parallel to the first one (cannot happen with rank 3); stay on a line.
    on = np.zeros(M.shape[1], dtype=bool)
    return y, beta, on


def _line_search(
    beta: np.ndarray,
    gamma: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    span: np.ndarray,
    on: np.ndarray,
) -> tuple[float, int] | None:
    """Exact minimiser t > 0 of h(y + t d), with beta = y M, gamma = d M.

    h is piecewise linear in t; its slope rises by span_k |gamma_k| where beta_k + t gamma_k
    changes sign. Returns (t, index whose line is reached) or None if h does not descend.
    """
    qp = np.where(on, np.where(gamma > 0.0, hi, lo), np.where(beta > 0.0, hi, lo))
    slope0 = float(qp @ gamma)
    if slope0 >= 0.0:
        return None
    cross = (~on) & (beta * gamma < 0.0)
    idx = np.flatnonzero(cross)
    if idx.size == 0:
        return None
    t = -beta[idx] / gamma[idx]
    order = np.argsort(t)
    inc = (span[idx] * np.abs(gamma[idx]))[order]
    cum = slope0 + np.cumsum(inc)
    if cum[-1] < 0.0:
        return None
    m = int(np.argmax(cum >= 0.0))  # cum increases: the first breakpoint where h turns up
    k = int(order[m])
    return float(t[k]), int(idx[k])


# --------------------------------------------------------------------------------------
# Least norm: min |q|^2 s.t. E q = e, lo <= q <= hi
# --------------------------------------------------------------------------------------


def _facet_solution(
    M: np.ndarray,
    a: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    y: np.ndarray,
    beta: np.ndarray,
    on: np.ndarray,
    s: float,
    q_start: np.ndarray | None = None,
) -> tuple[np.ndarray, int, bool]:
    """Least-norm q with M q = s a when s is the LP optimum with dual y.

    Thrusts off the facet (y.g_k != 0) sit at their bang-bang bound in every solution;
    the rest solve a least-norm problem in the plane orthogonal to y. ``q_start``, if
    given, is a feasible LP solution (used if Newton stalls).
    """
    q = np.where(beta > 0.0, hi, lo)
    Z = np.flatnonzero(on)
    if Z.size == 0:
        return q, 0, True
    q[Z] = 0.0
    b = s * a - M @ q
    GZ = M[:, Z]
    # Project out y (the facet normal): the system is consistent only in y's complement.
    P = np.linalg.svd(y[None, :])[2][1:]
    E = P @ GZ
    e = P @ b
    Ue, Se, Ve = np.linalg.svd(E, full_matrices=False)
    k = int(np.count_nonzero(Se > _RANK_TOL * Se[0])) if Se.size and Se[0] > 0 else 0
    if k == 0:
        return q, 0, True
    Er = Ve[:k]
    er = (Ue[:, :k].T @ e) / Se[:k]
    loz, hiz = lo[Z], hi[Z]
    qz, iters, ok, _ = _least_norm(Er, er, loz, hiz, er.copy())
    if not ok and q_start is not None:
        qz, it2, ok = _primal_active_set(Er, er, loz, hiz, q_start[Z])
        iters += it2
    q[Z] = qz
    return q, iters, ok


def _psi_sum(t: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """sum_k psi_k(t_k), psi_k' = clip(., lo_k, hi_k), psi_k(0) = 0."""
    c = np.minimum(np.maximum(t, lo), hi)
    return float((c * (t - 0.5 * c)).sum())


def _least_norm(
    E: np.ndarray,
    e: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    lam: np.ndarray,
    max_iter: int = 40,
) -> tuple[np.ndarray, int, bool, np.ndarray]:
    """Semismooth Newton on the dual of min |x|^2/2, E x = e, lo <= x <= hi.

    E has orthonormal rows (k <= 3). The dual, max e.lam - sum psi_k((E^T lam)_k) with
    psi_k' = clip(., lo_k, hi_k), is concave and piecewise quadratic; a Newton step on the
    current free set solves it exactly once the clipped set is right, and an exact line
    search keeps it ascending otherwise. At the answer x = clip(E^T lam) and E x = e to a
    relative 1e-12 (or 1e-14 of the largest limit): that is the KKT
    system, so x is the unique least-norm thrust.
    Returns (x, iterations, converged, lam); lam can warm-start another call.
    """
    # Relative to the demand, with a floor at the rounding level of the thrusts themselves.
    tol = _KKT_TOL * math.sqrt(float(e @ e)) + 1e-14 * max(float(hi.max()), float(-lo.min()))
    t = lam @ E
    x = np.minimum(np.maximum(t, lo), hi)
    g = e - E @ x
    gn = math.sqrt(float(g @ g))
    dual = None
    for it in range(max_iter):
        if gn <= tol:
            if gn > 1e-4 * tol:
                # Polish: one more Newton step on the (now right) free set takes the
                # residual to rounding level, which matters when rows of J are tiny.
                EF = E[:, x == t]
                lam1 = lam + _solve_psd(EF @ EF.T, g)
                t1 = lam1 @ E
                x1 = np.minimum(np.maximum(t1, lo), hi)
                g1 = e - E @ x1
                if float(g1 @ g1) < gn * gn:
                    return x1, it + 1, True, lam1
            return x, it, True, lam
        EF = E[:, x == t]  # the free set: E^T lam inside its box
        dlam = _solve_psd(EF @ EF.T, g)
        lam1 = lam + dlam
        t1 = lam1 @ E
        x1 = np.minimum(np.maximum(t1, lo), hi)
        g1 = e - E @ x1
        gn1 = math.sqrt(float(g1 @ g1))
        if gn1 > tol:
            if dual is None:
                dual = float(e @ lam) - float(x @ (t - 0.5 * x))
            dual1 = float(e @ lam1) - float(x1 @ (t1 - 0.5 * x1))
            if not dual1 >= dual + 1e-4 * float(g @ dlam):
                alpha = _exact_dual_step(E, e, t, dlam, lo, hi)
                if alpha is None:
                    return x, it, False, lam
                lam1 = lam + alpha * dlam
                t1 = lam1 @ E
                x1 = np.minimum(np.maximum(t1, lo), hi)
                g1 = e - E @ x1
                gn1 = math.sqrt(float(g1 @ g1))
                dual1 = float(e @ lam1) - float(x1 @ (t1 - 0.5 * x1))
            dual = dual1
        lam, t, x, g, gn = lam1, t1, x1, g1, gn1
    return x, max_iter, gn <= tol, lam


def _solve_psd(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(H + 1e-12 I)^-1 g for a small symmetric positive semi-definite H (eigenvalues
    <= 1 here); 3x3 by an inline Cholesky, which is much cheaper than a LAPACK call."""
    if H.shape[0] != 3:
        return np.linalg.solve(H + 1e-12 * np.eye(H.shape[0]), g)
    (h00, h01, h02), (_, h11, h12), (_, _, h22) = H.tolist()
    g0, g1, g2 = g.tolist()
    l00 = math.sqrt(h00 + 1e-12)
    l10 = h01 / l00
    l20 = h02 / l00
    l11 = math.sqrt(max(h11 + 1e-12 - l10 * l10, 1e-300))
    l21 = (h12 - l20 * l10) / l11
    l22 = math.sqrt(max(h22 + 1e-12 - l20 * l20 - l21 * l21, 1e-300))
    z0 = g0 / l00
    z1 = (g1 - l10 * z0) / l11
    z2 = (g2 - l20 * z0 - l21 * z1) / l22
    x2 = z2 / l22
    x1 = (z1 - l21 * x2) / l11
    x0 = (z0 - l10 * x1 - l20 * x2) / l00
    return np.array([x0, x1, x2])


def _exact_dual_step(
    E: np.ndarray, e: np.ndarray, t: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> float | None:
    """alpha > 0 maximising the dual along d: root of the decreasing piecewise-linear
    phi'(alpha) = e.d - sum_k tau_k clip(t_k + alpha tau_k)."""
    tau = d @ E
    ed = float(e @ d)
    with np.errstate(divide="ignore", invalid="ignore"):
        bp = np.concatenate([(lo - t) / tau, (hi - t) / tau])
    bp = np.unique(bp[np.isfinite(bp) & (bp > 0.0)])
    if bp.size == 0:
        return None
    vals = ed - (np.minimum(np.maximum(t[None, :] + bp[:, None] * tau[None, :], lo), hi) @ tau)
    if vals[-1] > 0.0:
        return None
    m = int(np.argmax(vals <= 0.0))  # phi' decreases: first breakpoint past the root
    a1 = bp[m]
    v1 = vals[m]
    a0 = bp[m - 1] if m > 0 else 0.0
    v0 = vals[m - 1] if m > 0 else ed - float(np.minimum(np.maximum(t, lo), hi) @ tau)
    if v0 - v1 <= 0.0:
        return float(a1)
    return float(a0 + (a1 - a0) * v0 / (v0 - v1))


def _primal_active_set(
    E: np.ndarray, e: np.ndarray, lo: np.ndarray, hi: np.ndarray, x0: np.ndarray
) -> tuple[np.ndarray, int, bool]:
    """Exact primal active-set method for min |x|^2/2, E x = e, box, from feasible x0."""
    p = E.shape[1]
    k = E.shape[0]
    x = np.minimum(np.maximum(x0, lo), hi)
    span = np.maximum(hi - lo, 1e-300)
    at_hi = x >= hi - 1e-13 * span
    at_lo = (~at_hi) & (x <= lo + 1e-13 * span)
    work = at_hi | at_lo
    # The working set must leave E's free columns with full row rank: free greedily.
    while True:
        F = ~work
        if np.count_nonzero(F) >= k and np.linalg.matrix_rank(E[:, F]) >= k:
            break
        cand = np.flatnonzero(work)
        if cand.size == 0:
            break
        if np.count_nonzero(F) == 0:
            work[cand[0]] = False
            continue
        Q = np.linalg.qr(E[:, F])[0]
        res = E[:, cand] - Q @ (Q.T @ E[:, cand])
        work[cand[int(np.argmax(np.einsum("ij,ij->j", res, res)))]] = False
    scale = max(float(np.max(hi)), float(-np.min(lo)), 1e-300)
    it = 0
    for it in range(1, 4 * p + 20):  # noqa: B007
        F = ~work
        EF = E[:, F]
        rhs = e - E[:, work] @ x[work]
        lam = np.linalg.lstsq(EF @ EF.T, rhs, rcond=None)[0]
        xF = lam @ EF
        step = xF - x[F]
        if float(np.max(np.abs(step), initial=0.0)) <= 1e-13 * scale:
            z = lam @ E
            mult = np.where(x >= hi, z - hi, lo - z)
            mult = np.where(work, mult, np.inf)
            j = int(np.argmin(mult))
            if mult[j] >= -1e-11 * scale:
                return x, it, True
            work[j] = False
            continue
        xf = x[F]
        lof, hif = lo[F], hi[F]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(
                step > 1e-15 * scale,
                (hif - xf) / step,
                np.where(step < -1e-15 * scale, (lof - xf) / step, np.inf),
            )
        jf = int(np.argmin(ratio))
        alpha = min(1.0, max(float(ratio[jf]), 0.0))
        x[F] = xf + alpha * step
        if alpha < 1.0:
            jj = int(np.flatnonzero(F)[jf])
            x[jj] = hi[jj] if step[jf] > 0 else lo[jj]
            work[jj] = True
    return np.minimum(np.maximum(x, lo), hi), it, False


# --------------------------------------------------------------------------------------
# Many demands for one swarm at once (vectorised)
# --------------------------------------------------------------------------------------


@dataclass
class BatchAllocation:
    """:func:`allocate_optimal_batch`'s answer for m demands: row k is what
    ``allocate_optimal`` returns for demand k (``thrust_n``, ``scale``, ``raw_thrust_n``);
    ``path[k]`` is ``"pinv"``, ``"facet"``, ``"inside"`` (solved in the vectorised path) or
    ``"single"`` (handed to :func:`allocate_optimal`: a degenerate vertex, a Newton solve
    that did not settle, or inputs the vectorised path does not take)."""

    thrust_n: np.ndarray  # (m, n)
    scale: np.ndarray  # (m,)
    raw_thrust_n: np.ndarray  # (m, n)
    path: list[str]


_BATCH_CHUNK = 128  # demands per block: bounds the (block, facets) work arrays
_BATCH_NEWTON = 12  # vectorised Newton steps before the remaining demands go one by one


def allocate_optimal_batch(
    J: np.ndarray,
    demands_body: np.ndarray,
    forward_limit_n: np.ndarray,
    reverse_limit_n: np.ndarray,
) -> BatchAllocation:
    """:func:`allocate_optimal` for m demands (rows of ``demands_body``) and one swarm,
    vectorised: the same s and, to rounding, the same least-norm thrusts.

    Exact allocator (beyond the paper; compare eq. 8). With one J and one set of limits the
    reachable set Z is fixed: its facets (one per pair of vessels, both signs, normal
    c = g_i x g_j in the whitened frame) and their support values h(c) are computed once,
    and a demand a reaches s_free = 1 / max_c (c.a / h(c)) (the gauge of Z), one matrix
    product for the whole batch. Saturated demands then take the facet's bang-bang thrusts
    and the two basic ones from three dot products; reachable demands take the least-norm
    thrust from a semismooth Newton method run on all of them at once. A demand whose
    vertex is degenerate, or whose Newton solve does not settle in a few steps, is solved by
    :func:`allocate_optimal` alone (``path = "single"``).

    >>> J = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 0.0]]) / 100.0
    >>> A = np.array([[10.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    >>> b = allocate_optimal_batch(J, A, np.full(3, 400.0), np.full(3, 400.0))
    >>> b.scale.round(12).tolist(), b.path
    ([0.8, 1.0, 1.0], ['facet', 'pinv', 'single'])
    >>> (b.thrust_n[0].round(6) + 0.0).tolist()
    [400.0, 400.0, 0.0]
    """
    J = np.asarray(J, dtype=float)
    D = np.asarray(demands_body, dtype=float)
    hi = np.asarray(forward_limit_n, dtype=float).reshape(-1)
    lo = -np.asarray(reverse_limit_n, dtype=float).reshape(-1)
    if D.ndim != 2 or J.ndim != 2 or D.shape[1] != J.shape[0]:
        raise ValueError("J must be (k, n), demands (m, k), limits (n,)")
    if hi.shape != lo.shape or hi.shape[0] != J.shape[1]:
        raise ValueError("J must be (k, n), demands (m, k), limits (n,)")
    m, n = D.shape[0], J.shape[1]
    out = BatchAllocation(np.zeros((m, n)), np.ones(m), np.zeros((m, n)), ["single"] * m)
    span = hi - lo
    white = None
    if (
        J.shape[0] == 3
        and n >= 2
        and m > 0
        and math.isfinite(float(span.sum()) + float(D.sum()))
        and float(hi.min()) >= 0.0
        and float(lo.max()) <= 0.0
    ):
        white = _whiten3(J, np.zeros(3))
    if white is None:
        for k in range(m):
            _store(out, k, allocate_optimal(J, D[k], hi, -lo), "single")
        return out
    M = white[0]
    W = M @ np.linalg.pinv(J)  # the whitening: a = W A (M = W J, J full row rank here)
    facets = _facets(M, lo, hi, span)
    for start in range(0, m, _BATCH_CHUNK):
        _batch_block(out, J, D, start, min(start + _BATCH_CHUNK, m), M, W, lo, hi, span, facets)
    return out


def _store(out: BatchAllocation, k: int, r: AllocationResult, path: str) -> None:
    out.thrust_n[k] = r.thrust_n
    out.scale[k] = r.scale
    out.raw_thrust_n[k] = r.raw_thrust_n
    out.path[k] = path


def _facets(
    M: np.ndarray, lo: np.ndarray, hi: np.ndarray, span: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Facet normals of Z = {M q : q in box} (both signs of g_i x g_j, parallel pairs
    dropped) as (C (3, 2P), C / h(C) (3, 2P), i (2P,), j (2P,))."""
    I, Jp, take = _pairs(M.shape[1])
    X = np.ascontiguousarray(M).take(take)
    C = X[0] * X[1] - X[2] * X[3]
    cn2 = np.einsum("ij,ij->j", M, M)
    ok = np.einsum("ij,ij->j", C, C) > 1e-24 * cn2[I] * cn2[Jp]
    C, I, Jp = C[:, ok], I[ok], Jp[ok]
    B = C.T @ M
    hl = B @ (hi + lo)
    ha = np.abs(B) @ span
    h = 0.5 * np.concatenate([ha + hl, ha - hl])  # h(c), h(-c)
    C2 = np.hstack([C, -C])
    # c / h(c); a facet through the origin (h = 0: some limit is 0) gets a huge factor, so a
    # demand pointing out of it has a huge gauge (s ~ 0) and goes to the single path.
    Ch = C2 * np.where(h > 0.0, 1.0 / np.maximum(h, 1e-300), 1e300)
    return C2, Ch, np.concatenate([I, I]), np.concatenate([Jp, Jp])


def _batch_block(
    out: BatchAllocation,
    J: np.ndarray,
    D: np.ndarray,
    k0: int,
    k1: int,
    M: np.ndarray,
    W: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    span: np.ndarray,
    facets: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    a = D[k0:k1] @ W.T  # whitened demands (b, 3)
    raw = a @ M  # J+ A
    out.raw_thrust_n[k0:k1] = raw
    nonzero = np.any(D[k0:k1] != 0.0, axis=1)
    fits = nonzero & np.all((raw <= hi) & (raw >= lo), axis=1)
    out.thrust_n[k0:k1][fits] = raw[fits]
    for k in np.flatnonzero(fits):
        out.path[k0 + int(k)] = "pinv"
    rest = np.flatnonzero(nonzero & ~fits)
    zero = np.flatnonzero(~nonzero)
    for k in zero:  # A = 0: allocate_optimal's answer (q = 0, s = 1)
        _store(out, k0 + int(k), allocate_optimal(J, D[k0 + int(k)], hi, -lo), "single")
    if rest.size == 0:
        return
    Ch = facets[1]
    ar = a[rest]
    # c.a / h(c) for every facet: the gauge of a is the largest. einsum, not matmul: an inner
    # dimension of 3 gains nothing from BLAS, whose threads only contend on a busy machine.
    ratio = np.einsum("ki,ip->kp", ar, Ch)
    f = ratio.argmax(axis=1)
    g = ratio[np.arange(rest.size), f]
    good = np.isfinite(g) & (g > 0.0) & (g < 1e200)
    s_free = np.where(good, 1.0 / np.where(good, g, 1.0), 0.0)
    sat = good & (s_free < 1.0)
    inside = good & ~sat
    single = list(rest[~good])
    if sat.any():
        single += _batch_facet(out, k0, rest[sat], ar[sat], f[sat], M, lo, hi, span, facets)
    if inside.any():
        single += _batch_inside(out, k0, rest[inside], ar[inside], M, lo, hi)
    for k in single:
        _store(out, k0 + int(k), allocate_optimal(J, D[k0 + int(k)], hi, -lo), "single")


def _batch_facet(
    out: BatchAllocation,
    k0: int,
    idx: np.ndarray,
    a: np.ndarray,
    f: np.ndarray,
    M: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    span: np.ndarray,
    facets: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> list[int]:
    """Saturated demands: the thrusts at the optimal vertex (basis {i, j}, y = c / c.a);
    returns the rows (of idx) left to the single-demand path."""
    C, _, fi, fj = facets
    b = idx.size
    rows = np.arange(b)
    c = C[:, f].T  # (b, 3)
    y = c / np.einsum("ij,ij->i", c, a)[:, None]
    beta = y @ M
    i, j = fi[f], fj[f]
    cn2 = np.einsum("ij,ij->j", M, M)
    on = beta * beta <= (_ON_LINE_TOL * _ON_LINE_TOL) * np.einsum("ij,ij->i", y, y)[:, None] * cn2
    on[rows, i] = True
    on[rows, j] = True
    degenerate = on.sum(axis=1) > 2
    q = np.where(beta > 0.0, hi, lo)
    q[rows, i] = 0.0
    q[rows, j] = 0.0
    rhs = q @ M.T  # (b, 3)
    s = np.einsum("ij,ij->i", y, rhs)
    gi, gj = M[:, i].T, M[:, j].T
    cja, cia = np.cross(gj, a), np.cross(gi, a)
    qi = -np.einsum("ij,ij->i", rhs, cja) / np.einsum("ij,ij->i", gi, cja)
    qj = -np.einsum("ij,ij->i", rhs, cia) / np.einsum("ij,ij->i", gj, cia)
    lo_i, hi_i, lo_j, hi_j = lo[i], hi[i], lo[j], hi[j]
    ok = (
        ~degenerate
        & (qi <= hi_i + 1e-12 * span[i])
        & (qi >= lo_i - 1e-12 * span[i])
        & (qj <= hi_j + 1e-12 * span[j])
        & (qj >= lo_j - 1e-12 * span[j])
    )
    q[rows, i] = np.minimum(np.maximum(qi, lo_i), hi_i)
    q[rows, j] = np.minimum(np.maximum(qj, lo_j), hi_j)
    keep = idx[ok]
    out.thrust_n[k0 + keep] = np.minimum(np.maximum(q[ok], lo), hi)
    out.scale[k0 + keep] = np.minimum(np.maximum(s[ok], 0.0), 1.0)
    for k in keep:
        out.path[k0 + int(k)] = "facet"
    return list(idx[~ok])


def _batch_inside(
    out: BatchAllocation,
    k0: int,
    idx: np.ndarray,
    a: np.ndarray,
    M: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> list[int]:
    """Reachable demands (s = 1), J+ A outside the box: least norm q with M q = a by
    semismooth Newton on the dual for all rows at once, the single-demand test of
    :func:`_least_norm` (|M q - a| <= 1e-12 |a| + 1e-14 max limit) as its stop; returns
    the rows left to the single-demand path."""
    b = idx.size
    tol = _KKT_TOL * np.sqrt(np.einsum("ij,ij->i", a, a)) + 1e-14 * max(
        float(hi.max()), float(-lo.min())
    )
    lam = a.copy()
    done = np.zeros(b, dtype=bool)
    q_done = np.zeros((b, M.shape[1]))
    eye = 1e-12 * np.eye(3)
    for _ in range(_BATCH_NEWTON + 1):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        t = lam[act] @ M
        x = np.minimum(np.maximum(t, lo), hi)
        g = a[act] - x @ M.T
        gn = np.sqrt(np.einsum("ij,ij->i", g, g))
        conv = gn <= tol[act]
        if conv.any():
            q_done[act[conv]] = x[conv]
            done[act[conv]] = True
        more = ~conv
        if not more.any():
            break
        act, t, x, g = act[more], t[more], x[more], g[more]
        free = (x == t).astype(float)  # E^T lam inside the box
        H = np.einsum("kn,in,jn->kij", free, M, M) + eye
        lam[act] = lam[act] + np.linalg.solve(H, g[:, :, None])[:, :, 0]
    out.thrust_n[k0 + idx[done]] = q_done[done]
    out.scale[k0 + idx[done]] = 1.0
    for k in idx[done]:
        out.path[k0 + int(k)] = "inside"
    return list(idx[~done])
