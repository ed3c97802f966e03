"""The engagement state the mission carries between steps (opaque to it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from controllers.engagement.config import EngagementConfig
from controllers.engagement.docking_paths import _Plan
from controllers.engagement.link import LinkHistory

if TYPE_CHECKING:
    from controllers.engagement.plan_job import PlanJob
    from controllers.engagement.track_table import TrackTable


@dataclass(frozen=True, eq=False)
class EngagementState:
    """Opaque to the mission: paths, schedules, ranking, passes."""

    config: EngagementConfig
    max_speed_mps: np.ndarray
    min_turn_radius_m: np.ndarray
    heading_gain_K_u: np.ndarray
    hull_world_vertices_m: np.ndarray
    targets_world: np.ndarray
    plans: tuple[_Plan | None, ...] = ()
    ranking: tuple[int, ...] = ()
    progress_s: tuple[float, ...] = ()
    passes: tuple[int, ...] = ()
    status: tuple[str, ...] = ()  # "approach", "latched", "stuck", "paper"
    t_origin_s: float | None = None  # plan time 0 = time_s of the first step
    notes: tuple[str, ...] = field(default_factory=tuple)  # replans, fallbacks (diagnostics)
    link: LinkHistory | None = None  # commands sent, poses seen, the latency estimate
    pending_pass: tuple[int, ...] = ()  # new passes planned next step (the fleet halted)
    events: tuple[tuple[int, str, str], ...] = ()  # (vessel, new status, why) of this step
    astern_speed_mps: tuple[float, ...] = ()  # > 0: back off astern at this speed, own heading
    failure_notes: tuple[tuple[int, str], ...] = ()  # (vessel, why) for status "failed"
    next_try_s: tuple[float, ...] = ()  # plan time of the next planning try ("stuck" vessels)
    misses: tuple[int, ...] = ()  # failed passes (missed, or no path) per vessel
    ready_since_s: tuple[float, ...] = ()  # plan time each vessel became ready (nan: not)
    # (vessel, what its last path search was given) for vessels whose last search found no
    # path: the same search again finds none (retries of a vessel that has not moved)
    failed_searches: tuple[tuple[int, np.ndarray], ...] = ()
    plan_job: PlanJob | None = None  # the plan being made (the fleet holds until it comes)
    # the tracker's arrays of ``plans`` (a cache, built once per set of plans; not pickled)
    track_table: TrackTable | None = None

    @property
    def failures(self) -> dict[int, str]:
        return dict(self.failure_notes)

    @property
    def latency_estimate_s(self) -> float:
        """The round-trip latency the predictor uses (configured, or estimated online)."""
        if self.config.latency_s is not None:
            return float(self.config.latency_s)
        return 0.0 if self.link is None else self.link.latency_s
