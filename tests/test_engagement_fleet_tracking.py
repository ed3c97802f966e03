"""The fleet tracker (:mod:`controllers.engagement.fleet_tracking`, all vessels of a tick as
arrays) against the per-vessel tracker it replaced, kept here as the reference: random
fleets of paths, schedules and poses (Hypothesis), both vessel responses; every output
within 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.angles import wrap_angle_rad
from controllers.engagement import EngagementConfig, plan_docking_path
from controllers.engagement.docking_paths import _Path, _Plan
from controllers.engagement.fleet_tracking import _track_many
from controllers.engagement.geometry import _ray_hull_hit, _unit
from controllers.engagement.scheduling import schedule_along_path
from controllers.engagement.tracking import heading_offset_for_turn
from controllers.hull import ConvexHull


# --- the per-vessel tracker before issue 12 (the reference) --------------------------------
def _ref_track(
    plan: _Plan,
    pose: np.ndarray,
    s_hint: float,
    t_plan: float,
    v_max: float,
    r_min: float,
    k_u: float,
    hull: ConvexHull,
    cfg: EngagementConfig,
    run_on_s: float = 0.0,
    u_prev_mps: float = math.inf,
    step_s: float | None = None,
) -> tuple[np.ndarray, float, float, float, float, float]:
    """Velocity command on a plan for a vessel at ``pose`` (its predicted pose when the
    command arrives). Returns (v, s, cross_track, heading_error, speed, to_stop), ``to_stop``
    being the distance left to where the vessel must stop (path end or hull, less the
    stop margin). ``u_prev_mps`` is the speed commanded last step (ArduPilot response: the
    command rises at most ``accel_mps2``)."""
    path = plan.path
    T = cfg.control_period_s
    pos = pose[:2]
    theta = float(pose[2])
    s, psi, cross = _ref_project_on_path(path, pos, s_hint, s_hint + max(1.0, 3.0 * v_max * T))
    heading_err = float(wrap_angle_rad(theta - psi))
    # speed: the schedule's own speed plus a share of the schedule error (1 = deadbeat)
    s_ref_now = float(plan.s_ref(t_plan))
    v_ff = (float(plan.s_ref(t_plan + T)) - s_ref_now) / T
    u = v_ff + cfg.speed_feedback_fraction * (s_ref_now - s) / T
    u = min(max(u, 0.0), v_max)
    # never run on past the stop point, even if the command is late by the allowance
    to_stop = path.length_m - s - path.stop_back_m
    ray, cos_in = _ray_hull_hit(pos, _unit(theta), hull)
    if math.isfinite(ray):
        to_stop = min(to_stop, ray - cfg.stop_margin_m / max(0.5, cos_in))
    if cfg.vessel_response == "ardupilot":
        u = _ref_ardupilot_speed(u, to_stop, v_max, u_prev_mps, cfg, step_s)
    u = min(u, max(0.0, to_stop) / (T + run_on_s))
    if u <= 1e-9:
        return np.zeros(2), s, cross, heading_err, 0.0, to_stop
    if cfg.vessel_response == "ardupilot":
        v = _ref_pursuit_velocity(path, pos, s, u, cfg)
        return v, s, cross, heading_err, u, to_stop
    # heading: the path's own turn over the period (curvature feed-forward) plus a share of
    # the heading / line-of-sight error, realised through eq. (2)'s lag
    psi_ahead = path.heading_at(s + u * T)
    if s >= path.s_terminal:
        los = math.atan2(cross, cfg.terminal_lookahead_m)
        # at the very end the heading matters (the latch's cone), a cm or two aside does not
        los *= min(1.0, max(0.0, to_stop / cfg.terminal_heading_only_m))
    else:
        los = math.atan2(cross, cfg.lookahead_m)
    err = float(wrap_angle_rad(psi - los - theta))
    want = (psi_ahead - psi) + cfg.heading_feedback_fraction * err
    off = heading_offset_for_turn(want, u, r_min, k_u, T)
    ang = theta + off
    return u * _unit(ang), s, cross, heading_err, u, to_stop


def _ref_project_on_path(
    path: _Path, pos: np.ndarray, s_from: float, s_to: float
) -> tuple[float, float, float]:
    """Project ``pos`` on the path between about ``s_from - 0.5`` and ``s_to`` (near the last
    arc length): ``(s, heading there, cross-track offset, left of the path positive)``.

    """
    i0 = int(np.searchsorted(path.s, s_from - 0.5))
    i1 = int(np.searchsorted(path.s, s_to)) + 1
    i0 = min(max(0, i0), len(path.s) - 2)
    i1 = min(len(path.s), max(i1, i0 + 2))
    seg_a = path.xy[i0 : i1 - 1]
    seg_b = path.xy[i0 + 1 : i1]
    ab = seg_b - seg_a
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    u_par = np.clip(np.einsum("ij,ij->i", pos - seg_a, ab) / ab2, 0.0, 1.0)
    proj = seg_a + u_par[:, None] * ab
    j = int(np.argmin(np.einsum("ij,ij->i", proj - pos, proj - pos)))
    s = float(path.s[i0 + j] + u_par[j] * (path.s[i0 + j + 1] - path.s[i0 + j]))
    psi = path.heading_at(s)
    rel = pos - proj[j]
    return s, psi, float(-math.sin(psi) * rel[0] + math.cos(psi) * rel[1])


def _ref_pursuit_velocity(
    path: _Path, pos: np.ndarray, s: float, u: float, cfg: EngagementConfig
) -> np.ndarray:
    """ArduPilot response: the autopilot steers to the direction it is sent with its own
    heading controller (lag ~1 s), so the command is pure pursuit of a point ahead on the
    path, further ahead at speed (past the end: on the final line), at speed ``u``."""
    ahead = max(cfg.pursuit_lookahead_m, cfg.pursuit_lookahead_s * u)
    if s >= path.s_terminal:
        ahead = min(ahead, max(cfg.terminal_lookahead_m, path.length_m - s))
    p_ahead = path.at(s + ahead)
    if s + ahead > path.length_m:  # past the end: keep on the final line
        p_ahead = path.at(path.length_m) + (s + ahead - path.length_m) * _unit(
            path.heading_at(path.length_m))
    d = p_ahead - pos
    return u * d / max(1e-9, float(np.hypot(d[0], d[1])))


def _ref_ardupilot_speed(u: float, to_stop_m: float, v_max: float, u_prev_mps: float,
                     cfg: EngagementConfig, step_s: float | None = None) -> float:
    """Speed command shaped for a boat whose speed lags and overshoots (ArduPilot's
    ATC_ACCEL_MAX ramp and speed PID): at most the approach speed; braking early, so that
    the boat is down to ``terminal_speed_mps`` ``terminal_slow_m`` before its stop point
    (the boat is asked for ``decel_mps2``, well inside what it can do, so the lag does not
    carry it on); and rising at most ``accel_mps2`` over ``step_s`` (the time since the last
    command; the control period if not given: a busy ground station steps less often).

    """
    v_app = min(v_max, cfg.approach_speed_mps if cfg.approach_speed_mps else v_max)
    brake = math.sqrt(cfg.terminal_speed_mps**2
                      + 2.0 * cfg.decel_mps2 * max(0.0, to_stop_m - cfg.terminal_slow_m))
    # the last decimetres: slower the closer (time constant 1 s), down to a creep
    final = max(cfg.creep_speed_mps, to_stop_m / cfg.final_time_constant_s)
    u = min(u, v_app, brake, final)
    step = cfg.control_period_s if step_s is None else max(cfg.control_period_s, step_s)
    return min(u, max(0.0, u_prev_mps) + cfg.accel_mps2 * step)


# --- the comparison -------------------------------------------------------------------------
HULL = ConvexHull.rectangle(6.0, 4.0)


def _plan(rng: np.random.Generator, cfg: EngagementConfig) -> _Plan | None:
    """A docking plan from a random start to a random attachment point, with a schedule
    (free run from a random progress, or a slow constant-speed one)."""
    edge = int(rng.integers(4))
    v, e = HULL.vertices_m[edge], HULL.edge_vectors_m[edge]
    point = v + rng.uniform(0.2, 0.8) * e
    nrm = HULL.edge_inward_normals[edge]
    heading = math.atan2(nrm[1], nrm[0]) + rng.uniform(-0.5, 0.5)
    bearing, r = rng.uniform(-math.pi, math.pi), rng.uniform(6.0, 14.0)
    start = np.array([r * math.cos(bearing), r * math.sin(bearing), rng.uniform(-3, 3)])
    path = plan_docking_path(start, np.array([*point, heading]), HULL, 1.6, cfg)
    if path is None:
        return None
    s0 = float(rng.uniform(0.0, 0.5 * path.length_m))
    if rng.random() < 0.5:
        res = schedule_along_path(path, s0, 0.0, 2.0, [], cfg)
        assert res is not None
        t, s = res
    else:
        t = np.array([0.0, rng.uniform(5.0, 60.0)])
        s = np.array([s0, path.length_m])
    return _Plan(path, np.array([*point, heading]), t, s)


def _case(rng: np.random.Generator, plan: _Plan, t_plan: float) -> tuple[np.ndarray, float,
                                                                        _Plan]:
    """A pose near the plan's path (at a random arc length, off it and turned a little, or
    past its end), an arc-length hint near it, and the plan with its schedule moved in time
    so that at ``t_plan`` it is near that arc length (ahead, behind or on it)."""
    path = plan.path
    s = float(rng.uniform(0.0, path.length_m + 0.3))
    scale = float(rng.choice([0.0, 0.01, 0.1, 1.0]))
    xy = path.at(s) + rng.normal(0.0, 0.3 * scale, 2)
    th = path.heading_at(s) + rng.normal(0.0, 0.3 * scale)
    hint = max(0.0, s + float(rng.uniform(-0.4, 0.4)))
    s_sched = min(max(s + float(rng.normal(0.0, 0.1)), plan.sched_s[0]), path.length_m)
    t_there = float(np.interp(s_sched, plan.sched_s, plan.sched_t))
    moved = _Plan(path, plan.target, plan.sched_t + (t_plan - t_there), plan.sched_s)
    return np.array([xy[0], xy[1], th]), hint, moved


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 6),
       response=st.sampled_from(["ideal", "ardupilot"]),
       step_s=st.sampled_from([None, 0.05, 0.3]), run_on=st.sampled_from([0.0, 0.05, 0.4]))
def test_fleet_tracker_matches_the_per_vessel_tracker(seed, k, response, step_s, run_on):
    rng = np.random.default_rng(seed)
    cfg = EngagementConfig(vessel_response=response,
                           approach_speed_mps=1.0 if response == "ardupilot" else None)
    plans = [p for p in (_plan(rng, cfg) for _ in range(k)) if p is not None]
    if not plans:
        return
    t_plan = float(rng.uniform(0.0, 30.0))
    cases = [_case(rng, p, t_plan) for p in plans]
    poses = np.array([c[0] for c in cases])
    hints = np.array([c[1] for c in cases])
    plans = [c[2] for c in cases]
    n = len(plans)
    v_max = rng.uniform(0.5, 2.5, n)
    r_min = rng.uniform(0.8, 2.0, n)
    k_u = rng.uniform(0.5, 2.0, n)
    u_prev = rng.uniform(0.0, 2.5, n)
    got = _track_many(plans, poses, hints, t_plan, (v_max, r_min, k_u), HULL, cfg, run_on,
                      u_prev, step_s)
    for i, plan in enumerate(plans):
        v, s, cross, herr, u, to_stop = _ref_track(
            plan, poses[i], float(hints[i]), t_plan, float(v_max[i]), float(r_min[i]),
            float(k_u[i]), HULL, cfg, run_on, float(u_prev[i]), step_s)
        want = [*v, s, cross, herr, u, to_stop, float(plan.s_ref(t_plan))]
        have = [*got.v[i], got.s[i], got.cross[i], got.heading_err[i], got.u[i],
                got.to_stop[i], got.s_ref_now[i]]
        assert np.allclose(have, want, rtol=0.0, atol=1e-9), (i, have, want)
