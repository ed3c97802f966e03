"""Hull intrusion and vessel spacing as the ground station sees them, for the whole fleet
at once (the mission's per-tick geometry monitor).

The all-pairs Python loop this replaces cost 81 ms per tick at 256 vessels (issue 12);
here the hull depths are one vectorised call and the spacing uses a k-d tree
(:class:`scipy.spatial.cKDTree`): each free vessel's nearest neighbour for the minimum
spacing, and the pairs within the contact distance for the contact events, so the cost
grows ~ n log n with the fleet; with no vessel latched, one radius search holds both
(:func:`controllers.contact_scoring.spacing_pairs`).

The rule is :func:`controllers.contact_scoring.score_contacts` (shared with the
simulator's world), given the pairs :func:`candidate_pairs` picks (all of a small fleet's,
else those a k-d tree found). In short:
a free vessel (known pose, not latched) deeper inside the hull than before raises the
maximum intrusion, except one seen within the telemetry's position grid of the surface just
after its grab was sent (the latch race); spacing and contacts count every pair of known
vessels of which at least one is free; a pair starts a contact event when it comes closer
than the contact distance and ends it when it is at least that far apart again (a pair of
latched vessels, or one with an unknown pose, keeps its contact state).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.contact_scoring import candidate_pairs, score_contacts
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
    score = score_contacts(hull, object_pose_world, poses[:, :2], latched, in_contact,
                           contact_distance_m, exempt=grab_race,
                           surface_tolerance_m=surface_tolerance_m,
                           candidate_pairs=candidate_pairs(poses[:, :2], latched,
                                                           contact_distance_m))
    in_contact.clear()
    in_contact |= score.in_contact
    return GeometryObservation(score.max_intrusion_m, score.min_distance_m, score.new_contacts)


def _ordered_pair(a: int, b: int) -> tuple[int, int]:
    """The pair ``(a, b)`` smaller first (as ``tuple(sorted((a, b)))``)."""
    return (a, b) if a <= b else (b, a)


def _grab_race(grab_sent_s: Mapping[int, float | None], t: float, race_window_s: float,
               n: int, where: dict[int, int] | None) -> np.ndarray:
    """(n,) bool: the vessel at position k had its grab sent at most ``race_window_s``
    before ``t`` (``grab_sent_s``: vessel index -> when, None or absent: never); ``where``
    maps an index to its position (None: position k is index k).

    >>> _grab_race({0: 1.0, 2: 0.2, 3: None, 7: 1.0}, 1.2, 0.5, 4, None).tolist()
    [True, False, False, False]
    >>> _grab_race({5: 1.0, 9: 1.1, 2: 1.2}, 1.2, 0.5, 2, {9: 0, 5: 1}).tolist()
    [True, True]
    """
    race = np.zeros(n, bool)
    if not grab_sent_s:
        return race
    # None -> NaN, whose difference compares False: ``grab is not None and t - grab <= w``
    sent = np.array(list(grab_sent_s.values()), float).reshape(-1)
    ids = np.array(list(grab_sent_s), int).reshape(-1)
    recent = ids[t - sent <= race_window_s]
    if where is None:
        race[recent[(recent >= 0) & (recent < n)]] = True
    else:
        race[[where[i] for i in recent.tolist() if i in where]] = True
    return race


def observe_state_geometry(
    hull: ConvexHull,
    object_pose_world: np.ndarray,
    state: Any,
    vessel_poses_world: np.ndarray,
    dropped: set[int],
    grab_sent_s: Mapping[int, float | None],
    race_window_s: float,
    contact_distance_m: float,
    surface_tolerance_m: float,
    in_contact: set[tuple[int, int]],
) -> tuple[GeometryObservation, set[tuple[int, int]]]:
    """:func:`observe_fleet_geometry` for a :class:`gcs.vessel.FleetState`: a dropped
    vessel (silent, rebooted: no longer steered by the mission) is left out - where it
    drifts is not a docking intrusion nor a contact; a vessel whose grab was sent at most
    ``race_window_s`` ago is in the latch race. ``in_contact`` holds vessel *indices*
    (the state's vessels may come in another order); returns the tick's observation and
    the pairs in contact afterwards."""
    t = state.time_s
    vessels = state.vessels
    n = len(vessels)
    index = [v.index for v in vessels]
    poses = np.array(vessel_poses_world, float)
    if dropped:
        poses[[k for k, i in enumerate(index) if i in dropped]] = np.nan
    latched = np.array([v.latched for v in vessels], bool).reshape(n)
    by_position = index != list(range(n))  # both transports: k is index k
    where = {i: k for k, i in enumerate(index)} if by_position else {}
    race = _grab_race(grab_sent_s, t, race_window_s, n, where if by_position else None)
    pairs = in_contact
    if by_position:
        pairs = {_ordered_pair(where[a], where[b]) for a, b in pairs
                 if a in where and b in where}
    g = observe_fleet_geometry(hull, object_pose_world, poses, latched, race,
                               contact_distance_m, surface_tolerance_m, pairs)
    if by_position:
        pairs = {_ordered_pair(index[a], index[b]) for a, b in pairs}
    return g, pairs
