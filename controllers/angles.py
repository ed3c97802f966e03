"""Angle helpers shared by every controller."""

from __future__ import annotations

import math
from typing import overload

import numpy as np

_TWO_PI = 2.0 * np.pi


@overload
def wrap_angle_rad(angle_rad: float) -> float: ...
@overload
def wrap_angle_rad(angle_rad: np.ndarray) -> np.ndarray: ...
@overload
def wrap_angle_rad(angle_rad: float | np.ndarray) -> float | np.ndarray: ...
def wrap_angle_rad(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle to (-pi, pi] (NOTES P3).

    >>> round(float(wrap_angle_rad(3 * np.pi / 2)), 6)
    -1.570796
    >>> float(wrap_angle_rad(np.pi)) == float(np.pi)
    True
    >>> wrap_angle_rad(-math.pi) == math.pi
    True

    One float takes plain float arithmetic (the same bits as numpy's ``mod``: Python's float
    ``%`` is the same fmod-and-adjust, at a thirtieth of the cost of an array round trip;
    the simulator wraps several angles per vessel per step).
    """
    if isinstance(angle_rad, float):
        return math.pi - (math.pi - angle_rad) % _TWO_PI
    wrapped = np.pi - np.mod(np.pi - np.asarray(angle_rad, dtype=float), 2.0 * np.pi)
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def rotation_2d(angle_rad: float) -> np.ndarray:
    """The 2x2 rotation taking body-frame vectors to the world frame.

    >>> np.round(rotation_2d(np.pi / 2) @ np.array([1.0, 0.0]), 6)
    array([0., 1.])
    """
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


def pose_rotation(theta_w_rad: float) -> np.ndarray:
    """R of eq. (4): rotates body-frame accelerations [a_x, a_y, alpha] into the world.

    >>> np.round(pose_rotation(np.pi) @ np.array([1.0, 0.0, 2.0]), 6)
    array([-1.,  0.,  2.])
    """
    R = np.eye(3)
    R[:2, :2] = rotation_2d(theta_w_rad)
    return R


def body_to_world_point(object_pose_world: np.ndarray, point_body_m: np.ndarray) -> np.ndarray:
    """World position of body-frame point(s) on an object at pose [x_w, y_w, theta_w].

    >>> body_to_world_point(np.array([1.0, 2.0, np.pi / 2]), np.array([1.0, 0.0])).round(6)
    array([1., 3.])
    """
    pose = np.asarray(object_pose_world, dtype=float)
    pts = np.asarray(point_body_m, dtype=float)
    return pts @ rotation_2d(pose[2]).T + pose[:2]


def world_to_body_point(object_pose_world: np.ndarray, point_world_m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`body_to_world_point`.

    >>> world_to_body_point(np.array([1.0, 2.0, np.pi / 2]), np.array([1.0, 3.0])).round(6)
    array([1., 0.])
    """
    pose = np.asarray(object_pose_world, dtype=float)
    pts = np.asarray(point_world_m, dtype=float)
    return (pts - pose[:2]) @ rotation_2d(pose[2])
