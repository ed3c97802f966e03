"""The docking planner's clearance test (:func:`_path_clear`, decided by a Lipschitz
bound where it can) against sampling every part at 0.1 m, as the planner did before issue
12: the same verdict for random Dubins parts near, along and through a hull.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.dubins import dubins_all, sample_segments
from controllers.engagement.docking_paths import _path_clear
from controllers.hull import ConvexHull

HULL = ConvexHull.rectangle(6.0, 4.0)


def _sampled_clear(part, hull: ConvexHull, clearance: float) -> bool:
    """The reference: every sample 0.1 m apart at least ``clearance`` from the hull."""
    _, xy, _, _ = sample_segments(np.asarray(part.start_pose), part.segments, 0.1)
    return bool(np.atleast_1d(hull.signed_distance_m(xy)).min() >= clearance)


def _pose(rng: np.random.Generator) -> np.ndarray:
    """A pose around the hull: mostly just outside its clearance band, some further out."""
    edge = int(rng.integers(4))
    v, e = HULL.vertices_m[edge], HULL.edge_vectors_m[edge]
    out = -HULL.edge_inward_normals[edge]
    p = v + rng.uniform(-0.2, 1.2) * e + out * float(rng.choice([rng.uniform(0.3, 1.2),
                                                                  rng.uniform(1.0, 8.0)]))
    return np.array([p[0], p[1], rng.uniform(-math.pi, math.pi)])


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), clearance=st.sampled_from([0.0, 0.3, 0.5, 0.52]),
       radius=st.sampled_from([0.5, 1.6, 3.0]))
def test_bounded_clearance_test_agrees_with_sampling(seed, clearance, radius):
    rng = np.random.default_rng(seed)
    a, b = _pose(rng), _pose(rng)
    for part in dubins_all(a, b, radius):
        assert _path_clear(part, HULL, clearance) == _sampled_clear(part, HULL, clearance)


def test_a_part_grazing_the_clearance_is_sampled():
    """A straight part passing a corner at about the clearance: the bound cannot settle
    it; the samples do, as before."""
    from controllers.dubins import DubinsPath

    for off in (0.45, 0.499, 0.5, 0.501, 0.53, 0.56):
        part = DubinsPath((-8.0, 2.0 + off, 0.0), "LSL", (0.0, 16.0, 0.0), 1.0)
        assert _path_clear(part, HULL, 0.5) == _sampled_clear(part, HULL, 0.5), off
