"""Engagement settings (Section III.B, NOTES P9-P13): :class:`EngagementConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.attachment.boundary import DEFAULT_ACHIEVABLE_CONE_RAD


@dataclass(frozen=True)
class EngagementConfig:
    """Engagement settings. The first five are the mission-facing ones (NOTES P13).

    >>> EngagementConfig().method, round(math.degrees(EngagementConfig().heading_tolerance_rad))
    ('docking', 10)
    """

    method: str = "docking"  # or "paper"
    gain_K_e: float = 1.0  # eq. (6)
    capture_distance_m: float = 0.2  # NOTES P13
    heading_tolerance_rad: float = math.radians(10)  # NOTES P13
    contact_distance_m: float = 0.3  # vessel centres closer than this = contact
    achievable_cone_rad: float = DEFAULT_ACHIEVABLE_CONE_RAD  # NOTES P9: the latch's cone
    cone_margin_rad: float = math.radians(3.0)  # docking aims this far inside the cone
    # --- paper method
    literal_gamma: bool = False  # NOTES P11
    # --- docking: geometry
    turn_radius_margin: float = 1.1  # plan at this x the minimum turn radius
    hull_clearance_m: float = 0.5  # Dubins part of a path keeps this from the hull
    standoff_distances_m: tuple[float, ...] = (0.3, 1.0, 2.0, 3.5, 6.0)  # terminal run lengths
    via_offsets_m: tuple[float, ...] = (0.15, 0.8, 2.0)  # via poses: this beyond the clearance
    via_poses_max: int = 1  # 2: a path via two via poses where none via one is clear (off)
    path_spacing_m: float = 0.02  # path sampling for tracking
    # --- docking: tracking
    control_period_s: float = 0.05  # how often engagement_step is called
    lookahead_m: float = 1.0  # line-of-sight cross-track correction
    stop_margin_m: float = 0.04  # a vessel stops this far (signed distance) outside the hull
    latch_distance_m: float = 0.03  # report ready once this close to the stop point
    terminal_lookahead_m: float = 0.5  # line of sight on the straight terminal run
    terminal_heading_only_m: float = 0.15  # the cross-track correction fades out this far
    speed_feedback_fraction: float = 0.5  # of the schedule error corrected per period
    heading_feedback_fraction: float = 0.3  # of the heading error corrected per period
    # --- docking: link latency (commands and telemetry; see "Link latency" above)
    latency_s: float | None = None  # round trip (command + telemetry); None: estimate online
    latency_max_s: float = 1.0  # the online estimate lies in [0, latency_max_s]
    latency_resolution_s: float = 0.01  # grid of the online estimate
    latency_window_s: float = 0.2  # displacement window the estimate compares
    latency_memory_s: float = 10.0  # forgetting time of the estimator's evidence
    latency_loss_scale_m: float = 0.05  # residuals beyond this count less (robust loss)
    latency_uncertainty_s: float = 0.05  # extra run-on allowed for near the hull ...
    late_step_memory: int = 200  # ... plus the lateness of the latest steps (this many)
    late_step_ignore_s: float = 0.5  # steps later than this (planning) are not counted
    timing_error_gain: float = 2.0  # ... plus this x the latency estimate's recent error
    timing_error_memory_s: float = 5.0  # which fades over this time
    timing_error_min_speed_mps: float = 0.5  # (displacement error / speed, at least this)
    prediction_step_s: float = 0.01  # integration step of the eq. (1)-(2) predictor
    repeat_age_max_s: float = 0.3  # a repeated pose is taken as at most this much older
    halt_to_replan: bool = True  # stop the fleet for one step before planning new passes
    replan_cross_track_m: float = 0.5  # new pass if further off the path
    replan_heading_rad: float = math.radians(45)
    abort_cross_track_m: float = 0.1  # before the point of no return on the terminal run
    abort_heading_rad: float = math.radians(5)
    # --- docking: fleet schedule
    separation_moving_m: float = 0.7  # planned centre distance to a moving vessel
    separation_static_m: float = 0.4  # ... to a latched / arrived vessel
    schedule_dt_s: float = 0.1
    schedule_cells_per_step: int = 4  # arc-length cells a vessel may advance per step at v_max
    schedule_horizon_s: float = 300.0
    max_rankings_tried: int = 30
    # --- docking: the vessels' speed and heading response, passes
    vessel_response: str = "ideal"  # "ideal" (eqs. 1-2: speed at once) | "ardupilot" (lags)
    approach_speed_mps: float | None = None  # cruise speed on the path; None: the vessel's max
    terminal_speed_mps: float = 0.3  # ardupilot: speed of the last metres before the grab
    terminal_slow_m: float = 1.5  # ... over this distance before the stop point
    decel_mps2: float = 0.2  # ardupilot: the deceleration the planner asks for
    final_time_constant_s: float = 1.5  # ardupilot: within terminal speed x this of the stop
    creep_speed_mps: float = 0.1  # ... the speed falls with the distance, down to this
    accel_mps2: float = 0.5  # ardupilot: commanded speed rises at most this fast
    max_passes: int = 4  # failed passes (missed / no path) per vessel before engagement fails
    backoff_distance_m: float = 2.0  # a missed vessel backs off this far from the hull
    backoff_speed_mps: float = 0.4  # astern, holding its heading
    retry_interval_s: float = 1.0  # a vessel with no path tries planning again this often
    grab_timeout_s: float = 3.0  # ready this long without a latch: a missed pass
    late_abort_m: float = 1.0  # ardupilot: within this of its stop point, a boat far off its
    # final line (3 x heading tolerance, or the capture distance + half the distance left
    # aside) has missed
    brake_zone_m: float = 0.3  # ardupilot: a boat stopped this close to the hull is held ...
    brake_astern_mps: float = 0.05  # ... by a slow astern target (it would coast on)
    pursuit_lookahead_m: float = 1.0  # ardupilot: pure pursuit of a point this far ahead ...
    pursuit_lookahead_s: float = 1.5  # ... or this many seconds ahead at the commanded speed
