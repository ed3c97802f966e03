"""Hull intrusion and vessel-vessel contact scoring: the one rule the simulator's world
(``vehicle_sim/world.py``, from its true poses) and the ground station's geometry monitor
(``gcs/geometry_monitor.py``, from telemetry) both apply.

Rule: a *scored* vessel is one with a known position (finite) that is not latched (a
latched vessel sits on the hull by design). A scored vessel's intrusion depth is how far
inside the hull it is (positive inside, the negated signed distance of
:meth:`controllers.hull.ConvexHull.signed_distance_m` in the object's body frame), except
that a vessel marked ``exempt`` within ``surface_tolerance_m`` of the surface is not
counted (the ground station's latch race: the gripper snapping a boat on before the ACK
marks it latched). Spacing and contacts count every pair of known vessels of which at
least one is scored; a pair starts a contact event when it comes closer than
``contact_distance_m`` and ends it when it is at least that far apart again (a pair of
latched vessels, or one with an unknown position, keeps its contact state).

Pure numpy: no I/O, no clock.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from controllers.angles import world_to_body_point
from controllers.hull import ConvexHull


@dataclass(frozen=True)
class ContactScore:
    """One instant's scoring.

    ``intrusion_depth_m`` (n,): each counted vessel's depth inside the hull (m, > 0 inside,
    < 0 outside), NaN where not counted; ``min_distance_m``: the smallest counted spacing
    (inf if none); ``in_contact``: the pairs ``(a, b)``, a < b, in contact afterwards;
    ``new_contacts``: the contact events that started."""

    intrusion_depth_m: np.ndarray
    min_distance_m: float
    in_contact: frozenset[tuple[int, int]]
    new_contacts: int

    @property
    def max_intrusion_m(self) -> float:
        """The deepest counted intrusion (m; -inf if no vessel is counted)."""
        d = self.intrusion_depth_m[np.isfinite(self.intrusion_depth_m)]
        return float(d.max()) if d.size else -np.inf


def neighbour_pairs(positions_world: np.ndarray, latched: np.ndarray,
                    contact_distance_m: float) -> np.ndarray:
    """The pairs (k, 2) of vessel indices the scoring needs to measure, found with a k-d
    tree: those within ``contact_distance_m`` and each free vessel's nearest known
    neighbour (the smallest counted spacing is among them).

    >>> pos = np.array([[0.0, 0.0], [0.1, 0.0], [5.0, 0.0], [np.nan, np.nan]])
    >>> neighbour_pairs(pos, np.array([True, False, False, False]), 0.3).tolist()
    [[0, 1], [1, 0], [2, 1]]
    """
    pos = np.asarray(positions_world, float)
    known = np.all(np.isfinite(pos), axis=1)
    free = known & ~np.asarray(latched, bool).reshape(-1)
    kidx = np.flatnonzero(known)
    if len(kidx) < 2 or not free.any():
        return np.zeros((0, 2), int)
    from scipy.spatial import cKDTree  # only large fleets search (~0.7 s import)

    pts = pos[kidx]
    tree = cKDTree(pts)
    is_free = free[kidx]
    _, nn = tree.query(pts[is_free], k=2)
    me = np.flatnonzero(is_free)
    other = np.where(nn[:, 1] == me, nn[:, 0], nn[:, 1])  # a duplicate point may come first
    close = tree.query_pairs(contact_distance_m, output_type="ndarray").reshape(-1, 2)
    return kidx[np.concatenate([close, np.column_stack([me, other])])]


#: up to this many vessels the scoring measures every pair; a neighbour search beyond
ALL_PAIRS_UP_TO_VESSELS = 24


def prepare_pair_search(n_vessels: int) -> None:
    """Import what :func:`candidate_pairs` will use for a fleet of ``n_vessels`` now, at
    start-up, not inside the first control tick (scipy's k-d tree: ~0.7 s of imports,
    which a fleet beyond ``ALL_PAIRS_UP_TO_VESSELS`` paid in its first geometry tick).

    >>> prepare_pair_search(4)  # a small fleet measures all pairs: nothing to import
    """
    if n_vessels > ALL_PAIRS_UP_TO_VESSELS:
        import scipy.spatial  # noqa: F401


def candidate_pairs(positions_world: np.ndarray, latched: np.ndarray,
                    contact_distance_m: float) -> np.ndarray | None:
    """The pairs :func:`score_contacts` should measure: all of them (``None``) for a fleet of
    at most ``ALL_PAIRS_UP_TO_VESSELS``, else :func:`neighbour_pairs` (a subset holding the
    same result, cheaper only for large fleets).

    >>> candidate_pairs(np.zeros((3, 2)), np.zeros(3, bool), 0.3) is None
    True
    """
    if len(positions_world) <= ALL_PAIRS_UP_TO_VESSELS:
        return None
    if not np.asarray(latched, bool).any():
        return spacing_pairs(positions_world, contact_distance_m)
    return neighbour_pairs(positions_world, latched, contact_distance_m)


#: a pair the radius search found counts as "nearer than the radius" only this far inside
#: it (relative): the k-d tree's distance and ``np.hypot`` may differ in the last bits
_RADIUS_MARGIN = 1e-9


def spacing_pairs(positions_world: np.ndarray, contact_distance_m: float) -> np.ndarray:
    """For a fleet with no vessel latched (every known vessel scored): the pairs (k, 2)
    within ``contact_distance_m`` and the closest pair, from one radius search of a k-d
    tree (cheaper than each vessel's nearest neighbour, :func:`neighbour_pairs`, when
    every vessel is free; the same scores as all pairs).

    The radius starts at the contact distance or half the fleet's mean spacing (from its
    bounding box), whichever is larger, and doubles until it holds a pair measured
    (``np.hypot``, as :func:`score_contacts` measures) clearly nearer than itself: every
    nearer pair is then inside it too; a radius beyond the fleet's extent holds every pair.

    >>> pos = np.array([[0.0, 0.0], [0.1, 0.0], [5.0, 0.0], [np.nan, np.nan], [9.0, 0.0]])
    >>> spacing_pairs(pos, 0.3).tolist()
    [[0, 1]]
    >>> spacing_pairs(np.array([[0.0, 0.0], [40.0, 30.0], [0.0, 100.0]]), 0.3).tolist()
    [[0, 1]]
    """
    pos = np.asarray(positions_world, float)[:, :2]
    kidx = np.flatnonzero(np.isfinite(pos).all(axis=1))
    if len(kidx) < 2:
        return np.zeros((0, 2), int)
    from scipy.spatial import cKDTree  # only large fleets search (~0.7 s import)

    pts = pos[kidx]
    width_m, height_m = (pts.max(axis=0) - pts.min(axis=0)).tolist()
    extent_m = (1.0 + 1e-6) * math.hypot(width_m, height_m) + 1e-9
    contact_m = contact_distance_m * (1.0 + _RADIUS_MARGIN)
    # half the mean spacing: about the nearest neighbour's distance of a uniform fleet
    radius_m = max(contact_m, 0.5 * math.sqrt(width_m * height_m / len(pts)),
                   (width_m + height_m) / len(pts), 1e-9)  # > 0: it doubles
    tree = cKDTree(pts)
    while True:
        pairs = tree.query_pairs(radius_m, output_type="ndarray").reshape(-1, 2)
        a, b = pairs[:, 0], pairs[:, 1]
        dist = np.hypot(pts[a, 0] - pts[b, 0], pts[a, 1] - pts[b, 1])
        if (dist.size and dist.min() < radius_m * (1.0 - _RADIUS_MARGIN)) or radius_m > extent_m:
            break
        radius_m *= 2.0
    if not dist.size:
        return np.zeros((0, 2), int)
    keep = dist <= max(contact_distance_m, float(dist.min()))
    return kidx[pairs[keep]]


@functools.lru_cache(maxsize=64)
def all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair ``(a[k], b[k])``, a < b, of ``n`` vessels (``np.triu_indices(n, 1)``),
    made once per fleet size and read-only: the simulator scores contacts every world step,
    and building them each time was ~30 us of a small fleet's ~100 us step.

    >>> [x.tolist() for x in all_pairs(3)]
    [[0, 0, 1], [1, 2, 2]]
    """
    a, b = np.triu_indices(n, k=1)
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


def score_contacts(
    hull: ConvexHull,
    object_pose_world: np.ndarray,
    positions_world: np.ndarray,
    latched: np.ndarray,
    in_contact: Iterable[tuple[int, int]],
    contact_distance_m: float,
    *,
    exempt: np.ndarray | None = None,
    surface_tolerance_m: float = 0.0,
    candidate_pairs: np.ndarray | None = None,
) -> ContactScore:
    """Score hull intrusion and vessel contacts (module docstring: the rule).

    ``positions_world`` (n, 2+), a row of NaN where unknown; ``latched`` (n,);
    ``in_contact``: the pairs in contact before. ``candidate_pairs`` (k, 2): the pairs to
    measure (default: all pairs); a caller with a large fleet passes the pairs a neighbour
    search found (those within the contact distance and each scored vessel's nearest
    neighbour) - the pairs of ``in_contact`` are always measured too.

    >>> hull = ConvexHull.rectangle(2.0, 2.0)  # x, y in [-1, 1]
    >>> pos = np.array([[0.5, 0.0], [3.0, 0.0], [3.1, 0.0], [1.0, 0.0]])
    >>> s = score_contacts(hull, np.zeros(3), pos, np.array([False, False, False, True]),
    ...                    set(), 0.3)
    >>> s.intrusion_depth_m.round(3).tolist(), round(s.max_intrusion_m, 3)
    ([0.5, -2.0, -2.1, nan], 0.5)
    >>> round(s.min_distance_m, 3), sorted(s.in_contact), s.new_contacts
    (0.1, [(1, 2)], 1)
    >>> s2 = score_contacts(hull, np.zeros(3), pos + [[0, 0], [0, 0], [0.5, 0], [0, 0]],
    ...                     np.array([False, False, False, True]), s.in_contact, 0.3)
    >>> sorted(s2.in_contact), s2.new_contacts
    ([], 0)
    """
    pos = np.asarray(positions_world, float)
    pos = pos.reshape(-1, pos.shape[-1] if pos.ndim > 1 else 2)[:, :2]
    n = len(pos)
    latched = np.asarray(latched, bool).reshape(-1)
    known = np.all(np.isfinite(pos), axis=1)
    scored = known & ~latched

    depth = np.full(n, np.nan)
    if scored.any():
        idx = np.flatnonzero(scored)
        body = np.atleast_2d(world_to_body_point(object_pose_world, pos[idx]))
        d = -np.atleast_1d(hull.signed_distance_m(body))
        if exempt is not None:
            race = np.asarray(exempt, bool).reshape(-1)[idx]
            d = np.where(race & (d <= surface_tolerance_m), np.nan, d)
        depth[idx] = d

    before = {(int(a), int(b)) if a < b else (int(b), int(a)) for a, b in in_contact}
    if candidate_pairs is None:
        a, b = all_pairs(n)
    else:
        cp = np.asarray(candidate_pairs, int).reshape(-1, 2)
        a, b = np.minimum(cp[:, 0], cp[:, 1]), np.maximum(cp[:, 0], cp[:, 1])
    ordered = sorted(before)
    if before:
        extra = np.array(ordered, int).reshape(-1, 2)
        a, b = np.concatenate([a, extra[:, 0]]), np.concatenate([b, extra[:, 1]])
    counted = (a != b) & known[a] & known[b] & (scored[a] | scored[b])
    ca, cb = a[counted], b[counted]
    dist = np.hypot(pos[ca, 0] - pos[cb, 0], pos[ca, 1] - pos[cb, 1])
    min_dist = float(dist.min()) if dist.size else np.inf
    near = dist < contact_distance_m
    close = set(zip(ca[near].tolist(), cb[near].tolist(), strict=True))
    after = close
    if before:
        # a pair of ``before`` was measured iff its own row (at the end) is counted: any
        # other row of the same pair has the same verdict
        after = close | {p for p, c in zip(ordered, counted[len(a) - len(ordered):].tolist(),
                                           strict=True) if not c}
    return ContactScore(depth, min_dist, frozenset(after), len(close - before))
