"""The path search's batch screen (:func:`may_be_clear`, issue 12) is a necessary test: it
never rejects a Dubins part that the exact clearance test (:func:`_path_clear`) accepts,
for random parts near, along and through a hull, at any screen spacing and clearance; and
it rejects parts that go through the hull.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.dubins import DubinsPath, dubins_all
from controllers.engagement.docking_paths import CLEARANCE_SPACING_M, _path_clear
from controllers.engagement.screening import may_be_clear
from controllers.hull import ConvexHull

HULLS = (ConvexHull.rectangle(6.0, 4.0),
         ConvexHull.from_vertices(np.array([[0.0, -3.0], [4.0, -1.0], [3.0, 2.5], [-2.0, 3.0],
                                            [-3.5, 0.0]])))


def _pose(rng: np.random.Generator, hull: ConvexHull) -> np.ndarray:
    """A pose around the hull: mostly just outside a clearance band, some further out."""
    edge = int(rng.integers(len(hull.vertices_m)))
    v, e = hull.vertices_m[edge], hull.edge_vectors_m[edge]
    out = -hull.edge_inward_normals[edge]
    p = v + rng.uniform(-0.2, 1.2) * e + out * float(rng.choice([rng.uniform(0.3, 1.2),
                                                                  rng.uniform(1.0, 8.0)]))
    return np.array([p[0], p[1], rng.uniform(-math.pi, math.pi)])


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), clearance=st.sampled_from([0.0, 0.3, 0.5, 0.52]),
       radius=st.sampled_from([0.5, 1.6, 2.26, 3.0]), hull=st.sampled_from(HULLS),
       spacing=st.sampled_from([0.05, 0.3, 1.0, 4.0]))
def test_the_screen_never_rejects_a_part_the_exact_test_accepts(seed, clearance, radius,
                                                                hull, spacing):
    rng = np.random.default_rng(seed)
    parts = [p for _ in range(4) for p in dubins_all(_pose(rng, hull), _pose(rng, hull),
                                                     radius)]
    ok = may_be_clear(parts, hull, clearance, CLEARANCE_SPACING_M, spacing)
    for part, fine in zip(parts, ok, strict=True):
        if not fine:
            assert not _path_clear(part, hull, clearance), part


def test_grazing_parts_are_left_to_the_exact_test():
    """A straight part passing an edge at about the clearance: rejected only when some
    sample is certainly inside it (then the exact test rejects it too)."""
    hull = HULLS[0]
    for off in (0.3, 0.44, 0.449, 0.4499, 0.45, 0.451, 0.499, 0.5, 0.501, 0.6):
        part = DubinsPath((-8.0, 2.0 + off, 0.0), "LSL", (0.0, 16.0, 0.0), 1.0)
        ok = bool(may_be_clear([part], hull, 0.5, CLEARANCE_SPACING_M, 0.05)[0])
        assert ok == (off >= 0.45 - 1e-6), off  # clearance - half the sample spacing
        if not ok:
            assert not _path_clear(part, hull, 0.5)


def test_parts_through_the_hull_are_rejected_in_one_batch():
    hull = HULLS[0]
    through = DubinsPath((-8.0, 0.0, 0.0), "LSL", (0.0, 16.0, 0.0), 1.0)
    far = DubinsPath((-8.0, 5.0, 0.0), "LSL", (0.0, 16.0, 0.0), 1.0)
    arc = DubinsPath((-8.0, -3.0, 0.0), "LSL", (math.pi, 0.0, 0.0), 1.0)  # a U-turn
    assert may_be_clear([through, far, arc, through], hull, 0.5,
                        CLEARANCE_SPACING_M).tolist() == [False, True, True, False]
    assert may_be_clear([], hull, 0.5, CLEARANCE_SPACING_M).tolist() == []
