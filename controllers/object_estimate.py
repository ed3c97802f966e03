"""The object's pose from latched vessels (when its tracker is silent).

A latched vessel i at body-frame attachment [x_i, y_i, theta_i] sits at world pose
p_i = p_o + R(theta_o) [x_i, y_i], heading theta_o + theta_i (NOTES P2). Given several,
the least-squares object pose is: theta_o = circular mean of (heading_i - theta_i) and
p_o = mean(p_i - R(theta_o) [x_i, y_i]).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.angles import rotation_2d


def object_pose_from_latched_vessels(
    vessel_poses_world: np.ndarray, attachment_poses_body: np.ndarray
) -> np.ndarray:
    """Least-squares object pose [x_m, y_m, theta_rad] from k >= 1 latched vessels.

    >>> att = np.array([[1.5, 0.0, np.pi], [-1.5, 0.0, 0.0]])
    >>> ves = np.array([[1.0, 3.5, -np.pi / 2], [1.0, 0.5, np.pi / 2]])  # object at (1, 2), +90 deg
    >>> object_pose_from_latched_vessels(ves, att).round(6).tolist()
    [1.0, 2.0, 1.570796]
    """
    v = np.asarray(vessel_poses_world, dtype=float)
    a = np.asarray(attachment_poses_body, dtype=float)
    d = v[:, 2] - a[:, 2]
    theta = math.atan2(float(np.mean(np.sin(d))), float(np.mean(np.cos(d))))
    centre = np.mean(v[:, :2] - a[:, :2] @ rotation_2d(theta).T, axis=0)
    return np.array([centre[0], centre[1], theta])


def attachment_pose_from_world(
    object_pose_world: np.ndarray, vessel_pose_world: np.ndarray
) -> np.ndarray:
    """Body-frame attachment [x_i, y_i, theta_i] of a vessel seen at a world pose.

    >>> attachment_pose_from_world(np.array([1.0, 2.0, np.pi / 2]),
    ...                            np.array([1.0, 3.5, -np.pi / 2 + 0.1])).round(6).tolist()
    [1.5, 0.0, -3.041593]
    """
    o = np.asarray(object_pose_world, dtype=float)
    p = np.asarray(vessel_pose_world, dtype=float)
    xy = (p[:2] - o[:2]) @ rotation_2d(o[2])
    th = math.atan2(math.sin(p[2] - o[2]), math.cos(p[2] - o[2]))
    return np.array([xy[0], xy[1], th])
