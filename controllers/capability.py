"""The thrust-to-acceleration map J, eq. (3), and capability measures (Section II.C).

Attachment poses are body-frame rows ``[x_i_m, y_i_m, theta_i_rad]``; J maps the thrust
vector q (N) to body-frame accelerations A = [a_x (m/s^2), a_y (m/s^2), alpha (rad/s^2)].
"""

from __future__ import annotations

import numpy as np


def thrust_jacobian(
    attachment_poses_body: np.ndarray, mass_kg: float, inertia_kg_m2: float
) -> np.ndarray:
    """Eq. (3): the 3 x n matrix J with A = J q.

    Column i is [cos(th_i)/m, sin(th_i)/m, (x_i sin(th_i) - y_i cos(th_i))/I_z].

    >>> J = thrust_jacobian(np.array([[1.5, 0.0, np.pi], [0.0, 1.0, 0.0]]), 1000.0, 1000.0)
    >>> (J * 1000).round(6) + 0.0  # + 0.0 folds -0 into 0
    array([[-1.,  1.],
           [ 0.,  0.],
           [ 0., -1.]])
    """
    poses = np.asarray(attachment_poses_body, dtype=float)
    x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
    c, s = np.cos(th), np.sin(th)
    return np.vstack([c / mass_kg, s / mass_kg, (x * s - y * c) / inertia_kg_m2])


def jacobian_partials(
    attachment_poses_body: np.ndarray, mass_kg: float, inertia_kg_m2: float
) -> np.ndarray:
    """d J[:, i] / d(x_i, y_i, theta_i) of eq. (3): shape (n, 3 pose coords, 3 rows of J).

    >>> (jacobian_partials(np.array([[1.5, 0.0, np.pi]]), 1.0, 1.0).round(6) + 0.0).tolist()
    [[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, -1.5]]]
    """
    poses = np.asarray(attachment_poses_body, dtype=float)
    x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
    c, s = np.cos(th), np.sin(th)
    n = len(poses)
    d = np.zeros((n, 3, 3))
    d[:, 0, 2] = s / inertia_kg_m2
    d[:, 1, 2] = -c / inertia_kg_m2
    d[:, 2, 0] = -s / mass_kg
    d[:, 2, 1] = c / mass_kg
    d[:, 2, 2] = (x * c + y * s) / inertia_kg_m2
    return d


def normalised_jacobian(J: np.ndarray, mass_kg: float, inertia_kg_m2: float) -> np.ndarray:
    """diag(m, m, I_z) J: J with rows in consistent units (NOTES P5 option).

    >>> J = thrust_jacobian(np.array([[1.5, 0.5, np.pi]]), 1000.0, 1083.0)
    >>> (normalised_jacobian(J, 1000.0, 1083.0).round(6) + 0.0).tolist()
    [[-1.0], [0.0], [0.5]]
    """
    return np.diag([mass_kg, mass_kg, inertia_kg_m2]) @ J


def ellipsoid_volume(J: np.ndarray) -> float:
    """V = sqrt(det(J J^T)) (Section II.C); proportional to the volume of the ellipsoid
    {J q : |q| <= 1} = {A : A^T (J J^T)^-1 A <= 1} (NOTES P5).

    >>> round(ellipsoid_volume(np.eye(3) * 2.0), 9)
    8.0
    """
    det = float(np.linalg.det(J @ J.T))
    return float(np.sqrt(max(det, 0.0)))


def ellipsoid_volume_gradient(
    attachment_poses_body: np.ndarray, mass_kg: float, inertia_kg_m2: float
) -> np.ndarray:
    """dV/d(x_i, y_i, theta_i) for every vessel: shape (n, 3).

    dV = V tr((J J^T)^-1 dJ J^T), so dV/dJ = V (J J^T)^-1 J.

    >>> poses = np.array([[1.5, 0.5, np.pi], [1.5, -0.5, np.pi], [-1.5, 0.0, 0.3]])
    >>> g = ellipsoid_volume_gradient(poses, 1000.0, 1083.0)
    >>> g.shape
    (3, 3)
    """
    J = thrust_jacobian(attachment_poses_body, mass_kg, inertia_kg_m2)
    M = J @ J.T
    V = ellipsoid_volume(J)
    dV_dJ = V * np.linalg.solve(M, J)  # (3, n)
    d = jacobian_partials(attachment_poses_body, mass_kg, inertia_kg_m2)
    return np.einsum("ipr,ri->ip", d, dV_dJ)


def task_compatibility(J: np.ndarray, direction_body: np.ndarray) -> float:
    """alpha(u) = [u^T (J J^T)^-1 u]^(-1/2): distance from the origin to the ellipsoid
    {J q : |q| <= 1} along the unit body-frame direction u (NOTES P5, consistent form).

    >>> round(task_compatibility(np.diag([2.0, 1.0, 1.0]), np.array([1.0, 0.0, 0.0])), 6)
    2.0
    """
    u = _unit(direction_body)
    w = np.linalg.solve(J @ J.T, u)
    return float((u @ w) ** -0.5)


def task_compatibility_literal(J: np.ndarray, direction_body: np.ndarray) -> float:
    """The paper's printed alpha = [u^T (J J^T) u]^(-1/2) (NOTES P5, literal option).

    >>> round(task_compatibility_literal(np.diag([2.0, 1.0, 1.0]), np.array([1.0, 0, 0])), 6)
    0.5
    """
    u = _unit(direction_body)
    return float((u @ (J @ J.T) @ u) ** -0.5)


def task_compatibility_gradient(
    attachment_poses_body: np.ndarray,
    mass_kg: float,
    inertia_kg_m2: float,
    direction_body: np.ndarray,
    *,
    literal: bool = False,
) -> np.ndarray:
    """d alpha / d(x_i, y_i, theta_i), shape (n, 3), for the consistent or literal alpha
    (NOTES P5). Four vessels round the paper's object, the third turned by 0.3 rad:

    >>> P = np.array([[1.5, 0.5, np.pi], [1.5, -0.5, np.pi], [0.0, 1.0, -np.pi / 2 + 0.3],
    ...               [0.0, -1.0, np.pi / 2]])
    >>> g = task_compatibility_gradient(P, 1000.0, 1083.0, np.array([1.0, 0.0, 0.0]))
    >>> (g[2:] * 1e3).round(4).tolist()  # per m, m and rad, x 1e-3
    [[-0.0079, -0.0025, 0.0907], [0.0079, -0.0, -0.1026]]
    """
    J = thrust_jacobian(attachment_poses_body, mass_kg, inertia_kg_m2)
    u = _unit(direction_body)
    if literal:
        beta = task_compatibility_literal(J, u)
        d_dJ = -(beta**3) * np.outer(u, J.T @ u)
    else:
        w = np.linalg.solve(J @ J.T, u)
        alpha = float((u @ w) ** -0.5)
        d_dJ = alpha**3 * np.outer(w, J.T @ w)
    d = jacobian_partials(attachment_poses_body, mass_kg, inertia_kg_m2)
    return np.einsum("ipr,ri->ip", d, d_dJ)


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)
