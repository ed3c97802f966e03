"""New passes: new paths for some vessels, then the whole free fleet rescheduled ("New pass."
in :mod:`controllers.engagement`), and the fleet halt that precedes planning.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from controllers.engagement.docking_paths import _Path, plan_docking_path
from controllers.engagement.fleet_schedule import (
    _certain_failures,
    _FleetProblem,
    _schedule_fleet,
)
from controllers.engagement.geometry import aim_heading_rad
from controllers.engagement.scheduling import _initial_ranking
from controllers.engagement.state import EngagementState
from controllers.hull import ConvexHull

STILL_M = 0.05  # a vessel without a path that moved less since its last search: no re-schedule
SAME_INPUT_TOL = 1e-6  # search inputs this close (m, rad) are the same search (round-off)


def _plan_pass(
    state: EngagementState,
    i: int,
    pose: np.ndarray,
    target: np.ndarray,
    hull: ConvexHull,
    avoid_points: np.ndarray | None = None,
    avoid_radius_m: float = 0.0,
    cache: dict | None = None,
) -> _Path | None:
    """A docking path for vessel ``i`` from ``pose`` to ``target``, aimed inside the cone
    (:func:`aim_heading_rad`), at ``turn_radius_margin`` x its minimum turn radius
    (``cache``: shared by the searches of one re-plan, :func:`plan_docking_path`)."""
    cfg = state.config
    radius = cfg.turn_radius_margin * float(state.min_turn_radius_m[i])
    aim = np.array([target[0], target[1], aim_heading_rad(target, hull, cfg)])
    return plan_docking_path(pose, aim, hull, radius, cfg, avoid_points=avoid_points,
                             avoid_radius_m=avoid_radius_m, cache=cache)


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


def _search_key(state: EngagementState, i: int, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Everything vessel i's path search depends on (its pose, target, radius; the hull)."""
    return np.concatenate([pose, target, [state.min_turn_radius_m[i]],
                           state.hull_world_vertices_m.ravel()])


@dataclass
class _Book:
    """The bookkeeping of new passes (per vessel), filled in place."""

    status: list[str]
    passes: list[int]
    s_now: list[float]
    notes: list[str]
    tg: list[np.ndarray]
    failed: dict[int, np.ndarray]


def _new_paths(
    state: EngagementState, t_plan: float, poses: np.ndarray, latched: np.ndarray,
    which: list[int], targets: np.ndarray, hull: ConvexHull, cache: dict | None = None,
) -> tuple[list[_Path | None], _Book, bool]:
    """New paths for ``which`` (and the bookkeeping of a new pass: status, passes, notes,
    progress, targets), and whether nothing changed for the rest of the fleet: every vessel
    of ``which`` had no path, found none again, and is within ``STILL_M`` of where it was
    at its last search (as a fixed obstacle it has not moved). A search with the inputs of
    the vessel's last failed one (to round-off, ``SAME_INPUT_TOL``: a heading wrapped
    again differs in its last bit) is not run again: it would find none again."""
    paths: list[_Path | None] = [p.path if p is not None else None for p in state.plans]
    book = _Book(list(state.status), list(state.passes), list(state.progress_s),
                 list(state.notes),
                 [p.target if p is not None else targets[i] for i, p in enumerate(state.plans)],
                 dict(state.failed_searches))
    searched = repeats = 0
    for i in which:
        if latched[i]:
            continue
        searched += 1
        key = _search_key(state, i, poses[i], targets[i])
        known = book.failed.get(i)
        if (known is not None and known.shape == key.shape
                and bool(np.all(np.abs(known - key) <= SAME_INPUT_TOL))):
            path = paths[i] = None
        else:
            path = paths[i] = _plan_pass(state, i, poses[i], targets[i], hull, cache=cache)
        if (path is None and known is not None and state.plans[i] is None
                and math.hypot(known[0] - key[0], known[1] - key[1]) <= STILL_M):
            repeats += 1
        book.tg[i] = targets[i].copy()
        book.s_now[i] = 0.0
        book.passes[i] += 1
        if path is None:
            book.failed[i] = key
            book.status[i] = "stuck"
            book.notes.append(f"t={t_plan:.2f}: vessel {i}: no collision-free path")
        else:
            book.failed.pop(i, None)
            book.status[i] = "planned"
            book.notes.append(f"t={t_plan:.2f}: vessel {i}: pass {book.passes[i]} "
                                 f"{path.description}")
    return paths, book, searched > 0 and repeats == searched


def _replan(
    state: EngagementState,
    t_plan: float,
    poses: np.ndarray,
    latched: np.ndarray,
    which: list[int],
    targets: np.ndarray,
) -> EngagementState:
    """New paths for ``which`` (a new pass), then reschedule the whole free fleet; unless
    no new path came of it for vessels that had none and have not moved (a retry that
    failed again, :func:`_new_paths`): then the others keep their schedules (re-planning
    only the vessels the trigger concerns: the retries of 134 vessels without a path
    re-scheduled the 106 others every second at 240 vessels, 60-80 s each, issue 12)."""
    hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
    n = len(poses)
    searches: dict = {}  # what the path searches of this re-plan share (plan_docking_path)
    paths, book, repeated = _new_paths(state, t_plan, poses, latched, which, targets, hull,
                                       searches)
    status, passes, s_now, notes, tg = book.status, book.passes, book.s_now, book.notes, book.tg
    failed = book.failed
    if repeated:
        return dataclasses.replace(
            state, ranking=tuple(_replan_ranking(state, paths, targets, which)),
            progress_s=tuple(s_now), passes=tuple(passes), status=tuple(status),
            notes=tuple(notes[-50:]), failed_searches=tuple(failed.items()))
    for i in range(n):
        if latched[i]:
            paths[i] = None
    ranking = _replan_ranking(state, paths, targets, which)
    memo: dict = {}  # one time, one set of poses, latches and targets: schedules are shared
    problem = _FleetProblem(state, paths, tg, s_now, t_plan, poses, latched, ranking)
    plans, ranking, more, bad = _schedule_fleet(problem, memo=memo)
    notes.extend(f"t={t_plan:.2f}: {m}" for m in more)
    if bad:
        alt = _alternative_schedule(dataclasses.replace(problem, ranking=ranking), hull, bad,
                                    memo, searches)
        if alt is not None:
            f, plans, ranking, paths, s_now = alt
            new_path = paths[f]
            assert new_path is not None, "the alternative schedule gives vessel f a path"
            notes.append(f"t={t_plan:.2f}: vessel {f}: alternative path {new_path.description}")
            passes[f] += 1
            failed.pop(f, None)
    return dataclasses.replace(
        state,
        plans=tuple(plans),
        ranking=tuple(ranking),
        progress_s=tuple(s_now),
        passes=tuple(passes),
        status=tuple(status),
        notes=tuple(notes[-50:]),
        failed_searches=tuple(failed.items()),
    )


def _alternative_schedule(
    problem: _FleetProblem, hull: ConvexHull, bad: set[int], memo: dict,
    cache: dict | None = None,
) -> tuple[int, list, list[int], list[_Path | None], list[float]] | None:
    """No ranking works with these paths: give a conflicting vessel a path that keeps clear
    of where the others are now (they may have to wait there). Returns the first that makes
    the fleet schedulable: ``(vessel, plans, ranking, paths, progress)``, or None."""
    state, poses, latched = problem.state, problem.poses, problem.latched
    cfg = state.config
    n = len(poses)
    hopeless = _certain_failures(problem, bad, memo)  # (the two of them: no f can help)
    for f in sorted(bad):
        if hopeless - {f}:
            continue  # another vessel fails in every ranking whatever f's path
        others = np.array([poses[j, :2] for j in range(n) if j != f and not latched[j]])
        alt = _plan_pass(state, f, poses[f], problem.targets[f], hull, avoid_points=others,
                         avoid_radius_m=cfg.separation_moving_m + 0.5, cache=cache)
        if alt is None:
            continue
        paths2 = list(problem.paths)
        paths2[f] = alt
        s2 = list(problem.s_now)
        s2[f] = 0.0
        plans2, ranking2, _, bad2 = _schedule_fleet(
            dataclasses.replace(problem, paths=paths2, s_now=s2), try_permutations=False,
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
