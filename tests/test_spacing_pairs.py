"""The radius search for a fleet with no vessel latched (controllers.contact_scoring.
spacing_pairs, issue 12) gives the scores of all pairs: the same smallest spacing (bit for
bit), the same pairs in contact and the same new contact events, over random large fleets
(rings, clusters, a line, duplicates, unknown poses) and sequences of ticks."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.contact_scoring import ALL_PAIRS_UP_TO_VESSELS, candidate_pairs, score_contacts
from controllers.hull import ConvexHull

CONTACT_M = 0.3


def _fleet(rng: np.random.Generator, n: int, kind: int) -> np.ndarray:
    if kind == 0:  # two rings round the hull
        ang = rng.uniform(-np.pi, np.pi, n)
        r = np.where(rng.random(n) < 0.5, 35.0, 45.0) + rng.normal(0.0, 0.05, n)
        return np.c_[r * np.cos(ang), r * np.sin(ang)]
    if kind == 1:  # a few tight clusters
        centres = rng.uniform(-50, 50, (int(rng.integers(1, 5)), 2))
        return centres[rng.integers(0, len(centres), n)] + rng.normal(0.0, 0.4, (n, 2))
    if kind == 2:  # on a line (a bounding box of no area)
        return np.c_[np.sort(rng.uniform(0, 200, n)), np.full(n, 3.0)]
    return rng.uniform(-1000, 1000, (n, 2))  # sparse


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(ALL_PAIRS_UP_TO_VESSELS + 1, 260),
       st.integers(0, 3), st.integers(1, 4))
def test_the_scores_of_all_pairs(seed: int, n: int, kind: int, ticks: int) -> None:
    rng = np.random.default_rng(seed)
    hull = ConvexHull.rectangle(60.0, 40.0)
    pos = _fleet(rng, n, kind)
    latched = np.zeros(n, bool)
    mine: frozenset[tuple[int, int]] = frozenset()
    ref: frozenset[tuple[int, int]] = frozenset()
    for _ in range(ticks):
        pos = pos + rng.normal(0.0, 0.1, (n, 2))
        p = pos.copy()
        p[rng.random(n) < 0.05] = np.nan
        if rng.random() < 0.5:
            p[1] = p[0]  # a duplicate point
        if rng.random() < 0.3:
            p[rng.random(n) < 0.97] = np.nan  # only a few known
        pairs = candidate_pairs(p, latched, CONTACT_M)
        assert pairs is not None
        s = score_contacts(hull, np.zeros(3), p, latched, mine, CONTACT_M,
                           candidate_pairs=pairs)
        r = score_contacts(hull, np.zeros(3), p, latched, ref, CONTACT_M)
        assert np.float64(s.min_distance_m).tobytes() == np.float64(r.min_distance_m).tobytes()
        assert s.in_contact == r.in_contact
        assert s.new_contacts == r.new_contacts
        mine, ref = s.in_contact, r.in_contact
