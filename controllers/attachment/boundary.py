"""The hull boundary as the phantoms see it (NOTES P8, P9): arc lengths, corners, faces and
the achievable thrust cone round each face's inward normal.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.hull import ConvexHull

DEFAULT_ACHIEVABLE_CONE_RAD = math.radians(60.0)
"""NOTES P9: a latched vessel's thrust may point at most this far from the inward normal of
its face (the half-angle of the achievable cone; on a corner, of either face's cone)."""

_VERTEX_TOL_M = 1e-7  # an arc length this close to a vertex is on the corner (as ConvexHull)
_CONE_TOL = 1e-12  # projection: an angle this close to a cone counts as inside
_CHECK_TOL = 1e-9  # "is theta in this face's cone" for the corner rule


# --- the boundary, vectorised over any stack of phantoms -----------------------------------
class _Boundary:
    """Per-hull constants and the vectorised boundary walk of the climb (NOTES P8, P9)."""

    def __init__(self, hull: ConvexHull, cone: float):
        t = hull.boundary_tables
        self.hull = hull
        self.cone = float(cone)
        self.k = len(t.vertices_m)
        self.perimeter = t.perimeter_m
        self.vertices = t.vertices_m
        self.cum = t.cumulative_s_m
        self.ext = t.cumulative_ext_m
        self.length = t.edge_lengths_m
        self.tangent = t.unit_tangents
        self.phi = t.normal_angles_rad
        prev = (np.arange(self.k) - 1) % self.k
        self.prev = prev
        self.length_prev = self.length[prev]
        self.tangent_prev = t.unit_tangents[prev]
        self.phi_prev = self.phi[prev]
        self.vertex_after = np.arange(self.k + 1) % self.k  # vertex at ext[j]

    def locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Wrap arc lengths and snap those within 1e-7 m of a vertex onto it.

        Returns (s, edge, vertex): ``edge`` is the edge a phantom sits on (on a corner the
        edge that starts there, so the corner's faces are ``edge`` and ``edge - 1``),
        ``vertex`` the corner's index or -1.
        """
        P = self.perimeter
        if s.size and (s.min() < 0.0 or s.max() >= P):
            s = s - P * np.floor(s * (1.0 / P))
            s = np.where(s >= P, s - P, s)
        j = np.searchsorted(self.ext, s, side="right")  # ext[j-1] <= s < ext[j]
        jm = j - 1
        lo = self.ext[jm]
        d_lo = s - lo
        d_hi = self.ext[j] - s
        near = np.minimum(d_lo, d_hi) <= _VERTEX_TOL_M
        if not near.any():
            return s, jm, np.full(s.shape, -1)
        at_lo = d_lo <= _VERTEX_TOL_M
        at_hi = near & ~at_lo
        nxt = self.vertex_after[j]
        e = np.where(at_hi, nxt, jm)
        v = np.where(at_lo, jm, np.where(at_hi, nxt, -1))
        s = np.where(at_lo, lo, np.where(at_hi, self.cum[nxt], s))
        return s, e, v

    def points(self, s: np.ndarray, e: np.ndarray) -> np.ndarray:
        return self.vertices[e] + (s - self.cum[e])[..., None] * self.tangent[e]

    def project(self, e: np.ndarray, v: np.ndarray, th: np.ndarray) -> np.ndarray:
        """NOTES P9: theta into the cone of the face at (e, v); on a corner into the union
        of both faces' cones (the nearer cone's edge when outside both)."""
        cone = self.cone
        phi1 = self.phi[e]
        err1 = wrap_angle_rad(th - phi1)
        a1 = np.abs(err1)
        corner = v >= 0
        if not corner.any():
            return np.where(a1 <= cone + _CONE_TOL, th, phi1 + np.copysign(cone, err1))
        phi2 = self.phi_prev[e]
        err2 = wrap_angle_rad(th - phi2)
        a2 = np.where(corner, np.abs(err2), np.inf)
        inside = np.minimum(a1, a2) <= cone + _CONE_TOL
        clipped = np.where(a1 <= a2, phi1 + np.copysign(cone, err1),
                           phi2 + np.copysign(cone, err2))
        return np.where(inside, th, clipped)

    def grid(self, points: int,
             thetas: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Candidate poses for coordinate sweeps: every corner with angles across both faces'
        cones, ``points`` positions spread along the edges (by length) with angles across
        the face's cone. Returns (s, e, v, theta, points)."""
        u = np.linspace(-1.0, 1.0, max(int(thetas), 1)) if thetas > 1 else np.zeros(1)
        s_list = [np.repeat(self.cum, 2 * len(u))]
        th_list = [np.concatenate([np.concatenate([p + self.cone * u, q + self.cone * u])
                                   for p, q in zip(self.phi, self.phi_prev, strict=True)])]
        for edge in range(self.k):
            q = max(1, int(round(points * self.length[edge] / self.perimeter)))
            pos = self.cum[edge] + self.length[edge] * (np.arange(q) + 0.5) / q
            s_list.append(np.repeat(pos, len(u)))
            th_list.append(np.tile(self.phi[edge] + self.cone * u, q))
        s, e, v = self.locate(np.concatenate(s_list))
        th = self.project(e, v, np.concatenate(th_list))
        return s, e, v, th, self.points(s, e)

    def in_cone(self, phi: np.ndarray, th: np.ndarray) -> np.ndarray:
        return np.abs(wrap_angle_rad(th - phi)) <= self.cone + _CHECK_TOL

    def into_cone(self, phi: np.ndarray, th: np.ndarray) -> np.ndarray:
        """The angle of the cone around ``phi`` nearest to ``th``."""
        return phi + np.clip(wrap_angle_rad(th - phi), -self.cone, self.cone)


# --- constraints -------------------------------------------------------------------------
def achievable_thrust_angle(
    hull: ConvexHull, s_m: float, theta_rad: float, cone_half_angle_rad: float
) -> float:
    """NOTES P9: project a thrust angle into the cone around the inward normal of the face at
    ``s`` (at a corner the nearer of the two faces' cones).

    >>> h = ConvexHull.rectangle(3.0, 2.0)   # s = 1 is on the +x face, inward normal = pi
    >>> cone = DEFAULT_ACHIEVABLE_CONE_RAD  # 60 deg
    >>> round(achievable_thrust_angle(h, 1.0, 0.3, cone), 6)  # pointing out: to the cone's edge
    2.094395
    >>> round(achievable_thrust_angle(h, 2.0, -1.7, cone), 6)  # corner: inside the +y face's
    -1.7
    """
    b = _Boundary(hull, cone_half_angle_rad)
    _, e, v = b.locate(np.array([s_m], dtype=float))
    return float(wrap_angle_rad(b.project(e, v, np.array([theta_rad], dtype=float))[0]))


def thrust_angle_is_achievable(
    hull: ConvexHull, s_m: float, theta_rad: float, cone_half_angle_rad: float, tol: float = 1e-7
) -> bool:
    """NOTES P9: is ``theta`` within the cone of a face at ``s`` (either face on a corner)?

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> thrust_angle_is_achievable(h, 1.0, 0.3, DEFAULT_ACHIEVABLE_CONE_RAD)
    False
    """
    for normal in hull.inward_normals_at(s_m):
        phi = math.atan2(normal[1], normal[0])
        if abs(float(wrap_angle_rad(theta_rad - phi))) <= cone_half_angle_rad + tol:
            return True
    return False
