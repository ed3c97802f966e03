"""Attachment pose generator, eq. (5): phantom points climb a capability measure.

Each phantom i has an arc-length position ``s_i`` on the convex hull boundary (body frame)
and a thrust angle ``theta_i``. One iteration of the sampled-data version of (5):

- ``G = grad`` of the measure (V, or the task compatibility alpha) w.r.t. (x_i, y_i, theta_i);
- ``D = max(G_xy . s+, G_xy . s-)``; the phantom moves along the better tangent with speed
  D only if D > 0 (NOTES P8); a step never passes a corner: it stops on it (an arc length
  within 1e-7 m of a vertex is snapped onto it);
- ``theta_i`` follows dV/dtheta_i and is projected onto the achievable set: within a cone
  around the inward normal of the face it sits on; on a corner the union of both faces'
  cones (NOTES P9);
- the step size h is chosen by backtracking (halve on a decrease, x1.5 after a success) so
  the measure never decreases (NOTES P6). A climb ends when backtracking fails, the
  gradient vanishes, 10 consecutive steps each gain less than ``tolerance`` (relative), or
  100 steps together gain less than 0.01 % (a zigzag creeping along a ridge).

The climb runs on the logarithm of the measure: the same gradient directions and the same
maximiser as V itself, but scale-free (V of the paper case is ~1e-8), so one step-size rule
works for any mass, inertia or vessel count.

Turning a corner (NOTES P8, P9), ``corner_rule``:

- ``"transfer"`` (default, our reading of P8/P9). On a corner either face's cone may
  serve, so the feasible thrust angles there are the union of the two cones and theta
  climbs inside that union. A phantom on a corner whose D points onto face F, with a
  theta outside F's cone, is evaluated both ways in each trial step: holding on the corner
  (theta keeps climbing in the union, possibly into F's cone) and stepping onto F with the
  theta it needs there (projected into F's cone); the better is the trial, accepted if V
  does not decrease. When ordinary steps stall (3 small gains, and again before the climb
  may stop), *corner transfers* are tried: every phantom on a corner whose theta lies
  outside one face's cone is stepped onto that face with theta projected into the face's
  cone, by 1, 1/2, ..., 1/32 of the face's length (never past its far corner), whatever
  its D says with its current theta; the best transfer that raises V and keeps sigma is
  taken and the climb resumes. Every accepted state is feasible and V never decreases
  (P6); the climb stops only when neither an ordinary step nor a transfer raises V.
- ``"strict"`` (the generator's behaviour before this rule): the step onto the next face
  projects theta into that face's cone inside the joint step; when that projection lowers
  V backtracking rejects the whole step, so phantoms end stuck on corners. Kept to
  compare (paper case: V 3.0e-12 -> 2.59e-9, all four phantoms on the +x face; the
  transfer rule turns the corners and moves phantoms along the two horizontal edges, as
  the paper's text says its phantoms did: 5.38e-9).

Minimum separation sigma (NOTES P10): a pair of phantoms at least sigma apart may never
come closer than sigma; a pair that starts closer (the paper's start has phantoms
centimetres apart) may only separate. A step that would break this is first shortened to
where the offending pair reaches sigma (within one step every path is a straight segment);
a move that still breaks it is undone for both phantoms of the pair (as before). If the
climb still ends with a pair closer than sigma, two feasible restarts are climbed with the
constraint active from the first step: the start spread along the boundary until every pair
is sigma apart, and the end state spread likewise; the higher is returned. The reported
history is that of the final climb, so it is monotone either way.

The climb is vectorised over phantoms and over starts: one numpy pass climbs a stack of
starts, each row with its own step size and termination; :func:`generate_attachment_poses`
is a stack of one, :func:`generate_attachment_poses_many` climbs many. The climb finds a
local optimum (NOTES, after P10); :func:`generate_attachment_poses_global` (issue 5) climbs
from the paper start plus stratified starts, refines the best with coordinate sweeps and
keeps the best.

Departures from the generator as it was, besides the corner rule: CW from vertex 0 a
phantom now reaches the last vertex (``ConvexHull.distance_to_corner_m`` returns 0 there,
which froze such a phantom's arc position); an arc length within 1e-7 m below a vertex
now counts as on it for its tangents and faces too (it took the previous edge's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.capability import (
    ellipsoid_volume,
    ellipsoid_volume_gradient,
    normalised_jacobian,
    task_compatibility,
    task_compatibility_gradient,
    task_compatibility_literal,
    thrust_jacobian,
)
from controllers.hull import ConvexHull

CORNER_RULES = ("transfer", "strict")
_TWO_PI = 2.0 * math.pi
_VERTEX_TOL_M = 1e-7  # an arc length this close to a vertex is on the corner (as ConvexHull)
_CONE_TOL = 1e-12  # projection: an angle this close to a cone counts as inside
_CHECK_TOL = 1e-9  # "is theta in this face's cone" for the corner rule
_STEP_FLOOR = 1e-10  # backtracking gives up below this step size
_MAX_STEP = 10.0
_STALL_ITERATIONS = 10  # consecutive gains below the tolerance that end a climb
_EARLY_PROBE_STALLS = 3  # ... that make the "transfer" rule try corner transfers
_WINDOW, _WINDOW_GAIN = 100, 1e-4  # a climb also ends if 100 steps raised V < 0.01 %
_TRANSFER_FRACTIONS = 2.0 ** -np.arange(6)  # transfer trial arc lengths / the face's length
# N = [[a b c] [b d e] [c e f]] flattened (a=0, b=1, c=2, d=4, e=5, f=8): the cofactors
# A00 = df - ee, A01 = ce - bf, A02 = be - cd, A11 = af - cc, A12 = bc - ae, A22 = ad - bb
_COF_A, _COF_B = np.array([4, 2, 1, 0, 1, 0]), np.array([8, 5, 5, 8, 2, 4])
_COF_C, _COF_D = np.array([5, 1, 2, 2, 0, 1]), np.array([5, 8, 4, 2, 5, 1])
_ADJ9 = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])


@dataclass(frozen=True)
class CapabilityMeasure:
    """Which capability the generator maximises (Section II.C, NOTES P5)."""

    kind: str = "volume"  # "volume" | "task_compatibility"
    direction_body: tuple[float, float, float] = (1.0, 0.0, 0.0)
    literal_task_compatibility: bool = False
    normalised_jacobian: bool = False

    def value(self, poses: np.ndarray, mass_kg: float, inertia_kg_m2: float) -> float:
        J = thrust_jacobian(poses, mass_kg, inertia_kg_m2)
        if self.normalised_jacobian:
            J = normalised_jacobian(J, mass_kg, inertia_kg_m2)
        if self.kind == "volume":
            return ellipsoid_volume(J)
        u = np.asarray(self.direction_body, dtype=float)
        if np.linalg.matrix_rank(J, tol=1e-12 * max(1.0, float(np.abs(J).max()))) < 3:
            return 0.0
        if self.literal_task_compatibility:
            return task_compatibility_literal(J, u)
        return task_compatibility(J, u)

    def gradient(self, poses: np.ndarray, mass_kg: float, inertia_kg_m2: float) -> np.ndarray:
        """d measure / d(x_i, y_i, theta_i), shape (n, 3)."""
        m_eff, i_eff = self._scales(mass_kg, inertia_kg_m2)
        if self.kind == "volume":
            return ellipsoid_volume_gradient(poses, m_eff, i_eff)
        return task_compatibility_gradient(
            poses, m_eff, i_eff, np.asarray(self.direction_body, dtype=float),
            literal=self.literal_task_compatibility,
        )

    def _scales(self, mass_kg: float, inertia_kg_m2: float) -> tuple[float, float]:
        # diag(m, m, I) J is J with m = I = 1 in the rows' denominators (NOTES P5 option)
        return (1.0, 1.0) if self.normalised_jacobian else (mass_kg, inertia_kg_m2)

    # --- stacked (vectorised) forms, used by the climb ------------------------------------
    def values(self, poses: np.ndarray, mass_kg: float, inertia_kg_m2: float) -> np.ndarray:
        """:meth:`value` for a stack of pose sets: shape (..., n, 3) -> (...).

        >>> poses = np.array([[1.5, 0.5, np.pi], [1.5, -0.5, np.pi], [-1.5, 0.0, 0.3]])
        >>> m = CapabilityMeasure()
        >>> bool(np.isclose(m.values(poses[None], 1e3, 1083.0)[0], m.value(poses, 1e3, 1083.0)))
        True
        """
        p = np.asarray(poses, dtype=float)
        val, _ = _Evaluator(self, mass_kg, inertia_kg_m2).evaluate(p[..., 0], p[..., 1],
                                                                    p[..., 2])
        return val

    def log_gradients(self, poses: np.ndarray, mass_kg: float,
                      inertia_kg_m2: float) -> np.ndarray:
        """d log(measure) / d(x_i, y_i, theta_i) for a stack: (..., n, 3) -> (..., n, 3);
        equal to :meth:`gradient` / :meth:`value` (the climb's scale-free direction).

        >>> poses = np.array([[1.5, 0.5, np.pi], [1.5, -0.5, np.pi], [-1.5, 0.0, 0.3]])
        >>> m = CapabilityMeasure()
        >>> g = m.gradient(poses, 1e3, 1083.0) / m.value(poses, 1e3, 1083.0)
        >>> bool(np.allclose(m.log_gradients(poses[None], 1e3, 1083.0)[0], g))
        True
        """
        p = np.asarray(poses, dtype=float)
        ev = _Evaluator(self, mass_kg, inertia_kg_m2)
        _, cache = ev.evaluate(p[..., 0], p[..., 1], p[..., 2])
        return np.stack(ev.log_gradient(p[..., 0], p[..., 1], cache), axis=-1)


class _Evaluator:
    """The measure and its log-gradient on stacks of phantoms, via K = [cos, sin, x sin -
    y cos] (the columns of J of eq. (3) without the 1/m, 1/I_z row scales) and the closed
    3 x 3 adjugate of N = K K^T (J J^T = S N S with S = diag(1/m, 1/m, 1/I_z)):

    - V = sqrt(det N) / (m^2 I_z), d log V / dK = N^-1 K;
    - alpha(u) = (u'^T N^-1 u')^-1/2 with u' = S^-1 u (NOTES P5, consistent form);
    - the literal alpha = (u''^T N u'')^-1/2 with u'' = S u.
    """

    def __init__(self, measure: CapabilityMeasure, mass_kg: float, inertia_kg_m2: float):
        m_eff, i_eff = measure._scales(mass_kg, inertia_kg_m2)
        self.kind = measure.kind
        self.literal = measure.literal_task_compatibility
        self.scale = np.array([1.0 / m_eff, 1.0 / m_eff, 1.0 / i_eff])
        self.volume_factor = 1.0 / (m_eff * m_eff * i_eff)
        if self.kind not in ("volume", "task_compatibility"):
            raise ValueError(f"unknown capability measure {self.kind!r}")
        u = np.asarray(measure.direction_body, dtype=float)
        u = u / np.linalg.norm(u)
        self.u_t = u * self.scale if self.literal else u / self.scale

    def evaluate(self, x: np.ndarray, y: np.ndarray, th: np.ndarray) -> tuple[np.ndarray, tuple]:
        c, s = np.cos(th), np.sin(th)
        K = np.stack([c, s, x * s - y * c], axis=-2)  # (..., 3, n)
        N = K @ np.swapaxes(K, -1, -2)
        # adjugate of the symmetric N: [A00, A01, A02, A11, A12, A22]
        Nf = N.reshape(N.shape[:-2] + (9,))
        cof = Nf[..., _COF_A] * Nf[..., _COF_B] - Nf[..., _COF_C] * Nf[..., _COF_D]
        det = np.sum(Nf[..., :3] * cof[..., :3], axis=-1)
        if self.kind == "volume":
            val = np.sqrt(np.maximum(det, 0.0)) * self.volume_factor
            return val, (c, s, K, N, det, cof)
        adj = cof[..., _ADJ9].reshape(cof.shape[:-1] + (3, 3))
        J = K * self.scale[:, None]
        sv = np.linalg.svd(J, compute_uv=False)
        singular = sv[..., -1] <= 1e-12 * np.maximum(1.0, np.abs(J).max(axis=(-1, -2)))
        u = self.u_t
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.literal:
                q = np.einsum("i,...ij,j->...", u, N, u)
            else:
                q = np.einsum("i,...ij,j->...", u, adj, u) / det
            val = q**-0.5
        val = np.where(singular | ~np.isfinite(val), 0.0, val)
        return val, (c, s, K, N, det, cof)

    def log_gradient(self, x: np.ndarray, y: np.ndarray,
                     cache: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(d/dx_i, d/dy_i, d/dtheta_i) of log(measure), each shaped like x."""
        c, s, K, N, det, cof = cache
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.kind == "volume":
                adj = (cof[..., _ADJ9]
                       / det[..., None]).reshape(cof.shape[:-1] + (3, 3))
                G = adj @ K  # N^-1 K
                G0, G1, G2 = G[..., 0, :], G[..., 1, :], G[..., 2, :]
            else:
                adj = cof[..., _ADJ9].reshape(cof.shape[:-1] + (3, 3))
                u = self.u_t
                Kt = np.swapaxes(K, -1, -2)
                if self.literal:
                    # d log beta / dK = -u'' (K^T u'')^T / (u''^T N u'')
                    q = np.einsum("i,...ij,j->...", u, N, u)
                    G = -(u[:, None] * (Kt @ u)[..., None, :]) / q[..., None, None]
                else:
                    # w = N^-1 u': d log alpha / dK = w (K^T w)^T / (u'^T w)
                    w = (adj @ u) / det[..., None]
                    q = np.einsum("i,...i->...", u, w)
                    G = w[..., :, None] * (Kt @ w[..., None])[..., None, :, 0] / q[..., None,
                                                                                     None]
                G0, G1, G2 = G[..., 0, :], G[..., 1, :], G[..., 2, :]
        return G2 * s, -G2 * c, G1 * c - G0 * s + G2 * (x * c + y * s)


@dataclass(frozen=True)
class AttachmentResult:
    """Output of the generator: body-frame poses [x_i, y_i, theta_i] and the climb.

    For :func:`generate_attachment_poses_global` the history, iterations and initial poses
    are those of the winning climb; ``method``, ``starts`` (climbs run), ``best_start`` and
    ``final_measures`` (one per climb, index 0 = the paper climb) describe the search.
    """

    poses_body: np.ndarray
    arc_positions_m: np.ndarray
    measure_history: np.ndarray  # measure value per accepted iteration (starts at the start)
    iterations: int
    converged: bool
    restarted_spread: bool = False
    initial_poses_body: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    method: str = "paper"
    starts: int = 1
    best_start: int = 0
    final_measures: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def measure_initial(self) -> float:
        return float(self.measure_history[0])

    @property
    def measure_final(self) -> float:
        return float(self.measure_history[-1])

    @property
    def monotone(self) -> bool:
        h = self.measure_history
        return bool(np.all(np.diff(h) >= -1e-12 * np.abs(h[:-1]).clip(1e-300)))


# --- the boundary, vectorised over any stack of phantoms -----------------------------------
def _wrap(x: np.ndarray) -> np.ndarray:
    """Angle into [-pi, pi] (cheap; the exact (-pi, pi] wrap is applied to outputs)."""
    return x - _TWO_PI * np.rint(x * (1.0 / _TWO_PI))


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
        err1 = _wrap(th - phi1)
        a1 = np.abs(err1)
        corner = v >= 0
        if not corner.any():
            return np.where(a1 <= cone + _CONE_TOL, th, phi1 + np.copysign(cone, err1))
        phi2 = self.phi_prev[e]
        err2 = _wrap(th - phi2)
        a2 = np.where(corner, np.abs(err2), np.inf)
        inside = np.minimum(a1, a2) <= cone + _CONE_TOL
        clipped = np.where(a1 <= a2, phi1 + np.copysign(cone, err1),
                           phi2 + np.copysign(cone, err2))
        return np.where(inside, th, clipped)

    def grid(self, points: int, thetas: int) -> tuple[np.ndarray, ...]:
        """Candidate poses for coordinate sweeps: every corner with angles across both faces'
        cones, ``points`` positions spread along the edges (by length) with angles across
        the face's cone. Returns (s, e, v, theta, points)."""
        u = np.linspace(-1.0, 1.0, max(int(thetas), 1)) if thetas > 1 else np.zeros(1)
        s_list = [np.repeat(self.cum, 2 * len(u))]
        th_list = [np.concatenate([np.concatenate([p + self.cone * u, q + self.cone * u])
                                   for p, q in zip(self.phi, self.phi_prev, strict=True)])]
        for e in range(self.k):
            q = max(1, int(round(points * self.length[e] / self.perimeter)))
            pos = self.cum[e] + self.length[e] * (np.arange(q) + 0.5) / q
            s_list.append(np.repeat(pos, len(u)))
            th_list.append(np.tile(self.phi[e] + self.cone * u, q))
        s, e, v = self.locate(np.concatenate(s_list))
        th = self.project(e, v, np.concatenate(th_list))
        return s, e, v, th, self.points(s, e)

    def in_cone(self, phi: np.ndarray, th: np.ndarray) -> np.ndarray:
        return np.abs(_wrap(th - phi)) <= self.cone + _CHECK_TOL

    def into_cone(self, phi: np.ndarray, th: np.ndarray) -> np.ndarray:
        """The angle of the cone around ``phi`` nearest to ``th``."""
        return phi + np.clip(_wrap(th - phi), -self.cone, self.cone)


def _pairwise(points: np.ndarray) -> np.ndarray:
    x, y = points[..., 0], points[..., 1]
    dx = x[..., :, None] - x[..., None, :]
    dy = y[..., :, None] - y[..., None, :]
    return np.sqrt(dx * dx + dy * dy)


# --- constraints -------------------------------------------------------------------------
def achievable_thrust_angle(
    hull: ConvexHull, s_m: float, theta_rad: float, cone_half_angle_rad: float
) -> float:
    """NOTES P9: project a thrust angle into the cone around the inward normal of the face at
    ``s`` (at a corner the nearer of the two faces' cones).

    >>> h = ConvexHull.rectangle(3.0, 2.0)   # s = 1 is on the +x face, inward normal = pi
    >>> round(achievable_thrust_angle(h, 1.0, 0.3, math.radians(60)), 6)  # pointing out
    2.094395
    >>> round(achievable_thrust_angle(h, 2.0, -1.7, math.radians(60)), 6)  # corner: +y face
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
    >>> thrust_angle_is_achievable(h, 1.0, 0.3, math.radians(60))
    False
    """
    for normal in hull.inward_normals_at(s_m):
        phi = math.atan2(normal[1], normal[0])
        if abs(float(wrap_angle_rad(theta_rad - phi))) <= cone_half_angle_rad + tol:
            return True
    return False


def pairwise_distances_m(points_m: np.ndarray) -> np.ndarray:
    """Distances between all pairs of points (any leading stack shape): (..., n, n)."""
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

    >>> s, th = initial_phantoms(ConvexHull.rectangle(3.0, 2.0), np.array([[10.0, 0.0]]),
    ...                          np.array([0.3]), math.radians(60))
    >>> s.tolist(), th.round(6).tolist()
    ([1.0], [2.094395])
    """
    b = _Boundary(hull, cone_half_angle_rad)
    s, e, v = b.locate(np.array([hull.ray_from_centre_param(p)
                                 for p in vessel_positions_body_m], dtype=float))
    th = b.project(e, v, np.asarray(vessel_headings_body_rad, dtype=float))
    return s, np.asarray(wrap_angle_rad(th), dtype=float).reshape(s.shape)


def poses_from_phantoms(hull: ConvexHull, s_m: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
    """Body-frame poses [x_i, y_i, theta_i] of phantoms at arc lengths ``s`` (any stack)."""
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


def _spread_many(hull: ConvexHull, S: np.ndarray,
                 sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`spread_phantoms` for each row of S at once; returns (spread S, feasible)."""
    S = np.asarray(S, dtype=float)
    B, n = S.shape
    P = hull.perimeter_m
    Sw = np.mod(S, P)
    order = np.argsort(Sw, axis=1)
    s = np.take_along_axis(Sw, order, axis=1)
    result = s.copy()
    done = np.zeros(B, dtype=bool)
    gap = min(P / n, 1.25 * sigma + 1e-6)
    todo = np.arange(B)
    for _ in range(200):
        sep = _min_distances(hull, s[todo]) >= sigma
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
        start = float(np.mod(np.mean(S[r]), P))
        for shift in np.arange(16) / 16.0:
            even = np.mod(start + (np.arange(n) + shift) * P / n, P)
            if _min_distances(hull, even[None])[0] >= sigma:
                result[r], done[r] = even, True
                break
    out = np.empty_like(result)
    np.put_along_axis(out, order, result, axis=1)
    return out, done


def _check_corner_rule(corner_rule: str) -> None:
    if corner_rule not in CORNER_RULES:
        raise ValueError(f"corner_rule must be one of {CORNER_RULES}, got {corner_rule!r}")


def generate_attachment_poses(
    hull: ConvexHull,
    initial_s_m: np.ndarray,
    initial_theta_rad: np.ndarray,
    mass_kg: float,
    inertia_kg_m2: float,
    *,
    measure: CapabilityMeasure | None = None,
    cone_half_angle_rad: float = math.radians(60.0),
    min_separation_m: float = 0.5,
    max_iterations: int = 2000,
    initial_step: float = 0.05,
    tolerance: float = 1e-9,
    corner_rule: str = "transfer",
) -> AttachmentResult:
    """Eq. (5), sampled: climb the capability measure from the given phantoms (the paper's
    method; NOTES P6-P10; ``corner_rule`` as in the module docstring).

    >>> hull = ConvexHull.rectangle(3.0, 2.0)
    >>> s0, th0 = initial_phantoms(hull, np.array([[10, -0.1], [15, 0], [13, 0.1], [7, 0.5]]),
    ...                            np.array([np.pi, np.pi, np.pi, np.pi + 0.1]), np.radians(60))
    >>> r = generate_attachment_poses(hull, s0, th0, 1000.0, 1083.0)
    >>> r.monotone, r.measure_final > 1000 * r.measure_initial
    (True, True)
    >>> strict = generate_attachment_poses(hull, s0, th0, 1000.0, 1083.0, corner_rule="strict")
    >>> bool(np.all(strict.poses_body[:, 0] == 1.5)), r.measure_final > strict.measure_final
    (True, True)
    """
    _check_corner_rule(corner_rule)
    climber = _Climber(hull, mass_kg, inertia_kg_m2, measure or CapabilityMeasure(),
                       cone_half_angle_rad, min_separation_m, max_iterations, initial_step,
                       tolerance, corner_rule)
    b = climber.boundary
    s0, e0, v0 = b.locate(np.asarray(initial_s_m, dtype=float))
    th0 = b.project(e0, v0, np.asarray(initial_theta_rad, dtype=float))
    result = climber.climb(s0[None], th0[None]).result(0)
    if min_pairwise_distance_m(result.poses_body[:, :2]) >= min_separation_m - 1e-9:
        return result
    # NOTES P10: a pair ended closer than sigma; climb from the spread start and from the
    # spread end state with sigma enforced from the first step, keep the higher
    restarts_s = [spread_phantoms(hull, s0, min_separation_m)]
    restarts_th = [th0]
    try:
        restarts_s.append(spread_phantoms(hull, result.arc_positions_m, min_separation_m))
        restarts_th.append(result.poses_body[:, 2])
    except ValueError:
        pass
    s1, e1, v1 = b.locate(np.array(restarts_s))
    again = climber.climb(s1, b.project(e1, v1, np.array(restarts_th)))
    best = int(np.argmax(again.final_values))
    r = again.result(best)
    return AttachmentResult(
        r.poses_body, r.arc_positions_m, r.measure_history, r.iterations, r.converged, True,
        poses_from_phantoms(hull, s0, th0),
    )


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

    >>> S, TH = attachment_starts(ConvexHull.rectangle(3.0, 2.0), 4, 8, math.radians(60),
    ...                           0.5, np.random.default_rng(0))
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


def generate_attachment_poses_many(
    hull: ConvexHull,
    starts_s_m: np.ndarray,
    starts_theta_rad: np.ndarray,
    mass_kg: float,
    inertia_kg_m2: float,
    *,
    measure: CapabilityMeasure | None = None,
    cone_half_angle_rad: float = math.radians(60.0),
    min_separation_m: float = 0.5,
    max_iterations: int = 2000,
    initial_step: float = 0.05,
    tolerance: float = 1e-9,
    corner_rule: str = "transfer",
    chunk: int = 2048,
) -> list[AttachmentResult]:
    """Eq. (5) from a stack of starts (rows of ``starts_*``), climbed together; the same
    climb as :func:`generate_attachment_poses` row by row, without its sigma restart (the
    starts should already be sigma apart, as :func:`attachment_starts` makes them).

    >>> S, TH = attachment_starts(ConvexHull.rectangle(3.0, 2.0), 4, 4, math.radians(60),
    ...                           0.5, np.random.default_rng(0))
    >>> rs = generate_attachment_poses_many(ConvexHull.rectangle(3.0, 2.0), S, TH, 1e3, 1083.0)
    >>> len(rs), all(r.monotone for r in rs)
    (4, True)
    """
    _check_corner_rule(corner_rule)
    climber = _Climber(hull, mass_kg, inertia_kg_m2, measure or CapabilityMeasure(),
                       cone_half_angle_rad, min_separation_m, max_iterations, initial_step,
                       tolerance, corner_rule)
    S = np.atleast_2d(np.asarray(starts_s_m, dtype=float))
    TH = np.atleast_2d(np.asarray(starts_theta_rad, dtype=float))
    out: list[AttachmentResult] = []
    for lo in range(0, len(S), chunk):
        stack = climber.climb(S[lo:lo + chunk], TH[lo:lo + chunk])
        out.extend(stack.result(b) for b in range(len(stack.count)))
    return out


def generate_attachment_poses_global(
    hull: ConvexHull,
    initial_s_m: np.ndarray,
    initial_theta_rad: np.ndarray,
    mass_kg: float,
    inertia_kg_m2: float,
    *,
    measure: CapabilityMeasure | None = None,
    cone_half_angle_rad: float = math.radians(60.0),
    min_separation_m: float = 0.5,
    starts: int = 64,
    seed: int = 0,
    max_iterations: int = 2000,
    initial_step: float = 0.05,
    tolerance: float = 1e-9,
    corner_rule: str = "transfer",
    refine: int = 8,
    rounds: int = 12,
    grid_points: int = 96,
    grid_thetas: int = 9,
    kicks: int = 2,
    kick_starts: int = 24,
) -> AttachmentResult:
    """Issue 5: a global search built on eq. (5)'s climb (NOTES: "nothing stops us from
    doing better"). Deterministic for a ``seed``; never below the paper climb.

    1. the paper climb from the given start (NOTES P7), and the climb from ``starts``
       stratified starts (:func:`attachment_starts`), all kept in a pool;
    2. up to ``rounds`` times, the ``refine`` best distinct pool entries not yet refined
       get *coordinate sweeps*: each phantom in turn jumps to the candidate pose that
       raises the measure most with the others fixed and sigma kept (P10) -- a boundary
       grid (every corner with both faces' cones, ``grid_points`` points along the edges,
       ``grid_thetas`` angles across each cone; NOTES P9) and the points sigma either side
       of every other phantom; a swept state that changed is climbed again and joins the
       pool. Sweeps and climbs never lower the measure.
    3. when the best entries are all refined, up to ``kicks`` times: ``kick_starts``
       perturbed copies of the two best (every phantom jiggled, or one moved anywhere)
       are climbed and join the pool, whose new best entries step 2 refines in turn.

    The pool's best wins. Phantoms are interchangeable for V and alpha (both depend on
    J J^T only), so a winner other than the paper climb has its poses assigned to the
    vessels by least total distance from their initial phantoms (vessel i gets row i).

    >>> hull = ConvexHull.rectangle(3.0, 2.0)
    >>> s0, th0 = initial_phantoms(hull, np.array([[10, -0.1], [15, 0], [13, 0.1], [7, 0.5]]),
    ...                            np.array([np.pi, np.pi, np.pi, np.pi + 0.1]), np.radians(60))
    >>> g = generate_attachment_poses_global(hull, s0, th0, 1000.0, 1083.0, starts=16)
    >>> g.monotone, round(g.measure_final * 1e9, 2), g.method
    (True, 6.56, 'global')
    """
    _check_corner_rule(corner_rule)
    measure = measure or CapabilityMeasure()
    paper = generate_attachment_poses(
        hull, initial_s_m, initial_theta_rad, mass_kg, inertia_kg_m2, measure=measure,
        cone_half_angle_rad=cone_half_angle_rad, min_separation_m=min_separation_m,
        max_iterations=max_iterations, initial_step=initial_step, tolerance=tolerance,
        corner_rule=corner_rule)
    n = len(paper.poses_body)
    rng = np.random.default_rng(seed)
    climber = _Climber(hull, mass_kg, inertia_kg_m2, measure, cone_half_angle_rad,
                       min_separation_m, max_iterations, initial_step, tolerance, corner_rule)
    # the pool: end states and where their climb is (None = the paper climb)
    values = [paper.measure_final]
    arcs = [paper.arc_positions_m]
    thetas = [paper.poses_body[:, 2]]
    source: list[tuple[_ClimbStack, int] | None] = [None]

    def add(stack: _ClimbStack) -> None:
        fv = stack.final_values
        for r in range(len(fv)):
            values.append(float(fv[r]))
            arcs.append(stack.s[r])
            thetas.append(stack.poses[r, :, 2])
            source.append((stack, r))

    S, TH = attachment_starts(hull, n, starts, cone_half_angle_rad, min_separation_m, rng)
    if len(S):
        add(climber.climb(S, TH))
    grid = climber.boundary.grid(grid_points, grid_thetas)
    refined: set[int] = set()
    for _ in range(rounds if refine > 0 else 0):
        tops: list[int] = []
        for q in np.argsort(-np.array(values), kind="stable"):
            if all(abs(values[q] - values[p]) > 1e-9 * abs(values[p]) for p in tops):
                tops.append(int(q))
            if len(tops) == refine:
                break
        todo = [q for q in tops if q not in refined]
        if not todo:
            if kicks <= 0 or kick_starts <= 0:
                break
            kicks -= 1
            kicked = _kicked_starts(climber.boundary, [arcs[q] for q in tops[:2]],
                                    [thetas[q] for q in tops[:2]], kick_starts, rng)
            S_k, ok = _spread_many(hull, kicked[0], min_separation_m)
            if ok.any():
                s_k, e_k, v_k = climber.boundary.locate(S_k[ok])
                add(climber.climb(s_k, climber.boundary.project(e_k, v_k, kicked[1][ok])))
            continue
        refined.update(todo)
        s_sw, th_sw, changed = climber.sweep(np.array([arcs[q] for q in todo]),
                                             np.array([thetas[q] for q in todo]), grid,
                                             grid_thetas)
        if changed.any():
            add(climber.climb(s_sw[changed], th_sw[changed]))
    final_measures = np.array(values)
    best = int(np.argmax(final_measures))
    meta = dict(method="global", starts=len(final_measures), best_start=best,
                final_measures=final_measures)
    if source[best] is None:
        return AttachmentResult(paper.poses_body, paper.arc_positions_m, paper.measure_history,
                                paper.iterations, paper.converged, paper.restarted_spread,
                                paper.initial_poses_body, **meta)
    stack, r = source[best]
    start_pts = paper.initial_poses_body[:, :2]
    cost = _pairwise(np.concatenate([start_pts, stack.poses[r, :, :2]]))[:n, n:]
    res = stack.result(r, _assignment(cost))
    return AttachmentResult(res.poses_body, res.arc_positions_m, res.measure_history,
                            res.iterations, res.converged, False, res.initial_poses_body,
                            **meta)


def _kicked_starts(b: _Boundary, arcs: list[np.ndarray], thetas: list[np.ndarray],
                   count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Perturbed copies of end states (global method, step 3): alternately every phantom
    jiggled (arc ~ N(0, 0.1 P/n), angle ~ N(0, 0.3 cone)) or one phantom moved anywhere
    with any angle in its cone."""
    n = len(arcs[0])
    S = np.empty((count, n))
    TH = np.empty((count, n))
    for r in range(count):
        q = r % len(arcs)
        s, th = arcs[q].copy(), thetas[q].copy()
        if (r // len(arcs)) % 2 == 0:
            s += rng.normal(0.0, 0.1 * b.perimeter / n, n)
            th += rng.normal(0.0, 0.3 * b.cone, n)
        else:
            j = int(rng.integers(n))
            s[j] = rng.random() * b.perimeter
            _, e_j, _ = b.locate(s[j:j + 1])
            th[j] = b.phi[e_j[0]] + b.cone * (2.0 * rng.random() - 1.0)
        S[r], TH[r] = s, th
    return S, TH


def _assignment(cost: np.ndarray) -> np.ndarray:
    """Least-total-cost assignment of rows to columns (Hungarian method, O(n^3)); returns
    the column of each row.

    >>> _assignment(np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])).tolist()
    [1, 0, 2]
    """
    n = len(cost)
    INF = math.inf
    u, v = [0.0] * (n + 1), [0.0] * (n + 1)
    p, way = [0] * (n + 1), [0] * (n + 1)  # p[j]: row (1-based) assigned to column j
    for i in range(1, n + 1):
        p[0], j0 = i, 0
        minv, used = [INF] * (n + 1), [False] * (n + 1)
        while True:
            used[j0] = True
            i0, delta, j1 = p[j0], INF, 0
            for j in range(1, n + 1):
                if not used[j]:
                    cur = float(cost[i0 - 1, j - 1]) - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j], way[j] = cur, j0
                    if minv[j] < delta:
                        delta, j1 = minv[j], j
            for j in range(n + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
    col = np.zeros(n, dtype=int)
    for j in range(1, n + 1):
        col[p[j] - 1] = j - 1
    return col


# --- the stacked climb ---------------------------------------------------------------------
@dataclass
class _ClimbStack:
    """A stack of B finished climbs (each row one start)."""

    s: np.ndarray  # (B, n)
    poses: np.ndarray  # (B, n, 3), theta wrapped to (-pi, pi]
    history: np.ndarray  # (B, max_iterations + 1), valid up to count
    count: np.ndarray  # (B,)
    iterations: np.ndarray  # (B,)
    converged: np.ndarray  # (B,)
    initial_poses: np.ndarray  # (B, n, 3)

    @property
    def final_values(self) -> np.ndarray:
        return self.history[np.arange(len(self.count)), self.count - 1]

    def result(self, b: int, order: np.ndarray | None = None) -> AttachmentResult:
        """Row b as an AttachmentResult; ``order`` reassigns phantoms to vessels."""
        idx = np.arange(self.s.shape[1]) if order is None else np.asarray(order)
        return AttachmentResult(
            self.poses[b, idx].copy(), self.s[b, idx].copy(),
            self.history[b, : self.count[b]].copy(), int(self.iterations[b]),
            bool(self.converged[b]), False, self.initial_poses[b, idx].copy(),
        )


class _Climber:
    """Eq. (5) sampled, for a stack of starts at once (module docstring for the rules)."""

    def __init__(self, hull: ConvexHull, mass_kg: float, inertia_kg_m2: float,
                 measure: CapabilityMeasure, cone: float, sigma: float, max_iterations: int,
                 initial_step: float, tolerance: float, corner_rule: str):
        self.boundary = _Boundary(hull, cone)
        self.evaluator = _Evaluator(measure, mass_kg, inertia_kg_m2)
        self.sigma = float(sigma)
        self.max_iterations = int(max_iterations)
        self.initial_step = float(initial_step)
        self.tolerance = float(tolerance)
        self.transfer = corner_rule == "transfer"

    def climb(self, S0: np.ndarray, TH0: np.ndarray) -> _ClimbStack:
        """Climb every row of (S0, TH0): feasible arc lengths and thrust angles, (B, n).

        The rows still climbing are kept compact; per iteration each takes at most one
        accepted step (an ordinary step found by backtracking, or a corner transfer).
        """
        bd, ev = self.boundary, self.evaluator
        s, e, v = bd.locate(np.asarray(S0, dtype=float))
        th = bd.project(e, v, np.asarray(TH0, dtype=float))
        B, n = s.shape
        pts = bd.points(s, e)
        value, cache = ev.evaluate(pts[..., 0], pts[..., 1], th)
        st = _State(s, e, v, th, pts, value, cache)
        out = _ClimbStack(s.copy(), np.concatenate([pts, th[..., None]], axis=-1),
                          np.empty((B, self.max_iterations + 1)), np.ones(B, dtype=int),
                          np.ones(B, dtype=int), np.zeros(B, dtype=bool),
                          np.concatenate([pts, th[..., None]], axis=-1))
        out.history[:, 0] = value
        ids = np.arange(B)  # output rows of the rows still climbing
        h = np.full(B, self.initial_step)
        stalls = np.zeros(B, dtype=int)
        probe = np.zeros(B, dtype=bool)  # this iteration tries corner transfers
        final = np.zeros(B, dtype=bool)  # ... and stops if none raises the measure
        done = ~(value > 0)  # a degenerate start (V = 0) has no gradient to follow
        converged = np.zeros(B, dtype=bool)
        sigma_on = self.sigma > 0 and n > 1

        for k in range(1, self.max_iterations + 1):
            if done.any():  # retire finished rows, keep the rest compact
                self._retire(out, st, ids, done, converged)
                keep = np.flatnonzero(~done)
                st, ids, h = st.take(keep), ids[keep], h[keep]
                stalls, probe, final = stalls[keep], probe[keep], final[keep]
                done, converged = done[keep], converged[keep]
            if ids.size == 0:
                break
            out.iterations[ids] = k
            old_value = st.value.copy()
            moved = np.zeros(ids.size, dtype=bool)
            stop = np.zeros(ids.size, dtype=bool)  # no ordinary step raises the measure
            regular = ~probe
            if probe.any():
                pi = np.flatnonzero(probe)
                got, cand = self._transfers(st.take(pi))
                won = pi[got]
                st.put(won, cand)
                moved[won] = True
                h[won] = self.initial_step
                stalls[won] = 0
                lost = pi[~got]
                ends = lost[final[lost]]
                done[ends] = True
                converged[ends] = True
                regular[lost[~final[lost]]] = True  # an early probe failed: climb on
                probe[:] = False
                final[:] = False
            if regular.any():
                gx, gy, gth = ev.log_gradient(st.pts[..., 0], st.pts[..., 1], st.cache)
                rate = self._rates(st, gx, gy)
                d_old = _pairwise(st.pts) if sigma_on else None
                if sigma_on:
                    rate = self._pin(st, rate, d_old)
                frozen = (np.abs(rate).max(axis=1) < 1e-12) & (np.abs(gth).max(axis=1) < 1e-12)
                stop |= regular & frozen
                pend = regular & ~frozen
                while pend.any():
                    tiny = pend & (h <= _STEP_FLOOR)
                    stop |= tiny
                    pend &= ~tiny
                    if not pend.any():
                        break
                    if pend.all():
                        sub, idx = st, slice(None)
                    else:
                        idx = np.flatnonzero(pend)
                        sub = st.take(idx)
                    cand = self._trial(sub, rate[idx], gth[idx], h[idx],
                                       None if d_old is None else d_old[idx])
                    changed = (np.any(np.abs(cand.pts - sub.pts) > 1e-13, axis=(1, 2))
                               | np.any(np.abs(cand.th - sub.th) > 1e-13, axis=1))
                    ok = (cand.value >= sub.value) & changed
                    if isinstance(idx, slice):
                        rows_ok = ok
                        rows_bad = ~ok
                    else:
                        rows_ok = np.zeros(ids.size, dtype=bool)
                        rows_ok[idx[ok]] = True
                        rows_bad = pend & ~rows_ok
                    st.put_mask(rows_ok, cand, ok)
                    moved |= rows_ok
                    h = np.where(rows_ok, np.minimum(h * 1.5, _MAX_STEP),
                                 np.where(rows_bad, h * 0.5, h))
                    pend = rows_bad
            if moved.any():
                r = ids[moved]
                out.history[r, out.count[r]] = st.value[moved]
                out.count[r] += 1
                gain = (st.value - old_value) / old_value
                stalls = np.where(moved, np.where(gain < self.tolerance, stalls + 1, 0), stalls)
                stop |= moved & (stalls >= _STALL_ITERATIONS)
                back = out.count[r] - 1 - _WINDOW  # ... or creeps (a zigzag)
                if np.any(back >= 0):
                    past = out.history[r, np.maximum(back, 0)]
                    slow = np.zeros(ids.size, dtype=bool)
                    slow[moved] = (back >= 0) & (st.value[moved] < past * (1.0 + _WINDOW_GAIN))
                    stop |= slow
                if self.transfer:  # try transfers early on a plateau, again before stopping
                    probe |= moved & (stalls == _EARLY_PROBE_STALLS)
            if stop.any():
                if self.transfer:
                    probe |= stop
                    final |= stop
                else:
                    done |= stop
                    converged |= stop
        converged |= probe  # out of iterations while about to try transfers
        self._retire(out, st, ids, np.ones(ids.size, dtype=bool), converged)
        return out

    def sweep(self, S: np.ndarray, TH: np.ndarray, grid: tuple[np.ndarray, ...],
              thetas: int = 9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coordinate sweeps of the global method: for each row of (S, TH) and each phantom
        in turn, move it to the candidate pose that raises the measure most with the others
        fixed, keeping every pair sigma apart (NOTES P9, P10). Candidates: the grid, and the
        points sigma (along the boundary) either side of every other phantom, with
        ``thetas`` angles across the cone there. Returns (s, theta, changed)."""
        bd, ev = self.boundary, self.evaluator
        gs, _, _, gth, gpts = grid
        s, e, v = bd.locate(np.asarray(S, dtype=float))
        th = bd.project(e, v, np.asarray(TH, dtype=float))
        pts = bd.points(s, e)
        value, _ = ev.evaluate(pts[..., 0], pts[..., 1], th)
        R, n = s.shape
        u = np.linspace(-1.0, 1.0, thetas) if thetas > 1 else np.zeros(1)
        changed = np.zeros(R, dtype=bool)
        for j in range(n):
            cs, cth, cpts = gs[None, :], gth[None, :], gpts[None, :, :]
            if n > 1 and self.sigma > 0:  # packed against a neighbour, at sigma
                nb = np.delete(s, j, axis=1)
                ns = np.concatenate([nb - self.sigma * (1 + 1e-6), nb + self.sigma * (1 + 1e-6)],
                                    axis=1)
                ns, ne, nv = bd.locate(np.repeat(ns, len(u), axis=1))
                nth = bd.project(ne, nv, bd.phi[ne] + bd.cone * np.tile(u, ns.shape[1] // len(u)))
                cs = np.concatenate([np.broadcast_to(cs, (R, len(gs))), ns], axis=1)
                cth = np.concatenate([np.broadcast_to(cth, (R, len(gs))), nth], axis=1)
                cpts = np.concatenate([np.broadcast_to(cpts, (R, len(gs), 2)),
                                       bd.points(ns, ne)], axis=1)
            G = cs.shape[1]
            X = np.repeat(pts[:, None, :, 0], G, axis=1)
            Y = np.repeat(pts[:, None, :, 1], G, axis=1)
            T = np.repeat(th[:, None, :], G, axis=1)
            X[:, :, j], Y[:, :, j], T[:, :, j] = cpts[..., 0], cpts[..., 1], cth
            vals, _ = ev.evaluate(X, Y, T)  # (R, G)
            if self.sigma > 0 and n > 1:
                others = np.delete(pts, j, axis=1)  # (R, n-1, 2)
                d = cpts[:, :, None, :] - others[:, None, :, :]
                ok = np.all(d[..., 0] ** 2 + d[..., 1] ** 2 >= self.sigma**2, axis=-1)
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

    def _retire(self, out: _ClimbStack, st: _State, ids: np.ndarray, mask: np.ndarray,
                converged: np.ndarray) -> None:
        r = ids[mask]
        if r.size == 0:
            return
        out.s[r] = st.s[mask]
        out.poses[r, :, :2] = st.pts[mask]
        out.poses[r, :, 2] = np.asarray(wrap_angle_rad(st.th[mask])).reshape(st.th[mask].shape)
        out.converged[r] = converged[mask]

    def _rates(self, cur: _State, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        """Eq. (5): signed arc-length rate of each phantom (+ CCW).

        s+ is the CCW tangent of the edge the phantom is on, s- the CW tangent (on a corner
        that of the edge ending there, NOTES P8); the phantom moves along the better one
        with speed D = max(G . s+, G . s-) if D > 0.
        """
        bd = self.boundary
        tp = bd.tangent[cur.e]
        d_plus = gx * tp[..., 0] + gy * tp[..., 1]
        d_minus = -d_plus
        corner = cur.v >= 0
        if corner.any():
            tm = bd.tangent_prev[cur.e]
            d_minus = np.where(corner, -(gx * tm[..., 0] + gy * tm[..., 1]), d_minus)
        D = np.maximum(d_plus, d_minus)
        return np.where(D > 0, np.where(d_plus >= d_minus, D, -D), 0.0)

    def _pin(self, c: _State, rate: np.ndarray, d_old: np.ndarray) -> np.ndarray:
        """NOTES P10 shortcut: a pair sigma apart (to 1e-6, as :meth:`_separate` leaves
        them) whose motion closes it would have both moves undone by nearly every trial, so
        neither moves this iteration."""
        bd = self.boundary
        near = np.abs(d_old - self.sigma) <= self.sigma * 1e-6
        if not near.any():
            return rate
        tan = np.where(((c.v >= 0) & (rate < 0))[..., None], bd.tangent_prev[c.e],
                       bd.tangent[c.e])
        vx, vy = rate * tan[..., 0], rate * tan[..., 1]
        x, y = c.pts[..., 0], c.pts[..., 1]
        closing = ((x[..., None, :] - x[..., :, None]) * (vx[..., None, :] - vx[..., :, None])
                   + (y[..., None, :] - y[..., :, None]) * (vy[..., None, :] - vy[..., :, None])
                   ) < 0
        return np.where(np.any(near & closing, axis=-1), 0.0, rate)

    def _trial(self, c: _State, rate: np.ndarray, th_rate: np.ndarray, h: np.ndarray,
               d_old: np.ndarray | None) -> _State:
        """One trial step of size h (per row)."""
        bd = self.boundary
        hh = h[:, None]
        corner = c.v >= 0
        ccw = bd.ext[c.e + 1] - c.s
        cw = np.where(corner, bd.length_prev[c.e], c.s - bd.cum[c.e])
        move = np.minimum(np.abs(rate) * hh, np.where(rate > 0, ccw, cw))  # P8: stop at
        s_try = c.s + np.sign(rate) * move                                  # the corner
        th_try = c.th + hh * th_rate
        if self.transfer and corner.any():
            # on a corner theta climbs in the union of both cones; a phantom leaves onto face
            # F only with theta in F's cone: if its theta is not, the step is evaluated both
            # ways, holding it on the corner and stepping it onto F with theta projected into
            # F's cone (NOTES P8, P9); the better is the trial
            th_union = bd.project(c.e, c.v, th_try)
            phi_f = np.where(rate > 0, bd.phi[c.e], bd.phi_prev[c.e])
            blocked = corner & (rate != 0) & ~bd.in_cone(phi_f, th_union)
            if blocked.any():
                hold = self._finish(c, np.where(blocked, c.s, s_try), th_try, d_old)
                leave = self._finish(c, s_try, th_try, d_old)
                return _State.pick(leave.value > hold.value, leave, hold)
        return self._finish(c, s_try, th_try, d_old)

    def _finish(self, c: _State, s_try: np.ndarray, th_try: np.ndarray,
                d_old: np.ndarray | None) -> _State:
        """Snap, keep sigma, project theta and evaluate a trial state."""
        bd = self.boundary
        s_new, e_new, v_new = bd.locate(s_try)
        pts = bd.points(s_new, e_new)
        if d_old is not None:
            s_new, e_new, v_new, pts = self._separate(c, d_old, s_new, e_new, v_new, pts)
        th_new = bd.project(e_new, v_new, th_try)
        value, cache = self.evaluator.evaluate(pts[..., 0], pts[..., 1], th_new)
        return _State(s_new, e_new, v_new, th_new, pts, value, cache)

    def _separate(self, c: _State, d_old: np.ndarray, s_new: np.ndarray, e_new: np.ndarray,
                  v_new: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, ...]:
        """NOTES P10: a pair at least sigma apart stays so, a closer pair may only separate.

        A move that would bring a pair below sigma is first shortened to where the pair
        reaches sigma (within one step a phantom's path is a straight segment, since a step
        never passes a corner); a move that still breaks the rule is undone.
        """
        sigma = self.sigma
        moved = s_new != c.s
        if not moved.any():
            return s_new, e_new, v_new, pts
        close = _pairwise(pts)
        close = (close < sigma) & (close < d_old - 1e-12)
        bad = np.any(close, axis=-1) & moved
        rows = np.flatnonzero(bad.any(axis=-1))
        if rows.size == 0:
            return s_new, e_new, v_new, pts
        # only the rows with a violation from here on
        s0, e0, v0, p0 = c.s[rows], c.e[rows], c.v[rows], c.pts[rows]
        sn, pn, close, bad, do = s_new[rows], pts[rows], close[rows], bad[rows], d_old[rows]
        # shorten: all phantoms move along their straight paths, p_i(t) = p_i + t u_i; for an
        # offending pair the first t in [0, 1] with |w + t du| = sigma (w = p_i - p_j,
        # du = u_i - u_j), or t = 0 if it starts closer than sigma and approaches
        ux, uy = pn[..., 0] - p0[..., 0], pn[..., 1] - p0[..., 1]
        dux = ux[:, :, None] - ux[:, None, :]
        duy = uy[:, :, None] - uy[:, None, :]
        wx = p0[..., 0][:, :, None] - p0[..., 0][:, None, :]
        wy = p0[..., 1][:, :, None] - p0[..., 1][:, None, :]
        a = dux * dux + duy * duy
        bq = dux * wx + duy * wy
        target = sigma * (1.0 + 1e-9)
        cq = wx * wx + wy * wy - target * target
        disc = bq * bq - a * cq
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hit = np.where(bq >= 0, np.inf, np.where(
                cq < 0, 0.0, np.where(disc >= 0, (-bq - np.sqrt(np.maximum(disc, 0.0))) / a,
                                      np.inf)))
        t_hit = np.where(close, np.maximum(t_hit, 0.0), np.inf)  # only the offending pairs
        t = np.where(bad, np.clip(np.min(t_hit, axis=-1), 0.0, 1.0), 1.0)
        P = self.boundary.perimeter
        delta = sn - s0
        delta -= P * np.rint(delta / P)
        sn, en, vn = self.boundary.locate(np.where(bad, s0 + t * delta, sn))
        pn = self.boundary.points(sn, en)
        still = sn != s0
        live = np.arange(len(rows))
        for _ in range(sn.shape[-1] + 1):  # undo whatever still breaks the rule
            d_new = _pairwise(pn[live])
            undo = np.any((d_new < sigma) & (d_new < do[live] - 1e-12), axis=-1) & still[live]
            hit = undo.any(axis=-1)
            if not hit.any():
                break
            live, undo = live[hit], undo[hit]
            sn[live] = np.where(undo, s0[live], sn[live])
            en[live] = np.where(undo, e0[live], en[live])
            vn[live] = np.where(undo, v0[live], vn[live])
            pn[live] = np.where(undo[..., None], p0[live], pn[live])
            still[live] &= ~undo
        s_new, e_new, v_new, pts = s_new.copy(), e_new.copy(), v_new.copy(), pts.copy()
        s_new[rows], e_new[rows], v_new[rows], pts[rows] = sn, en, vn, pn
        return s_new, e_new, v_new, pts

    def _transfers(self, c: _State) -> tuple[np.ndarray, _State]:
        """The "transfer" corner rule (NOTES P8, P9): every phantom on a corner whose theta
        lies outside a face's cone there is stepped onto that face with theta projected into
        the face's cone, by 1, 1/2, ... 1/32 of the face's length; per row the best trial
        that raises the measure and keeps sigma (P6, P10) is returned.

        Returns (mask over the rows of ``c`` that transfer, their new states).
        """
        bd = self.boundary
        corner = c.v >= 0
        nothing = np.zeros(len(c.s), dtype=bool)
        if not corner.any():
            return nothing, c.take(np.zeros(0, dtype=int))
        # the faces at a corner: edge e (leaving CCW, +1) and edge e - 1 (leaving CW, -1)
        groups = []
        for direction, phi in ((1.0, bd.phi[c.e]), (-1.0, bd.phi_prev[c.e])):
            rr, jj = np.nonzero(corner & ~bd.in_cone(phi, c.th))
            groups.append((rr, jj, np.full(rr.size, direction)))
        rr = np.concatenate([g[0] for g in groups])
        if rr.size == 0:
            return nothing, c.take(np.zeros(0, dtype=int))
        jj = np.concatenate([g[1] for g in groups])
        sense = np.concatenate([g[2] for g in groups])
        order = np.argsort(rr, kind="stable")
        rr, jj, sense = rr[order], jj[order], sense[order]
        e_at = c.e[rr, jj]
        face_len = np.where(sense > 0, bd.length[e_at], bd.length_prev[e_at])
        face_phi = np.where(sense > 0, bd.phi[e_at], bd.phi_prev[e_at])
        m = len(_TRANSFER_FRACTIONS)
        rr_m, jj_m = np.repeat(rr, m), np.repeat(jj, m)
        idx = np.arange(rr_m.size)
        S = c.s[rr_m]
        TH = c.th[rr_m]
        S[idx, jj_m] = c.s[rr_m, jj_m] + np.repeat(sense * face_len, m) * np.tile(
            _TRANSFER_FRACTIONS, rr.size)
        TH[idx, jj_m] = np.repeat(bd.into_cone(face_phi, c.th[rr, jj]), m)
        S, E, V = bd.locate(S)
        TH = bd.project(E, V, TH)
        pts = bd.points(S, E)
        ok = np.ones(rr_m.size, dtype=bool)
        if self.sigma > 0 and S.shape[1] > 1:
            d_old = _pairwise(c.pts[rr_m])[idx, jj_m]
            diff = pts[idx, jj_m][:, None, :] - pts
            d_new = np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)
            bad = (d_new < self.sigma) & (d_new < d_old - 1e-12)
            bad[idx, jj_m] = False
            ok = ~bad.any(axis=1)
        value, cache = self.evaluator.evaluate(pts[..., 0], pts[..., 1], TH)
        ok &= value > c.value[rr_m]
        if not ok.any():
            return nothing, c.take(np.zeros(0, dtype=int))
        score = np.where(ok, value, -np.inf)
        first = np.flatnonzero(np.diff(rr_m, prepend=-1))  # rr_m is sorted: one group a row
        best = np.maximum.reduceat(score, first)
        group = np.cumsum(np.diff(rr_m, prepend=-1) != 0) - 1
        pick = np.minimum.reduceat(np.where(score == best[group], idx, rr_m.size), first)
        pick = pick[np.isfinite(best)]
        cand = _State(S, E, V, TH, pts, value, cache).take(pick)
        got = nothing.copy()
        got[rr_m[pick]] = True
        return got, cand


@dataclass
class _State:
    """Phantoms of a stack of climbs: arc lengths, edges, corners, thrust angles, points,
    the measure and the evaluator's cache for its gradient."""

    s: np.ndarray
    e: np.ndarray
    v: np.ndarray
    th: np.ndarray
    pts: np.ndarray
    value: np.ndarray
    cache: tuple

    @staticmethod
    def pick(mask: np.ndarray, a: _State, b: _State) -> _State:
        """Row-wise: rows of ``a`` where ``mask``, else rows of ``b``."""
        def sel(x: np.ndarray | None, y: np.ndarray | None) -> np.ndarray | None:
            if x is None:
                return None
            return np.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y)
        return _State(*(sel(x, y) for x, y in zip(
            (a.s, a.e, a.v, a.th, a.pts, a.value), (b.s, b.e, b.v, b.th, b.pts, b.value),
            strict=True)), tuple(sel(x, y) for x, y in zip(a.cache, b.cache, strict=True)))

    def take(self, idx: np.ndarray) -> _State:
        if len(idx) == len(self.s) and (len(idx) == 0 or (idx[0] == 0 and idx[-1] == len(idx) - 1
                                                          and np.all(np.diff(idx) == 1))):
            return self  # every row, in order (read-only use)
        cache = None if self.cache is None else tuple(
            None if a is None else a[idx] for a in self.cache)
        return _State(self.s[idx], self.e[idx], self.v[idx], self.th[idx], self.pts[idx],
                      self.value[idx], cache)

    def put_mask(self, mask: np.ndarray, other: _State, other_mask: np.ndarray) -> None:
        """Rows ``mask`` of self become rows ``other_mask`` of other (equal counts)."""
        if not mask.any():
            return
        if mask.all() and other_mask.all() and len(other.s) == len(self.s):
            self.s, self.e, self.v, self.th = other.s, other.e, other.v, other.th
            self.pts, self.value, self.cache = other.pts, other.value, other.cache
            return
        self.s[mask], self.e[mask], self.v[mask] = (other.s[other_mask], other.e[other_mask],
                                                    other.v[other_mask])
        self.th[mask], self.pts[mask] = other.th[other_mask], other.pts[other_mask]
        self.value[mask] = other.value[other_mask]
        for mine, theirs in zip(self.cache, other.cache, strict=True):
            if mine is not None:
                mine[mask] = theirs[other_mask]

    def put(self, idx: np.ndarray, other: _State) -> None:
        if len(idx) == 0:
            return
        if len(idx) == len(self.s) == len(other.s) and np.all(idx == np.arange(len(idx))):
            self.s, self.e, self.v, self.th = other.s.copy(), other.e.copy(), other.v.copy(), \
                other.th.copy()
            self.pts, self.value = other.pts.copy(), other.value.copy()
            self.cache = tuple(None if a is None else a.copy() for a in other.cache)
            return
        self.s[idx], self.e[idx], self.v[idx] = other.s, other.e, other.v
        self.th[idx], self.pts[idx], self.value[idx] = other.th, other.pts, other.value
        if self.cache is None:
            self.cache = tuple(None if a is None else np.zeros((len(self.s),) + a.shape[1:])
                               for a in other.cache)
        for mine, theirs in zip(self.cache, other.cache, strict=True):
            if mine is not None:
                mine[idx] = theirs
