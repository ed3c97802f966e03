"""The alternative path search's obstacle screen (:class:`AvoidGrid`, :func:`may_keep_away`,
issue 12) is a necessary test: it never rejects a Dubins part that the exact test
(:func:`_path_clear`, its obstacle clearance) accepts, for random parts among random
obstacle points at any radius, grid cell and screen spacing; and it rejects parts that
pass through an obstacle.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.dubins import DubinsPath, dubins_all
from controllers.engagement.docking_paths import CLEARANCE_SPACING_M, _path_clear
from controllers.engagement.screening import AvoidGrid, may_keep_away
from controllers.hull import ConvexHull

FAR_HULL = ConvexHull.from_vertices(ConvexHull.rectangle(1.0, 1.0).vertices_m + 500.0)


def _pose(rng: np.random.Generator) -> np.ndarray:
    return np.array([*rng.uniform(-10.0, 10.0, 2), rng.uniform(-math.pi, math.pi)])


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), radius=st.sampled_from([0.05, 0.5, 1.0, 1.7, 3.0]),
       turn=st.sampled_from([0.5, 1.6, 2.26]), cell=st.sampled_from([0.05, 0.2, 0.7]),
       spacing=st.sampled_from([0.05, 0.5, 2.0]), count=st.integers(1, 40))
def test_the_obstacle_screen_never_rejects_a_part_the_exact_test_accepts(
        seed, radius, turn, cell, spacing, count):
    rng = np.random.default_rng(seed)
    avoid = rng.uniform(-12.0, 12.0, (count, 2))
    parts = [p for _ in range(4) for p in dubins_all(_pose(rng), _pose(rng), turn)]
    ok = may_keep_away(parts, AvoidGrid(avoid, radius, CLEARANCE_SPACING_M, cell), spacing)
    for part, fine in zip(parts, ok, strict=True):
        if not fine:
            assert not _path_clear(part, FAR_HULL, 0.5, avoid, radius), part


def test_grazing_parts_are_left_to_the_exact_test():
    """A straight part passing one obstacle point: rejected only when some sample is
    certainly within the radius (then the exact test rejects it too)."""
    grid = AvoidGrid(np.array([[0.0, 0.0]]), 1.7, CLEARANCE_SPACING_M, 0.01)
    for off in (0.0, 1.0, 1.5, 1.6, 1.64, 1.65, 1.66, 1.7, 2.0):
        part = DubinsPath((-8.0, off, 0.0), "LSL", (0.0, 16.0, 0.0), 1.0)
        ok = bool(may_keep_away([part], grid, 0.01)[0])
        # within radius - half the sample spacing - a cell's diagonal (1.64): rejected;
        # beyond radius - half the sample spacing (1.65): kept
        assert ok if off >= 1.65 else (not ok if off <= 1.63 else True), off
        if not ok:
            assert not _path_clear(part, FAR_HULL, 0.5, np.array([[0.0, 0.0]]), 1.7)


def test_parts_through_an_obstacle_are_rejected_in_one_batch():
    grid = AvoidGrid(np.array([[0.0, 0.0], [0.0, 40.0]]), 1.7, CLEARANCE_SPACING_M)
    through = DubinsPath((-8.0, 0.0, 0.0), "LSL", (0.0, 16.0, 0.0), 1.0)
    far = DubinsPath((-8.0, 5.0, 0.0), "LSL", (0.0, 16.0, 0.0), 1.0)
    assert may_keep_away([through, far, through], grid).tolist() == [False, True, False]
    assert may_keep_away([], grid).tolist() == []
