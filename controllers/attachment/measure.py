"""The capability measures the generator climbs (Section II.C, eq. 3; NOTES P5): the
manipulability-ellipsoid volume V and the task compatibility alpha, with their gradients,
vectorised over stacks of phantom sets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.capability import (
    ellipsoid_volume,
    ellipsoid_volume_gradient,
    normalised_jacobian,
    task_compatibility,
    task_compatibility_gradient,
    task_compatibility_literal,
    thrust_jacobian,
)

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
        """V = sqrt(det J J^T) of eq. (3)'s J, or the task compatibility alpha (NOTES P5).

        >>> P = np.array([[1.5, 0.5, np.pi], [1.5, -0.5, np.pi], [0.0, 1.0, -np.pi / 2],
        ...               [0.0, -1.0, np.pi / 2]])
        >>> round(CapabilityMeasure().value(P, 1000.0, 1083.0) * 1e9, 6)
        1.30583
        """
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
        """d measure / d(x_i, y_i, theta_i), shape (n, 3).

        >>> P = np.array([[1.5, 0.5, np.pi], [1.5, -0.5, np.pi], [0.0, 1.0, -np.pi / 2],
        ...               [0.0, -1.0, np.pi / 2]])
        >>> (CapabilityMeasure().gradient(P, 1000.0, 1083.0)[0] * 1e9).round(3) + 0.0
        array([ 0.   ,  1.306, -1.959])
        """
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
