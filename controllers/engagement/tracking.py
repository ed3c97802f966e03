"""The tracker's laws of "docking" ("Tracker." in :mod:`controllers.engagement`): the heading
offset that realises a turn through eq. (2)'s lag, and the ArduPilot speed shaping (the
tracker itself, over the fleet: :mod:`controllers.engagement.fleet_tracking`).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.engagement.config import EngagementConfig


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


def _ardupilot_speed(u: np.ndarray, to_stop_m: np.ndarray, v_max: np.ndarray,
                     u_prev_mps: np.ndarray, cfg: EngagementConfig,
                     step_s: float | None = None) -> np.ndarray:
    """Speed command shaped for a boat whose speed lags and overshoots (ArduPilot's
    ATC_ACCEL_MAX ramp and speed PID): at most the approach speed; braking early, so that
    the boat is down to ``terminal_speed_mps`` ``terminal_slow_m`` before its stop point
    (the boat is asked for ``decel_mps2``, well inside what it can do, so the lag does not
    carry it on); and rising at most ``accel_mps2`` over ``step_s`` (the time since the last
    command; the control period if not given: a busy ground station steps less often).
    Element-wise over the vessels (arrays, or floats).

    >>> c = EngagementConfig(vessel_response="ardupilot", approach_speed_mps=1.0)
    >>> _ardupilot_speed(np.full(2, 2.0), np.full(2, 20.0), np.full(2, 2.0),
    ...                  np.array([0.5, 1.0]), c).tolist()
    [0.525, 1.0]
    >>> _ardupilot_speed(np.full(3, 2.0), np.array([2.0, 1.2, 0.3]), np.full(3, 2.0),
    ...                  np.ones(3), c).round(3).tolist()  # the last decimetres: slower
    [0.539, 0.3, 0.2]
    """
    v_app = np.minimum(v_max, cfg.approach_speed_mps if cfg.approach_speed_mps else v_max)
    brake = np.sqrt(cfg.terminal_speed_mps**2
                    + 2.0 * cfg.decel_mps2 * np.maximum(0.0, to_stop_m - cfg.terminal_slow_m))
    # the last decimetres: slower the closer (time constant 1 s), down to a creep
    final = np.maximum(cfg.creep_speed_mps, to_stop_m / cfg.final_time_constant_s)
    u = np.minimum(np.minimum(u, v_app), np.minimum(brake, final))
    step = cfg.control_period_s if step_s is None else max(cfg.control_period_s, step_s)
    return np.minimum(u, np.maximum(0.0, u_prev_mps) + cfg.accel_mps2 * step)
