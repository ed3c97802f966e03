"""What the fleet transport's ``observe`` takes from N :class:`gcs.telemetry.TelemetryCache` s
each tick (issue 12), and the per-cache view it is made of.

:func:`cache_view` is one cache's pose, velocity, mode, armed flag, servo outputs and latest
STATUSTEXT (exactly the fields of :meth:`TelemetryCache.vessel_view`, which is
:func:`fleet_views` of that one cache). The cache computes it on the receive side, under its
lock, after each message that changes it (:meth:`TelemetryCache.update_typed`; the fix's
geodetic conversion included), and keeps it: the one thing in it that depends on the time of
reading is whether a stale GLOBAL_POSITION_INT gives way to LOCAL_POSITION_NED, and the view
records which way that went, so a reader on the other side of that moment computes it again.

:func:`fleet_views` reads every cache's kept view (one attribute each, no lock: the view is
immutable and made under the cache's lock) and writes the poses and velocities into one
fresh (n, 3) and one (n, 2) array, each vessel's its own row (a view: no two vessels share
an element, and nothing else holds the arrays), instead of converting the fleet's telemetry
inside the control tick (tests/test_telemetry_fleet.py: bit for bit what each cache's
``vessel_view`` gives, on random caches; tests/test_telemetry_view.py: the snapshot's).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from asv_interface.frames import theta_enu_from_heading_cdeg, theta_enu_from_yaw_ned
from gcs.telemetry_checks import HDG_UNKNOWN

if TYPE_CHECKING:  # gcs.telemetry builds on this module
    from asv_interface.frames import GeodeticOrigin
    from gcs.telemetry import StatusText, TelemetryCache


class CachedView(NamedTuple):
    """:func:`cache_view`: one cache's view, and what it is valid for."""

    #: the world origin the fix was converted in
    world: GeodeticOrigin | None
    #: None: the view holds at any time of reading; else the fix's receive time, and the
    #: view holds while ``now - fix_time > fallback_after_s`` is what it was when made:
    fix_time: float | None
    #: that comparison when made (True: the position is LOCAL_POSITION_NED's)
    fallen_back: bool
    pose: tuple[float, float, float] | None  # world x, y (m), theta (rad)
    velocity: tuple[float, float] | None  # world east, north (m/s)
    mode: str
    armed: bool
    servo_outputs_us: tuple[int, ...]
    last_status_text: StatusText | None


#: CachedView(*fields) without the keyword-handling constructor (0.9 -> 0.4 us; the
#: receive side makes one per message)
_made = tuple.__new__


def heading_rad(gpi: Any, gpi_t: float | None, att: Any, att_t: float | None
                ) -> tuple[float | None, float | None]:
    """(theta, its time): the more recent of ATTITUDE.yaw and GLOBAL_POSITION_INT.hdg."""
    hdg_ok = gpi is not None and gpi.hdg != HDG_UNKNOWN
    if att is not None and (not hdg_ok or (att_t or 0.0) >= (gpi_t or 0.0)):
        return theta_enu_from_yaw_ned(float(att.yaw)), att_t
    if hdg_ok:
        return theta_enu_from_heading_cdeg(gpi.hdg), gpi_t
    return None, None


def cache_view(c: TelemetryCache, now: float) -> CachedView:
    """``c``'s view at ``now``; the caller holds ``c._lock``."""
    gpi, gpi_t, lpn, lpn_t, frame = c._gpi, c._gpi_time, c._lpn, c._lpn_time, c._ekf_frame
    xy, source, _, vel = c._position_shared(now, gpi, gpi_t, lpn, lpn_t, frame)
    theta, _ = heading_rad(gpi, gpi_t, c._att, c._att_time)
    # _position_shared's fallback: a fix with a newer LOCAL_POSITION_NED behind it
    timed = (lpn is not None and frame is not None and gpi is not None and gpi_t is not None
             and lpn_t is not None and lpn_t > gpi_t and c._global_view(gpi)[3] is not None)
    hb = c._hb
    fields = c._heartbeat_fields(hb) if hb is not None else None
    texts = c._texts
    return CachedView(
        c.world_origin, gpi_t if timed else None, source == "local",
        None if xy is None or theta is None else (float(xy[0]), float(xy[1]), theta),
        vel if vel is None or type(vel) is tuple else (float(vel[0]), float(vel[1])),
        "UNKNOWN" if fields is None else fields["mode"],
        False if fields is None else fields["armed"],
        c._servo, texts[-1] if texts else None)


def cache_view_after_attitude(c: TelemetryCache, now: float) -> CachedView:
    """:func:`cache_view` after an ATTITUDE (``c._att``, received at ``now``): where only the
    heading can have changed (a kept view with a pose, whose heading the new ATTITUDE
    decides), the kept view with the new heading, and the kept view's validity (its world,
    the fallback it had: :func:`fleet_views` checks them when it reads); else the whole view
    made again. The caller holds ``c._lock``."""
    v = c._view
    gpi = c._gpi
    if v is None or v.pose is None or (
            gpi is not None and gpi.hdg != HDG_UNKNOWN and not now >= (c._gpi_time or 0.0)):
        return cache_view(c, now)  # no position kept, or the fix's heading is the newer
    x, y, _ = v.pose
    return _made(CachedView, (v.world, v.fix_time, v.fallen_back,
                              (x, y, theta_enu_from_yaw_ned(float(c._att.yaw))), v.velocity,
                              v.mode, v.armed, v.servo_outputs_us, v.last_status_text))


def cache_view_after_fix(c: TelemetryCache, now: float) -> CachedView:
    """:func:`cache_view` after a GLOBAL_POSITION_INT (``c._gpi``, received at ``now``) with
    no newer LOCAL_POSITION_NED behind it (then the fix is the position, whatever the time
    of reading): the kept view's mode, armed flag, servo outputs and text with the fix's
    position, velocity and the newer heading; else the whole view made again. The caller
    holds ``c._lock``."""
    v, gpi = c._view, c._gpi
    lpn_t = c._lpn_time
    if v is None or gpi is None or (lpn_t is not None and lpn_t > (c._gpi_time or 0.0)):
        return cache_view(c, now)
    _, _, _, xy, vel = c._global_view(gpi)
    theta, _ = heading_rad(gpi, c._gpi_time, c._att, c._att_time)
    if xy is None or theta is None:
        return cache_view(c, now)
    return _made(CachedView, (c.world_origin, None, False, (xy[0], xy[1], theta), vel, v.mode,
                              v.armed, v.servo_outputs_us, v.last_status_text))


class FleetViews(NamedTuple):
    """Per cache (in the order given), the :class:`gcs.telemetry.VesselView` fields."""

    poses: list[np.ndarray | None]
    velocities: list[np.ndarray | None]
    modes: list[str]
    armed: list[bool]
    servo_outputs_us: list[tuple[int, ...]]
    last_status_texts: list[StatusText | None]


def fleet_views(caches: list[TelemetryCache], now: float) -> FleetViews:
    """``[c.vessel_view(now) for c in caches]`` as columns, in one pass (module docstring)."""
    if not caches:
        return FleetViews([], [], [], [], [], [])
    views: list[CachedView] = []
    for c in caches:
        v = c._view
        if (v is None or v.world is not c.world_origin
                or (v.fix_time is not None
                    and (now - v.fix_time > c.fallback_after_s) != v.fallen_back)):
            with c._lock:
                v = c._view = cache_view(c, now)
        views.append(v)
    _, _, _, poses, vels, modes, armed, servos, texts = zip(*views, strict=True)
    return FleetViews(_rows(poses, 3), _rows(vels, 2), list(modes), list(armed), list(servos),
                      list(texts))


def _rows(values: tuple[Any, ...], width: int) -> list[np.ndarray | None]:
    """The float tuples (or None) as rows of one fresh (k, width) array, None kept."""
    have = [v for v in values if v is not None]
    block = np.array(have, dtype=float).reshape(len(have), width)
    if len(have) == len(values):
        return list(block)
    rows = iter(block)
    return [None if v is None else next(rows) for v in values]


__all__ = ["CachedView", "FleetViews", "cache_view", "cache_view_after_attitude",
           "cache_view_after_fix", "fleet_views", "heading_rad"]
