"""The one adapter from a :class:`~asv_interface.config.MissionConfig` to the controllers' settings.

Every value a mission file sets reaches the controller that uses it through here, and every
default is written once: in the controllers' own dataclasses (``controllers/``), which the
config parser reads its defaults from. ``docs/configuration.md`` lists the fields;
``tests/test_controller_settings.py`` changes each one and checks that it has an effect.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from asv_interface.config import MissionConfig
from controllers.engagement import EngagementConfig

#: Presets of the docking planner per vessel response. ArduPilot boats lag and overshoot
#: (speed t63 0.5-1.7 s, speed steps overshoot 7-42 %, heading steps take 1-2 s): plan wider
#: turns and keep moving vessels further apart than ideal eq. (1)-(2) vessels need.
RESPONSE_PRESETS: dict[str, dict[str, Any]] = {
    "ideal": {},
    "ardupilot": {
        "turn_radius_margin": 1.6,
        "separation_moving_m": 1.2,
        "standoff_distances_m": (2.0, 3.5, 6.0),
        "halt_to_replan": False,
        "latency_max_s": 0.6,
        "prediction_step_s": 0.05,
        "approach_speed_mps": 1.0,
        "stop_margin_m": 0.06,
        "cone_margin_rad": 0.1,
        "replan_cross_track_m": 1.5,
        "replan_heading_rad": 1.0,
        "abort_cross_track_m": 0.25,
        "abort_heading_rad": 0.2,
    },
}


CONTACT_MARGIN_STATIC_M = 0.1  # planned distance to a latched boat: contact distance + this
CONTACT_MARGIN_MOVING_M = 0.9  # ... to a moving one (ArduPilot preset: 0.3 + 0.9 = 1.2 m)


def vessel_response(cfg: MissionConfig) -> str:
    """How the vessels respond to setpoints: ``[engagement] vessel_response``, else the
    simulator's vessel model (``[sim] vessel_model``), else ArduPilot."""
    if cfg.engagement.vessel_response:
        return cfg.engagement.vessel_response
    return "ideal" if cfg.sim.vessel_model == "ideal" else "ardupilot"


def engagement_config(cfg: MissionConfig) -> EngagementConfig:
    """The engagement controller's settings for this mission.

    >>> from asv_interface.config import load_config
    >>> e = engagement_config(load_config("configs/paper.toml"))
    >>> e.method, e.control_period_s, round(e.capture_distance_m, 2)
    ('docking', 0.05, 0.2)
    """
    e = cfg.engagement
    response = vessel_response(cfg)
    base = dataclasses.replace(EngagementConfig(), **RESPONSE_PRESETS[response])
    standoffs = base.standoff_distances_m
    if e.standoff_m is not None:
        s0 = e.standoff_m
        standoffs = tuple(sorted({s0, *[x for x in standoffs if x > s0]}))
    changes: dict[str, Any] = {
        "method": e.method,
        "gain_K_e": e.gain_K_e,
        "capture_distance_m": e.capture_distance_m,
        "heading_tolerance_rad": e.heading_tolerance_rad,
        "contact_distance_m": e.contact_distance_m,
        "achievable_cone_rad": cfg.attachment.achievable_cone_rad,
        "control_period_s": cfg.mission.control_period_s,
        "vessel_response": response,
        "terminal_speed_mps": e.terminal_speed_mps,
        "decel_mps2": e.decel_mps2,
        "standoff_distances_m": standoffs,
        "hull_clearance_m": e.hull_clearance_m,
        "max_passes": e.max_passes,
        "backoff_distance_m": e.backoff_distance_m,
        "via_poses_max": e.via_poses_max,
    }
    if e.approach_speed_mps is not None:
        changes["approach_speed_mps"] = e.approach_speed_mps
    if e.turn_radius_margin is not None:
        changes["turn_radius_margin"] = e.turn_radius_margin
    # planned spacing never below what counts as a contact (boats ~1 m wide need more
    # room than the paper's points): the presets are for contact_distance_m = 0.3
    changes["separation_static_m"] = max(e.separation_static_m,
                                         e.contact_distance_m + CONTACT_MARGIN_STATIC_M)
    changes["separation_moving_m"] = max(base.separation_moving_m,
                                         e.contact_distance_m + CONTACT_MARGIN_MOVING_M)
    if e.separation_moving_m is not None:
        changes["separation_moving_m"] = e.separation_moving_m
    if e.latency_s is not None:
        changes["latency_s"] = e.latency_s
    return dataclasses.replace(base, **changes)
