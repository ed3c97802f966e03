"""The LP max s s.t. M q = s a, lo <= q <= hi (s uncapped), solved as min h(y) over y . a = 1
by walking the vertices of the line arrangement (a dual simplex on the 3-row LP).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.allocation_optimal.tolerances import _CANDIDATE_LINES, _ON_LINE_TOL, _SLOPE_TOL
from controllers.allocation_optimal.whitening import _ellipsoid_guess3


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


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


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
        enter = _entering_line(M, beta, span, qp, gp, bound, o, d)
        if enter is None:
            return _walk_general(M, a, lo, hi, None, steps)
        steps += 1
        i, gi = o, go
        j, gj = enter, M[:, enter].tolist()
        if not _good_vertex(gi, gj, a):
            return _walk_general(M, a, lo, hi, None, steps)


def _entering_line(
    M: np.ndarray,
    beta: np.ndarray,
    span: np.ndarray,
    qp: float,
    gp: list[float],
    bound: float,
    o: int,
    d: list[float],
) -> int | None:
    """One long step of the vertex walk: thrust p (at ``qp``, outside its box, ``bound``
    the bound it violates) leaves the basis; moving along the line of ``o`` (direction
    ``+-d``, the one that lowers h), the exact minimiser of h on that line is the
    breakpoint where the accumulated slope changes sign: the line entering there (None if
    there is none: the careful walk takes over)."""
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
        return None
    gk = gamma[idx]
    t = beta[idx] / gk  # minus the crossing points: sort descending
    order = np.argsort(-t)
    cum = np.cumsum((span[idx] * np.abs(gk))[order])
    m = int(cum.searchsorted(-slope0))
    if m >= idx.size:
        return None
    return int(idx[order[m]])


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
    if r == 1:
        y = a / float(a @ a)
        beta = y @ M
        on = np.abs(beta) <= _ON_LINE_TOL * abs(y[0]) * col_norm
        return y, beta, on, _support(beta, on, lo, hi), 0
    if r == 2:
        return _max_scale_plane(M, a, lo, hi, col_norm)
    if start is None:
        y0, _, along = _ellipsoid_guess3(M, a.tolist(), lo, hi, span)
        y = np.array(y0)
        y, beta, on = _nearest_vertex(M, a, y, y @ M, col_norm)
    else:
        y, beta, on = start
        beta = beta.copy()
        beta[on] = 0.0
    steps = 0
    max_steps = 4 * n + 20
    while steps < max_steps:
        step = _descent_step(M, a, lo, hi, span, beta, on)
        if step is None:
            break  # no descent direction along any line: optimal vertex
        t, d, line, enter = step
        steps += 1
        y_new = _vertex(M[:, line], M[:, enter], a)
        y = y + t * d if y_new is None else y_new
        beta = y @ M
        on = _on_lines(beta, y, col_norm)
        on[line] = True
        on[enter] = True
        beta[on] = 0.0
    return y, beta, on, _support(beta, on, lo, hi), steps


def _max_scale_plane(
    M: np.ndarray, a: np.ndarray, lo: np.ndarray, hi: np.ndarray, col_norm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
    """:func:`_max_scale` for two rows: the plane y.a = 1 is a line, one exact line search
    (both directions) is enough."""
    n = M.shape[1]
    span = hi - lo
    aa = float(a @ a)
    steps = 0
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


def _descent_step(
    M: np.ndarray,
    a: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    span: np.ndarray,
    beta: np.ndarray,
    on: np.ndarray,
) -> tuple[float, np.ndarray, int, int] | None:
    """The steepest descent of h along a line through the vertex (3 rows): ``(t, unit
    direction, the line followed, the line entering at the exact minimiser)``, or None at
    the optimal vertex (no descent direction) or for an unbounded line search."""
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
        return None
    res = _line_search(beta, Gam[k], lo, hi, span, on)
    if res is None:  # cannot happen for a bounded problem; stop with what we have
        return None
    return res[0], D[k], int(Zk[k]), res[1]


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
