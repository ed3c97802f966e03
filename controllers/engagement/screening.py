"""A cheap necessary test of many Dubins parts' hull clearance at once (issue 12): the
docking planner's path search rejects with it, in one numpy pass per batch, the parts
that its exact test (:func:`controllers.engagement.docking_paths._path_clear`) would reject
one by one; at 240 vessels most candidate parts fail (in a sample, 26 of 8 776 via ->
standoff parts were clear), and each exact test costs ~0.2 ms of numpy overhead.

The exact test asks that the part's samples (every ``CLEARANCE_SPACING_M`` of arc length,
segment ends included) keep ``clearance`` from the hull. Every point of the part is within
half a spacing of arc length (so of distance) of a sample, and the signed distance is
1-Lipschitz: a point with ``d < clearance - spacing / 2`` puts some sample closer than
``clearance``. The screen evaluates points every ``SCREEN_SPACING_M`` of every part (both
ends included) and rejects a part with such a point (with a further margin
``SCREEN_MARGIN_M`` for the round-off between this vectorised arithmetic and the exact
test's): it never rejects a part the exact test accepts
(``tests/test_engagement_screening.py``, Hypothesis), and a part it keeps is tested
exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from controllers.dubins import DubinsPath
from controllers.hull import ConvexHull

FIRST_PIECE_M = 4.0  # the clearance bound starts from pieces about this long
SCREEN_SPACING_M = FIRST_PIECE_M  # the screen looks at points of each part this far apart
SCREEN_MARGIN_M = 1e-6  # ... and rejects only beyond this (round-off of the batch)


def _starts(parts: Sequence[DubinsPath]) -> tuple[np.ndarray, ...]:
    """Per part and segment (M, 3) arrays: arc length, x, y, heading where the segment
    starts, its curvature; and (M,) the parts' lengths."""
    m = len(parts)
    pose = np.array([p.start_pose for p in parts], float).reshape(m, 3)
    kl = np.array([p.segments for p in parts], float).reshape(m, 3, 2)
    k, ln = kl[..., 0], kl[..., 1]
    s0, x0, y0, th0 = (np.empty((m, 3)) for _ in range(4))
    s, x, y, th = np.zeros(m), pose[:, 0].copy(), pose[:, 1].copy(), pose[:, 2].copy()
    for j in range(3):
        s0[:, j], x0[:, j], y0[:, j], th0[:, j] = s, x, y, th
        kj, lj = k[:, j], ln[:, j]
        straight = np.abs(kj) < 1e-12
        r = np.where(straight, 0.0, 1.0 / np.where(straight, 1.0, kj))
        th1 = th + kj * lj
        x = np.where(straight, x + lj * np.cos(th), x + r * (np.sin(th1) - np.sin(th)))
        y = np.where(straight, y + lj * np.sin(th), y - r * (np.cos(th1) - np.cos(th)))
        th = np.where(straight, th, th1)
        s = s + lj
    return s0, x0, y0, th0, k, s


def _screen_points(parts: Sequence[DubinsPath], spacing_m: float) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """Points every ``spacing_m`` of arc length along each part, both ends included:
    ``(owner (P,), xy (P, 2))``, the part each point belongs to."""
    s0, x0, y0, th0, k, length = _starts(parts)
    count = np.floor(length / spacing_m).astype(int) + 2  # 0, spacing, ..., and the end
    owner = np.repeat(np.arange(len(parts)), count)
    first = np.cumsum(count) - count
    u_all = (np.arange(len(owner)) - first[owner]) * spacing_m
    s = np.minimum(u_all, length[owner])
    j = (s[:, None] >= s0[owner][:, 1:]).sum(axis=1)  # the segment each point lies on
    o = owner
    u = s - s0[o, j]
    kk, t0 = k[o, j], th0[o, j]
    straight = np.abs(kk) < 1e-12
    r = np.where(straight, 0.0, 1.0 / np.where(straight, 1.0, kk))
    th = t0 + kk * u
    x = np.where(straight, x0[o, j] + u * np.cos(t0), x0[o, j] + r * (np.sin(th) - np.sin(t0)))
    y = np.where(straight, y0[o, j] + u * np.sin(t0), y0[o, j] - r * (np.cos(th) - np.cos(t0)))
    return owner, np.column_stack([x, y])


def _signed_distances(hull: ConvexHull, pts: np.ndarray) -> np.ndarray:
    """:meth:`ConvexHull.signed_distance_m` of the rows of ``pts`` (the same arithmetic,
    lighter: the clearance bound and the screen call it on few or many points)."""
    a, e = hull.vertices_m, hull.edge_vectors_m
    rel = pts[:, None, :] - a[None]
    t = np.clip((rel[..., 0] * e[:, 0] + rel[..., 1] * e[:, 1]) / hull.edge_lengths_m**2,
                0.0, 1.0)
    dx, dy = rel[..., 0] - t * e[:, 0], rel[..., 1] - t * e[:, 1]
    dist = np.sqrt((dx * dx + dy * dy).min(axis=1))
    nrm = hull.edge_inward_normals
    inside = ((rel[..., 0] * nrm[:, 0] + rel[..., 1] * nrm[:, 1]) > 0).all(axis=1)
    return np.where(inside, -dist, dist)


def may_be_clear(
    parts: Sequence[DubinsPath],
    hull: ConvexHull,
    clearance: float,
    sample_spacing_m: float,
    spacing_m: float = SCREEN_SPACING_M,
) -> np.ndarray:
    """(M,) bool: False where the part certainly fails the exact clearance test (some
    point of it is closer to the hull than ``clearance - sample_spacing_m / 2``), True
    where it may pass (test it exactly).

    >>> from controllers.dubins import dubins_shortest
    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> far = dubins_shortest(np.array([10.0, -5.0, 0.0]), np.array([10.0, 5.0, np.pi]), 2.0)
    >>> through = dubins_shortest(np.array([-5.0, 0.0, 0.0]), np.array([5.0, 0.0, 0.0]), 2.0)
    >>> may_be_clear([far, through], h, 0.5, 0.1).tolist()
    [True, False]
    """
    if not parts:
        return np.zeros(0, bool)
    owner, xy = _screen_points(parts, spacing_m)
    sd = _signed_distances(hull, xy)
    lowest = np.minimum.reduceat(sd, np.cumsum(np.bincount(owner)) - np.bincount(owner))
    return ~(lowest + 0.5 * sample_spacing_m * (1.0 + 1e-9) + SCREEN_MARGIN_M < clearance)


AVOID_CELL_M = 0.2  # the cells of the obstacle screen's grid (:class:`AvoidGrid`)
AVOID_SCREEN_SPACING_M = 0.5  # the obstacle screen looks at points of each part this far apart


class AvoidGrid:
    """The cells certainly too close to some obstacle point (the other vessels of an
    alternative path search): a cell is marked when each of its points is closer than
    ``avoid_radius_m - sample_spacing_m / 2`` (less ``SCREEN_MARGIN_M``) to one obstacle
    (``points``: one or more).
    The exact test (:func:`controllers.engagement.docking_paths._path_clear`) asks that its
    samples, every ``sample_spacing_m`` of arc length, keep ``avoid_radius_m`` from every
    obstacle; every point of a part is within half a spacing of a sample and the distance to
    a point is 1-Lipschitz, so a part with a point in a marked cell fails it.

    >>> g = AvoidGrid(np.array([[0.0, 0.0]]), 1.7, 0.1)
    >>> g.marked(np.array([[0.0, 0.0], [1.3, 0.0], [1.7, 0.0]])).tolist()
    [True, True, False]
    """

    def __init__(self, points: np.ndarray, avoid_radius_m: float, sample_spacing_m: float,
                 cell_m: float = AVOID_CELL_M) -> None:
        pts = np.asarray(points, float).reshape(-1, 2)
        reach = avoid_radius_m - 0.5 * sample_spacing_m * (1.0 + 1e-9) - SCREEN_MARGIN_M
        r_cell = reach - cell_m * math.sqrt(0.5)  # a cell centre this close: the whole cell
        k = max(0, math.ceil(r_cell / cell_m)) + 1
        self.cell_m = cell_m
        self.origin = pts.min(axis=0) - (k + 1) * cell_m
        cells = np.floor((pts - self.origin) / cell_m).astype(int)
        self.bad = np.zeros(tuple(cells.max(axis=0) + k + 2), bool)
        if r_cell <= 0.0:
            return
        off = np.arange(-k, k + 1)
        ix, iy = cells[:, :1] + off, cells[:, 1:] + off  # (points, 2k + 1) cell indices
        dx = self.origin[0] + (ix + 0.5) * cell_m - pts[:, :1]
        dy = self.origin[1] + (iy + 0.5) * cell_m - pts[:, 1:]
        a, b, c = np.nonzero(dx[:, :, None] ** 2 + dy[:, None, :] ** 2 < r_cell**2)
        self.bad[ix[a, b], iy[a, c]] = True

    def marked(self, xy: np.ndarray) -> np.ndarray:
        """(P,) bool: whether each point lies in a marked cell."""
        idx = np.floor((xy - self.origin) / self.cell_m).astype(int)
        inside = np.all((idx >= 0) & (idx < np.array(self.bad.shape)), axis=1)
        out = np.zeros(len(xy), bool)
        out[inside] = self.bad[idx[inside, 0], idx[inside, 1]]
        return out


def may_keep_away(
    parts: Sequence[DubinsPath], grid: AvoidGrid, spacing_m: float = AVOID_SCREEN_SPACING_M,
) -> np.ndarray:
    """(M,) bool: False where the part certainly fails the exact test's obstacle clearance
    (a point of it, among points every ``spacing_m`` of arc length, both ends included,
    lies in a cell of ``grid``), True where it may pass (test it exactly).

    >>> from controllers.dubins import dubins_shortest
    >>> line = dubins_shortest(np.array([-5.0, 0.0, 0.0]), np.array([5.0, 0.0, 0.0]), 2.0)
    >>> may_keep_away([line], AvoidGrid(np.array([[0.0, 1.0], [0.0, 3.0]]), 1.7, 0.1)).tolist()
    [False]
    >>> may_keep_away([line], AvoidGrid(np.array([[0.0, 3.0]]), 1.7, 0.1)).tolist()
    [True]
    """
    if not parts:
        return np.zeros(0, bool)
    owner, xy = _screen_points(parts, spacing_m)
    return np.bincount(owner, weights=grid.marked(xy), minlength=len(parts)) == 0
