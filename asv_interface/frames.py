"""Frame conversions: the ONLY module that converts between frames (NOTES P1).

- paper / world frame: local ENU around a geodetic origin; x east, y north (m),
  theta counter-clockwise from east (rad);
- MAVLink local frames: NED (x north, y east, z down), yaw clockwise from north;
- GPS: WGS84 latitude, longitude (deg), altitude (m), via ECEF (exact both ways).

Each ArduPilot boat has its own EKF origin, so a vessel's LOCAL_POSITION_NED is converted
through :class:`LocalNedFrame` built on *that vessel's* GPS_GLOBAL_ORIGIN.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from controllers.angles import wrap_angle_rad

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


# --- headings and vectors: ENU <-> NED ----------------------------------------------------
def yaw_ned_from_theta_enu(theta_enu_rad: float) -> float:
    """yaw_ned = pi/2 - theta, wrapped to (-pi, pi]. A boat heading east: theta 0, yaw pi/2.

    >>> round(yaw_ned_from_theta_enu(0.0), 6), round(yaw_ned_from_theta_enu(math.pi / 2), 6)
    (1.570796, 0.0)
    """
    return _wrap(math.pi / 2.0 - theta_enu_rad)


def theta_enu_from_yaw_ned(yaw_ned_rad: float) -> float:
    """theta = pi/2 - yaw_ned, wrapped to (-pi, pi].

    >>> round(theta_enu_from_yaw_ned(math.pi), 6)  # heading south
    -1.570796
    """
    return _wrap(math.pi / 2.0 - yaw_ned_rad)


def ned_from_enu(vec_enu: np.ndarray) -> np.ndarray:
    """[east, north(, up)] -> [north, east(, down)].

    >>> ned_from_enu(np.array([1.0, 2.0, 3.0])).tolist()
    [2.0, 1.0, -3.0]
    """
    v = np.asarray(vec_enu, dtype=float)
    out = np.array([v[1], v[0]] + ([-v[2]] if len(v) > 2 else []))
    return out


def enu_from_ned(vec_ned: np.ndarray) -> np.ndarray:
    """[north, east(, down)] -> [east, north(, up)].

    >>> enu_from_ned(np.array([2.0, 1.0, -3.0])).tolist()
    [1.0, 2.0, 3.0]
    """
    v = np.asarray(vec_ned, dtype=float)
    return np.array([v[1], v[0]] + ([-v[2]] if len(v) > 2 else []))


def enu_velocity_from_ned_cm_s(vx_north_cm_s: int, vy_east_cm_s: int) -> tuple[float, float]:
    """A MAVLink ground velocity in cm/s (GLOBAL_POSITION_INT's vx north, vy east) ->
    (east, north) m/s: :func:`enu_from_ned` of ``[vx, vy] / 100``, the same two divisions,
    as plain floats (the ground station converts every received fix).

    >>> enu_velocity_from_ned_cm_s(150, -20)
    (-0.2, 1.5)
    >>> enu_velocity_from_ned_cm_s(7, 3) == tuple(enu_from_ned(np.array([7, 3]) / 100.0))
    True
    """
    return vy_east_cm_s / 100.0, vx_north_cm_s / 100.0


def ned_from_body_frd(vec_body: np.ndarray, yaw_ned_rad: float) -> np.ndarray:
    """A planar body-frame (forward, right) vector -> local NED (north, east) for a vehicle
    with heading ``yaw_ned_rad`` (ArduPilot's BODY_NED / BODY_OFFSET_NED rotation).

    >>> np.round(ned_from_body_frd(np.array([1.0, 0.0]), math.pi / 2), 6).tolist()  # east
    [0.0, 1.0]
    """
    c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
    x, y = float(vec_body[0]), float(vec_body[1])
    return np.array([x * c - y * s, x * s + y * c])


# --- WGS84 ----------------------------------------------------------------------------------
def ecef_xyz_from_geodetic(lat_deg: float, lon_deg: float,
                           alt_m: float) -> tuple[float, float, float]:
    """WGS84 (deg, deg, m) -> ECEF (x, y, z) m, as plain floats.

    >>> [round(c) for c in ecef_xyz_from_geodetic(0.0, 90.0, 0.0)]
    [0, 6378137, 0]
    """
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sl ** 2)
    return ((n + alt_m) * cl * math.cos(lon), (n + alt_m) * cl * math.sin(lon),
            (n * (1.0 - WGS84_E2) + alt_m) * sl)


def ecef_from_geodetic(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """:func:`ecef_xyz_from_geodetic` as an array."""
    return np.array(ecef_xyz_from_geodetic(lat_deg, lon_deg, alt_m))


def geodetic_from_ecef(ecef_m: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in ecef_m)
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(8):  # converges to < 1e-12 rad in a few iterations near the surface
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
        alt = p / math.cos(lat) - n
        previous, lat = lat, math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
        if lat == previous:  # a fixed point: the remaining iterations would change nothing
            break
    return math.degrees(lat), math.degrees(lon), alt


def _geodetic_from_ecef_many(x: np.ndarray, y: np.ndarray,
                             z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`geodetic_from_ecef` element-wise (the same floats). Every point runs the
    rounds until all have repeated their latitude (at most 8): a round is a function of
    the latitude alone, so a point that has repeated stays where it is."""
    lon = np.arctan2(y, x)
    p = np.array([math.hypot(a, b) for a, b in zip(x.tolist(), y.tolist(), strict=True)])
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    alt = np.zeros_like(p)
    for _ in range(8):
        n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        alt = p / np.cos(lat) - n
        previous, lat = lat, np.arctan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
        if np.array_equal(lat, previous):
            break
    return np.degrees(lat), np.degrees(lon), alt


# an upper bound of the Earth's radii of curvature (WGS84: at most a^2 / b = 6 399 594 m)
_RADIUS_BOUND_M = 6_400_000.0
_E7_RAD = math.pi / 180.0 / 1e7


@dataclass(frozen=True)
class GeodeticOrigin:
    """A local ENU tangent plane at (lat, lon, alt) WGS84.

    >>> o = GeodeticOrigin(38.9786, -76.48, 0.0)
    >>> lat, lon, alt = o.geodetic_from_enu(np.array([0.0, 111.0, 0.0]))
    >>> round(lat - 38.9786, 4), round(lon + 76.48, 6)   # 111 m north ~ 0.001 deg
    (0.001, 0.0)
    >>> np.round(o.enu_from_geodetic(lat, lon, alt), 6).tolist()[:2]
    [0.0, 111.0]
    """

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def _rotation(self) -> np.ndarray:
        lat, lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])

    @functools.cached_property
    def _ecef_m(self) -> np.ndarray:  # computed once per origin (the GCS converts per message)
        return ecef_from_geodetic(self.lat_deg, self.lon_deg, self.alt_m)

    @functools.cached_property
    def _rotation_cached(self) -> np.ndarray:
        return self._rotation()

    def enu_from_geodetic(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        d = ecef_from_geodetic(lat_deg, lon_deg, alt_m) - self._ecef_m
        return self._rotation_cached @ d

    @functools.cached_property
    def _xy_rows(self) -> tuple[float, float, float, float, float, float, float, float]:
        """The ECEF origin and the rotation's east and north rows, as Python floats."""
        (x0, y0, z0), r = self._ecef_m.tolist(), self._rotation_cached.tolist()
        return x0, y0, z0, r[0][0], r[0][1], r[1][0], r[1][1], r[1][2]

    def enu_xy_from_geodetic(self, lat_deg: float, lon_deg: float,
                             alt_m: float) -> tuple[float, float]:
        """The (east, north) m of :meth:`enu_from_geodetic`, in plain floating point (no
        array: ~1 us, the ground station's conversion of every received fix); equal to it
        to rounding (~1e-9 m at 50 km).

        >>> o = GeodeticOrigin(38.9786, -76.48, 0.0)
        >>> e, n = o.enu_xy_from_geodetic(38.9796, -76.479, 3.0)
        >>> bool(np.allclose([e, n], o.enu_from_geodetic(38.9796, -76.479, 3.0)[:2],
        ...                  rtol=0.0, atol=1e-9))
        True
        >>> round(n, 1)  # 0.001 deg of latitude ~ 111 m
        111.0
        """
        x0, y0, z0, r00, r01, r10, r11, r12 = self._xy_rows
        x, y, z = ecef_xyz_from_geodetic(lat_deg, lon_deg, alt_m)
        dx, dy, dz = x - x0, y - y0, z - z0
        return r00 * dx + r01 * dy, r10 * dx + r11 * dy + r12 * dz

    def surely_within_m(self, lat_e7: int, lon_e7: int, within_m: float) -> bool:
        """Whether a surface point (degE7) is certainly within ``within_m`` (horizontal, in
        this ENU plane) of the origin, from a bound on the path along its meridian and its
        parallel (ENU distance <= chord <= that path, with an upper bound of WGS84's radii
        of curvature); False means "do the exact conversion". Cheaper than
        :meth:`enu_from_geodetic` (the ground station's range check of every fix).

        >>> o = GeodeticOrigin(38.9786, -76.48, 0.0)
        >>> o.surely_within_m(389786000 + 10_000, -764800000, 1000.0)  # ~111 m north
        True
        >>> o.surely_within_m(389786000 + 100_000, -764800000, 1000.0)  # ~1.1 km
        False
        """
        lat0 = math.radians(self.lat_deg)
        dlat = abs(lat_e7 * _E7_RAD - lat0)
        dlon = abs(lon_e7 * _E7_RAD - math.radians(self.lon_deg))
        coslat = max(abs(math.cos(lat0)), abs(math.cos(lat_e7 * _E7_RAD)))
        return _RADIUS_BOUND_M * (dlat + dlon * coslat) < within_m

    def geodetic_from_enu(self, enu_m: np.ndarray) -> tuple[float, float, float]:
        e = np.zeros(3)
        e[: len(enu_m)] = enu_m
        return geodetic_from_ecef(self._ecef_m + self._rotation_cached.T @ e)

    def geodetic_from_enu_many(self, enu_m: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                   np.ndarray]:
        """:meth:`geodetic_from_enu` of many points at once ((n, 2) or (n, 3) ENU): the
        same floats as the one-point conversion, bit for bit except that a zero may come
        out with the other sign (the same operations in the same order, element-wise;
        ``math.hypot`` kept per point, numpy's differs in the last bit).
        tests/test_frames_many.py checks it by Hypothesis.

        >>> o = GeodeticOrigin(38.9786, -76.48, 0.0)
        >>> lat, lon, alt = o.geodetic_from_enu_many(np.array([[0.0, 111.0], [5.0, -3.0]]))
        >>> (lat[1], lon[1], alt[1]) == o.geodetic_from_enu(np.array([5.0, -3.0]))
        True
        """
        e = np.zeros((len(enu_m), 3))
        e[:, : np.shape(enu_m)[1]] = enu_m
        rt, o = self._rotation_cached.T, self._ecef_m
        # rt @ e of one point is ((r0 e0) + (r1 e1)) + (r2 e2) per row: written out so
        # (a matrix product over many points may sum or fuse differently)
        x, y, z = (o[j] + (rt[j, 0] * e[:, 0] + rt[j, 1] * e[:, 1] + rt[j, 2] * e[:, 2])
                   for j in range(3))
        return _geodetic_from_ecef_many(x, y, z)


@dataclass(frozen=True)
class LocalNedFrame:
    """One vessel's own MAVLink local NED frame (its EKF origin), seen from the world frame.

    >>> world = GeodeticOrigin(38.9786, -76.48, 0.0)
    >>> ekf = LocalNedFrame(world, *world.geodetic_from_enu(np.array([10.0, 0.0, 0.0])))
    >>> np.round(ekf.ned_from_world(np.array([10.0, 5.0])), 4).tolist()  # 5 m north of it
    [5.0, 0.0]
    >>> np.round(ekf.world_from_ned(np.array([5.0, 0.0])), 4).tolist()
    [10.0, 5.0]
    """

    world: GeodeticOrigin
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    @functools.cached_property
    def _local(self) -> GeodeticOrigin:  # the frame's own tangent plane, made once per frame
        return GeodeticOrigin(self.lat_deg, self.lon_deg, self.alt_m)

    def _origin_enu(self) -> np.ndarray:
        return self.world.enu_from_geodetic(self.lat_deg, self.lon_deg, self.alt_m)

    def ned_from_world(self, position_world_m: np.ndarray) -> np.ndarray:
        """World ENU [x, y] -> this frame's [north, east] (m)."""
        lat, lon, alt = self.world.geodetic_from_enu(np.asarray(position_world_m, dtype=float))
        return self.ned_from_geodetic(lat, lon, alt)

    def ned_from_geodetic(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        """A WGS84 point -> this frame's [north, east] (m): the second half of
        :meth:`ned_from_world`, for a fix already converted (e.g. by
        :meth:`GeodeticOrigin.geodetic_from_enu_many`)."""
        enu = self._local.enu_from_geodetic(lat_deg, lon_deg, alt_m)
        return np.array([enu[1], enu[0]])

    def world_from_ned(self, position_ned_m: np.ndarray) -> np.ndarray:
        """This frame's [north, east] (m) -> world ENU [x, y]."""
        n, e = float(position_ned_m[0]), float(position_ned_m[1])
        lat, lon, alt = self._local.geodetic_from_enu(np.array([e, n, 0.0]))
        return self.world.enu_from_geodetic(lat, lon, alt)[:2]


# --- MAVLink integer units -----------------------------------------------------------------
def theta_enu_from_heading_cdeg(hdg_cdeg: int) -> float:
    """GLOBAL_POSITION_INT.hdg (centidegrees clockwise from north) -> theta (rad, CCW from east).

    >>> round(theta_enu_from_heading_cdeg(9000), 6), round(theta_enu_from_heading_cdeg(0), 6)
    (0.0, 1.570796)
    """
    return theta_enu_from_yaw_ned(math.radians(hdg_cdeg / 100.0))


def yaw_rate_enu_from_ned(yaw_rate_ned_radps: float) -> float:
    """Yaw rate clockwise-positive (NED, ATTITUDE.yawspeed) -> CCW-positive (ENU).

    >>> yaw_rate_enu_from_ned(0.5)
    -0.5
    """
    return -float(yaw_rate_ned_radps)


def degrees_to_e7(deg: float) -> int:
    """WGS84 degrees -> MAVLink degE7 integer.

    >>> degrees_to_e7(38.9786)
    389786000
    """
    return int(round(deg * 1e7))


def e7_to_degrees(value_e7: int) -> float:
    return value_e7 * 1e-7


def heading_cdeg_from_theta_enu(theta_enu_rad: float) -> int:
    """GLOBAL_POSITION_INT.hdg: centidegrees 0..35999, clockwise from north.

    >>> heading_cdeg_from_theta_enu(0.0)  # east
    9000
    """
    yaw = math.degrees(yaw_ned_from_theta_enu(theta_enu_rad)) % 360.0
    return int(round(yaw * 100.0)) % 36000


def _wrap(a: float) -> float:
    return wrap_angle_rad(float(a))
