"""Vessel kinematics, eq. (1), and the open-water velocity tracker, eq. (2)."""

from __future__ import annotations

import math

import numpy as np

from controllers.angles import wrap_angle_rad

# The paper's vessel (Section IV), the defaults wherever a vessel is described: eq. (1)'s
# half-length L, the rudder limit, the top speed, and eq. (2)'s heading gain K_u.
PAPER_LENGTH_L_M = 0.5
PAPER_MAX_RUDDER_RAD = math.pi / 4
PAPER_MAX_SPEED_MPS = 2.0
PAPER_HEADING_GAIN_K_U = 1.0


def vessel_pose_rates(
    pose_world: np.ndarray, speed_mps: float, rudder_rad: float, length_L_m: float
) -> np.ndarray:
    """Eq. (1): [xdot, ydot, thetadot] of a free vessel; thetadot = u sin(delta) / (2L).

    >>> vessel_pose_rates(np.array([0.0, 0.0, 0.0]), 1.0, np.pi / 2, 0.5).round(6)
    array([1., 0., 1.])
    """
    theta = float(pose_world[2])
    turn_rate = float(vessel_turn_rates_radps(speed_mps, rudder_rad, length_L_m))
    return np.array([speed_mps * math.cos(theta), speed_mps * math.sin(theta), turn_rate])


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
    turn_rate = vessel_turn_rates_radps(speed_mps, rudder_rad, length_L_m)
    return advance_vessel_poses(np.asarray(pose_world, float), speed_mps, turn_rate, dt_s)


def open_water_velocity_tracker(
    desired_velocity_world_mps: np.ndarray,
    heading_rad: float,
    *,
    heading_gain_K_u: float,
    length_L_m: float,
    max_speed_mps: float,
    max_rudder_rad: float = PAPER_MAX_RUDDER_RAD,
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
    speed, rudder = track_velocities(
        np.asarray(desired_velocity_world_mps, float)[:2], np.asarray(heading_rad, float),
        heading_gain_K_u=heading_gain_K_u, length_L_m=length_L_m,
        max_speed_mps=max_speed_mps, max_rudder_rad=max_rudder_rad)
    return float(speed), float(rudder)


# --------------------------------------------------------------------------------------
# eqs. (1)-(2) vectorised over any stack of vessels: the one implementation of the motion
# (the one-vessel functions above, the simulator's world, the planner's predictor and the
# benchmark's batch world all run these)
# --------------------------------------------------------------------------------------


def vessel_turn_rates_radps(
    speed_mps: np.ndarray | float, rudder_rad: np.ndarray | float, length_L_m: np.ndarray | float
) -> np.ndarray:
    """Eq. (1), third row, for any stack: ``thetadot = u sin(delta) / (2L)`` (rad/s).

    >>> vessel_turn_rates_radps(np.array([1.0, 2.0]), np.array([np.pi / 2, 0.0]), 0.5)
    array([1., 0.])
    """
    return np.asarray(speed_mps, float) * np.sin(rudder_rad) / (2.0 * np.asarray(length_L_m))


def heading_rates_toward_radps(
    direction_rad: np.ndarray | float,
    heading_rad: np.ndarray | float,
    heading_gain_K_u: np.ndarray | float,
    max_turn_rate_radps: np.ndarray | float,
) -> np.ndarray:
    """Eq. (2)'s heading response for any stack: ``K_u * wrap(direction - theta)``, clipped
    to the tightest turn ``+-u / R_min`` (= u sin(delta_max) / 2L: the rudder saturates).

    >>> heading_rates_toward_radps(np.array([np.pi / 2, 0.1]), 0.0, 1.0, 1.0).round(6)
    array([1. , 0.1])
    """
    err = wrap_angle_rad(np.asarray(direction_rad) - heading_rad)
    rate_max = np.asarray(max_turn_rate_radps)
    return np.minimum(np.maximum(heading_gain_K_u * err, -rate_max), rate_max)  # np.clip


def advance_vessel_states(
    x_m: np.ndarray,
    y_m: np.ndarray,
    theta_rad: np.ndarray,
    speed_mps: np.ndarray | float,
    turn_rate_radps: np.ndarray | float,
    dt_s: float | np.ndarray,
    *,
    wrap_heading: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact solution of eq. (1) for constant speed and turn rate over ``dt_s``, for a stack
    of vessels given as components (``x_m``, ``y_m``, ``theta_rad``, ENU, NOTES P1; every
    argument broadcasts). A straight line where ``|thetadot dt| < 1e-9``, else the arc of
    radius ``u / thetadot``; an arc's heading is wrapped to (-pi, pi] unless
    ``wrap_heading=False`` (a predictor that wraps once at the end). Returns the new
    ``(x_m, y_m, theta_rad)``. :func:`advance_vessel_poses` is the same on ``(..., 3)``
    poses; :func:`integrate_vessel_pose` is the same arithmetic for one vessel in floats.

    >>> x, y, th = advance_vessel_states(np.zeros(2), np.zeros(2), np.zeros(2), 1.0,
    ...                                  np.array([1.0, 0.0]), np.pi / 2)
    >>> x.round(6).tolist(), y.round(6).tolist(), th.round(6).tolist()
    ([1.0, 1.570796], [1.0, 0.0], [1.570796, 0.0])
    """
    u = np.asarray(speed_mps, float)
    w = np.asarray(turn_rate_radps, float)
    dth = w * dt_s
    straight = np.abs(dth) < 1e-9
    nth = th_arc = theta_rad + dth
    if wrap_heading:
        th_arc = wrap_angle_rad(nth)
    sin_th, cos_th = np.sin(theta_rad), np.cos(theta_rad)
    if not straight.any():  # every vessel on an arc: the same arithmetic, no selections
        r = u / w
        return (x_m + r * (np.sin(nth) - sin_th), y_m - r * (np.cos(nth) - cos_th), th_arc)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(straight, 0.0, u / np.where(straight, 1.0, w))
    step = u * dt_s
    return (np.where(straight, x_m + step * cos_th, x_m + r * (np.sin(nth) - sin_th)),
            np.where(straight, y_m + step * sin_th, y_m - r * (np.cos(nth) - cos_th)),
            np.where(straight, theta_rad, th_arc))


def advance_vessel_poses(
    poses_world: np.ndarray,
    speed_mps: np.ndarray | float,
    turn_rate_radps: np.ndarray | float,
    dt_s: float,
    *,
    wrap_heading: bool = True,
) -> np.ndarray:
    """:func:`advance_vessel_states` on poses: ``poses_world`` ``(..., 3)`` rows
    ``[x_m, y_m, theta_rad]``, ``speed_mps`` and ``turn_rate_radps`` broadcast against
    ``(...)``; returns the new poses, ``(..., 3)``.

    One vessel is a stack of one, N vessels a stack of N:

    >>> advance_vessel_poses(np.array([0.0, 0.0, 0.0]), 2.0, 0.0, 0.5).round(6)
    array([1., 0., 0.])
    >>> p = advance_vessel_poses(np.zeros((2, 3)), np.array([1.0, 1.0]), np.array([1.0, 0.0]),
    ...                          np.pi / 2)
    >>> p.round(6)  # a quarter circle of radius 1 m, and 1.57 m straight on
    array([[1.      , 1.      , 1.570796],
           [1.570796, 0.      , 0.      ]])
    """
    pose = np.asarray(poses_world, float)
    x, y, th = advance_vessel_states(pose[..., 0], pose[..., 1], pose[..., 2], speed_mps,
                                     turn_rate_radps, dt_s, wrap_heading=wrap_heading)
    return np.stack(np.broadcast_arrays(x, y, th), axis=-1)


def track_velocities(
    desired_velocity_world_mps: np.ndarray,
    heading_rad: np.ndarray,
    *,
    heading_gain_K_u: np.ndarray | float,
    length_L_m: np.ndarray | float,
    max_speed_mps: np.ndarray | float,
    max_rudder_rad: np.ndarray | float = PAPER_MAX_RUDDER_RAD,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2) (:func:`open_water_velocity_tracker`) for a stack of vessels: desired
    velocities ``(..., 2)`` world m/s and headings ``(...)`` -> ``(speed_mps, rudder_rad)``,
    each ``(...)``; u = delta = 0 for a zero demand (NOTES P3).

    >>> u, d = track_velocities(np.array([[0.0, 1.0], [0.0, 0.0]]), np.zeros(2),
    ...                         heading_gain_K_u=1.0, length_L_m=0.5, max_speed_mps=2.0)
    >>> u.tolist(), d.round(6).tolist()  # 90 deg error saturates the rudder; zero demand
    ([1.0, 0.0], [0.785398, 0.0])
    """
    v = np.asarray(desired_velocity_world_mps, float)
    vx, vy = v[..., 0], v[..., 1]
    demand = np.hypot(vx, vy)
    moving = demand > 1e-12
    speed = np.where(moving, np.minimum(demand, max_speed_mps), 0.0)
    err = wrap_angle_rad(np.arctan2(vy, vx) - heading_rad)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = 2.0 * np.asarray(length_L_m) * (heading_gain_K_u * err) / np.where(
            moving, speed, 1.0)
    rudder = _rudder_for_ratio(ratio, max_rudder_rad)
    return speed, np.where(moving, rudder, 0.0)


def rudders_for_turn_rates_rad(
    speed_mps: np.ndarray | float,
    turn_rate_radps: np.ndarray | float,
    *,
    length_L_m: np.ndarray | float,
    max_rudder_rad: np.ndarray | float = PAPER_MAX_RUDDER_RAD,
) -> np.ndarray:
    """Eq. (2)'s rudder law for any stack: the rudder that turns at ``turn_rate_radps`` at
    (signed) speed ``u``, eq. (1) inverted, ``delta = asin(2 L thetadot / u)``, saturated at
    ``+-max_rudder_rad``; 0 where ``u`` = 0.

    >>> rudders_for_turn_rates_rad(np.array([1.0, 1.0, -1.0, 0.0]),
    ...                            np.array([0.5, 5.0, 0.5, 1.0]), length_L_m=0.5).round(6)
    array([ 0.523599,  0.785398, -0.523599,  0.      ])
    """
    u = np.asarray(speed_mps, float)
    moving = np.abs(u) >= 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = 2.0 * np.asarray(length_L_m) * np.asarray(turn_rate_radps) / np.where(
            moving, u, 1.0)
    return np.where(moving, _rudder_for_ratio(ratio, max_rudder_rad), 0.0)


def _rudder_for_ratio(ratio: np.ndarray, max_rudder_rad: np.ndarray | float) -> np.ndarray:
    """asin(ratio), saturated at +-max_rudder_rad (sin(delta) = 2 L thetadot / u)."""
    d_max = np.asarray(max_rudder_rad, float)
    return np.where(np.abs(ratio) > np.sin(d_max), np.copysign(d_max, ratio),
                    np.arcsin(np.clip(ratio, -1.0, 1.0)))


def step_vessels(
    poses_world: np.ndarray,
    desired_velocity_world_mps: np.ndarray,
    dt_s: float,
    *,
    heading_gain_K_u: np.ndarray | float,
    length_L_m: np.ndarray | float,
    max_speed_mps: np.ndarray | float,
    max_rudder_rad: np.ndarray | float = PAPER_MAX_RUDDER_RAD,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One simulator step of free vessels (as ``vehicle_sim.world.World.step``): eq. (2)'s
    speed and rudder for the desired velocities, then eq. (1) exactly over ``dt_s``.
    Returns ``(poses (..., 3), speed_mps (...), rudder_rad (...))``.

    >>> p, u, d = step_vessels(np.array([[0.0, 0.0, 0.0]]), np.array([[2.0, 0.0]]), 0.5,
    ...                        heading_gain_K_u=1.0, length_L_m=0.5, max_speed_mps=2.0)
    >>> p.round(6).tolist(), u.tolist(), d.tolist()
    ([[1.0, 0.0, 0.0]], [2.0], [0.0])
    """
    speed, rudder = track_velocities(
        desired_velocity_world_mps, np.asarray(poses_world, float)[..., 2],
        heading_gain_K_u=heading_gain_K_u, length_L_m=length_L_m, max_speed_mps=max_speed_mps,
        max_rudder_rad=max_rudder_rad)
    rate = vessel_turn_rates_radps(speed, rudder, length_L_m)
    return advance_vessel_poses(poses_world, speed, rate, dt_s), speed, rudder
