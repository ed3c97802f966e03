"""Where free vessels are when a command reaches them: eqs. (1)-(2) over the round trip.
"""

from __future__ import annotations

import bisect
import itertools
from dataclasses import dataclass

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.kinematics import advance_vessel_states, heading_rates_toward_radps


def predict_vessel_poses(
    poses_world: np.ndarray,
    latency_s: float | np.ndarray,
    time_s: float,
    command_times_s: np.ndarray,
    command_velocities: np.ndarray,
    max_speed_mps: np.ndarray,
    min_turn_radius_m: np.ndarray,
    heading_gain_K_u: np.ndarray,
    step_s: float = 0.01,
) -> np.ndarray:
    """Where free vessels are when a command sent at ``time_s`` reaches them.

    A pose observed at ``time_s`` left the vessel one telemetry latency ago; a command sent
    now acts one command latency from now. Measured in the time of the commands (each acts
    from when it was sent, shifted by the command latency), the observation is the state at
    ``time_s - latency_s`` (the round trip) and the new command starts acting at ``time_s``.
    This integrates eqs. (1)-(2) over that interval under the commands already sent (held
    between sends; zero before the first): speed ``min(|v_d|, max_speed)``, heading rate
    ``K_u * wrap(atan2(v_d) - theta)`` clipped by the rudder at ``u / R_min`` (NOTES P3),
    exact arcs over ``step_s`` steps, as ``vehicle_sim.world.World`` does. ``latency_s`` may
    differ per vessel (an observation that repeats an older sample is older still).

    >>> p = predict_vessel_poses(np.array([[0.0, 0.0, 0.0]]), 0.5, 1.0, np.array([0.0]),
    ...                          np.array([[[2.0, 0.0]]]), np.array([2.0]), np.array([1.4]),
    ...                          np.array([1.0]))
    >>> p.round(6).tolist()  # observed at rest at t = 0.5 - 0.5: 0.5 s at 2 m/s since
    [[1.0, 0.0, 0.0]]
    """
    out = np.array(poses_world, float).reshape(-1, 3).copy()
    lat = np.broadcast_to(np.asarray(latency_s, float), (len(out),))
    if len(command_times_s) == 0 or float(np.max(lat)) <= 1e-9:
        return out
    times = [float(t) for t in command_times_s]
    vessels = _VesselLimits(
        np.broadcast_to(np.asarray(max_speed_mps, float), (len(out),)),
        np.broadcast_to(np.asarray(min_turn_radius_m, float), (len(out),)),
        np.broadcast_to(np.asarray(heading_gain_K_u, float), (len(out),)),
    )
    vel = np.asarray(command_velocities, float)
    # each command's speed and direction, once for all intervals and vessels
    demand_all = np.hypot(vel[..., 0], vel[..., 1])
    phi_all = np.arctan2(vel[..., 1], vel[..., 0])
    # vessels seen equally long ago share their command intervals: integrated together
    live = np.flatnonzero(lat > 1e-9)
    values, group = np.unique(lat[live], return_inverse=True)
    for g, lat_g in enumerate(values.tolist()):
        idx = live[group == g]
        every = len(idx) == len(out)  # (all vessels: rows as they are, no gathers)
        limits = vessels if every else _VesselLimits(
            vessels.max_speed_mps[idx], vessels.min_turn_radius_m[idx],
            vessels.heading_gain_K_u[idx])
        cmds = _Commands.of(demand_all if every else demand_all[:, idx],
                            phi_all if every else phi_all[:, idx], limits)
        xyt = (out[idx, 0], out[idx, 1], out[idx, 2])
        for lo, hi in _command_intervals(float(time_s) - lat_g, float(time_s), times):
            j = bisect.bisect_right(times, lo + _TIME_TOL_S) - 1
            if j < 0:
                continue  # before the first command: at rest
            xyt = _follow_command(xyt, cmds, j, limits, hi - lo, step_s)
        out[idx, 0], out[idx, 1] = xyt[0], xyt[1]
        out[idx, 2] = np.asarray(wrap_angle_rad(xyt[2]))
    return out


_TIME_TOL_S = 1e-6  # command times this close to an interval's ends do not split it


@dataclass(frozen=True)
class _VesselLimits:
    max_speed_mps: np.ndarray
    min_turn_radius_m: np.ndarray
    heading_gain_K_u: np.ndarray


def _command_intervals(lo_t: float, hi_t: float, times: list[float]) -> list[tuple[float, float]]:
    """The intervals of [lo_t, hi_t] over which one command is in force (the command times
    inside split it); intervals shorter than the tolerance are left out.

    >>> _command_intervals(0.0, 1.0, [0.0, 0.5, 2.0])
    [(0.0, 0.5), (0.5, 1.0)]
    """
    bounds = [lo_t, *(t for t in times if lo_t + _TIME_TOL_S < t < hi_t - _TIME_TOL_S), hi_t]
    return [(lo, hi) for lo, hi in itertools.pairwise(bounds) if hi - lo > _TIME_TOL_S]


_States = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class _Commands:
    """Per kept command (rows) and vessel (columns): its direction ``atan2(v_d)``, the
    speed applied ``min(|v_d|, max_speed)``, the turn-rate limit ``u / R_min``, and whether
    the command is not zero (per row: any, all)."""

    phi: np.ndarray
    u_a: np.ndarray
    w_max: np.ndarray
    moving: np.ndarray
    any_moving: list[bool]
    all_moving: list[bool]

    @staticmethod
    def of(demand: np.ndarray, phi: np.ndarray, vessels: _VesselLimits) -> _Commands:
        moving = demand > 1e-12
        u_a = np.minimum(demand, vessels.max_speed_mps[None])
        with np.errstate(divide="ignore", invalid="ignore"):
            w_max = u_a / vessels.min_turn_radius_m[None]
        any_moving: list[bool] = np.any(moving, axis=1).tolist()
        all_moving: list[bool] = np.all(moving, axis=1).tolist()
        return _Commands(phi, u_a, w_max, moving, any_moving, all_moving)


def _follow_command(
    xyt: _States,
    cmds: _Commands,
    j: int,
    vessels: _VesselLimits,
    span_s: float,
    step_s: float,
) -> _States:
    """Eqs. (1)-(2) for ``span_s`` under the held velocity command ``j`` of ``cmds`` (``xyt``
    = (x, y, heading) of the vessels, ``vessels`` their limits): speed
    ``min(|v_d|, max_speed)`` at once, the heading rate of eq. (2) clipped at ``u / R_min``,
    exact arcs over ``step_s`` sub-steps (:func:`controllers.kinematics.advance_vessel_states`;
    the heading is wrapped once, at the end, by the caller). A zero command leaves a vessel
    where it is (every vessel is integrated, element by element, and those keep their
    state)."""
    if not cmds.any_moving[j]:
        return xyt
    phi, u_a, w_max = cmds.phi[j], cmds.u_a[j], cmds.w_max[j]
    n_sub = max(1, int(round(span_s / step_s)))
    h = span_s / n_sub
    x, y, th = xyt
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(n_sub):
            rate = heading_rates_toward_radps(phi, th, vessels.heading_gain_K_u, w_max)
            x, y, th = advance_vessel_states(x, y, th, u_a, rate, h, wrap_heading=False)
    if cmds.all_moving[j]:
        return x, y, th
    moving = cmds.moving[j]
    return (np.where(moving, x, xyt[0]), np.where(moving, y, xyt[1]),
            np.where(moving, th, xyt[2]))
