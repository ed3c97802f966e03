"""Many demands for one swarm at once (vectorised): :func:`allocate_optimal_batch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.allocation import AllocationResult
from controllers.allocation_optimal.solve import allocate_optimal
from controllers.allocation_optimal.tolerances import _KKT_TOL, _ON_LINE_TOL
from controllers.allocation_optimal.vertex_walk import _pairs
from controllers.allocation_optimal.whitening import _whiten3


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
