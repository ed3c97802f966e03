"""The batched WGS84 conversion gives the one-point conversion's floats (equal, bit for bit
up to a zero's sign, where numpy's float64 functions are libm's: :mod:`tests.libm_support`).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_interface.frames import GeodeticOrigin
from tests.libm_support import assert_same_floats

origins = st.builds(GeodeticOrigin, st.floats(-89.9, 89.9), st.floats(-180.0, 180.0),
                    st.floats(-100.0, 3000.0))
coords = st.one_of(st.floats(-1e5, 1e5), st.sampled_from([0.0, -0.0, 1e-300, -5e-324]))
points = st.lists(st.tuples(coords, coords, st.floats(-50.0, 50.0)), min_size=1, max_size=40)


@settings(max_examples=300, deadline=None)
@given(origins, points, st.booleans())
def test_many_points_give_the_one_point_floats(origin: GeodeticOrigin,
                                               pts: list[tuple[float, float, float]],
                                               with_up: bool) -> None:
    enu = np.array(pts)[:, : 3 if with_up else 2]
    lat, lon, alt = origin.geodetic_from_enu_many(enu)
    for k, p in enumerate(enu):
        one = origin.geodetic_from_enu(p)
        assert_same_floats(np.array([lat[k], lon[k], alt[k]]), np.array(one))


def test_a_dense_grid_at_the_fleet_origin() -> None:
    o = GeodeticOrigin(38.9786, -76.48, 0.0)
    rng = np.random.default_rng(12)
    enu = rng.uniform(-2000.0, 2000.0, (5000, 2))
    lat, lon, alt = o.geodetic_from_enu_many(enu)
    ref = np.array([o.geodetic_from_enu(p) for p in enu])
    assert_same_floats(np.column_stack([lat, lon, alt]), ref)


def test_a_signed_zero_on_the_prime_meridian() -> None:
    """The case Hypothesis found: -0.0 against 0.0 longitude, the same value."""
    o = GeodeticOrigin(-0.0, -0.0, 0.0)
    enu = np.array([[0.0, 0.0], [-0.0, 0.0]])
    lat, lon, alt = o.geodetic_from_enu_many(enu)
    for k in range(2):
        one = np.array(o.geodetic_from_enu(enu[k]))
        assert_same_floats(np.array([lat[k], lon[k], alt[k]]), one)
