"""Manipulation controller, eq. (7): PD demand on the object pose, mapped to the body frame.

The thrust allocation that follows (pseudo-inverse, null-space redistribution, eq. 8, or
the exact allocator) lives in :mod:`controllers.allocation` and
:mod:`controllers.allocation_optimal`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.angles import pose_rotation, wrap_angle_rad


@dataclass(frozen=True)
class PdGains:
    """Gains of eq. (7); the paper's Section IV uses 10 for all four."""

    K_p: float = 10.0
    K_v: float = 10.0
    K_ptheta: float = 10.0
    K_vtheta: float = 10.0


def pose_error_world(
    target_pose_world: np.ndarray, object_pose_world: np.ndarray, *, wrap_angle: bool = True
) -> np.ndarray:
    """[x_d - x, y_d - y, theta_d - theta]; the angle wrapped to (-pi, pi] (NOTES P14) unless
    the mission asks for whole turns.

    >>> pose_error_world(np.array([-5.0, -10.0, np.pi]), np.array([0.0, 0.0, -3.0])).round(4)
    array([ -5.    , -10.    ,  -0.1416])
    """
    e = np.asarray(target_pose_world, dtype=float) - np.asarray(object_pose_world, dtype=float)
    if wrap_angle:
        e[2] = float(wrap_angle_rad(e[2]))
    return e


def pd_world_acceleration_demand(
    target_pose_world: np.ndarray,
    object_pose_world: np.ndarray,
    object_velocity_world: np.ndarray,
    gains: PdGains,
    *,
    target_velocity_world: np.ndarray | None = None,
    target_acceleration_world: np.ndarray | None = None,
    wrap_angle: bool = True,
) -> np.ndarray:
    """Eq. (7): A_w^d = K_p (p_d - p) + K_v (v_d - v) + a_d, per axis (x, y, theta).

    >>> pd_world_acceleration_demand(np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3),
    ...                              PdGains()).tolist()
    [10.0, 0.0, 0.0]
    """
    vd = np.zeros(3) if target_velocity_world is None else np.asarray(target_velocity_world)
    ad = np.zeros(3) if target_acceleration_world is None else np.asarray(target_acceleration_world)
    e = pose_error_world(target_pose_world, object_pose_world, wrap_angle=wrap_angle)
    kp = np.array([gains.K_p, gains.K_p, gains.K_ptheta])
    kv = np.array([gains.K_v, gains.K_v, gains.K_vtheta])
    return kp * e + kv * (vd - np.asarray(object_velocity_world, dtype=float)) + ad


def body_acceleration_demand(
    world_demand: np.ndarray,
    object_pose_world: np.ndarray,
    object_velocity_world: np.ndarray | None = None,
    *,
    damping_linear_per_s: float = 0.0,
    damping_angular_per_s: float = 0.0,
) -> np.ndarray:
    """R^-1 A_w^d (eq. 7): the body-frame demand J q must meet (NOTES P14).

    With non-zero damping this also feeds forward the known damping of eq. (4), so that
    R A - K_f v equals the world demand (an option; the paper applies none).

    >>> body_acceleration_demand(np.array([1.0, 0.0, 0.5]),
    ...                          np.array([0.0, 0.0, np.pi / 2])).round(6).tolist()
    [0.0, -1.0, 0.5]
    """
    demand = np.asarray(world_demand, dtype=float).copy()
    if object_velocity_world is not None and (damping_linear_per_s or damping_angular_per_s):
        k = np.array([damping_linear_per_s, damping_linear_per_s, damping_angular_per_s])
        demand = demand + k * np.asarray(object_velocity_world, dtype=float)
    return pose_rotation(float(object_pose_world[2])).T @ demand
