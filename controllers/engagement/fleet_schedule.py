"""The fleet schedule: every free vessel scheduled in ranking order, infeasible rankings
repaired ("Fleet schedule." in :mod:`controllers.engagement`).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from controllers.engagement.docking_paths import _Path, _Plan
from controllers.engagement.scheduling import (
    _constant_speed_schedule,
    _Obstacle,
    schedule_along_path,
)
from controllers.engagement.state import EngagementState


def _schedule_fleet(
    state: EngagementState,
    paths: list[_Path | None],
    targets: list[np.ndarray],
    s_now: list[float],
    t_now: float,
    poses: np.ndarray,
    latched: np.ndarray,
    ranking: list[int],
    *,
    try_permutations: bool = True,
    memo: dict | None = None,
) -> tuple[list[_Plan | None], list[int], list[str], set[int]]:
    """Schedule every free vessel with a path, in ranking order; repair infeasible rankings
    (promote the vessel that failed; then other rankings). Returns plans, the ranking used,
    notes and the vessels that could not be scheduled (empty on success)."""
    cfg = state.config
    n = len(paths)
    notes: list[str] = []
    fixed: list[_Obstacle] = []
    fixed_at: list[int] = []
    for i in range(n):
        if latched[i]:
            fixed.append(_Obstacle(None, poses[i, :2].copy(), 0.0, cfg.separation_static_m))
            fixed_at.append(i)
        elif paths[i] is None:
            fixed.append(_Obstacle(None, poses[i, :2].copy(), 0.0, cfg.separation_moving_m))
            fixed_at.append(i)
    active = [i for i in ranking if paths[i] is not None and not latched[i]]
    failed: set[int] = set()
    # which vessels can meet at all: bounding boxes of the paths (of the points, for fixed
    # obstacles) closer than the largest separation. A pair that cannot is never handed to
    # schedule_along_path (which would drop it unseen): a vessel is scheduled against its
    # neighbours only, not against the whole fleet.
    reach = max(cfg.separation_moving_m, cfg.separation_static_m)
    lo = np.full((n, 2), np.nan)
    hi = np.full((n, 2), np.nan)
    active_set = set(active)
    for i in range(n):
        if i in active_set:
            lo[i], hi[i] = paths[i].bounds  # type: ignore[union-attr]
        elif latched[i] or paths[i] is None:
            lo[i] = hi[i] = poses[i, :2]
    near = np.all((lo[:, None, :] - reach <= hi[None, :, :])
                  & (hi[:, None, :] + reach >= lo[None, :, :]), axis=2)
    near |= np.isnan(lo).any(axis=1)[:, None] | np.isnan(lo).any(axis=1)[None, :]
    fixed_near = [[k for k, j in enumerate(fixed_at) if near[i, j]] for i in range(n)]

    def pair_radius(i: int, j: int, base: float) -> float:
        # two vessels already closer than the margin: do not demand what cannot be had
        d_now = math.hypot(poses[i, 0] - poses[j, 0], poses[i, 1] - poses[j, 1])
        return min(base, max(cfg.contact_distance_m + 0.02, d_now - 0.05))

    def schedule_one(i: int, done: dict[int, _Plan]) -> _Plan | None:
        obs = [fixed[k] for k in fixed_near[i]]
        for j, pj in done.items():
            if near[i, j]:
                obs.append(
                    _Obstacle(
                        pj,
                        None,
                        pair_radius(i, j, cfg.separation_moving_m),
                        pair_radius(i, j, cfg.separation_static_m),
                    )
                )
        path = paths[i]
        assert path is not None
        res = schedule_along_path(path, s_now[i], t_now, float(state.max_speed_mps[i]), obs, cfg)
        return None if res is None else _Plan(path, targets[i], res[0], res[1])

    # A vessel's schedule depends only on the vessels ranked before it (their paths and
    # progress) and on what is fixed for this call: rankings tried in turn share long
    # prefixes, and so do the re-schedules of _replan with one alternative path. ``memo``
    # maps (prefix id, vessel, its path, its progress) -> (id of the longer prefix, plan);
    # the caller passes one memo only to calls with the same time, poses, latches, targets.
    if memo is None:
        memo = {}

    def attempt(order: list[int]) -> tuple[dict[int, _Plan], int | None]:
        done: dict[int, _Plan] = {}
        key = 0
        for i in order:
            mk = (key, i, paths[i], s_now[i])
            hit = memo.get(mk)
            if hit is None:
                hit = (len(memo) + 1, schedule_one(i, done))
                memo[mk] = hit
            key, plan = hit
            if plan is None:
                failed.add(i)
                return done, i
            done[i] = plan
        return done, None

    def alone(i: int) -> tuple[np.ndarray, np.ndarray] | None:
        mk = ("alone", i, paths[i], s_now[i])
        if mk not in memo:
            path = paths[i]
            assert path is not None
            memo[mk] = schedule_along_path(path, s_now[i], t_now,
                                           float(state.max_speed_mps[i]), [], cfg)
        return memo[mk]

    order = list(active)
    tried: set[tuple[int, ...]] = set()
    best: dict[int, _Plan] | None = None
    for _ in range(len(order) + 1):
        tried.add(tuple(order))
        done, fail = attempt(order)
        if fail is None:
            best = done
            break
        notes.append(f"ranking {order} failed at vessel {fail}")
        order = [fail] + [i for i in order if i != fail]
        if tuple(order) in tried:
            break
    if best is None and try_permutations:
        best_cost = math.inf
        for count, perm in enumerate(itertools.permutations(active)):
            if count >= cfg.max_rankings_tried:
                break
            if perm in tried:
                continue
            done, fail = attempt(list(perm))
            if fail is None:
                cost = sum(p.arrival_t for p in done.values())
                if cost < best_cost:
                    best, best_cost, order = done, cost, list(perm)
    unscheduled: set[int] = set()
    if best is None:
        # last resort: schedule in ranking order, unschedulable vessels run at full speed
        # (once a vessel fails here, every later one is scheduled alone: the vessels
        # before it would be scheduled again with it first, and it would fail again)
        order = list(active)
        best = dict(attempt(order)[0])
        for i in order[len(best):]:
            unscheduled.add(i)
            path = paths[i]
            assert path is not None
            res = alone(i)
            if res is None:  # beyond the schedule's horizon even alone: full speed
                res = _constant_speed_schedule(path, s_now[i], t_now,
                                               float(state.max_speed_mps[i]))
            best[i] = _Plan(path, targets[i], res[0], res[1])
        notes.append(f"no conflict-free ranking; best effort, unscheduled {sorted(unscheduled)}")
        unscheduled |= failed
    plans: list[_Plan | None] = [best.get(i) for i in range(n)]
    full_order = order + [i for i in ranking if i not in order]
    return plans, full_order, notes, unscheduled
