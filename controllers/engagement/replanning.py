"""New passes: new paths for some vessels, then the whole free fleet rescheduled ("New pass."
in :mod:`controllers.engagement`), and the fleet halt that precedes planning.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers.engagement.docking_paths import _Path, plan_docking_path
from controllers.engagement.fleet_schedule import _schedule_fleet
from controllers.engagement.geometry import aim_heading_rad
from controllers.engagement.scheduling import _initial_ranking
from controllers.engagement.state import EngagementState
from controllers.hull import ConvexHull


def _plan_pass(
    state: EngagementState,
    i: int,
    pose: np.ndarray,
    target: np.ndarray,
    hull: ConvexHull,
    avoid_points: np.ndarray | None = None,
    avoid_radius_m: float = 0.0,
) -> _Path | None:
    """A docking path for vessel ``i`` from ``pose`` to ``target``, aimed inside the cone
    (:func:`aim_heading_rad`), at ``turn_radius_margin`` x its minimum turn radius."""
    cfg = state.config
    radius = cfg.turn_radius_margin * float(state.min_turn_radius_m[i])
    aim = np.array([target[0], target[1], aim_heading_rad(target, hull, cfg)])
    return plan_docking_path(pose, aim, hull, radius, cfg, avoid_points=avoid_points,
                             avoid_radius_m=avoid_radius_m)


def _replan_ranking(
    state: EngagementState, paths: list[_Path | None], targets: np.ndarray, which: list[int]
) -> list[int]:
    """The ranking to schedule in: the initial docking order on the first plan, else the
    current ranking with the vessels on a new pass moved last."""
    n = len(paths)
    if state.plans and all(p is None for p in state.plans):
        ranking = _initial_ranking(paths, targets, state.max_speed_mps,
                                   state.config.separation_static_m)
        return ranking + [i for i in range(n) if i not in ranking]
    keep = [i for i in state.ranking if i not in which]
    return keep + [i for i in which if i not in keep]


def _replan(
    state: EngagementState,
    t_plan: float,
    poses: np.ndarray,
    latched: np.ndarray,
    which: list[int],
    targets: np.ndarray,
) -> EngagementState:
    """New paths for ``which`` (a new pass), then reschedule the whole free fleet."""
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
        path = paths[i] = _plan_pass(state, i, poses[i], targets[i], hull)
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
    ranking = _replan_ranking(state, paths, targets, which)
    memo: dict = {}  # one time, one set of poses, latches and targets: schedules are shared
    plans, ranking, more, bad = _schedule_fleet(
        state, paths, tg, s_now, t_plan, poses, latched, ranking, memo=memo
    )
    notes.extend(f"t={t_plan:.2f}: {m}" for m in more)
    if bad:
        alt = _alternative_schedule(state, t_plan, poses, latched, hull, paths, tg, s_now,
                                    ranking, bad, memo)
        if alt is not None:
            f, plans, ranking, paths, s_now = alt
            new_path = paths[f]
            assert new_path is not None, "the alternative schedule gives vessel f a path"
            notes.append(f"t={t_plan:.2f}: vessel {f}: alternative path {new_path.description}")
            passes[f] += 1
    return dataclasses.replace(
        state,
        plans=tuple(plans),
        ranking=tuple(ranking),
        progress_s=tuple(s_now),
        passes=tuple(passes),
        status=tuple(status),
        notes=tuple(notes[-50:]),
    )


def _alternative_schedule(
    state: EngagementState,
    t_plan: float,
    poses: np.ndarray,
    latched: np.ndarray,
    hull: ConvexHull,
    paths: list[_Path | None],
    tg: list[np.ndarray],
    s_now: list[float],
    ranking: list[int],
    bad: set[int],
    memo: dict,
) -> tuple[int, list, list[int], list[_Path | None], list[float]] | None:
    """No ranking works with these paths: give a conflicting vessel a path that keeps clear
    of where the others are now (they may have to wait there). Returns the first that makes
    the fleet schedulable: ``(vessel, plans, ranking, paths, progress)``, or None."""
    cfg = state.config
    n = len(poses)
    for f in sorted(bad):
        others = np.array([poses[j, :2] for j in range(n) if j != f and not latched[j]])
        alt = _plan_pass(state, f, poses[f], tg[f], hull, avoid_points=others,
                         avoid_radius_m=cfg.separation_moving_m + 0.5)
        if alt is None:
            continue
        paths2 = list(paths)
        paths2[f] = alt
        s2 = list(s_now)
        s2[f] = 0.0
        plans2, ranking2, _, bad2 = _schedule_fleet(
            state, paths2, tg, s2, t_plan, poses, latched, ranking, try_permutations=False,
            memo=memo,
        )
        if not bad2:
            return f, plans2, ranking2, paths2, s2
    return None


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
