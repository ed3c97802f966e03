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
    vessels = _VesselLimits(
        np.broadcast_to(np.asarray(max_speed_mps, float), (len(out),)),
        np.broadcast_to(np.asarray(min_turn_radius_m, float), (len(out),)),
        np.broadcast_to(np.asarray(heading_gain_K_u, float), (len(out),)),
    )
    vel = np.asarray(command_velocities, float)
    # each command's speed and direction, once for all intervals and vessels
    demand, phi = np.hypot(vel[..., 0], vel[..., 1]), np.arctan2(vel[..., 1], vel[..., 0])
    times = np.asarray(command_times_s, float)
    live = np.flatnonzero(lat > 1e-9)
    unique = np.unique(lat[live], return_inverse=True)
    if len(unique[0]) <= _FEW_GROUPS or not bool(np.all(times[1:] >= times[:-1])):
        # few latencies (the stages would cost more than they share), or command times
        # out of order (NaN too): the general form
        return _predict_by_group(out, live, unique, float(time_s), [float(t) for t in times],
                                 (demand, phi), vessels, step_s)
    cmds = _Commands.of(demand, phi, vessels)
    stages = _Stages.of(unique, float(time_s), times, step_s)
    xyt = (out[live, 0], out[live, 1], out[live, 2])
    for k in range(stages.first, len(stages.j_shared) + 1):
        xyt = _follow_stage(xyt, cmds, live, vessels.heading_gain_K_u[live],
                            *stages.at(k))
    out[live, 0], out[live, 1] = xyt[0], xyt[1]
    out[live, 2] = np.asarray(wrap_angle_rad(xyt[2]))
    return out


def _predict_by_group(
    out: np.ndarray,
    live: np.ndarray,
    unique: tuple[np.ndarray, np.ndarray],
    time_s: float,
    times: list[float],
    commands: tuple[np.ndarray, np.ndarray],
    vessels: _VesselLimits,
    step_s: float,
) -> np.ndarray:
    """:func:`predict_vessel_poses`, the general form (any command times): the vessels
    seen equally long ago (``unique``: ``np.unique`` of the ``live`` vessels' latencies)
    integrated together, group by group, interval by interval (``commands``: each
    command's speed and direction per vessel; the stages of :class:`_Stages` do the same
    arithmetic for every vessel at once)."""
    values, group = unique
    demand, phi = commands
    for g, lat_g in enumerate(values.tolist()):
        idx = live[group == g]
        every = len(idx) == len(out)  # (all vessels: rows as they are, no gathers)
        limits = vessels if every else _VesselLimits(
            vessels.max_speed_mps[idx], vessels.min_turn_radius_m[idx],
            vessels.heading_gain_K_u[idx])
        sub = _Commands.of(demand if every else demand[:, idx],
                           phi if every else phi[:, idx], limits)
        xyt = (out[idx, 0], out[idx, 1], out[idx, 2])
        for lo, hi in _command_intervals(time_s - lat_g, time_s, times):
            j = bisect.bisect_right(times, lo + _TIME_TOL_S) - 1
            if j < 0:
                continue  # before the first command: at rest
            xyt = _follow_command(xyt, sub, j, limits, hi - lo, step_s)
        out[idx, 0], out[idx, 1] = xyt[0], xyt[1]
        out[idx, 2] = np.asarray(wrap_angle_rad(xyt[2]))
    return out


_FEW_GROUPS = 4  # this many distinct latencies or fewer: integrated group by group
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


@dataclass(frozen=True)
class _Stages:
    """The command intervals of every group of vessels seen equally long ago, as stages
    that every vessel steps through at once (sorted command times). A group's window
    ``[time_s - latency, time_s]`` is split by the command times inside it: a first
    interval of its own, then the intervals between the later command times, which are the
    same floats for every group ("shared" interval ``i`` runs from ``times[i]``). Stage
    ``k`` holds shared interval ``k - 1`` of the groups that passed it, and the first
    interval of the groups whose next bound is ``times[k]`` (or ``time_s``): per vessel the
    intervals come in the same order, with the same spans and sub-steps, as group by group.
    Per group (the rows of ``np.unique``) and per shared interval: the command in force
    (``j``), the sub-steps (0: nothing to do) and their length."""

    group: np.ndarray  # (live,) the group of each vessel
    stage: np.ndarray  # (G,) the stage of each group's first interval
    j_first: np.ndarray
    n_first: np.ndarray
    h_first: np.ndarray
    j_shared: np.ndarray  # (b,)
    n_shared: np.ndarray
    h_shared: np.ndarray
    first: int  # the first stage with anything in it

    @staticmethod
    def of(unique: tuple[np.ndarray, np.ndarray], time_s: float, times: np.ndarray,
           step_s: float) -> _Stages:
        values, group = unique
        b = int(np.searchsorted(times, time_s - _TIME_TOL_S, side="left"))  # inside: < b
        lo = time_s - values
        a = np.searchsorted(times, lo + _TIME_TOL_S, side="right")  # inside: >= a
        bound = np.where(a < b, times[np.minimum(a, len(times) - 1)], time_s)
        j_first = a - 1
        n_first, h_first = _sub_steps(bound - lo, j_first >= 0, step_s)
        lo_s = times[:b]
        span_s = np.append(times[1:b], time_s)[:b] - lo_s
        j_shared = np.searchsorted(times, lo_s + _TIME_TOL_S, side="right") - 1
        n_shared, h_shared = _sub_steps(span_s, np.ones(b, bool), step_s)
        stage = np.minimum(a, b)
        return _Stages(group, stage, j_first, n_first, h_first, j_shared, n_shared,
                       h_shared, int(stage.min()) if len(stage) else b + 1)

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per vessel at stage ``k``: the command, the sub-steps and their length."""
        st = self.stage[self.group]
        here = st == k
        j = np.where(here, self.j_first[self.group], 0)
        n = np.where(here, self.n_first[self.group], 0)
        h = np.where(here, self.h_first[self.group], 0.0)
        if k >= 1:
            shared = st < k
            j = np.where(shared, self.j_shared[k - 1], j)
            n = np.where(shared, self.n_shared[k - 1], n)
            h = np.where(shared, self.h_shared[k - 1], h)
        return j, n, h


def _sub_steps(span_s: np.ndarray, valid: np.ndarray,
               step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per interval of ``span_s`` (kept if longer than the tolerance and ``valid``): its
    sub-steps ``max(1, round(span / step))`` (0 if not kept) and their length, as
    :func:`_follow_command` computes them.

    >>> n, h = _sub_steps(np.array([0.025, 0.0, 0.004]), np.array([True, True, True]), 0.01)
    >>> n.tolist(), h.round(6).tolist()
    ([2, 0, 1], [0.0125, 0.0, 0.004])
    """
    keep = valid & (span_s > _TIME_TOL_S)
    with np.errstate(invalid="ignore", over="ignore"):
        n = np.where(keep, np.maximum(1.0, np.rint(np.where(keep, span_s, 0.0) / step_s)), 0.0)
        h = np.where(keep, span_s / np.maximum(n, 1.0), 0.0)
    return n.astype(int), h


def _follow_stage(
    xyt: _States,
    cmds: _Commands,
    live: np.ndarray,
    gain: np.ndarray,
    j: np.ndarray,
    n_sub: np.ndarray,
    h: np.ndarray,
) -> _States:
    """:func:`_follow_command` for every vessel at once, each under its own command ``j``
    (columns ``live`` of ``cmds``) for its own ``n_sub`` sub-steps of ``h`` (``gain``: the
    heading gains): the same arithmetic per vessel; a vessel with a zero command or no
    sub-steps keeps its state."""
    sel = np.flatnonzero((n_sub > 0) & cmds.moving[j, live])
    if not len(sel):
        return xyt
    jj, cc, ns, hh = j[sel], live[sel], n_sub[sel], h[sel]
    phi, u_a, w_max, k_u = cmds.phi[jj, cc], cmds.u_a[jj, cc], cmds.w_max[jj, cc], gain[sel]
    x, y, th = xyt[0][sel], xyt[1][sel], xyt[2][sel]
    fewest = int(ns.min())
    with np.errstate(divide="ignore", invalid="ignore"):
        for it in range(int(ns.max())):
            rate = heading_rates_toward_radps(phi, th, k_u, w_max)
            nx, ny, nth = advance_vessel_states(x, y, th, u_a, rate, hh, wrap_heading=False)
            if it < fewest:
                x, y, th = nx, ny, nth
            else:
                more = it < ns
                x, y, th = np.where(more, nx, x), np.where(more, ny, y), np.where(more, nth, th)
    if len(sel) == len(live):
        return x, y, th
    out = (xyt[0].copy(), xyt[1].copy(), xyt[2].copy())
    out[0][sel], out[1][sel], out[2][sel] = x, y, th
    return out
