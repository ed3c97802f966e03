"""The vectorised geometry monitor (gcs/geometry_monitor.py) against the per-pair loop it
replaced in Mission._observe_geometry: the same intrusion, spacing and contact events over
random fleets and sequences of ticks."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.angles import world_to_body_point
from controllers.hull import ConvexHull
from gcs.geometry_monitor import observe_fleet_geometry

CONTACT_M = 0.3
SURFACE_M = 0.015


def _reference(hull, obj_pose, poses, latched, race, in_contact):
    """The loop of Mission._observe_geometry before issue 12 (per vessel, per pair)."""
    max_depth, min_d, started = -math.inf, math.inf, 0
    n = len(poses)
    known = [i for i in range(n) if np.all(np.isfinite(poses[i, :2]))]
    for i in known:
        if latched[i]:
            continue
        depth = -float(hull.signed_distance_m(world_to_body_point(obj_pose, poses[i, :2])))
        if race[i] and depth <= SURFACE_M:
            continue
        max_depth = max(max_depth, depth)
    for a in range(len(known)):
        for b in range(a + 1, len(known)):
            ia, ib = known[a], known[b]
            if latched[ia] and latched[ib]:
                continue
            d = float(np.linalg.norm(poses[ia, :2] - poses[ib, :2]))
            min_d = min(min_d, d)
            if d < CONTACT_M and (ia, ib) not in in_contact:
                in_contact.add((ia, ib))
                started += 1
            elif d >= CONTACT_M:
                in_contact.discard((ia, ib))
    return max_depth, min_d, started


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(1, 6))
def test_matches_the_pairwise_loop(seed: int, n: int, ticks: int) -> None:
    rng = np.random.default_rng(seed)
    hull = ConvexHull.rectangle(4.0, 2.0)
    obj = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)])
    poses = np.c_[rng.uniform(-4, 4, (n, 2)), rng.uniform(-math.pi, math.pi, n)]
    mine: set[tuple[int, int]] = set()
    ref: set[tuple[int, int]] = set()
    for _ in range(ticks):
        poses[:, :2] += rng.normal(0.0, 0.2, (n, 2))
        p = poses.copy()
        p[rng.random(n) < 0.1] = np.nan
        latched = rng.random(n) < 0.3
        race = rng.random(n) < 0.3
        # some vessels exactly on the surface (the latch race) or clustered (contacts)
        if n >= 2:
            p[1, :2] = p[0, :2] + rng.normal(0.0, 0.1, 2)
        g = observe_fleet_geometry(hull, obj, p, latched, race, CONTACT_M, SURFACE_M, mine)
        depth, dist, started = _reference(hull, obj, p, latched, race, ref)
        assert g.max_intrusion_m == depth or math.isclose(g.max_intrusion_m, depth,
                                                          abs_tol=1e-12)
        assert g.min_distance_m == dist or math.isclose(g.min_distance_m, dist, abs_tol=1e-12)
        assert g.new_contacts == started
        assert mine == ref


def test_240_vessels_is_fast_enough_to_run_every_tick() -> None:
    import time

    rng = np.random.default_rng(0)
    hull = ConvexHull.rectangle(60.0, 40.0)
    ang = rng.uniform(-math.pi, math.pi, 240)
    r = rng.uniform(35.0, 60.0, 240)
    poses = np.c_[r * np.cos(ang), r * np.sin(ang), ang]
    pairs: set[tuple[int, int]] = set()
    t0 = time.process_time()
    for _ in range(20):
        observe_fleet_geometry(hull, np.zeros(3), poses, np.zeros(240, bool),
                               np.zeros(240, bool), CONTACT_M, SURFACE_M, pairs)
    per_tick = (time.process_time() - t0) / 20
    assert per_tick < 0.02  # CPU, generous (was 81 ms at 256 vessels); ~1 ms idle


def _world_reference(hull, obj_pose, positions, latched, in_contact, stats):
    """World._score before the scoring was shared (vehicle_sim/world.py, all poses known)."""
    free = [i for i in range(len(positions)) if not latched[i]]
    if free:
        sd = np.atleast_1d(hull.signed_distance_m(world_to_body_point(obj_pose,
                                                                      positions[free])))
        stats["intrusion"] = max(stats["intrusion"], float(-sd.min()))
    n = len(positions)
    for a in range(n):
        for b in range(a + 1, n):
            if latched[a] and latched[b]:
                continue
            d = float(np.linalg.norm(positions[a] - positions[b]))
            stats["distance"] = min(stats["distance"], d)
            if d < CONTACT_M:
                if (a, b) not in in_contact:
                    in_contact.add((a, b))
                    stats["contacts"] += 1
            else:
                in_contact.discard((a, b))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.integers(1, 6))
def test_one_scoring_rule_for_the_world_and_the_ground_station(seed: int, n: int,
                                                               ticks: int) -> None:
    """controllers/contact_scoring.py gives the simulator's old per-pair scores, and the
    ground station's k-d tree pairs give the same scores as all pairs."""
    from controllers.contact_scoring import score_contacts

    rng = np.random.default_rng(seed)
    hull = ConvexHull.rectangle(4.0, 2.0)
    obj = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)])
    pos = rng.uniform(-4, 4, (n, 2))
    ref_pairs: set[tuple[int, int]] = set()
    ref = {"intrusion": 0.0, "distance": math.inf, "contacts": 0}
    pairs: frozenset[tuple[int, int]] = frozenset()
    mine = {"intrusion": 0.0, "distance": math.inf, "contacts": 0}
    gcs_pairs: set[tuple[int, int]] = set()
    for _ in range(ticks):
        pos += rng.normal(0.0, 0.2, (n, 2))
        if n >= 2:
            pos[1] = pos[0] + rng.normal(0.0, 0.1, 2)
        latched = rng.random(n) < 0.3
        _world_reference(hull, obj, pos, latched, ref_pairs, ref)
        s = score_contacts(hull, obj, pos, latched, pairs, CONTACT_M)
        pairs = s.in_contact
        mine["intrusion"] = max(mine["intrusion"], s.max_intrusion_m)
        mine["distance"] = min(mine["distance"], s.min_distance_m)
        mine["contacts"] += s.new_contacts
        assert set(pairs) == ref_pairs
        assert mine["contacts"] == ref["contacts"]
        assert math.isclose(mine["intrusion"], ref["intrusion"], abs_tol=1e-12)
        assert mine["distance"] == ref["distance"] or math.isclose(
            mine["distance"], ref["distance"], abs_tol=1e-12)
        g = observe_fleet_geometry(hull, obj, np.c_[pos, np.zeros(n)], latched,
                                   np.zeros(n, bool), CONTACT_M, SURFACE_M, gcs_pairs)
        assert gcs_pairs == set(pairs)
        assert g.min_distance_m == s.min_distance_m or math.isclose(
            g.min_distance_m, s.min_distance_m, abs_tol=1e-12)
