"""The path tracker of "docking" over the whole fleet at once ("Tracker." in
:mod:`controllers.engagement`): each vessel's projection on its path, the ray along its
heading to the hull, its schedule, speed shaping and heading or pursuit command, as arrays
over the vessels tracked in one control period (one numpy pass per quantity, not one
Python call per vessel).

Only the parts of each path near the vessel are gathered (the projection window of the
per-vessel tracker, extended by the pursuit lookahead); interpolation inside those windows
reproduces ``np.interp`` on the whole path (same bracket, same formula).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.engagement.config import EngagementConfig
from controllers.engagement.docking_paths import _Plan
from controllers.engagement.geometry import _ray_hull_hits
from controllers.engagement.state import EngagementState
from controllers.engagement.track_table import TrackTable, interp_rows, search_rows
from controllers.engagement.tracking import _ardupilot_speed, heading_offset_for_turn
from controllers.hull import ConvexHull


@dataclass(frozen=True)
class _Windows:
    """Per vessel tracked, its rows of the :class:`TrackTable` ``tb`` (indices into it):
    samples ``lo .. hi - 1`` of its path, of which ``lo .. p1 - 1`` the projection
    window."""

    tb: TrackTable
    lo: np.ndarray  # (k,)
    p1: np.ndarray  # (k,)
    hi: np.ndarray  # (k,)
    at_end: np.ndarray  # (k,) the window holds the path's last sample
    length_m: np.ndarray  # (k,)


def _windows(tb: TrackTable, rows: np.ndarray, s_from: np.ndarray, s_to: np.ndarray,
             s_far: np.ndarray) -> _Windows:
    """The samples of each path (vessels ``rows`` of ``tb``) from about ``s_from - 0.5`` to
    ``s_far`` (the projection window ends near ``s_to``, as :func:`_project_on_paths`
    documents)."""
    base, n = tb.start[rows], tb.count[rows]
    k = len(rows)
    got = search_rows(tb.s, np.tile(base, 3), np.tile(base + n, 3),
                      np.concatenate([s_from - 0.5, s_to, s_far]), right=False)
    i0, i1, i2 = got[:k] - base, got[k:2 * k] - base + 1, got[2 * k:] - base
    i0 = np.minimum(np.maximum(0, i0), n - 2)
    i1 = np.minimum(n, np.maximum(i1, i0 + 2))
    i2 = np.minimum(n, np.maximum(i2 + 2, i1))
    return _Windows(tb, base + i0, base + i1, base + i2, i2 == n, tb.length_m[rows])


def _bracket(w: _Windows, q: np.ndarray) -> tuple[np.ndarray, ...]:
    """Where ``clip(q, 0, L)`` falls on each vessel's window (``q`` at or after the window's
    first sample, before its last unless that ends the path): ``(q, j, j1, s_j, take f_j)``
    for :func:`_at`."""
    q = np.minimum(np.maximum(q, 0.0), w.length_m)
    below = search_rows(w.tb.s, w.lo, w.hi, q, right=True) - w.lo
    last = w.hi - 1
    j = np.minimum(w.lo + np.maximum(below, 1) - 1, last)
    end = j == last
    j1 = np.minimum(j + 1, last)
    xj = w.tb.s[j]
    return q, j, j1, xj, end | (xj == q)


def _at(w: _Windows, br: tuple[np.ndarray, ...], values: np.ndarray) -> np.ndarray:
    """``np.interp(clip(q, 0, L), path.s, values)`` per vessel at the bracket ``br``."""
    q, j, j1, xj, take = br
    fj = values[j]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (values[j1] - fj) / (w.tb.s[j1] - xj)
        mid = slope * (q - xj) + fj
    return np.where(take, fj, mid)


def _interp(w: _Windows, q: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``np.interp(clip(q, 0, L), path.s, values)`` per vessel, inside its window (``q`` at
    or after the window's first sample, before its last unless that ends the path);
    ``values`` a column of the table."""
    return _at(w, _bracket(w, q), values)


def _project_on_paths(w: _Windows, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                             np.ndarray, np.ndarray]:
    """Each vessel projected on its path's projection window (the nearest point of the
    segments between samples ``i0`` and ``i1 - 1``, the first on a tie): ``(s, heading there,
    cross-track offset (left of the path positive), the nearest point)``."""
    k = len(w.lo)
    tb = w.tb
    segs = w.p1 - w.lo - 1
    seg_group = np.repeat(np.arange(k), segs)
    first_seg = np.cumsum(segs) - segs
    a_idx = np.arange(int(segs.sum())) + np.repeat(w.lo - first_seg, segs)
    # (by components: the same element-wise arithmetic as on (m, 2) rows, without the
    # strided columns)
    ax, ay, abx, aby = tb.x[a_idx], tb.y[a_idx], tb.abx[a_idx], tb.aby[a_idx]
    px, py = np.repeat(pos[:, 0], segs), np.repeat(pos[:, 1], segs)
    u = np.clip(((px - ax) * abx + (py - ay) * aby) / tb.ab2[a_idx], 0.0, 1.0)
    proj_x, proj_y = ax + u * abx, ay + u * aby
    ddx, ddy = proj_x - px, proj_y - py
    d2 = ddx * ddx + ddy * ddy
    d2 = np.where(np.isnan(d2), -np.inf, d2)  # np.argmin: the first nan
    is_min = d2 == np.minimum.reduceat(d2, first_seg)[seg_group]
    cand = np.flatnonzero(is_min)
    j = cand[np.r_[True, seg_group[cand[1:]] != seg_group[cand[:-1]]]]
    i = a_idx[j]
    s = tb.s[i] + u[j] * (tb.s[i + 1] - tb.s[i])
    nearest = np.column_stack([proj_x[j], proj_y[j]])
    psi = _interp(w, s, tb.psi)
    rel = pos - nearest
    cross = -np.sin(psi) * rel[:, 0] + np.cos(psi) * rel[:, 1]
    return s, psi, cross, nearest


@dataclass(frozen=True)
class _Tracked:
    """The tracker's output per vessel tracked (arrays over them)."""

    v: np.ndarray  # (k, 2) world m/s
    s: np.ndarray  # arc length reached
    cross: np.ndarray  # cross-track offset, left positive
    heading_err: np.ndarray
    u: np.ndarray  # speed commanded
    to_stop: np.ndarray  # distance left to where the vessel must stop
    s_ref_now: np.ndarray  # the schedule's arc length now


def _track_many(
    plans: list[_Plan],
    poses: np.ndarray,
    s_hint: np.ndarray,
    t_plan: float,
    limits: tuple[np.ndarray, np.ndarray, np.ndarray],
    hull: ConvexHull,
    cfg: EngagementConfig,
    run_on_s: float = 0.0,
    u_prev_mps: np.ndarray | None = None,
    step_s: float | None = None,
    table: tuple[TrackTable, np.ndarray] | None = None,
) -> _Tracked:
    """Velocity commands on their plans for vessels at ``poses`` (their predicted poses when
    the command arrives); ``limits`` = (top speed, minimum turn radius, K_u) per vessel,
    ``u_prev_mps`` the speed commanded last step (ArduPilot response: the command rises at
    most ``accel_mps2``; none: unlimited). The speed is the schedule's own plus
    ``speed_feedback_fraction`` of its error, never running on past the stop point (path
    end or hull along the heading, less the stop margin) even if the command is late by
    the run-on allowance. ``table``: the plans' :class:`TrackTable` and their rows in it
    (built here if not given)."""
    v_max, r_min, k_u = limits
    k = len(plans)
    T = cfg.control_period_s
    pos, theta = poses[:, :2], poses[:, 2]
    tb, rows = (TrackTable.build(tuple(plans)), np.arange(k)) if table is None else table
    s_to = s_hint + np.maximum(1.0, 3.0 * v_max * T)
    reach = np.maximum(cfg.pursuit_lookahead_m, cfg.pursuit_lookahead_s * v_max) + v_max * T
    w = _windows(tb, rows, s_hint, s_to, s_to + reach + 0.1)
    s, psi, cross, _ = _project_on_paths(w, pos)
    heading_err = np.asarray(wrap_angle_rad(theta - psi), float).reshape(k)
    lo, hi = tb.sched_start[rows], tb.sched_start[rows] + tb.sched_count[rows]
    ref = interp_rows(tb.sched_t, tb.sched_s, np.tile(lo, 2), np.tile(hi, 2),
                      np.repeat([t_plan, t_plan + T], k), np.tile(w.length_m, 2))
    ref = ref.reshape(2, k).T
    u = ref[:, 1] - ref[:, 0]
    u = u / T + cfg.speed_feedback_fraction * (ref[:, 0] - s) / T
    u = np.minimum(np.maximum(u, 0.0), v_max)
    to_stop = w.length_m - s - tb.stop_back_m[rows]
    ray, cos_in = _ray_hull_hits(pos, np.column_stack([np.cos(theta), np.sin(theta)]), hull)
    hit = np.isfinite(ray)
    to_stop = np.where(hit, np.minimum(to_stop, ray - cfg.stop_margin_m
                                       / np.maximum(0.5, cos_in)), to_stop)
    prev = np.full(k, math.inf) if u_prev_mps is None else u_prev_mps
    if cfg.vessel_response == "ardupilot":
        u = _ardupilot_speed(u, to_stop, v_max, prev, cfg, step_s)
    u = np.minimum(u, np.maximum(0.0, to_stop) / (T + run_on_s))
    moving = u > 1e-9
    u = np.where(moving, u, 0.0)
    s_term = tb.s_terminal[rows]
    if cfg.vessel_response == "ardupilot":
        v = _pursuit_velocities(w, pos, s, u, s_term, cfg)
    else:
        v = _heading_velocities(w, theta, s, psi, cross, u, s_term, to_stop,
                                (r_min, k_u), cfg)
    v[~moving] = 0.0
    return _Tracked(v, s, cross, heading_err, u, to_stop, ref[:, 0])


def _pursuit_velocities(w: _Windows, pos: np.ndarray, s: np.ndarray, u: np.ndarray,
                        s_term: np.ndarray, cfg: EngagementConfig) -> np.ndarray:
    """ArduPilot response: the autopilot steers to the direction it is sent with its own
    heading controller (lag ~1 s), so the command is pure pursuit of a point ahead on the
    path, further ahead at speed (past the end: on the final line), at speed ``u``."""
    ahead = np.maximum(cfg.pursuit_lookahead_m, cfg.pursuit_lookahead_s * u)
    length = w.length_m
    terminal = s >= s_term
    ahead = np.where(terminal, np.minimum(ahead, np.maximum(cfg.terminal_lookahead_m,
                                                            length - s)), ahead)
    q = s + ahead
    br = _bracket(w, q)
    p_ahead = np.column_stack([_at(w, br, w.tb.x), _at(w, br, w.tb.y)])
    past = q > length
    if past.any():  # past the end: keep on the final line
        br = _bracket(w, length)
        psi_end = _at(w, br, w.tb.psi)
        end = np.column_stack([_at(w, br, w.tb.x), _at(w, br, w.tb.y)])
        beyond = end + (q - length)[:, None] * np.column_stack([np.cos(psi_end),
                                                                np.sin(psi_end)])
        p_ahead = np.where(past[:, None], beyond, p_ahead)
    d = p_ahead - pos
    return u[:, None] * d / np.maximum(1e-9, np.hypot(d[:, 0], d[:, 1]))[:, None]


def _heading_velocities(w: _Windows, theta: np.ndarray, s: np.ndarray, psi: np.ndarray,
                        cross: np.ndarray, u: np.ndarray, s_term: np.ndarray,
                        to_stop: np.ndarray, turn: tuple[np.ndarray, np.ndarray],
                        cfg: EngagementConfig) -> np.ndarray:
    """Ideal response (eq. 2): the path's own turn over the period (curvature feed-forward)
    plus a share of the heading / line-of-sight error, realised through eq. (2)'s lag
    (:func:`heading_offset_for_turn`)."""
    r_min, k_u = turn
    T = cfg.control_period_s
    psi_ahead = _interp(w, s + u * T, w.tb.psi)
    terminal = s >= s_term
    fade = np.minimum(1.0, np.maximum(0.0, to_stop / cfg.terminal_heading_only_m))
    los = np.where(terminal, np.arctan2(cross, cfg.terminal_lookahead_m) * fade,
                   np.arctan2(cross, cfg.lookahead_m))
    err = np.asarray(wrap_angle_rad(psi - los - theta), float).reshape(len(s))
    want = (psi_ahead - psi) + cfg.heading_feedback_fraction * err
    off = np.array([heading_offset_for_turn(a, b, c, d, T) if b > 1e-9 else 0.0
                    for a, b, c, d in zip(want.tolist(), u.tolist(), r_min.tolist(),
                                          k_u.tolist(), strict=True)])
    ang = theta + off
    return u[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])


def table_for(state: EngagementState) -> TrackTable:
    """The state's :class:`TrackTable` if it was built for its plans, else a new one (once
    per set of plans: the tick keeps it in the state it returns)."""
    tb = state.track_table
    return tb if tb is not None and tb.fits(state.plans) else TrackTable.build(state.plans)


def with_track_table(state: EngagementState) -> EngagementState:
    """``state`` with the :class:`TrackTable` of its plans (built unless it has it). A
    planner that runs off the control tick calls it on the planned state it hands over, so
    the tick that takes a plan in does not build the table of the whole fleet (~10-30 ms at
    240 vessels); the table is a cache: every value the tick computes is the same.

    >>> from controllers.engagement.config import EngagementConfig
    >>> z = np.zeros(1)
    >>> st = with_track_table(EngagementState(EngagementConfig(), z, z, z, np.zeros((4, 2)),
    ...                                       np.zeros((1, 3)), plans=(None,)))
    >>> st.track_table.count.tolist(), with_track_table(st).track_table is st.track_table
    ([0], True)
    """
    tb = table_for(state)
    return state if tb is state.track_table else dataclasses.replace(state, track_table=tb)


def _track_vessels(
    state: EngagementState,
    idx: list[int],
    poses: np.ndarray,
    s_hint: list[float] | np.ndarray,
    t_plan: float,
    hull: ConvexHull,
    run_on_s: float,
    u_prev_mps: np.ndarray,
    step_s: float | None = None,
    tb: TrackTable | None = None,
) -> _Tracked:
    """:func:`_track_many` for the vessels ``idx`` of the state (each on its plan), on the
    table ``tb`` of the state's plans (:func:`table_for` if not given)."""
    plans = [state.plans[i] for i in idx]
    assert all(p is not None for p in plans), "every vessel tracked has a plan"
    limits = (state.max_speed_mps[idx], state.min_turn_radius_m[idx],
              state.heading_gain_K_u[idx])
    rows = np.asarray(idx, np.int64)
    return _track_many(plans, poses[idx], np.array(s_hint, float).reshape(len(idx)), t_plan,  # type: ignore[arg-type]
                       limits, hull, state.config, run_on_s, u_prev_mps[idx], step_s,
                       (table_for(state) if tb is None else tb, rows))
