"""Geometry checks of the mission config: the operating area, points in polygons, and
the world -> object body transform the start-position check needs."""

from __future__ import annotations

import math

import numpy as np

from asv_interface.config.schema import MissionSettings


def operating_area_problem(m: MissionSettings, pose: np.ndarray) -> str:
    """Why an object target pose is not allowed ("" if it is).

    >>> operating_area_problem(MissionSettings(waypoints_world=()), np.array([1e6, 0, 0]))[:46]
    'outside the operating area (1e+06 m from the o'
    """
    p = np.asarray(pose, dtype=float)
    if p.shape[0] < 2 or not np.all(np.isfinite(p)):
        return "must be finite"
    r = float(math.hypot(p[0], p[1]))
    if r > m.operating_area_radius_m:
        return (f"outside the operating area ({r:.4g} m from the origin, "
                f"mission.operating_area_radius_m = {m.operating_area_radius_m:g})")
    if m.operating_area_polygon_m and not inside_polygon(m.operating_area_polygon_m,
                                                         float(p[0]), float(p[1])):
        return "outside the operating area (mission.operating_area_polygon_m)"
    return ""


def inside_polygon(poly: tuple[tuple[float, float], ...], x: float, y: float) -> bool:
    """Even-odd rule; points on an edge count as inside.

    >>> sq = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))
    >>> inside_polygon(sq, 1, 1), inside_polygon(sq, 3, 1), inside_polygon(sq, 2, 1)
    (True, False, True)
    """
    inside = False
    n = len(poly)
    for k in range(n):
        (x1, y1), (x2, y2) = poly[k], poly[(k + 1) % n]
        cross = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
        if (min(x1, x2) <= x <= max(x1, x2) and min(y1, y2) <= y <= max(y1, y2)
                and abs(cross) <= 1e-9 * max(1.0, abs(x2 - x1) + abs(y2 - y1))):
            return True
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def world_to_body(pose: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A world point [x, y] in the body frame of ``pose`` [x, y, theta].

    >>> b = world_to_body(np.array([1.0, 0.0, math.pi / 2]), np.array([1.0, 2.0]))
    >>> [round(float(x), 9) + 0.0 for x in b]  # 2 m north of a pose heading north: ahead
    [2.0, 0.0]
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = p - pose[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
