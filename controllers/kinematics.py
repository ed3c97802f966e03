"""Vessel kinematics, eq. (1), and the open-water velocity tracker, eq. (2)."""

from __future__ import annotations

import math

import numpy as np

from controllers.angles import wrap_angle_rad


def vessel_pose_rates(
    pose_world: np.ndarray, speed_mps: float, rudder_rad: float, length_L_m: float
) -> np.ndarray:
    """Eq. (1): [xdot, ydot, thetadot] of a free vessel; thetadot = u sin(delta) / (2L).

    >>> vessel_pose_rates(np.array([0.0, 0.0, 0.0]), 1.0, np.pi / 2, 0.5).round(6)
    array([1., 0., 1.])
    """
    theta = float(pose_world[2])
    return np.array(
        [
            speed_mps * math.cos(theta),
            speed_mps * math.sin(theta),
            speed_mps * math.sin(rudder_rad) / (2.0 * length_L_m),
        ]
    )


def min_turn_radius_m(length_L_m: float, max_rudder_rad: float) -> float:
    """Tightest turn of eq. (1): R = u / thetadot_max = 2L / sin(delta_max).

    >>> round(min_turn_radius_m(0.5, np.pi / 4), 4)
    1.4142
    """
    return 2.0 * length_L_m / math.sin(max_rudder_rad)


def integrate_vessel_pose(
    pose_world: np.ndarray, speed_mps: float, rudder_rad: float, length_L_m: float, dt_s: float
) -> np.ndarray:
    """Exact solution of eq. (1) for constant (u, delta) over dt (a straight line or an arc).

    >>> integrate_vessel_pose(np.array([0.0, 0.0, 0.0]), 2.0, 0.0, 0.5, 0.5).round(6)
    array([1., 0., 0.])
    >>> p = integrate_vessel_pose(np.zeros(3), 1.0, np.pi / 2, 0.5, np.pi / 2)
    >>> p.round(6)  # a quarter circle of radius 1 m
    array([1.      , 1.      , 1.570796])
    """
    x, y, theta = (float(v) for v in pose_world)
    omega = speed_mps * math.sin(rudder_rad) / (2.0 * length_L_m)
    dtheta = omega * dt_s
    if abs(dtheta) < 1e-9:
        dist = speed_mps * dt_s
        return np.array([x + dist * math.cos(theta), y + dist * math.sin(theta), theta])
    radius = speed_mps / omega
    new_theta = theta + dtheta
    return np.array(
        [
            x + radius * (math.sin(new_theta) - math.sin(theta)),
            y - radius * (math.cos(new_theta) - math.cos(theta)),
            float(wrap_angle_rad(new_theta)),
        ]
    )


def open_water_velocity_tracker(
    desired_velocity_world_mps: np.ndarray,
    heading_rad: float,
    *,
    heading_gain_K_u: float,
    length_L_m: float,
    max_speed_mps: float,
    max_rudder_rad: float = math.pi / 4,
) -> tuple[float, float]:
    """Eq. (2): speed u and rudder delta that track a desired planar velocity.

    Follows NOTES P3: atan2, wrapped heading error, applied speed min(|v_d|, max_speed),
    the rudder law evaluated at the applied speed, u = delta = 0 for a zero demand.
    Returns ``(speed_mps, rudder_rad)``.

    >>> u, d = open_water_velocity_tracker(np.array([0.0, 1.0]), 0.0, heading_gain_K_u=1.0,
    ...                                    length_L_m=0.5, max_speed_mps=2.0)
    >>> round(u, 6), round(d, 6)  # 90 deg error: turn rate saturates the rudder at pi/4
    (1.0, 0.785398)
    >>> open_water_velocity_tracker(np.zeros(2), 0.3, heading_gain_K_u=1.0,
    ...                             length_L_m=0.5, max_speed_mps=2.0)
    (0.0, 0.0)
    """
    vx, vy = float(desired_velocity_world_mps[0]), float(desired_velocity_world_mps[1])
    demanded_speed = math.hypot(vx, vy)
    if demanded_speed <= 1e-12:
        return 0.0, 0.0
    speed = min(demanded_speed, max_speed_mps)
    heading_error = float(wrap_angle_rad(math.atan2(vy, vx) - heading_rad))
    desired_turn_rate = heading_gain_K_u * heading_error
    ratio = 2.0 * length_L_m * desired_turn_rate / speed
    if abs(ratio) > math.sin(max_rudder_rad):
        rudder = math.copysign(max_rudder_rad, ratio)
    else:
        rudder = math.asin(ratio)
    return speed, rudder
