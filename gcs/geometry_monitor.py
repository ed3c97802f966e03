"""Hull intrusion and vessel spacing as the ground station sees them, for the whole fleet
at once (the mission's per-tick geometry monitor).

The all-pairs Python loop this replaces cost 81 ms per tick at 256 vessels (issue 12);
here the hull depths are one vectorised call and the spacing uses a k-d tree
(:class:`scipy.spatial.cKDTree`): each free vessel's nearest neighbour for the minimum
spacing, and the pairs within the contact distance for the contact events, so the cost
grows ~ n log n with the fleet.

Rules (unchanged from the loop): a free vessel (known pose, not latched) deeper inside the
hull than before raises the maximum intrusion, except one seen within the telemetry's
position grid of the surface just after its grab was sent (the latch race); spacing and
contacts count every pair of known vessels of which at least one is free; a pair starts a
contact event when it comes closer than the contact distance and ends it when it is at
least that far apart again (a pair of latched vessels, or one with an unknown pose, keeps
its contact state).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from controllers.angles import world_to_body_point
from controllers.hull import ConvexHull


@dataclass(frozen=True)
class GeometryObservation:
    """One tick's geometry: the deepest counted intrusion (m, -inf if none), the smallest
    counted vessel spacing (m, inf if none) and the contact events that started."""

    max_intrusion_m: float
    min_distance_m: float
    new_contacts: int


def observe_fleet_geometry(
    hull: ConvexHull,
    object_pose_world: np.ndarray,
    vessel_poses_world: np.ndarray,
    latched: np.ndarray,
    grab_race: np.ndarray,
    contact_distance_m: float,
    surface_tolerance_m: float,
    in_contact: set[tuple[int, int]],
) -> GeometryObservation:
    """One tick of the geometry monitor; updates ``in_contact`` (pairs ``(a, b)``, a < b,
    of vessel indices) in place.

    ``vessel_poses_world`` (n, 3), a row of NaN where the pose is unknown; ``latched`` (n,);
    ``grab_race`` (n,): the vessel's grab was sent recently enough that a pose on the hull
    surface (within ``surface_tolerance_m``) is the gripper snapping it on, not an
    intrusion.

    >>> hull = ConvexHull.rectangle(2.0, 2.0)
    >>> poses = np.array([[0.5, 0.0, 0.0], [3.0, 0.0, 0.0], [3.1, 0.0, 0.0]])
    >>> pairs = set()
    >>> g = observe_fleet_geometry(hull, np.zeros(3), poses, np.zeros(3, bool),
    ...                            np.zeros(3, bool), 0.3, 0.015, pairs)
    >>> round(g.max_intrusion_m, 3), round(g.min_distance_m, 3), g.new_contacts, pairs
    (0.5, 0.1, 1, {(1, 2)})
    """
    poses = np.asarray(vessel_poses_world, float).reshape(-1, 3)
    latched = np.asarray(latched, bool).reshape(-1)
    race = np.asarray(grab_race, bool).reshape(-1)
    known = np.all(np.isfinite(poses[:, :2]), axis=1)
    free = known & ~latched

    max_depth = -np.inf
    if free.any():
        idx = np.flatnonzero(free)
        body = np.atleast_2d(world_to_body_point(object_pose_world, poses[idx, :2]))
        depth = -np.atleast_1d(hull.signed_distance_m(body))
        counted = ~(race[idx] & (depth <= surface_tolerance_m))
        if counted.any():
            max_depth = float(depth[counted].max())

    min_dist = np.inf
    started = 0
    kidx = np.flatnonzero(known)
    if len(kidx) >= 2 and free.any():
        pts = poses[kidx, :2]
        tree = cKDTree(pts)
        is_free = free[kidx]
        d, _ = tree.query(pts[is_free], k=2)
        min_dist = float(np.min(d[:, 1]))
        close = tree.query_pairs(contact_distance_m, output_type="ndarray")
        now_close: set[tuple[int, int]] = set()
        for a, b in close:
            if not (is_free[a] or is_free[b]):
                continue
            ia, ib = int(kidx[a]), int(kidx[b])
            pair = (ia, ib) if ia < ib else (ib, ia)
            if float(np.hypot(*(pts[a] - pts[b]))) < contact_distance_m:
                now_close.add(pair)
        started = len(now_close - in_contact)
        # pairs that were in contact and are counted this tick but no longer close: ended
        ended = {p for p in in_contact if p not in now_close and known[p[0]] and known[p[1]]
                 and (free[p[0]] or free[p[1]])}
        in_contact -= ended
        in_contact |= now_close
    return GeometryObservation(max_depth, min_dist, started)
