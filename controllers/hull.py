"""Convex polygon hulls in the object's body frame: boundary walk, tangents, normals.

The attachment pose generator, eq. (5), moves phantom points along the hull boundary,
parametrised here by arc length ``s`` (metres, counter-clockwise from vertex 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

# the ufunc np.clip calls (numpy/_core/_methods.py): the same values, without np.clip's
# Python-level dispatch
_CLIP = getattr(getattr(np, "_core", None), "umath", np).clip

_EPS = 1e-9


@dataclass(frozen=True)
class ConvexHull:
    """A convex polygon, vertices counter-clockwise in the body frame (metres).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> h.perimeter_m
    10.0
    >>> h.point_at(1.0).tolist(), h.point_at(3.5).tolist()
    ([1.5, 0.0], [0.0, 1.0])
    """

    vertices_m: np.ndarray

    @staticmethod
    def from_vertices(vertices_m: np.ndarray | list[list[float]]) -> ConvexHull:
        """Validate and orient (CCW) a convex polygon; raise ValueError if it is not one.

        >>> ConvexHull.from_vertices([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]).vertices_m.tolist()
        [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
        """
        pts = np.asarray(vertices_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
            raise ValueError("hull needs at least 3 vertices given as [x, y] pairs")
        if not np.all(np.isfinite(pts)):
            raise ValueError("hull vertices must be finite numbers")
        area2 = _signed_area2(pts)
        if abs(area2) < 1e-9:
            raise ValueError("hull vertices are degenerate (zero area)")
        if area2 < 0:
            pts = pts[::-1].copy()
        k = len(pts)
        for i in range(k):
            a, b, c = pts[i], pts[(i + 1) % k], pts[(i + 2) % k]
            cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
            if cross <= 1e-12:
                raise ValueError(
                    f"hull is not strictly convex at vertex {(i + 1) % k} "
                    "(vertices must form a convex polygon with no repeated or collinear points)"
                )
        return ConvexHull(pts)

    @staticmethod
    def rectangle(length_x_m: float, width_y_m: float) -> ConvexHull:
        """A length x width rectangle centred on the body origin (the paper's 3 m x 2 m);
        arc length 0 at the (+x, -y) corner, the +x face first.

        >>> ConvexHull.rectangle(3.0, 2.0).vertices_m.tolist()
        [[1.5, -1.0], [1.5, 1.0], [-1.5, 1.0], [-1.5, -1.0]]
        """
        hx, hy = length_x_m / 2.0, width_y_m / 2.0
        return ConvexHull(np.array([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]]))

    # --- geometry -----------------------------------------------------------------
    # the edge tables are computed once per hull (read-only: callers share them); the
    # docking planner and the geometry monitor evaluate distances to a hull thousands of
    # times per plan
    @cached_property
    def edge_vectors_m(self) -> np.ndarray:
        return _frozen(np.roll(self.vertices_m, -1, axis=0) - self.vertices_m)

    @cached_property
    def edge_lengths_m(self) -> np.ndarray:
        return _frozen(np.linalg.norm(self.edge_vectors_m, axis=1))

    @property
    def cumulative_s_m(self) -> np.ndarray:
        """Arc length at each vertex, starting with 0."""
        return np.concatenate([[0.0], np.cumsum(self.edge_lengths_m)[:-1]])

    @property
    def perimeter_m(self) -> float:
        return float(np.sum(self.edge_lengths_m))

    @cached_property
    def edge_inward_normals(self) -> np.ndarray:
        """Unit inward normal of each edge (left of a CCW edge)."""
        e = self.edge_vectors_m / self.edge_lengths_m[:, None]
        return _frozen(np.stack([-e[:, 1], e[:, 0]], axis=1))

    def wrap_s(self, s_m: float) -> float:
        """Arc length wrapped into [0, perimeter).

        >>> ConvexHull.rectangle(3.0, 2.0).wrap_s(-1e-17)  # not rounded up to 10.0
        0.0
        """
        w = float(np.mod(s_m, self.perimeter_m))
        return 0.0 if w >= self.perimeter_m else w

    def edge_index(self, s_m: float) -> int:
        """The edge that ``s`` lies on (at a vertex, the edge that starts there).

        >>> h = ConvexHull.rectangle(3.0, 2.0)
        >>> h.edge_index(1.0), h.edge_index(2.0)
        (0, 1)
        """
        s = self.wrap_s(s_m)
        idx = int(np.searchsorted(self.cumulative_s_m, s + _EPS, side="right") - 1)
        return max(0, min(idx, len(self.vertices_m) - 1))

    def vertex_at(self, s_m: float, tol_m: float = 1e-7) -> int | None:
        """Index of the vertex at ``s`` if ``s`` is (within tol) on a corner, else None.

        >>> h = ConvexHull.rectangle(3.0, 2.0)
        >>> h.vertex_at(2.0), h.vertex_at(1.0)
        (1, None)
        """
        s = self.wrap_s(s_m)
        cum = np.concatenate([self.cumulative_s_m, [self.perimeter_m]])
        d = np.abs(cum - s)
        i = int(np.argmin(d))
        if d[i] <= tol_m:
            return i % len(self.vertices_m)
        return None

    def point_at(self, s_m: float) -> np.ndarray:
        """The boundary point at arc length ``s``.

        >>> ConvexHull.rectangle(3.0, 2.0).point_at(3.5).tolist()  # the middle of the +y face
        [0.0, 1.0]
        """
        s = self.wrap_s(s_m)
        i = self.edge_index(s)
        t = (s - self.cumulative_s_m[i]) / self.edge_lengths_m[i]
        return self.vertices_m[i] + t * self.edge_vectors_m[i]

    def tangents_at(self, s_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Unit tangents (s+, s-) of eq. (5): CCW and CW directions of motion at ``s``.

        On a corner they belong to the two different edges meeting there (NOTES P8).

        >>> h = ConvexHull.rectangle(3.0, 2.0)
        >>> [(t + 0.0).tolist() for t in h.tangents_at(1.0)]  # on the +x face
        [[0.0, 1.0], [0.0, -1.0]]
        >>> [(t + 0.0).tolist() for t in h.tangents_at(2.0)]  # its corner with the +y face
        [[-1.0, 0.0], [0.0, -1.0]]
        """
        i = self.edge_index(s_m)
        e = self.edge_vectors_m / self.edge_lengths_m[:, None]
        s_plus = e[i]
        v = self.vertex_at(s_m)
        s_minus = -e[(i - 1) % len(e)] if v is not None else -e[i]
        return s_plus, s_minus

    def inward_normals_at(self, s_m: float) -> list[np.ndarray]:
        """Inward normal(s) of the face(s) at ``s``: one on an edge, two on a corner (P9).

        >>> h = ConvexHull.rectangle(3.0, 2.0)
        >>> [(n + 0.0).tolist() for n in h.inward_normals_at(2.0)]
        [[0.0, -1.0], [-1.0, 0.0]]
        """
        i = self.edge_index(s_m)
        n = self.edge_inward_normals
        if self.vertex_at(s_m) is not None:
            return [n[i], n[(i - 1) % len(n)]]
        return [n[i]]

    def distance_to_corner_m(self, s_m: float, direction: int) -> float:
        """Arc length from ``s`` to the next corner CCW (direction +1) or CW (-1).

        >>> h = ConvexHull.rectangle(3.0, 2.0)
        >>> h.distance_to_corner_m(0.5, 1), h.distance_to_corner_m(0.5, -1)
        (1.5, 0.5)
        """
        s = self.wrap_s(s_m)
        cum = np.concatenate([self.cumulative_s_m, [self.perimeter_m]])
        if direction > 0:
            ahead = cum[cum > s + 1e-7]
            return float(ahead[0] - s) if len(ahead) else float(self.perimeter_m - s)
        behind = cum[cum < s - 1e-7]
        if len(behind):
            return float(s - behind[-1])
        # on (or just past) vertex 0, going clockwise: the previous corner ends the last edge
        return float(s + self.perimeter_m - self.cumulative_s_m[-1])

    # --- vectorised boundary walk (many arc positions at once) ------------------------
    # These mirror the scalar methods above element by element (except where a docstring
    # says otherwise); the attachment pose generator, eq. (5), walks every phantom of every
    # start in one go.
    @cached_property
    def boundary_tables(self) -> BoundaryTables:
        """Edge vectors, lengths, arc lengths and normals, computed once per hull.

        The hull is frozen; the tables assume ``vertices_m`` is not mutated in place.
        """
        return BoundaryTables.of(self.vertices_m)

    def wrap_s_array(self, s_m: np.ndarray) -> np.ndarray:
        """``wrap_s`` for an array of arc lengths, always in [0, perimeter) (the scalar
        ``np.mod`` can round a tiny negative up to the perimeter itself).

        >>> ConvexHull.rectangle(3.0, 2.0).wrap_s_array(np.array([-1.0, 10.5])).tolist()
        [9.0, 0.5]
        """
        t = self.boundary_tables
        s = np.mod(np.asarray(s_m, dtype=float), t.perimeter_m)
        return np.where(s >= t.perimeter_m, 0.0, s)

    def edge_indices(self, s_m: np.ndarray) -> np.ndarray:
        """``edge_index`` for an array of arc lengths (at a vertex, the edge starting there).

        >>> ConvexHull.rectangle(3.0, 2.0).edge_indices(np.array([0.5, 2.0, 9.0])).tolist()
        [0, 1, 3]
        """
        t = self.boundary_tables
        s = self.wrap_s_array(s_m)
        idx = np.searchsorted(t.cumulative_s_m, s + _EPS, side="right") - 1
        return np.clip(idx, 0, len(t.vertices_m) - 1)

    def vertex_indices(self, s_m: np.ndarray, tol_m: float = 1e-7) -> np.ndarray:
        """``vertex_at`` for an array of arc lengths: the vertex index, or -1 off a corner.

        >>> h = ConvexHull.rectangle(3.0, 2.0)
        >>> h.vertex_indices(np.array([0.0, 1.0, 2.0, 9.99999999])).tolist()
        [0, -1, 1, 0]
        """
        t = self.boundary_tables
        s = self.wrap_s_array(s_m)
        ext = t.cumulative_ext_m
        j = np.clip(np.searchsorted(ext, s), 1, len(ext) - 1)
        below, above = s - ext[j - 1], ext[j] - s
        nearest = np.where(below <= above, j - 1, j)
        dist = np.minimum(np.abs(below), np.abs(above))
        return np.where(dist <= tol_m, nearest % len(t.vertices_m), -1)

    def points_at(self, s_m: np.ndarray) -> np.ndarray:
        """``point_at`` for an array of arc lengths: shape ``s.shape + (2,)``.

        >>> ConvexHull.rectangle(3.0, 2.0).points_at(np.array([1.0, 3.5, 10.0])).tolist()
        [[1.5, 0.0], [0.0, 1.0], [1.5, -1.0]]
        """
        t = self.boundary_tables
        s = self.wrap_s_array(s_m)
        i = self.edge_indices(s)
        u = (s - t.cumulative_s_m[i]) / t.edge_lengths_m[i]
        return t.vertices_m[i] + u[..., None] * t.edge_vectors_m[i]

    def distances_to_corners_m(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``distance_to_corner_m`` for an array: (to the next corner CCW, to the next CW).

        Unlike the scalar method (which returns 0 CW from vertex 0), CW from vertex 0 the
        next corner is the last vertex.

        >>> h = ConvexHull.rectangle(3.0, 2.0)
        >>> ccw, cw = h.distances_to_corners_m(np.array([0.5, 2.0, 0.0]))
        >>> ccw.tolist(), cw.tolist()
        ([1.5, 3.0, 2.0], [0.5, 2.0, 3.0])
        """
        t = self.boundary_tables
        s = self.wrap_s_array(s_m)
        ext = t.cumulative_ext_m
        k_ccw = np.searchsorted(ext, s + 1e-7, side="right")
        ccw = np.where(k_ccw < len(ext), ext[np.minimum(k_ccw, len(ext) - 1)] - s,
                       t.perimeter_m - s)
        k_cw = np.searchsorted(ext, s - 1e-7, side="left") - 1
        cw = np.where(k_cw >= 0, s - ext[np.maximum(k_cw, 0)],
                      s + t.perimeter_m - t.cumulative_s_m[-1])
        return ccw, cw

    def ray_hit(
        self, point_m: np.ndarray, direction: np.ndarray, *, strictly_ahead: bool = False
    ) -> tuple[float, int, float] | None:
        """Where the ray ``point + t direction`` (t >= 0; t > 0 if ``strictly_ahead``) first
        meets the boundary: ``(t, edge index, u)`` with the hit at ``v_i + u e_i``
        (``t`` is a distance if ``direction`` is a unit vector); None if it misses. The one
        ray/hull intersection of the controllers (NOTES P7's start rays, the engagement's
        stop along the heading).

        >>> h = ConvexHull.rectangle(3.0, 2.0)
        >>> h.ray_hit(np.array([5.0, 0.0]), np.array([-1.0, 0.0]))  # the +x face, halfway
        (3.5, 0, 0.5)
        >>> h.ray_hit(np.array([5.0, 0.0]), np.array([1.0, 0.0])) is None
        True
        """
        p = np.asarray(point_m, float)
        d = np.asarray(direction, float)
        e = self.edge_vectors_m
        ap = self.vertices_m - p
        den = d[0] * e[:, 1] - d[1] * e[:, 0]
        ok = np.abs(den) > 1e-12
        den = np.where(ok, den, 1.0)
        t = (ap[:, 0] * e[:, 1] - ap[:, 1] * e[:, 0]) / den
        u = (ap[:, 0] * d[1] - ap[:, 1] * d[0]) / den
        ahead = t > 0.0 if strictly_ahead else t >= 0.0
        valid = ok & ahead & (u >= -1e-9) & (u <= 1.0 + 1e-9)
        if not np.any(valid):
            return None
        j = int(np.argmin(np.where(valid, t, np.inf)))
        return float(t[j]), j, float(u[j])

    def ray_from_centre_param(self, point_m: np.ndarray) -> float:
        """Arc length where the ray from the body origin toward ``point`` meets the hull (P7).

        >>> ConvexHull.rectangle(3.0, 2.0).ray_from_centre_param(np.array([10.0, 0.0]))
        1.0
        """
        d = np.asarray(point_m, dtype=float)
        norm = float(np.linalg.norm(d))
        if norm < _EPS:
            d, norm = np.array([1.0, 0.0]), 1.0
        hit = self.ray_hit(np.zeros(2), d / norm, strictly_ahead=True)
        if hit is None:
            return self.wrap_s(0.0)
        _, i, u = hit
        s = self.cumulative_s_m[i] + np.clip(u, 0, 1) * self.edge_lengths_m[i]
        return self.wrap_s(float(s))

    def closest_param(self, point_m: np.ndarray) -> float:
        """Arc length of the boundary point closest to ``point``.

        >>> round(ConvexHull.rectangle(3.0, 2.0).closest_param(np.array([5.0, 0.2])), 6)
        1.2
        """
        p = np.asarray(point_m, dtype=float)
        a = self.vertices_m
        e = self.edge_vectors_m
        u = np.clip(np.einsum("ij,ij->i", p - a, e) / self.edge_lengths_m**2, 0.0, 1.0)
        proj = a + u[:, None] * e
        i = int(np.argmin(np.linalg.norm(proj - p, axis=1)))
        return self.wrap_s(self.cumulative_s_m[i] + u[i] * self.edge_lengths_m[i])

    def signed_distance_m(self, points_m: np.ndarray) -> np.ndarray | float:
        """Signed distance to the boundary: negative inside the hull, positive outside.

        Per point and edge: the point's projection onto the edge (clipped to it), the
        smallest distance to one, and inside iff on the inner side of every edge. Written
        per coordinate (the geometry monitor calls it for every vessel every tick): the
        same float operations as the vectorised einsum / norm form, the same bits
        (tests/test_hull_distance_fast.py).

        >>> h = ConvexHull.rectangle(2.0, 2.0)
        >>> h.signed_distance_m(np.array([[0.0, 0.0], [3.0, 0.0]])).round(6).tolist()
        [-1.0, 2.0]
        """
        pts = np.atleast_2d(np.asarray(points_m, dtype=float))
        ax, ay, ex, ey, len2, nx, ny = self._distance_tables
        px, py = pts[:, 0:1], pts[:, 1:2]
        rx, ry = px - ax, py - ay  # (points, edges): the point relative to each vertex
        u = _CLIP((rx * ex + ry * ey) / len2, 0.0, 1.0)
        dx, dy = px - (ax + u * ex), py - (ay + u * ey)  # to the projection onto the edge
        dist = np.min(np.sqrt(dx * dx + dy * dy), axis=1)
        inside = np.all(rx * nx + ry * ny > 0, axis=1)
        out = np.where(inside, -dist, dist)
        if np.ndim(points_m) == 1:
            return float(out[0])
        return out

    @cached_property
    def _distance_tables(self) -> tuple[np.ndarray, ...]:
        """Per edge: the start vertex's x, y, the edge vector's x, y, its squared length
        and the inward normal's x, y (contiguous rows of :meth:`signed_distance_m`)."""
        a, e, n = self.vertices_m, self.edge_vectors_m, self.edge_inward_normals
        cols = (a[:, 0], a[:, 1], e[:, 0], e[:, 1], self.edge_lengths_m**2, n[:, 0], n[:, 1])
        return tuple(_frozen(np.ascontiguousarray(c, dtype=float)) for c in cols)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _signed_area2(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


@dataclass(frozen=True)
class BoundaryTables:
    """Per-hull arrays for the vectorised boundary walk (see ``ConvexHull.boundary_tables``)."""

    vertices_m: np.ndarray
    edge_vectors_m: np.ndarray
    edge_lengths_m: np.ndarray
    unit_tangents: np.ndarray  # CCW unit tangent of each edge
    inward_normals: np.ndarray
    normal_angles_rad: np.ndarray  # atan2 of each edge's inward normal
    cumulative_s_m: np.ndarray  # arc length at each vertex, starting with 0
    cumulative_ext_m: np.ndarray  # the same with the perimeter appended
    perimeter_m: float

    @staticmethod
    def of(vertices_m: np.ndarray) -> BoundaryTables:
        v = np.asarray(vertices_m, dtype=float)
        e = np.roll(v, -1, axis=0) - v
        lengths = np.linalg.norm(e, axis=1)
        unit = e / lengths[:, None]
        normals = np.stack([-unit[:, 1], unit[:, 0]], axis=1)
        cum = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        perimeter = float(np.sum(lengths))
        return BoundaryTables(v, e, lengths, unit, normals,
                              np.arctan2(normals[:, 1], normals[:, 0]), cum,
                              np.concatenate([cum, [perimeter]]), perimeter)
