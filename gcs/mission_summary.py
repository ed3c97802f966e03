"""The mission's summary (the contract of issue 2), typed.

``summary.json``, the MCAP's ``/mission/summary`` and ``gcs run --resume`` read the dict
that :meth:`MissionSummary.to_dict` builds: its keys, their order and their values are the
contract (``pose_generation``, ``engagement``, ``manipulation``, ``success``, ``phase``,
``failure``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from asv_interface.config import MissionConfig
from controllers.attachment import AttachmentResult, min_pairwise_distance_m
from controllers.capability import ellipsoid_volume, normalised_jacobian, thrust_jacobian
from controllers.manipulation import pose_error_world
from gcs.history import MissionLog
from gcs.vessel import ObjectState


@dataclass(frozen=True)
class PlannedPoses:
    """What pose generation produced (present once the plan phase has run)."""

    measure: str
    V_initial: float
    V_final: float
    V_normalised_final: float
    iterations: int
    V_monotone: bool
    min_separation_m: float
    poses: list[list[float]]


@dataclass(frozen=True)
class PoseGenerationSummary:
    method: str
    planned: PlannedPoses | None = None

    @classmethod
    def build(cls, cfg: MissionConfig, attachment: AttachmentResult | None,
              initial_phantom_poses: np.ndarray | None) -> PoseGenerationSummary:
        if attachment is None:
            return cls(cfg.attachment.method)
        assert initial_phantom_poses is not None, "planned poses come with their phantoms"
        m, inertia = cfg.object.mass_kg, cfg.object.inertia_kg_m2
        J = thrust_jacobian(attachment.poses_body, m, inertia)
        return cls(cfg.attachment.method, PlannedPoses(
            measure=cfg.attachment.measure,
            V_initial=float(ellipsoid_volume(thrust_jacobian(initial_phantom_poses, m,
                                                             inertia))),
            V_final=ellipsoid_volume(J),
            V_normalised_final=ellipsoid_volume(normalised_jacobian(J, m, inertia)),
            iterations=int(attachment.iterations),
            V_monotone=bool(attachment.monotone),
            min_separation_m=float(min_pairwise_distance_m(attachment.poses_body[:, :2])),
            poses=np.round(attachment.poses_body, 6).tolist(),
        ))

    @property
    def monotone(self) -> bool:
        return bool(self.planned.V_monotone) if self.planned is not None else False

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"method": self.method}
        p = self.planned
        if p is not None:
            d.update({"measure": p.measure, "V_initial": p.V_initial, "V_final": p.V_final,
                      "V_normalised_final": p.V_normalised_final, "iterations": p.iterations,
                      "V_monotone": p.V_monotone, "min_separation_m": p.min_separation_m,
                      "poses": p.poses})
        return d


@dataclass(frozen=True)
class EngagementSummary:
    method: str
    latched: list[bool]
    latch_time_s: list[float | None]
    max_hull_intrusion_m: float
    min_vessel_distance_m: float | None
    vessel_contacts: int

    @classmethod
    def build(cls, method: str, latched_body: list[np.ndarray | None],
              latch_time_s: list[float | None], max_hull_intrusion_m: float,
              min_vessel_distance_m: float, contact_events: int) -> EngagementSummary:
        return cls(
            method=method,
            latched=[b is not None for b in latched_body],
            latch_time_s=[None if x is None else round(float(x), 3) for x in latch_time_s],
            max_hull_intrusion_m=float(max_hull_intrusion_m),
            min_vessel_distance_m=(float(min_vessel_distance_m)
                                   if math.isfinite(min_vessel_distance_m) else None),
            vessel_contacts=int(contact_events),
        )

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, "latched": list(self.latched),
                "latch_time_s": list(self.latch_time_s),
                "max_hull_intrusion_m": self.max_hull_intrusion_m,
                "min_vessel_distance_m": self.min_vessel_distance_m,
                "vessel_contacts": self.vessel_contacts}


@dataclass(frozen=True)
class ManipulationSummary:
    allocator: str
    settle_time_s: float | None
    final_error: list[float] | None
    overshoot_m: float
    max_thrust_ratio: float
    saturated_fraction: float
    # the error above is at rest: "done" needs speed and turn rate within tolerance
    final_speed_mps: float | None
    dropped: dict[str, str]
    safe_stop: dict[str, Any] | None

    @classmethod
    def build(cls, cfg: MissionConfig, log: MissionLog, final_waypoint: np.ndarray,
              settle_time_s: float | None, *, manipulated: bool, max_thrust_ratio: float,
              last_object: ObjectState | None, dropped: dict[int, str],
              safe_stop: dict[str, Any] | None) -> ManipulationSummary:
        final_error = None
        if log.last_object_pose is not None:
            final_error = pose_error_world(final_waypoint, log.last_object_pose)
        manip_ticks = log.manip.count
        return cls(
            allocator=cfg.manipulation.allocator,
            settle_time_s=None if settle_time_s is None else round(settle_time_s, 3),
            final_error=None if final_error is None else [float(x) for x in final_error],
            overshoot_m=overshoot_m(log, manipulated),
            max_thrust_ratio=float(max_thrust_ratio),
            saturated_fraction=(log.saturated_ticks / manip_ticks) if manip_ticks else 0.0,
            final_speed_mps=(None if last_object is None else float(
                np.hypot(*np.asarray(last_object.velocity_world, float)[:2]))),
            dropped={cfg.vessels[i].name: why for i, why in dropped.items()},
            safe_stop=safe_stop,
        )

    def to_dict(self) -> dict[str, Any]:
        return {"allocator": self.allocator, "settle_time_s": self.settle_time_s,
                "final_error": self.final_error, "overshoot_m": self.overshoot_m,
                "max_thrust_ratio": self.max_thrust_ratio,
                "saturated_fraction": self.saturated_fraction,
                "final_speed_mps": self.final_speed_mps, "dropped": self.dropped,
                "safe_stop": self.safe_stop}


@dataclass(frozen=True)
class MissionSummary:
    pose_generation: PoseGenerationSummary
    engagement: EngagementSummary
    manipulation: ManipulationSummary
    phase: str
    failure: str | None  # the mission's own reason to stop, else the checks that failed
    failed_checks: tuple[str, ...]

    @property
    def success(self) -> bool:
        return not self.failed_checks

    def to_dict(self) -> dict[str, Any]:
        return {
            "pose_generation": self.pose_generation.to_dict(),
            "engagement": self.engagement.to_dict(),
            "manipulation": self.manipulation.to_dict(),
            "success": self.success,
            "phase": self.phase,
            "failure": self.failure or ("; ".join(self.failed_checks)
                                        if self.failed_checks else None),
        }


def overshoot_m(log: MissionLog, manipulated: bool) -> float:
    """Largest excursion past the target along the manipulation's start->target line
    (the log's running value; 0 before manipulation).

    >>> log = MissionLog()
    >>> overshoot_m(log, True)
    0.0
    """
    if not manipulated or not log.manip.count:
        return 0.0
    return max(0.0, log.overshoot_m) if log.overshoot_m is not None else 0.0


def failed_checks(cfg: MissionConfig, phase: str, pg: PoseGenerationSummary,
                  eng: EngagementSummary, manip: ManipulationSummary) -> tuple[str, ...]:
    """What makes a run a failure, each worded as it is reported."""
    m = cfg.mission
    final_error = manip.final_error
    max_thrust_ratio = manip.max_thrust_ratio
    pos_err = (float(np.hypot(final_error[0], final_error[1]))
               if final_error is not None else math.inf)
    ang_err = abs(float(final_error[2])) if final_error is not None else math.inf
    checks = {
        f"mission ended in phase {phase}": phase == "done",
        "not every vessel latched": all(eng.latched),
        f"final position error {pos_err:.3f} m > {m.settle_position_m} m":
            pos_err <= m.settle_position_m,
        f"final angle error {ang_err:.3f} rad > {m.settle_angle_rad:.3f} rad":
            ang_err <= m.settle_angle_rad,
        f"max thrust ratio {max_thrust_ratio:.6f} > 1": max_thrust_ratio <= 1.0,
        f"hull intrusion {eng.max_hull_intrusion_m:.3f} m": eng.max_hull_intrusion_m <= 0.0,
        f"{eng.vessel_contacts} vessel-vessel contact(s)": eng.vessel_contacts == 0,
        "capability V decreased during pose generation": pg.monotone,
    }
    return tuple(what for what, ok in checks.items() if not ok)
