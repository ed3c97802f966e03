"""Planning as a job the mission hands to a planner ("Planning off the control tick" in
:mod:`controllers.engagement`): what a (re-)plan reads, and the plan it makes (pure).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controllers.engagement.passes import _bound_passes, _with_events
from controllers.engagement.replanning import _replan
from controllers.engagement.state import EngagementState


@dataclass(frozen=True, eq=False)
class PlanJob:
    """One (re-)plan: new passes for ``which`` and the fleet schedule, from the state, plan
    time, predicted poses, latches and targets of the step that asked for it. ``first``:
    the plan of :func:`start_engagement` (its events are relative to the unplanned state;
    passes are not bounded yet)."""

    state: EngagementState
    t_plan: float
    poses: np.ndarray
    latched: np.ndarray
    which: tuple[int, ...]
    targets: np.ndarray
    first: bool = False

    def run(self) -> EngagementState:
        """The planned state (pure: the same job always gives the same plan)."""
        planned = _replan(self.state, self.t_plan, self.poses, self.latched, list(self.which),
                          self.targets)
        if self.first:
            return _with_events(planned, self.state)
        return _bound_passes(planned)


# the planned state of a job once it is ready (the job handed to it, or computing), else None
Planner = Callable[[PlanJob], "EngagementState | None"]


def plan_now(job: PlanJob) -> EngagementState:
    """The synchronous planner: every plan is ready when asked for (the deterministic
    in-process mission; tests and benchmarks)."""
    return job.run()


def _plan_or_hold(
    planner: Planner | None, job: PlanJob
) -> EngagementState | None:
    """The job's planned state from ``planner`` (:func:`plan_now` if None), or None while
    it is not ready."""
    return (planner or plan_now)(job)


def _held(state: EngagementState, job: PlanJob, time_s: float) -> tuple[
        np.ndarray, np.ndarray, EngagementState]:
    """A step while ``job`` is being planned: every vessel holds (a zero row: the mission
    sends a heading hold, never a zero velocity vector), no latch, and the plan clock stands
    still at the job's plan time (the fleet waits: every schedule starts when the plan
    comes)."""
    n = len(job.poses)
    assert state.link is not None
    cmd = np.zeros((n, 2))
    state = dataclasses.replace(
        state, plan_job=job, t_origin_s=float(time_s) - job.t_plan,
        astern_speed_mps=(0.0,) * n,
        link=state.link.commanded(float(time_s), cmd, state.config))
    return cmd, np.zeros(n, bool), state


def _merged(planned: EngagementState, now: EngagementState, job: PlanJob,
            time_s: float) -> EngagementState:
    """The plan of ``job`` (made from its state) taken into the state of this step: this
    step's link history, the plan clock at the job's plan time, and only the events the
    planning added (those of the job's own state were reported when it was asked for)."""
    return dataclasses.replace(
        planned, link=now.link, t_origin_s=float(time_s) - job.t_plan, plan_job=None,
        events=planned.events[len(job.state.events):])
