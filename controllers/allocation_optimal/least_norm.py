"""Least norm: min |q|^2 s.t. E q = e, lo <= q <= hi (semismooth Newton on the dual, exact
primal active set as the fallback), and the facet solution at s < 1.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.allocation_optimal.tolerances import _KKT_TOL, _RANK_TOL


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
