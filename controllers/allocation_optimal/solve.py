"""The exact allocator for one demand (beyond the paper; compare eq. 8): :func:`allocate_optimal`
and its branches (pseudo-inverse, LP vertex walk, facet, least norm).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.allocation import AllocationResult
from controllers.allocation_optimal.least_norm import (
    _facet_solution,
    _least_norm,
    _primal_active_set,
)
from controllers.allocation_optimal.tolerances import (
    _ALL_PAIRS_MAX,
    _CANDIDATE_LINES,
    _RANGE_TOL,
    _RANK_TOL,
)
from controllers.allocation_optimal.vertex_walk import (
    _best_vertex,
    _max_scale,
    _Walk,
    _walk3,
    _walk3_from,
)
from controllers.allocation_optimal.whitening import _ellipsoid_guess3, _whiten3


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
