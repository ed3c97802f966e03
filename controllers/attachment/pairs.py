"""The phantom pairs the separation rule (NOTES P10) has to look at, found by a sort along
the boundary instead of all n^2 pairs (issue 12).

Phantoms live on a closed convex curve. Two boundary points closer than ``reach`` either lie
on the same edge (arc gap = distance), on two edges meeting at a corner of interior angle
alpha (arc gap a + b through the corner, and |p - q| >= (a + b) sin(alpha / 2)), or on two
edges that do not meet, which cannot happen when every such pair of edges is at least
``reach`` apart. When that holds, every pair closer than ``reach`` is within an arc gap
``reach / min sin(alpha / 2)`` of each other, so sorting each phantom set by arc length and
pairing each phantom with the next kw in cyclic order (kw from the sorted gaps) finds every
pair the rule can act on. Per pair the numbers are computed by the same formulas as the
dense n x n form, so the rule's results are the same; hulls where the bound does not hold
(an edge within ``reach`` of a non-adjacent one) and small fleets use the dense form.
"""

from __future__ import annotations

import numpy as np

_DENSE_BELOW = 24  # fewer phantoms than this: the dense n x n form is cheaper
_REACH_MARGIN = 1e-5  # reach = sigma (1 + this): covers "at sigma to 1e-6" (the pin rule)


def _segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    """Distance between two non-crossing segments (the least of the four endpoint-to-segment
    distances)."""
    def point_seg(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        ab = b - a
        t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-300), 0.0, 1.0))
        return float(np.linalg.norm(p - (a + t * ab)))
    return min(point_seg(p0, q0, q1), point_seg(p1, q0, q1), point_seg(q0, p0, p1),
               point_seg(q1, p0, p1))


def arc_window_m(vertices_m: np.ndarray, reach_m: float) -> float | None:
    """The arc gap within which every pair of boundary points closer than ``reach`` lies, or
    None when an edge comes within ``reach`` of an edge it does not meet (no such bound).

    On the 60 m x 40 m barge, sigma = 0.5 m: 0.5 / sin(45 deg).

    >>> rect = np.array([[30.0, -20.0], [30.0, 20.0], [-30.0, 20.0], [-30.0, -20.0]])
    >>> round(arc_window_m(rect, 0.5), 6)
    0.707107
    >>> arc_window_m(np.array([[3.0, -0.1], [3.0, 0.1], [-3.0, 0.1], [-3.0, -0.1]]), 0.5) is None
    True
    """
    v = np.asarray(vertices_m, dtype=float)
    k = len(v)
    nxt = np.roll(v, -1, axis=0)
    for i in range(k):
        for j in range(i + 1, k):
            if j == i + 1 or (i == 0 and j == k - 1):
                continue  # edges that meet at a corner
            if _segment_distance(v[i], nxt[i], v[j], nxt[j]) < reach_m:
                return None
    t = nxt - v
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    prev = np.roll(t, 1, axis=0)
    cos_ext = np.clip(np.sum(t * prev, axis=1), -1.0, 1.0)  # exterior angle at each vertex
    sin_half_interior = np.cos(0.5 * np.arccos(cos_ext))
    return float(reach_m / max(float(sin_half_interior.min()), 1e-12)) * (1.0 + 1e-9)


class PairSet:
    """Candidate pairs of a stack of phantom sets (B, n): pair (p, k) joins the phantom at
    sorted position p with the one k places further CCW (k = 1..kw); ``a`` and ``b`` are
    their indices, shaped (B, n) and (B, n, kw). The dense form (``order`` None) is every
    (i, j) including i = j, as an (n, n) matrix per set."""

    def __init__(self, a: np.ndarray, b: np.ndarray, order: np.ndarray | None):
        self.a, self.b, self.order = a, b, order
        if order is not None:
            n, kw = b.shape[1], b.shape[2]
            offsets = np.arange(1, kw + 1)
            self._as_b = ((np.arange(n)[:, None] - offsets[None, :]) % n, np.arange(kw))

    def dist(self, pts: np.ndarray) -> np.ndarray:
        """Distance of every candidate pair, by the dense form's formula."""
        xa, ya, xb, yb = self.ends(pts)
        dx, dy = xa - xb, ya - yb
        return np.sqrt(dx * dx + dy * dy)

    def ends(self, q: np.ndarray) -> tuple[np.ndarray, ...]:
        """(q_a x, q_a y, q_b x, q_b y) of every pair, for a (B, n, 2) array ``q``."""
        if self.order is None:
            x, y = q[..., 0], q[..., 1]
            return x[..., :, None], y[..., :, None], x[..., None, :], y[..., None, :]
        rows = np.arange(q.shape[0])[:, None]
        qa = q[rows, self.a]
        qb = q[rows[..., None], self.b]
        return qa[..., 0, None], qa[..., 1, None], qb[..., 0], qb[..., 1]

    def take(self, rows: np.ndarray) -> PairSet:
        if self.order is None:
            return self
        return PairSet(self.a[rows], self.b[rows], self.order[rows])

    def any_of(self, x: np.ndarray) -> np.ndarray:
        """Per phantom: does any of its pairs have ``x`` (B, n, kw) -> (B, n)."""
        if self.order is None:
            return np.any(x, axis=-1)
        return self._scatter(np.any(x, axis=2) | np.any(x[:, self._as_b[0], self._as_b[1]],
                                                         axis=2))

    def min_of(self, x: np.ndarray) -> np.ndarray:
        """Per phantom: the least ``x`` over its pairs (inf if none)."""
        if self.order is None:
            return np.min(x, axis=-1)
        return self._scatter(np.minimum(np.min(x, axis=2),
                                        np.min(x[:, self._as_b[0], self._as_b[1]], axis=2)))

    def _scatter(self, by_position: np.ndarray) -> np.ndarray:
        out = np.empty_like(by_position)
        out[np.arange(len(out))[:, None], self.order] = by_position
        return out


def find_pairs(s: np.ndarray, perimeter_m: float,
               window_m: float | np.ndarray | None) -> PairSet:
    """The candidate pairs of phantom sets at arc lengths ``s`` (B, n) in [0, P): every pair
    within an arc gap ``window_m`` (one for all, or one per set), and at least each phantom
    with the next (dense when
    there is no window or it would cover half the pairs).

    >>> ps = find_pairs(np.array([[0.0, 0.3, 5.0, 9.9] + [20.0 + 2 * i for i in range(40)]]),
    ...                 100.0, 0.71)
    >>> ps.b.shape, [(int(a), int(b)) for a, b in zip(ps.a[0], ps.b[0, :, 0]) if a < 4 and b < 4]
    ((1, 44, 1), [(0, 1), (1, 2), (2, 3)])
    """
    B, n = s.shape
    dense = PairSet(np.zeros(0, dtype=int), np.zeros(0, dtype=int), None)
    if window_m is None or n < _DENSE_BELOW:
        return dense
    order = np.argsort(s, axis=1, kind="stable")
    ss = np.take_along_axis(s, order, axis=1)
    most = (n - 1) // 2  # beyond half the ring a pair would be found twice
    ring = np.concatenate([ss, ss[:, : most + 1] + perimeter_m], axis=1)
    w = np.asarray(window_m, dtype=float)
    w = w[:, None] if w.ndim == 1 else w
    kw = 1
    while np.any(ring[:, kw + 1: kw + 1 + n] - ss < w):  # the next one k + 1 on
        kw += 1
        if kw >= most:
            return dense
    pos = (np.arange(n)[:, None] + np.arange(1, kw + 1)[None, :]) % n
    return PairSet(order, order[:, pos], order)


def reach_m(sigma_m: float) -> float:
    """The distance below which the separation rule looks at a pair."""
    return float(sigma_m) * (1.0 + _REACH_MARGIN) + 1e-12
