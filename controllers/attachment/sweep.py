"""The global method's coordinate sweeps (issue 5), with a large-fleet path (issue 12).

For each phantom in turn the sweep evaluates a few thousand candidate poses with the others
fixed. The general path evaluates each candidate set whole, O(n) per candidate, and checks
sigma against all others; with n = 240 phantoms that is O(n^3) per sweep. The large-fleet
path (V, n >= 24) uses the rank-one form of eq. (3)'s determinant: with N_j = N - k_j k_j^T
(phantom j removed, k = [cos, sin, x sin - y cos]), det(N_j + c c^T) = det N_j +
c^T adj(N_j) c for a candidate column c, O(1) per candidate; and it checks sigma only
against the others within the arc window of :mod:`controllers.attachment.pairs` (the
others further along the boundary are further than sigma). The same candidates and rules;
the values agree to rounding, so the large-fleet path may break an exact tie differently.
"""

from __future__ import annotations

import numpy as np

from controllers.attachment.climb import _Climber
from controllers.attachment.measure import _ADJ9, _COF_A, _COF_B, _COF_C, _COF_D
from controllers.attachment.pairs import _DENSE_BELOW


def _sweep(climber: _Climber, S: np.ndarray, TH: np.ndarray,
           grid: tuple[np.ndarray, ...],
           thetas: int = 9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coordinate sweeps of the global method: for each row of (S, TH) and each phantom
    in turn, move it to the candidate pose that raises the measure most with the others
    fixed, keeping every pair sigma apart (NOTES P9, P10). Candidates: the grid, and the
    points sigma (along the boundary) either side of every other phantom, with
    ``thetas`` angles across the cone there. Returns (s, theta, changed)."""
    bd, ev = climber.boundary, climber.evaluator
    s, e, v = bd.locate(np.asarray(S, dtype=float))
    th = bd.project(e, v, np.asarray(TH, dtype=float))
    pts = bd.points(s, e)
    value, _ = ev.evaluate(pts[..., 0], pts[..., 1], th)
    R, n = s.shape
    u = np.linspace(-1.0, 1.0, thetas) if thetas > 1 else np.zeros(1)
    changed = np.zeros(R, dtype=bool)
    fast = ev.kind == "volume" and n >= _DENSE_BELOW
    for j in range(n):
        cs, cth, cpts = _candidates(climber, grid, s, j, u)
        G = cs.shape[1]
        if fast:
            vals = _rank_one_values(climber, pts, th, j, cpts, cth)
        else:
            X = np.repeat(pts[:, None, :, 0], G, axis=1)
            Y = np.repeat(pts[:, None, :, 1], G, axis=1)
            T = np.repeat(th[:, None, :], G, axis=1)
            X[:, :, j], Y[:, :, j], T[:, :, j] = cpts[..., 0], cpts[..., 1], cth
            vals, _ = ev.evaluate(X, Y, T)  # (R, G)
        if climber.sigma > 0 and n > 1:
            ok = (_clear_near(climber, s, pts, j, cs, cpts) if fast
                  else _clear_all(climber, pts, j, cpts))
            vals = np.where(ok, vals, -np.inf)
        g = np.argmax(vals, axis=1)
        rows = np.arange(R)
        best = vals[rows, g]
        better = best > value * (1.0 + 1e-9)
        if better.any():
            cs_b = np.broadcast_to(cs, (R, G))
            cth_b = np.broadcast_to(cth, (R, G))
            cp_b = np.broadcast_to(cpts, (R, G, 2))
            s[better, j] = cs_b[rows, g][better]
            th[better, j] = cth_b[rows, g][better]
            pts[better, j] = cp_b[rows, g][better]
            value = np.where(better, best, value)
            changed |= better
    return s, th, changed


def _candidates(climber: _Climber, grid: tuple[np.ndarray, ...], s: np.ndarray, j: int,
                u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phantom j's candidates (s, theta, points): the grid, and sigma either side of every
    other phantom with the angles ``u`` across the cone there; (1 or R, G, ...)."""
    bd = climber.boundary
    gs, _, _, gth, gpts = grid
    R, n = s.shape
    cs, cth, cpts = gs[None, :], gth[None, :], gpts[None, :, :]
    if n > 1 and climber.sigma > 0:  # packed against a neighbour, at sigma
        nb = np.delete(s, j, axis=1)
        ns = np.concatenate([nb - climber.sigma * (1 + 1e-6), nb + climber.sigma * (1 + 1e-6)],
                            axis=1)
        ns, ne, nv = bd.locate(np.repeat(ns, len(u), axis=1))
        nth = bd.project(ne, nv, bd.phi[ne] + bd.cone * np.tile(u, ns.shape[1] // len(u)))
        cs = np.concatenate([np.broadcast_to(cs, (R, len(gs))), ns], axis=1)
        cth = np.concatenate([np.broadcast_to(cth, (R, len(gs))), nth], axis=1)
        cpts = np.concatenate([np.broadcast_to(cpts, (R, len(gs), 2)),
                               bd.points(ns, ne)], axis=1)
    return cs, cth, cpts


def _clear_all(climber: _Climber, pts: np.ndarray, j: int, cpts: np.ndarray) -> np.ndarray:
    """Is each candidate at least sigma from every other phantom? (R, G)"""
    others = np.delete(pts, j, axis=1)  # (R, n-1, 2)
    d = cpts[:, :, None, :] - others[:, None, :, :]
    return np.all(d[..., 0] ** 2 + d[..., 1] ** 2 >= climber.sigma**2, axis=-1)


def _clear_near(climber: _Climber, s: np.ndarray, pts: np.ndarray, j: int, cs: np.ndarray,
                cpts: np.ndarray) -> np.ndarray:
    """:func:`_clear_all` checking only the others within the arc window of each candidate
    (all others when the hull has no window)."""
    window = climber.window
    R = s.shape[0]
    m = s.shape[1] - 1
    if window is None:
        return _clear_all(climber, pts, j, np.broadcast_to(cpts, (R,) + cpts.shape[1:]))
    P = climber.boundary.perimeter
    so = np.delete(s, j, axis=1)
    po = np.delete(pts, j, axis=1)
    order = np.argsort(so, axis=1, kind="stable")
    ss = np.take_along_axis(so, order, axis=1)
    w = 1  # any w consecutive others (sorted) span at least the window
    while w < m:
        span = np.roll(ss, -w, axis=1) - ss
        if np.all(np.where(span < 0.0, span + P, span) >= window):
            break
        w += 1
    if 2 * w >= m:
        return _clear_all(climber, pts, j, np.broadcast_to(cpts, (R,) + cpts.shape[1:]))
    csb = np.broadcast_to(cs, (R, cs.shape[1]))
    cpb = np.broadcast_to(cpts, (R,) + cpts.shape[1:])
    ok = np.empty(csb.shape, dtype=bool)
    offsets = np.arange(-w, w)
    sig2 = climber.sigma**2
    for r in range(R):
        at = np.searchsorted(ss[r], csb[r])
        near = po[r, order[r, (at[:, None] + offsets[None, :]) % m]]  # (G, 2w, 2)
        d = cpb[r][:, None, :] - near
        ok[r] = np.all(d[..., 0] ** 2 + d[..., 1] ** 2 >= sig2, axis=-1)
    return ok


def _rank_one_values(climber: _Climber, pts: np.ndarray, th: np.ndarray, j: int,
                     cpts: np.ndarray, cth: np.ndarray) -> np.ndarray:
    """V with phantom j replaced by each candidate, by the rank-one determinant update."""
    c, sn = np.cos(th), np.sin(th)
    K = np.stack([c, sn, pts[..., 0] * sn - pts[..., 1] * c], axis=-2)  # (R, 3, n)
    kj = K[:, :, j]
    Nm = K @ np.swapaxes(K, -1, -2) - kj[:, :, None] * kj[:, None, :]
    Nf = Nm.reshape(Nm.shape[:-2] + (9,))
    cof = Nf[..., _COF_A] * Nf[..., _COF_B] - Nf[..., _COF_C] * Nf[..., _COF_D]
    det = np.sum(Nf[..., :3] * cof[..., :3], axis=-1)
    adj = cof[..., _ADJ9].reshape(cof.shape[:-1] + (3, 3))
    cc, ss = np.cos(cth), np.sin(cth)
    kc = np.stack([cc, ss, cpts[..., 0] * ss - cpts[..., 1] * cc], axis=-1)  # (1|R, G, 3)
    kc = np.broadcast_to(kc, (len(K),) + kc.shape[1:])
    quad = np.einsum("rgi,rij,rgj->rg", kc, adj, kc)
    return np.sqrt(np.maximum(det[:, None] + quad, 0.0)) * climber.evaluator.volume_factor
