"""Where free vessels are when a command reaches them: eqs. (1)-(2) over the round trip.
"""

from __future__ import annotations

import bisect
import itertools
import math

import numpy as np

from controllers.angles import wrap_angle_rad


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
    hi_t = float(time_s)
    tol = 1e-6
    times = [float(t) for t in command_times_s]
    vmax = np.broadcast_to(np.asarray(max_speed_mps, float), (len(out),))
    rmin = np.broadcast_to(np.asarray(min_turn_radius_m, float), (len(out),))
    ku = np.broadcast_to(np.asarray(heading_gain_K_u, float), (len(out),))
    vel = np.asarray(command_velocities, float)
    two_pi = 2.0 * math.pi
    # plain floats: a few vessels, tens of steps (numpy's per-call overhead would dominate)
    for i in range(len(out)):
        if lat[i] <= 1e-9:
            continue
        lo_t = hi_t - float(lat[i])
        bounds = [lo_t, *(t for t in times if lo_t + tol < t < hi_t - tol), hi_t]
        x, y, th = (float(c) for c in out[i])
        v_lim, r_i, k_i = float(vmax[i]), float(rmin[i]), float(ku[i])
        for lo, hi in itertools.pairwise(bounds):
            span = hi - lo
            if span <= tol:
                continue
            j = bisect.bisect_right(times, lo + tol) - 1
            if j < 0:
                continue  # before the first command: at rest
            vx, vy = float(vel[j, i, 0]), float(vel[j, i, 1])
            demand = math.hypot(vx, vy)
            if demand <= 1e-12:
                continue
            u = min(demand, v_lim)
            phi = math.atan2(vy, vx)
            w_max = u / r_i
            n_sub = max(1, int(round(span / step_s)))
            h = span / n_sub
            c, sn = math.cos(th), math.sin(th)
            for _ in range(n_sub):
                err = math.pi - (math.pi - (phi - th)) % two_pi
                w = min(max(k_i * err, -w_max), w_max)
                dth = w * h
                if abs(dth) < 1e-9:
                    x += u * h * c
                    y += u * h * sn
                    continue
                r = u / w
                th += dth
                c2, s2 = math.cos(th), math.sin(th)
                x += r * (s2 - sn)
                y -= r * (c2 - c)
                c, sn = c2, s2
        out[i] = (x, y, float(wrap_angle_rad(th)))
    return out
    lo_t, hi_t = float(time_s) - float(latency_s), float(time_s)
    tol = 1e-6
    inner = [float(t) for t in command_times_s if lo_t + tol < t < hi_t - tol]
    bounds = [lo_t, *inner, hi_t]
    x, y, th = out[:, 0].copy(), out[:, 1].copy(), out[:, 2].copy()
    vmax = np.asarray(max_speed_mps, float)
    rmin = np.asarray(min_turn_radius_m, float)
    ku = np.asarray(heading_gain_K_u, float)
    for lo, hi in itertools.pairwise(bounds):
        span = hi - lo
        if span <= tol:
            continue
        j = int(np.searchsorted(command_times_s, lo + tol, side="right")) - 1
        if j < 0:
            continue  # before the first command: at rest
        v = command_velocities[j]
        demand = np.hypot(v[:, 0], v[:, 1])
        moving = demand > 1e-12
        if not moving.any():
            continue
        u = np.where(moving, np.minimum(demand, vmax), 0.0)
        phi = np.arctan2(v[:, 1], v[:, 0])
        w_max = u / rmin
        n_sub = max(1, int(round(span / step_s)))
        h = span / n_sub
        for _ in range(n_sub):
            err = np.pi - np.mod(np.pi - (phi - th), 2.0 * np.pi)
            w = np.clip(ku * err, -w_max, w_max)
            dth = w * h
            straight = np.abs(dth) < 1e-9
            nth = th + dth
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(straight, 0.0, u / np.where(straight, 1.0, w))
            x = np.where(straight, x + u * h * np.cos(th), x + r * (np.sin(nth) - np.sin(th)))
            y = np.where(straight, y + u * h * np.sin(th), y - r * (np.cos(nth) - np.cos(th)))
            th = np.where(straight, th, nth)
    out[:, 0], out[:, 1] = x, y
    out[:, 2] = np.asarray(wrap_angle_rad(th))
    return out
