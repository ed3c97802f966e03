"""The paper's engagement law, eq. (6), as printed (with the NOTES P11 reading of gamma).
"""

from __future__ import annotations

import numpy as np

from controllers.angles import wrap_angle_rad


def paper_engagement_velocity(
    vessel_position_world: np.ndarray,
    target_position_world: np.ndarray,
    target_thrust_heading_world_rad: float | np.ndarray,
    gain_K_e: float,
    *,
    literal_gamma: bool = False,
) -> np.ndarray:
    """Eq. (6): ``v = K_e e + (|e| gamma)^2 tau_bar`` (world frame, m/s, unsaturated).

    ``e = target - position``, ``lambda = atan2(e)``; ``tau_bar`` is the unit vector at
    ``lambda + sgn(gamma) pi/2`` (the shortest swing onto the approach line). NOTES P11:
    ``gamma = wrap(lambda - theta_thrust)``, zero when the vessel sits behind the contact point
    on the approach line (so the field there is purely radial); ``literal_gamma=True`` gives
    the printed ``gamma = (pi + lambda) - theta_d`` (wrapped, NOTES P3), zero on the ray
    through the object. Works on one vessel ((2,) arrays) or many ((n, 2) arrays).

    >>> v = paper_engagement_velocity(np.array([5.0, 0.0]), np.array([1.5, 0.0]), np.pi, 1.0)
    >>> v.round(6).tolist()  # on the approach line: purely radial, K_e e
    [-3.5, 0.0]
    >>> v = paper_engagement_velocity(np.array([5.0, 1.0]), np.array([1.5, 0.0]), np.pi, 1.0)
    >>> bool(v[1] < 0)  # above the line: swung back down towards it
    True
    """
    p = np.asarray(vessel_position_world, dtype=float)
    q = np.asarray(target_position_world, dtype=float)
    single = p.ndim == 1 and q.ndim == 1
    p2, q2 = np.atleast_2d(p), np.atleast_2d(q)
    e = q2 - p2
    lam = np.arctan2(e[:, 1], e[:, 0])
    theta_d = np.broadcast_to(np.asarray(target_thrust_heading_world_rad, float), lam.shape)
    if literal_gamma:
        gamma = np.asarray(wrap_angle_rad((np.pi + lam) - theta_d))  # as printed
    else:
        gamma = np.asarray(wrap_angle_rad(lam - theta_d))  # NOTES P11
    sign = np.where(gamma >= 0.0, 1.0, -1.0)
    ang = lam + sign * (np.pi / 2.0)
    tau = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    mag = (np.linalg.norm(e, axis=1) * gamma) ** 2
    v = gain_K_e * e + mag[:, None] * tau
    return v[0] if single else v
