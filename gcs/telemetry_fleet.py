"""Every vessel's telemetry cache read at once (issue 12): what the fleet transport's
``observe`` takes from N :class:`gcs.telemetry.TelemetryCache` s each tick.

:func:`fleet_views` gives, per cache, exactly the fields of
:meth:`TelemetryCache.vessel_view` (tests/test_telemetry_fleet.py: equal, bit for bit, on
random caches), in one pass: each cache's state read under its lock, every new
GLOBAL_POSITION_INT converted in one numpy call (:func:`prime_global_views`), and the poses
and velocities written into one fresh (n, 3) and one (n, 2) array, each vessel's its own
row (a view: no two vessels share an element, and nothing else holds the arrays) instead
of two small arrays per vessel.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from asv_interface.frames import theta_enu_from_heading_cdeg, theta_enu_from_yaw_ned_many
from gcs.telemetry import StatusText, TelemetryCache
from gcs.telemetry_checks import HDG_UNKNOWN


class FleetViews(NamedTuple):
    """Per cache (in the order given), the :class:`gcs.telemetry.VesselView` fields."""

    poses: list[np.ndarray | None]
    velocities: list[np.ndarray | None]
    modes: list[str]
    armed: list[bool]
    servo_outputs_us: list[tuple[int, ...]]
    last_status_texts: list[StatusText | None]


def prime_global_views(caches: list[TelemetryCache]) -> None:
    """Convert the newest GLOBAL_POSITION_INT of every cache that has not been converted
    yet, all in one numpy pass (:meth:`GeodeticOrigin.enu_from_geodetic_many`) instead of
    one small-array conversion per vessel; the readers then find it done."""
    _prime(caches, [c._gpi for c in caches])


def _prime(caches: list[TelemetryCache], fixes: list[Any]) -> None:
    """:func:`prime_global_views` of the given fixes (``fixes[k]`` is ``caches[k]``'s)."""
    # per world origin: the caches and their fixes, and the fixes' raw fields in one flat
    # list (numpy reads a flat list of numbers faster than a list of tuples)
    groups: dict[int, tuple[Any, list[tuple[TelemetryCache, Any]], list[int]]] = {}
    for c, gpi in zip(caches, fixes, strict=True):
        if gpi is None:
            continue
        world, memo = c.world_origin, c._gpi_memo
        if world is None or (memo is not None and memo[0] is gpi and memo[1] is world):
            continue
        group = groups.get(id(world))
        if group is None:
            group = groups[id(world)] = (world, [], [])
        group[1].append((c, gpi))
        group[2].extend((gpi.lat, gpi.lon, gpi.alt, gpi.vy, gpi.vx))
    for world, todo, flat in groups.values():
        if len(todo) < 2:
            continue  # the reader converts it on its own
        raw = np.array(flat, dtype=float).reshape(-1, 5)
        # e7_to_degrees (x * 1e-7) and alt / 1000 of every fix: the same float operations
        lat, lon, alt = raw[:, 0] * 1e-7, raw[:, 1] * 1e-7, raw[:, 2] / 1000.0
        enu = world.enu_from_geodetic_many(lat, lon, alt)
        # enu_from_ned([vx, vy] / 100) of every message at once: the same divisions
        vel = raw[:, 3:5] / 100.0
        # TelemetryCache._remember_global of each, without the call (rows as views)
        for (c, g), la, lo, al, xy, v in zip(todo, lat.tolist(), lon.tolist(), alt.tolist(),
                                             enu[:, :2], vel, strict=True):
            c._gpi_memo = (g, world, (la, lo, al, xy, v))


def fleet_views(caches: list[TelemetryCache], now: float) -> FleetViews:
    """``[c.vessel_view(now) for c in caches]`` as columns, in one pass (module docstring)."""
    # the new fixes first (each cache's newest, read without its lock as vessel_view's
    # callers did): a fix that comes in after this is converted by _position_shared
    prime_global_views(caches)
    xys: list[Any] = []
    yaws: list[float] = []  # the headings from ATTITUDE, converted at the end in one pass
    thetas: list[float | None] = []  # None: ATTITUDE's (in yaws)
    has_pose: list[bool] = []
    vels: list[Any] = []
    modes: list[str] = []
    armed: list[bool] = []
    servos: list[tuple[int, ...]] = []
    last_texts: list[StatusText | None] = []
    for c in caches:
        with c._lock:  # what vessel_view reads under the lock
            hb = c._hb
            gpi, gpi_t = c._gpi, c._gpi_time
            att, att_t = c._att, c._att_time
            lpn, lpn_t = c._lpn, c._lpn_time
            frame = c._ekf_frame
            texts = c._texts
            last_texts.append(texts[-1] if texts else None)
            servos.append(c._servo)
        # TelemetryCache._position_shared; its common case (a converted fix, no fallback to
        # LOCAL_POSITION_NED) without the call
        memo = c._gpi_memo
        if (gpi is not None and memo is not None and memo[0] is gpi
                and memo[1] is c.world_origin and memo[2][3] is not None
                and (lpn is None or frame is None or lpn_t is None or gpi_t is None
                     or lpn_t <= gpi_t or not now - gpi_t > c.fallback_after_s)):
            xy, vel = memo[2][3], memo[2][4]
        else:
            xy, _, _, vel = c._position_shared(now, gpi, gpi_t, lpn, lpn_t, frame)
        # gcs.telemetry._heading: the more recent of ATTITUDE.yaw and GLOBAL_POSITION_INT.hdg
        hdg_ok = gpi is not None and gpi.hdg != HDG_UNKNOWN
        if att is not None and (not hdg_ok or (att_t or 0.0) >= (gpi_t or 0.0)):
            if xy is not None:
                xys.append(xy)
                yaws.append(float(att.yaw))
                thetas.append(None)
            has_pose.append(xy is not None)
        elif hdg_ok and xy is not None:
            xys.append(xy)
            thetas.append(theta_enu_from_heading_cdeg(gpi.hdg))
            has_pose.append(True)
        else:
            has_pose.append(False)
        vels.append(vel)
        if hb is None:
            modes.append("UNKNOWN")
            armed.append(False)
        else:
            hb_memo = c._hb_memo
            fields = (hb_memo[1] if hb_memo is not None and hb_memo[0] is hb
                      else c._heartbeat_fields(hb))
            modes.append(fields["mode"])
            armed.append(fields["armed"])
    return FleetViews(_pose_rows(has_pose, xys, thetas, yaws), _velocity_rows(vels), modes,
                      armed, servos, last_texts)


def _pose_rows(has_pose: list[bool], xys: list[Any], thetas: list[float | None],
               yaws: list[float]) -> list[np.ndarray | None]:
    """[x, y, theta] rows of one fresh array, None where ``has_pose`` is False; a theta of
    None is the next of ``yaws`` converted."""
    block = np.empty((len(xys), 3))
    if xys:
        block[:, :2] = np.concatenate(xys).reshape(-1, 2)  # each a (2,) float array
        if len(yaws) == len(thetas):  # every heading from ATTITUDE
            block[:, 2] = theta_enu_from_yaw_ned_many(np.array(yaws))
        elif yaws:
            from_att = np.array([th is None for th in thetas])
            block[from_att, 2] = theta_enu_from_yaw_ned_many(np.array(yaws))
            block[~from_att, 2] = [th for th in thetas if th is not None]
        else:
            block[:, 2] = thetas
    if len(xys) == len(has_pose):  # every pose known: the rows in order
        return list(block)
    rows = iter(block)
    return [next(rows) if p else None for p in has_pose]


def _velocity_rows(vels: list[Any]) -> list[np.ndarray | None]:
    """The velocities (shared memo arrays, or None) as rows of one fresh array."""
    have = [v for v in vels if v is not None]
    if not have:
        return [None] * len(vels)
    block = np.concatenate(have).reshape(-1, 2).astype(float, copy=False)
    if len(have) == len(vels):
        return list(block)
    rows = iter(block)
    return [None if v is None else next(rows) for v in vels]


__all__ = ["FleetViews", "fleet_views", "prime_global_views"]
