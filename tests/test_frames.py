"""The one frames module, tested both ways (NOTES P1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_interface.frames import (
    GeodeticOrigin,
    LocalNedFrame,
    enu_from_ned,
    heading_cdeg_from_theta_enu,
    ned_from_enu,
    theta_enu_from_yaw_ned,
    yaw_ned_from_theta_enu,
)

angles = st.floats(-10.0, 10.0)


def test_known_headings() -> None:
    assert yaw_ned_from_theta_enu(0.0) == pytest.approx(math.pi / 2)  # east
    assert yaw_ned_from_theta_enu(math.pi / 2) == pytest.approx(0.0)  # north
    assert abs(yaw_ned_from_theta_enu(-math.pi / 2)) == pytest.approx(math.pi)  # south
    assert heading_cdeg_from_theta_enu(math.pi) == 27000  # west
    assert ned_from_enu(np.array([1.0, 0.0])).tolist() == [0.0, 1.0]  # east -> NED y


@given(angles)
def test_heading_round_trip(theta: float) -> None:
    back = theta_enu_from_yaw_ned(yaw_ned_from_theta_enu(theta))
    assert math.remainder(back - theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


@given(st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3))
def test_vector_round_trip(v: list[float]) -> None:
    assert enu_from_ned(ned_from_enu(np.array(v))) == pytest.approx(v)


@given(st.floats(-60, 60), st.floats(-179, 179), st.floats(-2000, 2000), st.floats(-2000, 2000))
@settings(max_examples=100, deadline=None)
def test_geodetic_round_trip(lat: float, lon: float, east: float, north: float) -> None:
    o = GeodeticOrigin(lat, lon, 0.0)
    la, lo, al = o.geodetic_from_enu(np.array([east, north, 0.0]))
    assert o.enu_from_geodetic(la, lo, al) == pytest.approx([east, north, 0.0], abs=1e-6)


def test_north_means_latitude_grows_and_east_longitude() -> None:
    o = GeodeticOrigin(38.9786, -76.48, 0.0)
    lat_n, lon_n, _ = o.geodetic_from_enu(np.array([0.0, 100.0, 0.0]))
    lat_e, lon_e, _ = o.geodetic_from_enu(np.array([100.0, 0.0, 0.0]))
    assert lat_n > 38.9786 and lon_n == pytest.approx(-76.48, abs=1e-9)
    assert lon_e > -76.48 and lat_e == pytest.approx(38.9786, abs=1e-6)
    # ~ 100 m per 0.0009 deg of latitude
    assert (lat_n - 38.9786) * 111_000 == pytest.approx(100, rel=0.01)


@given(st.floats(-300, 300), st.floats(-300, 300), st.floats(-300, 300), st.floats(-300, 300))
@settings(max_examples=50, deadline=None)
def test_each_vessel_has_its_own_ekf_origin(ox: float, oy: float, px: float, py: float) -> None:
    world = GeodeticOrigin(38.9786, -76.48, 0.0)
    ekf = LocalNedFrame(world, *world.geodetic_from_enu(np.array([ox, oy, 0.0])))
    ned = ekf.ned_from_world(np.array([px, py]))
    # two tangent planes a few hundred metres apart agree to ~1 cm: their north axes differ
    # by the meridian convergence (~4e-5 rad per 300 m east at this latitude)
    assert ned == pytest.approx([py - oy, px - ox], abs=3e-2)
    assert ekf.world_from_ned(ned) == pytest.approx([px, py], abs=1e-4)  # 0.1 mm


def test_body_frd_to_ned_both_ways() -> None:
    from asv_interface.frames import ned_from_body_frd

    # a boat heading east (yaw 90 deg): forward is east, right is south
    assert ned_from_body_frd(np.array([1.0, 0.0]), math.pi / 2) == pytest.approx([0.0, 1.0])
    assert ned_from_body_frd(np.array([0.0, 1.0]), math.pi / 2) == pytest.approx([-1.0, 0.0])
    v = ned_from_body_frd(np.array([0.3, -0.7]), 1.1)
    assert ned_from_body_frd(v, -1.1) == pytest.approx([0.3, -0.7])


@settings(max_examples=400, deadline=None)
@given(st.floats(-89.0, 89.0), st.floats(-180.0, 180.0),
       st.integers(-3_000_000, 3_000_000), st.integers(-3_000_000, 3_000_000),
       st.sampled_from([10.0, 1_000.0, 45_000.0, 200_000.0]))
def test_surely_within_is_never_wrong(lat0: float, lon0: float, dlat_e7: int, dlon_e7: int,
                                      within_m: float) -> None:
    """The cheap bound says "within" only where the exact conversion agrees."""
    o = GeodeticOrigin(lat0, lon0, 0.0)
    lat_e7 = max(-900_000_000, min(900_000_000, round(lat0 * 1e7) + dlat_e7))
    lon_e7 = round(lon0 * 1e7) + dlon_e7
    if o.surely_within_m(lat_e7, lon_e7, within_m):
        enu = o.enu_from_geodetic(lat_e7 / 1e7, lon_e7 / 1e7, 0.0)
        assert float(np.hypot(enu[0], enu[1])) < within_m
