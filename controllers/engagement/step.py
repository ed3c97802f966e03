"""The mission API of the engagement: :func:`start_engagement` and :func:`engagement_step`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.engagement.config import EngagementConfig
from controllers.engagement.fleet_tracking import _track_vessels, table_for
from controllers.engagement.geometry import _p13
from controllers.engagement.link import LinkHistory, update_latency_estimate
from controllers.engagement.paper_law import paper_engagement_velocity
from controllers.engagement.passes import _previous_speeds, _track_fleet, _with_events
from controllers.engagement.plan_job import (
    PlanJob,
    Planner,
    _held,
    _merged,
    _plan_or_hold,
)
from controllers.engagement.prediction import predict_vessel_poses
from controllers.engagement.replanning import _halt
from controllers.engagement.state import EngagementState
from controllers.hull import ConvexHull


def start_engagement(
    config: EngagementConfig,
    vessel_poses_world: np.ndarray,
    targets_world: np.ndarray,
    hull_world_vertices_m: np.ndarray,
    max_speed_mps: np.ndarray,
    min_turn_radius_m: np.ndarray,
    heading_gain_K_u: np.ndarray,
    *,
    planner: Planner | None = None,
) -> EngagementState:
    """Plan the engagement (Section III.B): paths and a fleet schedule for "docking".

    The plan is a :class:`PlanJob` handed to ``planner`` (:func:`plan_now`, synchronous, if
    None); a planner that is not ready yet leaves it with the state, and every
    :func:`engagement_step` holds the fleet until the plan comes.

    ``targets_world`` rows are ``[x_m, y_m, thrust_heading_rad]`` (the heading the vessel must
    have when latched, NOTES P2/P13). The schedule is anchored at the first
    :func:`engagement_step` call.

    >>> cfg = EngagementConfig()
    >>> hull = ConvexHull.rectangle(3.0, 2.0).vertices_m
    >>> st = start_engagement(cfg, np.array([[10.0, 0.0, np.pi]]), np.array([[1.5, 0, np.pi]]),
    ...                       hull, np.array([2.0]), np.array([1.414]), np.array([1.0]))
    >>> st.status, round(st.plans[0].path.length_m, 2)
    (('planned',), 8.5)
    """
    if config.method not in ("docking", "paper"):
        raise ValueError(f"unknown engagement method {config.method!r}")
    poses = np.asarray(vessel_poses_world, float).reshape(-1, 3)
    targets = np.asarray(targets_world, float).reshape(-1, 3)
    n = len(poses)
    if len(targets) != n:
        raise ValueError("one target per vessel")
    base = EngagementState(
        config=config,
        max_speed_mps=np.broadcast_to(np.asarray(max_speed_mps, float), (n,)).copy(),
        min_turn_radius_m=np.broadcast_to(np.asarray(min_turn_radius_m, float), (n,)).copy(),
        heading_gain_K_u=np.broadcast_to(np.asarray(heading_gain_K_u, float), (n,)).copy(),
        hull_world_vertices_m=np.asarray(hull_world_vertices_m, float).copy(),
        targets_world=targets.copy(),
        plans=(None,) * n,
        ranking=tuple(range(n)),
        progress_s=(0.0,) * n,
        passes=(0,) * n,
        status=("paper",) * n if config.method == "paper" else ("approach",) * n,
    )
    if config.method == "paper":
        return base
    job = PlanJob(base, 0.0, poses, np.zeros(n, bool), tuple(range(n)), targets, first=True)
    planned = _plan_or_hold(planner, job)
    return dataclasses.replace(base, plan_job=job) if planned is None else planned


def engagement_step(
    state: EngagementState,
    time_s: float,
    vessel_poses_world: np.ndarray,
    latched: np.ndarray,
    hull_world_vertices_m: np.ndarray,
    targets_world: np.ndarray,
    *,
    pose_times_s: np.ndarray | None = None,
    planner: Planner | None = None,
) -> tuple[np.ndarray, np.ndarray, EngagementState]:
    """One control period: velocity commands (n, 2) world m/s (zero for latched vessels),
    ``ready_to_latch`` (n,) per NOTES P13, and the new state.

    ``time_s`` is the mission clock when the poses were read (the commands returned are
    taken as sent then, "Link latency" above); ``pose_times_s`` (n,), optional, is when each
    pose was measured on the same clock, if the transport knows (otherwise a repeated pose
    is taken as a repeated sample). Re-plans go to ``planner`` as in :func:`start_engagement`
    (while one is not ready: zero rows, none ready, the plan clock stands still).

    >>> cfg = EngagementConfig()
    >>> hull = ConvexHull.rectangle(3.0, 2.0).vertices_m
    >>> poses, tg = np.array([[10.0, 0.0, np.pi]]), np.array([[1.5, 0.0, np.pi]])
    >>> st = start_engagement(cfg, poses, tg, hull, np.array([2.0]), np.array([1.414]),
    ...                       np.array([1.0]))
    >>> v, ready, st = engagement_step(st, 0.0, poses, np.array([False]), hull, tg)
    >>> v.round(6).tolist(), ready.tolist()
    ([[-2.0, 0.0]], [False])
    """
    cfg = state.config
    poses = np.asarray(vessel_poses_world, float).reshape(-1, 3)
    latched = np.asarray(latched, bool).reshape(-1)
    targets = np.asarray(targets_world, float).reshape(-1, 3)
    n = len(poses)
    if cfg.method == "paper":
        return _paper_step(state, poses, latched, targets)
    # the link: remember what was seen, estimate the round trip, predict where each free
    # vessel will be when this step's command reaches it ("Link latency")
    state, t_plan = _observe_link(state, float(time_s), poses, latched, pose_times_s)
    poses = _predicted_poses(state, float(time_s), poses, latched)
    before = state  # (the statuses before a plan that comes now)
    carried: tuple[tuple[int, str, str], ...] = ()
    if (job := state.plan_job) is not None:  # a plan is being made: take it if ready
        if (planned := _plan_or_hold(planner, job)) is None:
            return _held(state, job, time_s)  # else hold
        state = _merged(planned, state, job, time_s)
        t_plan, carried = job.t_plan, state.events
    # object moved (hull) or targets changed: new passes for the affected vessels
    state, which = _moved_targets(state, np.asarray(hull_world_vertices_m, float), latched,
                                  targets)
    old = state if before.plan_job is None else dataclasses.replace(state, status=before.status)
    state = dataclasses.replace(state, events=carried, astern_speed_mps=(0.0,) * n)
    pending = [i for i in state.pending_pass if not latched[i]]
    if pending:  # the fleet was halted last step: plan now
        which = sorted(set(which) | set(pending))
        state = dataclasses.replace(state, pending_pass=())
    elif which and cfg.halt_to_replan:
        return _halt(state, time_s, which, np.zeros((n, 2)), np.zeros(n, bool))
    if pending or which:
        if isinstance(got := _replan_or_hold(planner, state, old, time_s, t_plan, poses,
                                             latched, which, targets), tuple):
            return got  # held while it is planned
        state = got

    link = state.link
    assert link is not None
    hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
    state, v_cmd, ready, new_pass = _track_fleet(state, t_plan, poses, latched, hull, link)
    if new_pass and cfg.halt_to_replan:
        return _halt(state, time_s, new_pass, np.zeros_like(v_cmd), ready)
    if new_pass:
        if isinstance(got := _replan_or_hold(planner, state, old, time_s, t_plan, poses,
                                             latched, new_pass, targets), tuple):
            return got  # held while it is planned
        state = _track_new_passes(got, t_plan, poses, new_pass, v_cmd, link.run_on_s(cfg))
    state = _with_events(state, old)
    assert state.link is not None
    state = dataclasses.replace(state, link=state.link.commanded(float(time_s), v_cmd, cfg))
    return v_cmd, ready, state


def _replan_or_hold(
    planner: Planner | None, state: EngagementState, old: EngagementState, time_s: float,
    t_plan: float, poses: np.ndarray, latched: np.ndarray, which: list[int],
    targets: np.ndarray,
) -> EngagementState | tuple[np.ndarray, np.ndarray, EngagementState]:
    """A re-plan of ``which`` asked for by this step (a :class:`PlanJob` to ``planner``):
    the planned state once it is ready, else this step's result (a tuple) with the fleet
    held while it is planned (the events since ``old`` reported now)."""
    job = PlanJob(state, t_plan, poses, latched, tuple(which), targets)
    if (planned := _plan_or_hold(planner, job)) is None:
        return _held(_with_events(state, old), job, time_s)
    return planned


def _paper_step(
    state: EngagementState, poses: np.ndarray, latched: np.ndarray, targets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, EngagementState]:
    """Method "paper": eq. (6) for every free vessel, saturated at its top speed; ready per
    NOTES P13."""
    cfg = state.config
    n = len(poses)
    v_cmd = np.zeros((n, 2))
    ready = np.zeros(n, bool)
    for i in range(n):
        if latched[i]:
            continue
        ok, _ = _p13(poses[i], targets[i], cfg)
        ready[i] = ok
        v = paper_engagement_velocity(
            poses[i, :2],
            targets[i, :2],
            float(targets[i, 2]),
            cfg.gain_K_e,
            literal_gamma=cfg.literal_gamma,
        )
        sp = float(np.linalg.norm(v))
        if sp > state.max_speed_mps[i]:
            v = v * (state.max_speed_mps[i] / sp)
        v_cmd[i] = v
    return v_cmd, ready, state


def _observe_link(
    state: EngagementState,
    time_s: float,
    poses: np.ndarray,
    latched: np.ndarray,
    pose_times_s: np.ndarray | None,
) -> tuple[EngagementState, float]:
    """The state with this observation in its link history (and the latency estimate
    updated), and the plan time of this step. The schedule starts at the first step, later
    if the first command left late (planning): the whole fleet started late."""
    cfg = state.config
    if state.t_origin_s is None:
        state = dataclasses.replace(state, t_origin_s=time_s)
    link = state.link if state.link is not None else LinkHistory.empty(len(poses), cfg)
    before = link
    link = link.observed(time_s, poses, ~latched, cfg, pose_times_s)
    if before.sent == 1 and link.cmd_t[-1] > before.cmd_t[-1]:
        late = float(link.cmd_t[-1] - before.cmd_t[-1])
        state = dataclasses.replace(state, t_origin_s=float(state.t_origin_s) + late)  # type: ignore[arg-type]
    t_plan = time_s - float(state.t_origin_s)  # type: ignore[arg-type]
    if cfg.latency_s is None:
        link = update_latency_estimate(link, cfg, state.max_speed_mps)
    return dataclasses.replace(state, link=link), t_plan


def _predicted_poses(
    state: EngagementState, time_s: float, poses: np.ndarray, latched: np.ndarray
) -> np.ndarray:
    """The free vessels' poses when this step's command reaches them (the round trip, plus
    the age of a repeated sample, integrated under the commands sent)."""
    free = ~latched
    link = state.link
    if not free.any() or link is None:
        return poses
    age = time_s - link.obs_t[-1]  # > 0: a repeated (older) sample
    poses = poses.copy()
    poses[free] = predict_vessel_poses(
        poses[free],
        state.latency_estimate_s + age[free],
        time_s,
        link.cmd_t,
        link.cmd_v[:, free],
        state.max_speed_mps[free],
        state.min_turn_radius_m[free],
        state.heading_gain_K_u[free],
        state.config.prediction_step_s,
    )
    return poses


def _moved_targets(
    state: EngagementState, hull_v: np.ndarray, latched: np.ndarray, targets: np.ndarray
) -> tuple[EngagementState, list[int]]:
    """The free vessels that need a new pass because the object moved more than 5 cm (all
    of them; the state takes the new hull) or their target moved more than 5 cm or
    turned more than 3 deg."""
    n = len(latched)
    which: list[int] = []
    hull_moved = (
        hull_v.shape != state.hull_world_vertices_m.shape
        or float(np.max(np.abs(hull_v - state.hull_world_vertices_m))) > 0.05
    )
    if hull_moved:
        state = dataclasses.replace(state, hull_world_vertices_m=hull_v.copy())
        which = [i for i in range(n) if not latched[i]]
    tb = table_for(state)  # (kept in the state: the tracking step uses it next)
    state = dataclasses.replace(state, track_table=tb)
    idx = np.flatnonzero((tb.count > 0) & ~latched) if not hull_moved else np.zeros(0, int)
    if len(idx):
        planned = tb.target[idx]
        moved = np.hypot(planned[:, 0] - targets[idx, 0], planned[:, 1] - targets[idx, 1])
        turned = np.abs(np.asarray(wrap_angle_rad(planned[:, 2] - targets[idx, 2]), float))
        which += idx[(moved > 0.05) | (turned > math.radians(3.0))].tolist()
    return state, which


def _track_new_passes(
    state: EngagementState,
    t_plan: float,
    poses: np.ndarray,
    new_pass: list[int],
    v_cmd: np.ndarray,
    run_on_s: float,
) -> EngagementState:
    """Track the new passes the tracking step asked for (without a halt) at once, as
    planned: their commands are written into ``v_cmd``."""
    hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
    idx = [i for i in new_pass if state.plans[i] is not None and state.status[i] != "failed"]
    if not idx:
        return state
    tb = table_for(state)
    tracked = _track_vessels(state, idx, poses, [0.0] * len(idx), t_plan, hull, run_on_s,
                             _previous_speeds(state), tb=tb)
    progress = list(state.progress_s)
    for r, i in enumerate(idx):
        progress[i] = float(tracked.s[r])
        v_cmd[i] = tracked.v[r]
    return dataclasses.replace(state, progress_s=tuple(progress), track_table=tb)
