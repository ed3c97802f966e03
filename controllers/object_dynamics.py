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


def predict_object_state(
    pose_world: np.ndarray,
    velocity_world: np.ndarray,
    command_times_s: np.ndarray,
    body_accelerations: np.ndarray,
    t_from_s: float,
    t_to_s: float,
    damping_linear_per_s: float,
    damping_angular_per_s: float,
    *,
    step_s: float = 0.01,
    literal_damping: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (4) integrated from ``t_from_s`` to ``t_to_s`` under the body accelerations that
    were commanded meanwhile (row k applies from ``command_times_s[k]`` until the next row;
    before the first row: none): where the object will be when a command sent at
    ``t_to_s`` starts acting, seen from a pose observed one link round trip earlier (a
    Smith predictor: the PD of eq. (7) then acts on the present, not on the past).

    >>> p, v = predict_object_state(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0]),
    ...                             np.array([[-1.0, 0.0, 0.0]]), 0.0, 0.2, 0.0, 0.0)
    >>> p.round(3).tolist(), v.round(3).tolist()  # braking at 1 m/s^2 for 0.2 s
    ([0.179, 0.0, 0.0], [0.8, 0.0, 0.0])
    """
    pose = np.asarray(pose_world, dtype=float).copy()
    vel = np.asarray(velocity_world, dtype=float).copy()
    times = np.asarray(command_times_s, dtype=float).reshape(-1)
    accels = np.asarray(body_accelerations, dtype=float).reshape(-1, 3)
    horizon = float(t_to_s) - float(t_from_s)
    if horizon <= 0.0:
        return pose, vel
    steps = max(1, int(np.ceil(horizon / step_s - 1e-9)))
    dt = horizon / steps
    for k in range(steps):
        s = float(t_from_s) + k * dt
        idx = int(np.searchsorted(times, s + 1e-12, side="right")) - 1
        body = accels[idx] if idx >= 0 else np.zeros(3)
        a = object_world_acceleration(body, pose, vel, damping_linear_per_s,
                                      damping_angular_per_s, literal_damping=literal_damping)
        pose, vel = integrate_object_state(pose, vel, a, dt)
    return pose, vel
