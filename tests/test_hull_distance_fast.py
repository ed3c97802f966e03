"""ConvexHull.signed_distance_m written per coordinate (issue 12: the geometry monitor
calls it for every vessel every tick) against the vectorised einsum / norm form it
replaced: the same bits for every point, on random convex hulls."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull as QHull

from controllers.hull import ConvexHull


def _reference(hull: ConvexHull, points_m: np.ndarray) -> np.ndarray | float:
    """signed_distance_m as it was before issue 12's sixth pass."""
    pts = np.atleast_2d(np.asarray(points_m, dtype=float))
    a = hull.vertices_m
    e = hull.edge_vectors_m
    rel = pts[:, None, :] - a[None, :, :]
    u = np.clip(np.einsum("pij,ij->pi", rel, e) / hull.edge_lengths_m**2, 0.0, 1.0)
    proj = a[None] + u[..., None] * e[None]
    dist = np.min(np.linalg.norm(pts[:, None, :] - proj, axis=2), axis=1)
    depth = np.einsum("pij,ij->pi", rel, hull.edge_inward_normals)
    inside = np.all(depth > 0, axis=1)
    out = np.where(inside, -dist, dist)
    if np.ndim(points_m) == 1:
        return float(out[0])
    return out


def _hull(seed: int, kind: int) -> ConvexHull:
    rng = np.random.default_rng(seed)
    if kind == 0:
        return ConvexHull.rectangle(float(rng.uniform(0.5, 80)), float(rng.uniform(0.5, 50)))
    cloud = rng.normal(0.0, rng.uniform(0.5, 30.0), (int(rng.integers(3, 30)), 2))
    return ConvexHull.from_vertices(cloud[QHull(cloud).vertices])


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 1), st.integers(1, 300))
def test_the_same_bits_as_the_einsum_form(seed: int, kind: int, n: int) -> None:
    hull = _hull(seed, kind)
    rng = np.random.default_rng(seed + 1)
    scale = float(np.abs(hull.vertices_m).max())
    pts = rng.uniform(-2 * scale, 2 * scale, (n, 2))
    # on vertices, on edges (midpoints), the origin, signed zeros, far away
    v = hull.vertices_m
    special = np.concatenate([v, (v + np.roll(v, -1, axis=0)) / 2,
                              [[0.0, 0.0], [-0.0, 0.0], [0.0, -0.0], [-0.0, -0.0],
                               [1e6, -1e6], [1e-300, 0.0]]])
    for p in (pts, special):
        got, want = hull.signed_distance_m(p), _reference(hull, p)
        assert isinstance(got, np.ndarray) and isinstance(want, np.ndarray)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes()
    for p in special[:4]:  # one point: a float
        one = hull.signed_distance_m(p)
        assert isinstance(one, float) and np.float64(one).tobytes() == np.float64(
            _reference(hull, p)).tobytes()
