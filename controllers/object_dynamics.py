"""Object dynamics, eq. (4): world accelerations of the manipulated object."""

from __future__ import annotations

import numpy as np

from controllers.angles import pose_rotation


def object_world_acceleration(
    body_acceleration: np.ndarray,
    object_pose_world: np.ndarray,
    object_velocity_world: np.ndarray,
    damping_linear_per_s: float,
    damping_angular_per_s: float,
    *,
    literal_damping: bool = False,
) -> np.ndarray:
    """Eq. (4): A_w = R A - diag(K_f, K_f, K_ftheta) [xdot, ydot, thetadot] (NOTES P4).

    ``literal_damping=True`` uses the printed -K_f [K_f xdot, K_f ydot, K_ftheta thetadot]
    (K_f squared on the linear terms, K_f K_ftheta on the angular one).

    >>> object_world_acceleration(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, np.pi / 2]),
    ...                           np.array([2.0, 0.0, 0.0]), 0.25, 0.25).round(6).tolist()
    [-0.5, 1.0, 0.0]
    """
    v = np.asarray(object_velocity_world, dtype=float)
    if literal_damping:
        damping = damping_linear_per_s * np.array(
            [damping_linear_per_s, damping_linear_per_s, damping_angular_per_s]
        )
    else:
        damping = np.array([damping_linear_per_s, damping_linear_per_s, damping_angular_per_s])
    return pose_rotation(float(object_pose_world[2])) @ np.asarray(body_acceleration) - damping * v


def integrate_object_state(
    pose_world: np.ndarray,
    velocity_world: np.ndarray,
    world_acceleration: np.ndarray,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Semi-implicit Euler step of the object's pose and velocity (velocity first).

    >>> p, v = integrate_object_state(np.zeros(3), np.zeros(3), np.array([1.0, 0, 0]), 0.1)
    >>> p.round(6).tolist(), v.round(6).tolist()
    ([0.01, 0.0, 0.0], [0.1, 0.0, 0.0])
    """
    new_velocity = np.asarray(velocity_world, dtype=float) + dt_s * np.asarray(world_acceleration)
    new_pose = np.asarray(pose_world, dtype=float) + dt_s * new_velocity
    return new_pose, new_velocity
