"""The path tracker of "docking" ("Tracker." in :mod:`controllers.engagement`): speed from the
schedule, heading through eq. (2)'s lag, the ArduPilot speed shaping.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.engagement.config import EngagementConfig
from controllers.engagement.docking_paths import _Path, _Plan
from controllers.engagement.geometry import _ray_hull_hit, _unit
from controllers.hull import ConvexHull


def heading_offset_for_turn(
    heading_change_rad: float,
    speed_mps: float,
    min_turn_radius_m: float,
    heading_gain_K_u: float,
    period_s: float,
    max_offset_rad: float = 3.0,
) -> float:
    """Direction offset ``atan2(v_d) - theta`` that turns the heading by the requested amount
    over one control period under eq. (2) (command held, heading error decaying).

    Unsaturated, eq. (2) gives ``theta_dot = K_u * err``, so a held command turns the heading
    by ``err0 (1 - exp(-K_u T))``; while ``K_u err > u / R_min`` the rudder saturates and the
    rate is ``u / R_min``. This inverts that response (the lag compensation of "docking").

    >>> off = heading_offset_for_turn(0.05, 2.0, 1.414, 1.0, 0.05)
    >>> round(off / 0.05, 3)  # unsaturated: 1 / (1 - e^-0.05)
    20.504
    >>> round(heading_offset_for_turn(1.0, 2.0, 1.414, 1.0, 0.05), 4)  # beyond reach: saturate
    1.5351
    """
    if speed_mps <= 0.0 or heading_change_rad == 0.0:
        return 0.0
    sgn = 1.0 if heading_change_rad > 0 else -1.0
    want = abs(heading_change_rad)
    w_max = speed_mps / min_turn_radius_m
    e_s = w_max / heading_gain_K_u
    a = 1.0 - math.exp(-heading_gain_K_u * period_s)
    if want <= e_s * a:
        return sgn * min(want / a, max_offset_rad)
    if want >= w_max * period_s or e_s >= max_offset_rad:
        return sgn * min(e_s + w_max * period_s + 0.05, max_offset_rad)

    def turned(e0: float) -> float:
        t_sat = (e0 - e_s) / w_max
        return (e0 - e_s) + e_s * (1.0 - math.exp(-heading_gain_K_u * (period_s - t_sat)))

    lo, hi = e_s, e_s + w_max * period_s
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if turned(mid) < want:
            lo = mid
        else:
            hi = mid
    return sgn * min(0.5 * (lo + hi), max_offset_rad)


def _track(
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
    s, psi, cross = _project_on_path(path, pos, s_hint, s_hint + max(1.0, 3.0 * v_max * T))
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
        u = _ardupilot_speed(u, to_stop, v_max, u_prev_mps, cfg, step_s)
    u = min(u, max(0.0, to_stop) / (T + run_on_s))
    if u <= 1e-9:
        return np.zeros(2), s, cross, heading_err, 0.0, to_stop
    if cfg.vessel_response == "ardupilot":
        v = _pursuit_velocity(path, pos, s, u, cfg)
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


def _project_on_path(
    path: _Path, pos: np.ndarray, s_from: float, s_to: float
) -> tuple[float, float, float]:
    """Project ``pos`` on the path between about ``s_from - 0.5`` and ``s_to`` (near the last
    arc length): ``(s, heading there, cross-track offset, left of the path positive)``.

    >>> p = _Path(np.array([0.0, 10.0]), np.array([[0.0, 0.0], [10.0, 0.0]]), np.zeros(2),
    ...           np.zeros(2), 0.0, "S")
    >>> [round(v, 6) for v in _project_on_path(p, np.array([4.0, 0.5]), 3.0, 6.0)]
    [4.0, 0.0, 0.5]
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


def _pursuit_velocity(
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


def _ardupilot_speed(u: float, to_stop_m: float, v_max: float, u_prev_mps: float,
                     cfg: EngagementConfig, step_s: float | None = None) -> float:
    """Speed command shaped for a boat whose speed lags and overshoots (ArduPilot's
    ATC_ACCEL_MAX ramp and speed PID): at most the approach speed; braking early, so that
    the boat is down to ``terminal_speed_mps`` ``terminal_slow_m`` before its stop point
    (the boat is asked for ``decel_mps2``, well inside what it can do, so the lag does not
    carry it on); and rising at most ``accel_mps2`` over ``step_s`` (the time since the last
    command; the control period if not given: a busy ground station steps less often).

    >>> c = EngagementConfig(vessel_response="ardupilot", approach_speed_mps=1.0)
    >>> _ardupilot_speed(2.0, 20.0, 2.0, 0.5, c), _ardupilot_speed(2.0, 20.0, 2.0, 1.0, c)
    (0.525, 1.0)
    >>> round(_ardupilot_speed(2.0, 2.0, 2.0, 1.0, c), 3), _ardupilot_speed(2.0, 1.2, 2.0, 1.0, c)
    (0.539, 0.3)
    >>> round(_ardupilot_speed(2.0, 0.3, 2.0, 1.0, c), 3)  # the last decimetres: slower
    0.2
    """
    v_app = min(v_max, cfg.approach_speed_mps if cfg.approach_speed_mps else v_max)
    brake = math.sqrt(cfg.terminal_speed_mps**2
                      + 2.0 * cfg.decel_mps2 * max(0.0, to_stop_m - cfg.terminal_slow_m))
    # the last decimetres: slower the closer (time constant 1 s), down to a creep
    final = max(cfg.creep_speed_mps, to_stop_m / cfg.final_time_constant_s)
    u = min(u, v_app, brake, final)
    step = cfg.control_period_s if step_s is None else max(cfg.control_period_s, step_s)
    return min(u, max(0.0, u_prev_mps) + cfg.accel_mps2 * step)
