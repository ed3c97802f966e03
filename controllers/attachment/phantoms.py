"""Phantom points: where they start (NOTES P7), their separation (NOTES P10) and the stacks of
feasible starts of the many-start methods.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.attachment.boundary import _Boundary
from controllers.attachment.pairs import arc_window_m, find_pairs, reach_m
from controllers.hull import ConvexHull


def _pairwise(points: np.ndarray) -> np.ndarray:
    x, y = points[..., 0], points[..., 1]
    dx = x[..., :, None] - x[..., None, :]
    dy = y[..., :, None] - y[..., None, :]
    return np.sqrt(dx * dx + dy * dy)


def pairwise_distances_m(points_m: np.ndarray) -> np.ndarray:
    """Distances between all pairs of points (any leading stack shape): (..., n, n).

    >>> pairwise_distances_m(np.array([[0.0, 0.0], [3.0, 4.0]])).tolist()
    [[0.0, 5.0], [5.0, 0.0]]
    """
    return _pairwise(np.asarray(points_m, dtype=float))


def min_pairwise_distance_m(points_m: np.ndarray) -> float:
    """Smallest distance between two distinct points (inf for fewer than two).

    >>> min_pairwise_distance_m(np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]]))
    1.0
    """
    if len(points_m) < 2:
        return math.inf
    d = pairwise_distances_m(points_m)
    return float(d[np.triu_indices(len(points_m), 1)].min())


# --- the generator -------------------------------------------------------------------------
def initial_phantoms(
    hull: ConvexHull,
    vessel_positions_body_m: np.ndarray,
    vessel_headings_body_rad: np.ndarray,
    cone_half_angle_rad: float,
) -> tuple[np.ndarray, np.ndarray]:
    """NOTES P7: phantom arc positions where the centre->vessel rays meet the hull; thrust
    angles start at the vessels' headings (projected into the achievable cone, NOTES P9).

    >>> from controllers.attachment import DEFAULT_ACHIEVABLE_CONE_RAD as CONE
    >>> s, th = initial_phantoms(ConvexHull.rectangle(3.0, 2.0), np.array([[10.0, 0.0]]),
    ...                          np.array([0.3]), CONE)
    >>> s.tolist(), th.round(6).tolist()
    ([1.0], [2.094395])
    """
    b = _Boundary(hull, cone_half_angle_rad)
    s, e, v = b.locate(np.array([hull.ray_from_centre_param(p)
                                 for p in vessel_positions_body_m], dtype=float))
    th = b.project(e, v, np.asarray(vessel_headings_body_rad, dtype=float))
    return s, np.asarray(wrap_angle_rad(th), dtype=float).reshape(s.shape)


def poses_from_phantoms(hull: ConvexHull, s_m: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
    """Body-frame poses [x_i, y_i, theta_i] of phantoms at arc lengths ``s`` (any stack).

    >>> poses_from_phantoms(ConvexHull.rectangle(3.0, 2.0), np.array([1.0, 3.5]),
    ...                     np.array([np.pi, -np.pi / 2])).round(6).tolist()
    [[1.5, 0.0, 3.141593], [0.0, 1.0, -1.570796]]
    """
    return np.concatenate([hull.points_at(s_m), np.asarray(theta_rad, float)[..., None]], axis=-1)


def spread_phantoms(hull: ConvexHull, s_m: np.ndarray, min_separation_m: float) -> np.ndarray:
    """Push phantoms apart along the boundary until every pair is ``min_separation`` apart
    (keeping their cyclic order); even spacing is the fallback (NOTES P10). Raises
    ValueError if even spacing cannot separate them (the hull is too small for this many
    vessels).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> s = spread_phantoms(h, np.array([1.0, 1.01, 1.02]), 0.5)
    >>> bool(min_pairwise_distance_m(h.points_at(s)) >= 0.5)
    True
    """
    out, ok = _spread_many(hull, np.asarray(s_m, dtype=float)[None], min_separation_m)
    if not ok[0]:
        raise ValueError(f"hull (perimeter {hull.perimeter_m:.2f} m) too small for {len(s_m)} "
                         f"vessels {min_separation_m} m apart")
    return out[0]


def _min_distances(hull: ConvexHull, S: np.ndarray) -> np.ndarray:
    d = _pairwise(hull.points_at(S))
    n = S.shape[-1]
    d[..., np.arange(n), np.arange(n)] = np.inf
    return d.min(axis=(-1, -2)) if n > 1 else np.full(S.shape[:-1], np.inf)


def _separated(hull: ConvexHull, S: np.ndarray, sigma: float,
               window: float | None) -> np.ndarray:
    """Per row of S: is every pair at least sigma apart? (the pairs of
    :mod:`controllers.attachment.pairs` when the hull has an arc window)"""
    pairs = find_pairs(S, hull.perimeter_m, window)
    if pairs.order is None:
        return _min_distances(hull, S) >= sigma
    return np.all(pairs.dist(hull.points_at(S)) >= sigma, axis=(1, 2))


def _spread_many(hull: ConvexHull, S: np.ndarray,
                 sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`spread_phantoms` for each row of S at once; returns (spread S, feasible)."""
    S = np.asarray(S, dtype=float)
    B, n = S.shape
    P = hull.perimeter_m
    window = arc_window_m(hull.vertices_m, reach_m(sigma)) if sigma > 0 else None
    Sw = np.mod(S, P)
    order = np.argsort(Sw, axis=1)
    s = np.take_along_axis(Sw, order, axis=1)
    s_sorted = s.copy()
    result = s.copy()
    done = np.zeros(B, dtype=bool)
    gap = min(P / n, 1.25 * sigma + 1e-6)
    todo = np.arange(B)
    for _ in range(200):
        sep = _separated(hull, s[todo], sigma, window)
        result[todo[sep]] = s[todo[sep]]
        done[todo[sep]] = True
        todo = todo[~sep]
        if todo.size == 0:
            break
        # enforce an arc gap between cyclic neighbours, pushing both sides symmetrically
        t = s[todo]
        for k in range(n):
            a, b = k, (k + 1) % n
            d = np.mod(t[:, b] - t[:, a], P)
            push = np.where(d < gap, (gap - d) / 2.0, 0.0)
            t[:, a] = np.mod(t[:, a] - push, P)
            t[:, b] = np.mod(t[:, b] + push, P)
        s[todo] = t
        gap = min(P / n, gap * 1.02)
    for r in todo:  # even spacing, rotated until it separates
        # the spacing's phase nearest the phantoms (least squares over their cyclic order:
        # the k-th phantom along the boundary goes to start + k P / n, so each stays about
        # where it was; the plain mean of arc positions all round the hull is ~P / 2 and
        # sent every phantom across the hull)
        start = float(np.mod(np.mean(s_sorted[r] - np.arange(n) * P / n), P))
        for shift in np.arange(16) / 16.0:
            even = np.mod(start + (np.arange(n) + shift) * P / n, P)
            if _min_distances(hull, even[None])[0] >= sigma:
                result[r], done[r] = even, True
                break
    out = np.empty_like(result)
    np.put_along_axis(out, order, result, axis=1)
    return out, done


# --- many starts ---------------------------------------------------------------------------
def attachment_starts(
    hull: ConvexHull,
    n_vessels: int,
    count: int,
    cone_half_angle_rad: float,
    min_separation_m: float,
    rng: np.random.Generator,
    *,
    stratified: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` feasible starts (arc lengths, thrust angles), each shaped (count, n).

    ``stratified=True`` (the global method's starts): a quarter are symmetric arrangements
    (evenly spaced phantoms, thrust at the cone's centre or edges, or phantoms on the
    corners), the rest evenly spaced with a stratified rotation and jitter, thrust angles a
    Latin hypercube over each face's cone. ``stratified=False``: independent uniform
    positions and cone angles (the brute-force reference). Every start is spread to sigma
    (NOTES P10) and projected into the achievable cones (NOTES P9); a start that cannot be
    separated is dropped.

    >>> from controllers.attachment import DEFAULT_ACHIEVABLE_CONE_RAD as CONE
    >>> S, TH = attachment_starts(ConvexHull.rectangle(3.0, 2.0), 4, 8, CONE, 0.5,
    ...                           np.random.default_rng(0))
    >>> S.shape, TH.shape
    ((8, 4), (8, 4))
    """
    n, b = n_vessels, _Boundary(hull, cone_half_angle_rad)
    P, cone = b.perimeter, b.cone
    spacing = P / n
    if stratified:
        offsets = (np.arange(count) + rng.random(count)) / max(count, 1) * spacing
        rng.shuffle(offsets)
        jitter = rng.choice([0.0, 0.25, 0.5, 1.0], size=count)
        S = (offsets[:, None] + np.arange(n)[None, :] * spacing
             + jitter[:, None] * (rng.random((count, n)) - 0.5) * spacing)
        U = np.empty((count, n))  # Latin hypercube over the cone, per phantom
        for j in range(n):
            U[:, j] = (rng.permutation(count) + rng.random(count)) / max(count, 1) * 2.0 - 1.0
        for r in range(0, count, 4):  # symmetric arrangements
            pattern = (r // 4) % 4
            if pattern == 0:
                U[r] = 0.0
            elif pattern == 1:
                U[r] = 1.0
            elif pattern == 2:
                U[r] = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
            else:  # phantoms on corners, spread round the polygon
                picks = np.floor(np.arange(n) * b.k / n + rng.integers(b.k)).astype(int) % b.k
                S[r] = b.cum[picks] + np.where(np.arange(n) >= b.k,
                                               rng.random(n) * b.length[picks], 0.0)
                U[r] = rng.choice([-1.0, 1.0], size=n)
    else:
        S = rng.random((count, n)) * P
        U = rng.random((count, n)) * 2.0 - 1.0
    S, keep = _spread_many(hull, S, min_separation_m)
    S, U = S[keep], U[keep]
    S, e, v = b.locate(S)
    # on a corner pick either face at random (the union of cones, NOTES P9)
    face_phi = np.where((v >= 0) & (rng.random(S.shape) < 0.5), b.phi_prev[e], b.phi[e])
    TH = b.project(e, v, face_phi + cone * U)
    return S, np.asarray(wrap_angle_rad(TH), dtype=float).reshape(S.shape)
