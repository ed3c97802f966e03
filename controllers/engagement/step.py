"""The mission API of the engagement: :func:`start_engagement` and :func:`engagement_step`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.engagement.config import EngagementConfig
from controllers.engagement.docking_paths import _Path, plan_docking_path
from controllers.engagement.fleet_schedule import _schedule_fleet
from controllers.engagement.geometry import _p13, aim_heading_rad
from controllers.engagement.link import LinkHistory, update_latency_estimate
from controllers.engagement.paper_law import paper_engagement_velocity
from controllers.engagement.passes import (
    _bound_passes,
    _previous_speeds,
    _track_fleet,
    _with_events,
)
from controllers.engagement.prediction import predict_vessel_poses
from controllers.engagement.scheduling import _initial_ranking
from controllers.engagement.state import EngagementState
from controllers.engagement.tracking import _track
from controllers.hull import ConvexHull


def start_engagement(
    config: EngagementConfig,
    vessel_poses_world: np.ndarray,
    targets_world: np.ndarray,
    hull_world_vertices_m: np.ndarray,
    max_speed_mps: np.ndarray,
    min_turn_radius_m: np.ndarray,
    heading_gain_K_u: np.ndarray,
) -> EngagementState:
    """Plan the engagement (Section III.B): paths and a fleet schedule for "docking".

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
    planned = _replan(base, 0.0, poses, np.zeros(n, bool), list(range(n)), targets)
    return _with_events(planned, base)


def _replan(
    state: EngagementState,
    t_plan: float,
    poses: np.ndarray,
    latched: np.ndarray,
    which: list[int],
    targets: np.ndarray,
) -> EngagementState:
    """New paths for ``which`` (a new pass), then reschedule the whole free fleet."""
    cfg = state.config
    hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
    n = len(poses)
    paths: list[_Path | None] = [p.path if p is not None else None for p in state.plans]
    status = list(state.status)
    passes = list(state.passes)
    s_now = list(state.progress_s)
    tg = [p.target if p is not None else targets[i] for i, p in enumerate(state.plans)]
    notes = list(state.notes)
    for i in which:
        if latched[i]:
            continue
        radius = cfg.turn_radius_margin * float(state.min_turn_radius_m[i])
        aim = np.array([targets[i, 0], targets[i, 1], aim_heading_rad(targets[i], hull, cfg)])
        path = plan_docking_path(poses[i], aim, hull, radius, cfg)
        paths[i] = path
        tg[i] = targets[i].copy()
        s_now[i] = 0.0
        passes[i] += 1
        if path is None:
            status[i] = "stuck"
            notes.append(f"t={t_plan:.2f}: vessel {i}: no collision-free path")
        else:
            status[i] = "planned"
            notes.append(f"t={t_plan:.2f}: vessel {i}: pass {passes[i]} {path.description}")
    for i in range(n):
        if latched[i]:
            paths[i] = None
    keep = [i for i in state.ranking if i not in which]
    if state.plans and all(p is None for p in state.plans):
        ranking = _initial_ranking(paths, targets, state.max_speed_mps, cfg.separation_static_m)
        ranking += [i for i in range(n) if i not in ranking]
    else:
        ranking = keep + [i for i in which if i not in keep]
    memo: dict = {}  # one time, one set of poses, latches and targets: schedules are shared
    plans, ranking, more, bad = _schedule_fleet(
        state, paths, tg, s_now, t_plan, poses, latched, ranking, memo=memo
    )
    notes.extend(f"t={t_plan:.2f}: {m}" for m in more)
    if bad:
        # no ranking works with these paths: give a conflicting vessel a path that keeps
        # clear of where the others are now (they may have to wait there)
        for f in sorted(bad):
            others = np.array([poses[j, :2] for j in range(n) if j != f and not latched[j]])
            radius = cfg.turn_radius_margin * float(state.min_turn_radius_m[f])
            aim = np.array([tg[f][0], tg[f][1], aim_heading_rad(tg[f], hull, cfg)])
            alt = plan_docking_path(
                poses[f],
                aim,
                hull,
                radius,
                cfg,
                avoid_points=others,
                avoid_radius_m=cfg.separation_moving_m + 0.5,
            )
            if alt is None:
                continue
            paths2 = list(paths)
            paths2[f] = alt
            s2 = list(s_now)
            s2[f] = 0.0
            plans2, ranking2, more2, bad2 = _schedule_fleet(
                state, paths2, tg, s2, t_plan, poses, latched, ranking, try_permutations=False,
                memo=memo,
            )
            if not bad2:
                notes.append(f"t={t_plan:.2f}: vessel {f}: alternative path {alt.description}")
                plans, ranking, paths, s_now = plans2, ranking2, paths2, s2
                passes[f] += 1
                break
    return dataclasses.replace(
        state,
        plans=tuple(plans),
        ranking=tuple(ranking),
        progress_s=tuple(s_now),
        passes=tuple(passes),
        status=tuple(status),
        notes=tuple(notes[-50:]),
    )


def _halt(
    state: EngagementState,
    time_s: float,
    which: list[int],
    v_cmd: np.ndarray,
    ready: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, EngagementState]:
    """Stop every vessel this step and plan the new passes of ``which`` at the next one.

    Planning takes the ground station a while (tens of milliseconds; several tenths of a
    second of a simulator running ten times faster than real time), and meanwhile every
    vessel keeps its last command: one that was slowing for the hull would run on into it.
    Stopped first, the fleet waits safely (u = 0 at once, eq. 2) and the plan starts from
    where the vessels are."""
    assert state.link is not None
    cmd = np.zeros_like(v_cmd)
    state = dataclasses.replace(
        state,
        pending_pass=tuple(sorted(set(state.pending_pass) | set(which))),
        link=state.link.commanded(float(time_s), cmd, state.config),
    )
    return cmd, ready, state


def engagement_step(
    state: EngagementState,
    time_s: float,
    vessel_poses_world: np.ndarray,
    latched: np.ndarray,
    hull_world_vertices_m: np.ndarray,
    targets_world: np.ndarray,
    *,
    pose_times_s: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, EngagementState]:
    """One control period: velocity commands (n, 2) world m/s (zero for latched vessels),
    ``ready_to_latch`` (n,) per NOTES P13, and the new state.

    ``time_s`` is the mission clock when the poses were read (the commands returned are
    taken as sent then, "Link latency" above); ``pose_times_s`` (n,), optional, is when each
    pose was measured on the same clock, if the transport knows (otherwise a repeated pose
    is taken as a repeated sample).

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
    hull_v = np.asarray(hull_world_vertices_m, float)
    n = len(poses)
    v_cmd = np.zeros((n, 2))
    ready = np.zeros(n, bool)

    if cfg.method == "paper":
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

    if state.t_origin_s is None:
        state = dataclasses.replace(state, t_origin_s=float(time_s))

    # the link: remember what was seen, estimate the round trip, predict where each free
    # vessel will be when this step's command reaches it ("Link latency")
    link = state.link if state.link is not None else LinkHistory.empty(n, cfg)
    before = link
    link = link.observed(float(time_s), poses, ~latched, cfg, pose_times_s)
    if before.sent == 1 and link.cmd_t[-1] > before.cmd_t[-1]:
        # the first command left late (planning): the whole fleet started late, so the
        # schedule starts then too
        late = float(link.cmd_t[-1] - before.cmd_t[-1])
        state = dataclasses.replace(state, t_origin_s=float(state.t_origin_s) + late)
    t_plan = float(time_s) - float(state.t_origin_s)  # type: ignore[arg-type]
    if cfg.latency_s is None:
        link = update_latency_estimate(link, cfg, state.max_speed_mps)
    state = dataclasses.replace(state, link=link)
    free = ~latched
    if free.any():
        age = float(time_s) - link.obs_t[-1]  # > 0: a repeated (older) sample
        poses = poses.copy()
        poses[free] = predict_vessel_poses(
            poses[free],
            state.latency_estimate_s + age[free],
            float(time_s),
            link.cmd_t,
            link.cmd_v[:, free],
            state.max_speed_mps[free],
            state.min_turn_radius_m[free],
            state.heading_gain_K_u[free],
            cfg.prediction_step_s,
        )

    # object moved (hull) or targets changed: new passes for the affected vessels
    which: list[int] = []
    hull_moved = (
        hull_v.shape != state.hull_world_vertices_m.shape
        or float(np.max(np.abs(hull_v - state.hull_world_vertices_m))) > 0.05
    )
    if hull_moved:
        state = dataclasses.replace(state, hull_world_vertices_m=hull_v.copy())
        which = [i for i in range(n) if not latched[i]]
    for i, plan in enumerate(state.plans):
        if plan is None or latched[i] or i in which:
            continue
        moved = float(np.hypot(*(plan.target[:2] - targets[i, :2])))
        turned = abs(float(wrap_angle_rad(plan.target[2] - targets[i, 2])))
        if moved > 0.05 or turned > math.radians(3.0):
            which.append(i)
    old = state
    state = dataclasses.replace(state, events=(), astern_speed_mps=(0.0,) * n)
    pending = [i for i in state.pending_pass if not latched[i]]
    if pending:  # the fleet was halted last step: plan now
        which = sorted(set(which) | set(pending))
        state = dataclasses.replace(state, pending_pass=())
        state = _replan(state, t_plan, poses, latched, which, targets)
    elif which and cfg.halt_to_replan:
        return _halt(state, time_s, which, v_cmd, ready)
    elif which:
        state = _replan(state, t_plan, poses, latched, which, targets)
    if pending or which:
        state = _bound_passes(state)

    hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
    run_on = link.run_on_s(cfg)
    state, v_cmd, ready, new_pass = _track_fleet(state, t_plan, poses, latched, hull, link)
    if new_pass and cfg.halt_to_replan:
        return _halt(state, time_s, new_pass, np.zeros_like(v_cmd), ready)
    if new_pass:
        state = _replan(state, t_plan, poses, latched, new_pass, targets)
        state = _bound_passes(state)
        hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
        progress = list(state.progress_s)
        prev = _previous_speeds(state)
        for i in new_pass:
            plan = state.plans[i]
            if plan is None or state.status[i] == "failed":
                continue
            v, s_i, *_ = _track(plan, poses[i], 0.0, t_plan, float(state.max_speed_mps[i]),
                                float(state.min_turn_radius_m[i]),
                                float(state.heading_gain_K_u[i]), hull, cfg, run_on,
                                float(prev[i]))
            progress[i] = s_i
            v_cmd[i] = v
        state = dataclasses.replace(state, progress_s=tuple(progress))
    state = _with_events(state, old)
    assert state.link is not None
    state = dataclasses.replace(state, link=state.link.commanded(float(time_s), v_cmd, cfg))
    return v_cmd, ready, state
