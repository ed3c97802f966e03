"""Target geometry of "docking": where a vessel stops, the heading it aims at, the latch's
cone rule (NOTES P9) and the capture test (NOTES P13).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.engagement.config import EngagementConfig
from controllers.hull import ConvexHull


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def ray_hull_distance_m(point: np.ndarray, direction: np.ndarray, hull: ConvexHull) -> float:
    """Distance along ``direction`` (unit) from ``point`` to the hull boundary (inf if none).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> ray_hull_distance_m(np.array([5.0, 0.0]), np.array([-1.0, 0.0]), h)
    3.5
    """
    return _ray_hull_hit(point, direction, hull)[0]


def _ray_hull_hit(
    point: np.ndarray, direction: np.ndarray, hull: ConvexHull
) -> tuple[float, float]:
    """(distance along the unit ``direction`` to the hull boundary, cosine between the
    direction and the inward normal of the edge hit); ``(inf, 1)`` if the ray misses."""
    hit = hull.ray_hit(point, direction)
    if hit is None:
        return math.inf, 1.0
    t, j, _ = hit
    return t, float(np.asarray(direction, float) @ hull.edge_inward_normals[j])


def _ray_hull_hits(
    points: np.ndarray, directions: np.ndarray, hull: ConvexHull
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_ray_hull_hit` for many rays at once (rows of ``points`` and unit
    ``directions``, as :meth:`ConvexHull.ray_hit` computes each): distances (inf where a
    ray misses) and the cosines to the inward normal of the edge hit (1 where it misses).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> t, c = _ray_hull_hits(np.array([[5.0, 0.0], [5.0, 0.0]]),
    ...                       np.array([[-1.0, 0.0], [1.0, 0.0]]), h)
    >>> t.tolist(), c.tolist()
    ([3.5, inf], [1.0, 1.0])
    """
    p = np.asarray(points, float).reshape(-1, 2)
    d = np.asarray(directions, float).reshape(-1, 2)
    e = hull.edge_vectors_m
    ap = hull.vertices_m[None, :, :] - p[:, None, :]
    den = d[:, 0:1] * e[None, :, 1] - d[:, 1:2] * e[None, :, 0]
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    t = (ap[..., 0] * e[None, :, 1] - ap[..., 1] * e[None, :, 0]) / den
    u = (ap[..., 0] * d[:, 1:2] - ap[..., 1] * d[:, 0:1]) / den
    valid = ok & (t >= 0.0) & (u >= -1e-9) & (u <= 1.0 + 1e-9)
    tt = np.where(valid, t, np.inf)
    j = np.argmin(tt, axis=1)
    rows = np.arange(len(p))
    dist = tt[rows, j]
    nrm = hull.edge_inward_normals[j]
    cos_in = np.where(np.isfinite(dist), d[:, 0] * nrm[:, 0] + d[:, 1] * nrm[:, 1], 1.0)
    return dist, cos_in


def stop_back_m(target_world: np.ndarray, hull: ConvexHull, config: EngagementConfig) -> float:
    """How far before the attachment point, along its approach line, "docking" stops a
    vessel: ``stop_margin_m / cos(alpha)`` with alpha the angle between the aimed thrust and
    the face's inward normal (the best face at a corner; at most 60 deg by NOTES P9), so the
    stopped vessel is at least ``stop_margin_m`` (signed distance) outside the hull however
    the link delays or quantises what the ground station sees, yet well within the gripper's
    reach (NOTES P13, 0.2 m).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> round(stop_back_m(np.array([1.5, 0.0, np.pi]), h, EngagementConfig()), 6)
    0.04
    >>> edge = np.pi + EngagementConfig().achievable_cone_rad  # on the cone's edge (60 deg)
    >>> round(stop_back_m(np.array([1.5, 0.0, edge]), h, EngagementConfig()), 6)
    0.08
    """
    s = hull.closest_param(np.asarray(target_world[:2], float))
    h = _unit(float(target_world[2]))
    c = max(float(h @ nrm) for nrm in hull.inward_normals_at(s))
    return config.stop_margin_m / max(0.5, c)


def aim_heading_rad(target_world: np.ndarray, hull: ConvexHull, config: EngagementConfig) -> float:
    """The heading "docking" steers for: the target's thrust angle, moved inside the
    achievable cone of its face (NOTES P9) by ``cone_margin_rad`` if it sits on or beyond the
    cone's edge, so that a latch request is not refused for a hair's breadth. The change is
    at most the margin for a valid target, far inside the heading tolerance (NOTES P13).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> cfg = EngagementConfig()
    >>> round(math.degrees(aim_heading_rad(np.array([1.5, 0.0, np.pi]), h, cfg)), 6)
    180.0
    >>> edge = np.pi + cfg.achievable_cone_rad  # on the cone's edge of the +x face (60 deg)
    >>> round(math.degrees(aim_heading_rad(np.array([1.5, 0.0, edge]), h, cfg)), 6)
    -123.0
    """
    th = float(target_world[2])
    s = hull.closest_param(np.asarray(target_world[:2], float))
    normals = hull.inward_normals_at(s)
    lim = max(0.0, config.achievable_cone_rad - config.cone_margin_rad)
    best, best_dev = th, math.inf
    for nrm in normals:
        phi = math.atan2(nrm[1], nrm[0])
        dev = float(wrap_angle_rad(th - phi))
        clipped = phi + max(-lim, min(lim, dev))
        change = abs(dev - max(-lim, min(lim, dev)))
        if change < best_dev:
            best, best_dev = float(wrap_angle_rad(clipped)), change
    return best


def _in_cone(pose: np.ndarray, hull: ConvexHull, cfg: EngagementConfig) -> bool:
    """The latch's own rule (NOTES P9, as ``vehicle_sim.world.World.try_latch`` applies it):
    the heading within the achievable cone of the inward normal of a face within reach."""
    p = np.asarray(pose[:2], float)
    a = hull.vertices_m
    e = hull.edge_vectors_m
    u = np.clip(((p - a) * e).sum(axis=1) / hull.edge_lengths_m**2, 0.0, 1.0)
    d = np.linalg.norm(a + u[:, None] * e - p, axis=1)
    near = d <= max(cfg.capture_distance_m, float(d.min()) + 1e-9)
    h = _unit(float(pose[2]))
    best = max(float(h @ nrm) for nrm, ok in zip(hull.edge_inward_normals, near, strict=True)
               if ok)
    return best >= math.cos(cfg.achievable_cone_rad) - 1e-12


def _in_cone_many(poses: np.ndarray, hull: ConvexHull, cfg: EngagementConfig) -> np.ndarray:
    """:func:`_in_cone` for the rows of ``poses`` at once.

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> _in_cone_many(np.array([[1.6, 0.0, np.pi], [1.6, 0.0, 0.0]]), h,
    ...               EngagementConfig()).tolist()
    [True, False]
    """
    p = np.asarray(poses, float).reshape(-1, 3)
    a = hull.vertices_m
    e = hull.edge_vectors_m
    rel = p[:, None, :2] - a[None]
    u = np.clip((rel[..., 0] * e[None, :, 0] + rel[..., 1] * e[None, :, 1])
                / hull.edge_lengths_m**2, 0.0, 1.0)
    d = np.linalg.norm(a[None] + u[..., None] * e[None] - p[:, None, :2], axis=2)
    near = d <= np.maximum(cfg.capture_distance_m, d.min(axis=1) + 1e-9)[:, None]
    nrm = hull.edge_inward_normals
    c = np.cos(p[:, 2:3]) * nrm[None, :, 0] + np.sin(p[:, 2:3]) * nrm[None, :, 1]
    best = np.max(np.where(near, c, -np.inf), axis=1)
    return best >= math.cos(cfg.achievable_cone_rad) - 1e-12


def _p13_many(poses: np.ndarray, targets: np.ndarray,
              cfg: EngagementConfig) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_p13` for the rows of ``poses`` and ``targets`` at once."""
    dist = np.hypot(poses[:, 0] - targets[:, 0], poses[:, 1] - targets[:, 1])
    head = np.abs(np.asarray(wrap_angle_rad(poses[:, 2] - targets[:, 2]), float))
    return (dist <= cfg.capture_distance_m) & (head <= cfg.heading_tolerance_rad), dist


def _p13(pose: np.ndarray, target: np.ndarray, cfg: EngagementConfig) -> tuple[bool, float]:
    dist = float(np.hypot(pose[0] - target[0], pose[1] - target[1]))
    head = abs(float(wrap_angle_rad(pose[2] - target[2])))
    return dist <= cfg.capture_distance_m and head <= cfg.heading_tolerance_rad, dist
