"""The global method's coordinate sweeps (issue 5), with a large-fleet path (issue 12).

For each phantom in turn the sweep evaluates a few thousand candidate poses with the others
fixed. The general path evaluates each candidate set whole, O(n) per candidate, and checks
sigma against all others; with n = 240 phantoms that is O(n^3) per sweep. The large-fleet
path (V, n >= 24) uses the rank-one form of eq. (3)'s determinant: with N_j = N - k_j k_j^T
(phantom j removed, k = [cos, sin, x sin - y cos]), det(N_j + c c^T) = det N_j +
c^T adj(N_j) c for a candidate column c, O(1) per candidate; and it keeps the candidates,
their products and their sigma conflicts from one phantom to the next, updating them for
the phantom that moved (:func:`_sweep_large`). The same candidates and rules; the values
agree to rounding, so the large-fleet path may break an exact tie differently.
"""

from __future__ import annotations

import numpy as np

from controllers.attachment.climb import _Climber
from controllers.attachment.measure import _COF_A, _COF_B, _COF_C, _COF_D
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
    if ev.kind == "volume" and n >= _DENSE_BELOW:
        return _sweep_large(climber, s, th, pts, value, grid, u)
    changed = np.zeros(R, dtype=bool)
    for j in range(n):
        cs, cth, cpts = _candidates(climber, grid, s, j, u)
        G = cs.shape[1]
        X = np.repeat(pts[:, None, :, 0], G, axis=1)
        Y = np.repeat(pts[:, None, :, 1], G, axis=1)
        T = np.repeat(th[:, None, :], G, axis=1)
        X[:, :, j], Y[:, :, j], T[:, :, j] = cpts[..., 0], cpts[..., 1], cth
        vals, _ = ev.evaluate(X, Y, T)  # (R, G)
        if climber.sigma > 0 and n > 1:
            vals = np.where(_clear_all(climber, pts, j, cpts), vals, -np.inf)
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


def _sweep_large(climber: _Climber, s: np.ndarray, th: np.ndarray, pts: np.ndarray,
                 value: np.ndarray, grid: tuple[np.ndarray, ...],
                 u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_sweep` for V and n >= 24 (issue 12), the same candidates and choices as the
    general path, computed incrementally: the candidates packed against every phantom are
    kept per row and recomputed only for the phantom that moved (phantom j's own are masked
    out, which leaves the others in the general path's order); V by the rank-one update;
    and per candidate the number of phantoms closer than sigma (and the sum of their
    indices), updated when one moves: a candidate keeps sigma for phantom j if it has no
    such phantom, or only j."""
    R, n = s.shape
    U = len(u)
    gs, _, _, gth, gpts = grid
    G0 = len(gs)
    sig_on = climber.sigma > 0 and n > 1
    cs = np.broadcast_to(gs, (R, G0))
    cth = np.broadcast_to(gth, (R, G0))
    cpts = np.broadcast_to(gpts, (R, G0, 2))
    if sig_on:
        ns, nth, npts = _packed(climber, s, u)
        cs = np.concatenate([cs, ns], axis=1)
        cth = np.concatenate([cth, nth], axis=1)
        cpts = np.concatenate([cpts, npts], axis=1)
        cnt, who = _conflicts(climber, cpts, pts)
    prods = _products(cpts, cth)
    rows = np.arange(R)
    changed = np.zeros(R, dtype=bool)
    for j in range(n):
        vals = _rank_one_values(climber, pts, th, j, prods)
        own = G0 + np.concatenate([np.arange(j * U, (j + 1) * U),
                                   np.arange((n + j) * U, (n + j + 1) * U)])
        if sig_on:
            vals = np.where((cnt == 0) | ((cnt == 1) & (who == j)), vals, -np.inf)
            vals[:, own] = -np.inf
        g = np.argmax(vals, axis=1)
        best = vals[rows, g]
        moved = best > value * (1.0 + 1e-9)
        if not moved.any():
            continue
        changed |= moved
        m, gm = rows[moved], g[moved]
        p_old = pts[m, j].copy()
        s[m, j], th[m, j], pts[m, j] = cs[m, gm], cth[m, gm], cpts[m, gm]
        value[m] = best[m]
        if sig_on:  # phantom j's packed candidates follow it; the counts follow it
            for p, sign in ((p_old, -1), (pts[m, j], 1)):
                d = cpts[m] - p[:, None, :]
                near = (d[..., 0] ** 2 + d[..., 1] ** 2 < climber.sigma**2) * sign
                cnt[m] += near
                who[m] += near * j
            ms, mth, mpts = _packed(climber, s[m, j:j + 1], u)
            cs[np.ix_(m, own)], cth[np.ix_(m, own)], cpts[np.ix_(m, own)] = ms, mth, mpts
            cnt[np.ix_(m, own)], who[np.ix_(m, own)] = _conflicts(climber, mpts, pts[m])
            prods[np.ix_(m, own)] = _products(mpts, mth)
    return s, th, changed


def _conflicts(climber: _Climber, cpts: np.ndarray,
               pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate (R, G): how many phantoms are closer than sigma, and the sum of their
    indices (by the general path's formula for the distance)."""
    R, G = cpts.shape[:2]
    cnt = np.zeros((R, G), dtype=np.int64)
    who = np.zeros((R, G), dtype=np.int64)
    idx = np.arange(pts.shape[1])
    step = max(1, 4096 // max(R, 1))
    for a in range(0, G, step):
        d = cpts[:, a:a + step, None, :] - pts[:, None, :, :]
        near = d[..., 0] ** 2 + d[..., 1] ** 2 < climber.sigma**2
        cnt[:, a:a + step] = near.sum(axis=-1)
        who[:, a:a + step] = near @ idx
    return cnt, who


def _packed(climber: _Climber, anchors: np.ndarray,
            u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidates packed at sigma against the ``anchors`` (R, m): sigma behind every
    anchor, then sigma ahead of every anchor, each with the angles ``u`` across the cone
    there; (R, 2 m len(u)) each, points (..., 2). :func:`_candidates` packs with it too."""
    bd = climber.boundary
    ns = np.concatenate([anchors - climber.sigma * (1 + 1e-6),
                         anchors + climber.sigma * (1 + 1e-6)], axis=1)
    ns, ne, nv = bd.locate(np.repeat(ns, len(u), axis=1))
    nth = bd.project(ne, nv, bd.phi[ne] + bd.cone * np.tile(u, ns.shape[1] // len(u)))
    return ns, nth, bd.points(ns, ne)


def _candidates(climber: _Climber, grid: tuple[np.ndarray, ...], s: np.ndarray, j: int,
                u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phantom j's candidates (s, theta, points): the grid, and sigma either side of every
    other phantom with the angles ``u`` across the cone there; (1 or R, G, ...)."""
    gs, _, _, gth, gpts = grid
    R, n = s.shape
    cs, cth, cpts = gs[None, :], gth[None, :], gpts[None, :, :]
    if n > 1 and climber.sigma > 0:  # packed against a neighbour, at sigma
        ns, nth, npts = _packed(climber, np.delete(s, j, axis=1), u)
        cs = np.concatenate([np.broadcast_to(cs, (R, len(gs))), ns], axis=1)
        cth = np.concatenate([np.broadcast_to(cth, (R, len(gs))), nth], axis=1)
        cpts = np.concatenate([np.broadcast_to(cpts, (R, len(gs), 2)), npts], axis=1)
    return cs, cth, cpts


def _clear_all(climber: _Climber, pts: np.ndarray, j: int, cpts: np.ndarray) -> np.ndarray:
    """Is each candidate at least sigma from every other phantom? (R, G)"""
    others = np.delete(pts, j, axis=1)  # (R, n-1, 2)
    d = cpts[:, :, None, :] - others[:, None, :, :]
    return np.all(d[..., 0] ** 2 + d[..., 1] ** 2 >= climber.sigma**2, axis=-1)


def _products(cpts: np.ndarray, cth: np.ndarray) -> np.ndarray:
    """Per candidate the products of its column c = [cos, sin, x sin - y cos] of eq. (3)'s
    J that c^T adj c needs: [c0 c0, 2 c0 c1, 2 c0 c2, c1 c1, 2 c1 c2, c2 c2], (..., 6)."""
    cc, ss = np.cos(cth), np.sin(cth)
    k0, k1, k2 = cc, ss, cpts[..., 0] * ss - cpts[..., 1] * cc
    return np.stack([k0 * k0, 2.0 * k0 * k1, 2.0 * k0 * k2, k1 * k1, 2.0 * k1 * k2, k2 * k2],
                    axis=-1)


def _rank_one_values(climber: _Climber, pts: np.ndarray, th: np.ndarray, j: int,
                     prods: np.ndarray) -> np.ndarray:
    """V with phantom j replaced by each candidate (its :func:`_products`, (R, G, 6)), by
    the rank-one determinant update det(N_j + c c^T) = det N_j + c^T adj(N_j) c."""
    c, sn = np.cos(th), np.sin(th)
    K = np.stack([c, sn, pts[..., 0] * sn - pts[..., 1] * c], axis=-2)  # (R, 3, n)
    kj = K[:, :, j]
    Nm = K @ np.swapaxes(K, -1, -2) - kj[:, :, None] * kj[:, None, :]
    Nf = Nm.reshape(Nm.shape[:-2] + (9,))
    cof = Nf[..., _COF_A] * Nf[..., _COF_B] - Nf[..., _COF_C] * Nf[..., _COF_D]
    det = np.sum(Nf[..., :3] * cof[..., :3], axis=-1)
    quad = (prods @ cof[..., None])[..., 0]  # cof: adj's [00, 01, 02, 11, 12, 22]
    return np.sqrt(np.maximum(det[:, None] + quad, 0.0)) * climber.evaluator.volume_factor
