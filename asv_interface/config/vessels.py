"""The ``[[vessels]]`` tables: identity, start pose, thrust limits, gripper, links,
throttle map and the optional hull fields of the simulator's realistic model.
Defaults are :class:`~asv_interface.config.schema.VesselConfig`'s and
:class:`~asv_interface.config.schema.ThrottleMap`'s."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from asv_interface.config.reader import REQUIRED, Reader, connection, existing_file, udp_peer
from asv_interface.config.schema import (
    ConfigError,
    ThrottleMap,
    VesselConfig,
    default_vessel_name,
    default_vessel_sysid,
)


def parse_vessel(table: object, i: int, base: Path) -> VesselConfig:
    """``vessels[i]`` -> :class:`VesselConfig` (``base``: the config file's directory)."""
    r = Reader(table, f"vessels[{i}]", VesselConfig)
    name = r.text("name", default_vessel_name(i))
    throttle_map = _throttle_map(r.section("throttle_map", ThrottleMap, required=False))
    v = VesselConfig(
        name=name,
        sysid=r.integer("sysid", default_vessel_sysid(i), lo=1, hi=254),
        start_pose_world=r.pose("start"),
        forward_thrust_limit_n=r.num("forward_thrust_limit_n", positive=True),
        reverse_thrust_limit_n=r.num("reverse_thrust_limit_n", positive=True),
        length_L_m=r.num("length_L_m", positive=True),
        max_rudder_rad=r.angle("max_rudder", positive=True),
        max_speed_mps=r.num("max_speed_mps", positive=True),
        heading_gain_K_u=r.num("heading_gain_K_u", positive=True),
        has_gripper=r.flag("has_gripper"),
        gripper_servo_channel=r.integer("gripper_servo_channel", lo=0, hi=16),
        gripper_grab_pwm=r.integer("gripper_grab_pwm", lo=800, hi=2200),
        gripper_release_pwm=r.integer("gripper_release_pwm", lo=800, hi=2200),
        connection=connection(r, "connection"),
        throttle_map=throttle_map,
        signing_key_file=existing_file(r, "signing_key_file", base, signing_key=True),
        udp_peer=udp_peer(r, "udp_peer"),
    )
    if v.max_rudder_rad >= math.pi / 2:
        raise ConfigError(f"{r.name('max_rudder_deg')}: must be below 90 deg")
    v = _vessel_hull(r, v)
    r.check_unknown()
    return v


def _throttle_map(tm: Reader) -> ThrottleMap:
    kind = tm.text("kind", choices=("linear", "curve"))
    thrust_pts: tuple[float, ...] = ()
    throttle_pts: tuple[float, ...] = ()
    if kind == "curve":
        thrust_pts, throttle_pts = _throttle_curve(tm)
    throttle_map = ThrottleMap(kind, thrust_pts, throttle_pts,
                               tm.num("deadzone_us", nonneg=True, hi=200))
    tm.check_unknown()
    return throttle_map


def _throttle_curve(tm: Reader) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``thrust_points_n`` / ``throttle_points``: increasing, through (0, 0), within -1..1."""
    raw_t = tm.raw("thrust_points_n", REQUIRED)
    raw_u = tm.raw("throttle_points", REQUIRED)
    if not isinstance(raw_t, list) or not isinstance(raw_u, list) or len(raw_t) != len(raw_u) \
            or len(raw_t) < 2:
        raise ConfigError(f"{tm.name('thrust_points_n')}: needs >= 2 points, "
                          "as many as throttle_points")
    for key, pts in (("thrust_points_n", raw_t), ("throttle_points", raw_u)):
        for k, x in enumerate(pts):
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                raise ConfigError(f"{tm.name(key)}[{k}]: must be a finite number (got {x!r})")
    thrust_pts = tuple(float(x) for x in raw_t)
    throttle_pts = tuple(float(x) for x in raw_u)
    if any(b <= a for a, b in zip(thrust_pts, thrust_pts[1:], strict=False)):
        raise ConfigError(f"{tm.name('thrust_points_n')}: must be strictly increasing")
    if any(abs(u) > 1 for u in throttle_pts):
        raise ConfigError(f"{tm.name('throttle_points')}: must lie in [-1, 1]")
    if (any(b < a for a, b in zip(throttle_pts, throttle_pts[1:], strict=False))
            or throttle_pts[-1] <= throttle_pts[0]):
        raise ConfigError(f"{tm.name('throttle_points')}: must increase with thrust "
                          "(an inverted curve would push the wrong way)")
    if abs(float(np.interp(0.0, thrust_pts, throttle_pts))) > 1e-9:
        raise ConfigError(f"{tm.name('throttle_points')}: the curve must pass through "
                          "(0 N, 0 throttle) so that zero thrust is zero throttle")
    return thrust_pts, throttle_pts


def _vessel_hull(r: Reader, v: VesselConfig) -> VesselConfig:
    """The optional hull fields of the simulator's realistic model."""
    top = r.maybe_num("top_speed_mps", positive=True)
    if top is not None and top <= v.max_speed_mps:
        raise ConfigError(f"{r.name('top_speed_mps')}: must be > max_speed_mps "
                          f"({top:g} <= {v.max_speed_mps:g}: CRUISE_SPEED out of reach)")
    return replace(
        v,
        hull_mass_kg=r.num("hull_mass_kg", positive=True),
        top_speed_mps=top,
        sway_damping_per_s=r.num("sway_damping_per_s", nonneg=True),
        turn_radius_full_m=r.maybe_num("turn_radius_full_m", positive=True),
        cruise_throttle_pct=r.maybe_num("cruise_throttle_pct", positive=True, hi=100.0),
    )
