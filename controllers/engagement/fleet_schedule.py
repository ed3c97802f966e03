"""The fleet schedule: every free vessel scheduled in ranking order, infeasible rankings
repaired ("Fleet schedule." in :mod:`controllers.engagement`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from controllers.engagement.config import EngagementConfig
from controllers.engagement.docking_paths import _Path, _Plan
from controllers.engagement.scheduling import (
    _constant_speed_schedule,
    _Obstacle,
    schedule_along_path,
)
from controllers.engagement.state import EngagementState


@dataclass(frozen=True, eq=False)
class _FleetProblem:
    """One scheduling problem: the vessels' paths, targets and progress along the paths at
    plan time ``t_now``, their poses and latches, and the ranking to schedule in."""

    state: EngagementState
    paths: list[_Path | None]
    targets: list[np.ndarray]
    s_now: list[float]
    t_now: float
    poses: np.ndarray
    latched: np.ndarray
    ranking: list[int]

    @property
    def active(self) -> list[int]:
        """The vessels to schedule: free, with a path, in ranking order."""
        return [i for i in self.ranking if self.paths[i] is not None and not self.latched[i]]


def _schedule_fleet(
    problem: _FleetProblem, *, try_permutations: bool = True, memo: dict | None = None,
) -> tuple[list[_Plan | None], list[int], list[str], set[int]]:
    """Schedule every free vessel with a path, in ranking order; repair infeasible rankings
    (promote the vessel that failed; then other rankings). Returns plans, the ranking used,
    notes and the vessels that could not be scheduled (empty on success)."""
    cfg = problem.state.config
    n = len(problem.paths)
    notes: list[str] = []
    active = problem.active
    fleet = _FleetScheduler(problem, {} if memo is None else memo)
    order = list(active)
    tried: set[tuple[int, ...]] = set()
    best: dict[int, _Plan] | None = None
    for _ in range(len(order) + 1):
        tried.add(tuple(order))
        done, fail = fleet.attempt(order)
        if fail is None:
            best = done
            break
        notes.append(f"ranking {order} failed at vessel {fail}")
        order = [fail] + [i for i in order if i != fail]
        if tuple(order) in tried:
            break
    if best is None and try_permutations and not fleet.certain:
        # (a vessel that failed ranked first fails in every ranking: more vessels ahead
        # of it only forbid more cells, so no permutation can succeed)
        best_cost = math.inf
        for count, perm in enumerate(itertools.permutations(active)):
            if count >= cfg.max_rankings_tried:
                break
            if perm in tried:
                continue
            done, fail = fleet.attempt(list(perm))
            if fail is None:
                cost = sum(p.arrival_t for p in done.values())
                if cost < best_cost:
                    best, best_cost, order = done, cost, list(perm)
    unscheduled: set[int] = set()
    if best is None:
        order = list(active)
        best, unscheduled = fleet.best_effort(order)
        notes.append(f"no conflict-free ranking; best effort, unscheduled {sorted(unscheduled)}")
        unscheduled |= fleet.failed
    plans: list[_Plan | None] = [best.get(i) for i in range(n)]
    full_order = order + [i for i in problem.ranking if i not in order]
    return plans, full_order, notes, unscheduled


def _certain_failures(problem: _FleetProblem, candidates: set[int], memo: dict) -> set[int]:
    """Up to two of ``candidates`` that cannot be scheduled even ranked first (against the
    latched vessels and those without a path only): each fails in every ranking, whatever
    the paths of the others (more vessels ahead only forbid more cells and hold the
    arrival back longer). Two of them: no alternative path of one vessel can make the fleet
    schedulable. ``memo`` as for :func:`_schedule_fleet` (the same schedules)."""
    fleet = _FleetScheduler(problem, memo)
    for i in sorted(candidates):
        if problem.paths[i] is not None and not problem.latched[i]:
            fleet.attempt([i])
            if len(fleet.certain) >= 2:
                break
    return fleet.certain


class _FleetScheduler:
    """One scheduling problem (a time, poses, latches and targets): the obstacles every
    vessel sees, which vessels can meet at all, and the schedules of rankings tried.

    A vessel's schedule depends only on the vessels ranked before it (their paths and
    progress) and on what is fixed for this call: rankings tried in turn share long
    prefixes, and so do the re-schedules of _replan with one alternative path. ``memo``
    maps (prefix id, vessel, its path, its progress) -> (id of the longer prefix, plan);
    the caller passes one memo only to calls with the same time, poses, latches, targets.
    """

    def __init__(self, problem: _FleetProblem, memo: dict):
        self.cfg: EngagementConfig = problem.state.config
        self.max_speed_mps = problem.state.max_speed_mps
        self.paths, self.targets = problem.paths, problem.targets
        self.s_now, self.t_now = problem.s_now, problem.t_now
        paths, poses, latched = problem.paths, problem.poses, problem.latched
        self.poses = poses
        self.memo = memo
        self.failed: set[int] = set()
        self.certain: set[int] = set()  # failed ranked first: they fail in every ranking
        self.fixed, fixed_at = _fixed_obstacles(self.cfg, paths, poses, latched)
        self.near = _may_meet(self.cfg, paths, poses, latched, set(problem.active))
        self.fixed_near = [[k for k, j in enumerate(fixed_at) if self.near[i, j]]
                           for i in range(len(paths))]

    def pair_radius(self, i: int, j: int, base: float) -> float:
        """Two vessels already closer than the margin: do not demand what cannot be had."""
        p = self.poses
        d_now = math.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1])
        return min(base, max(self.cfg.contact_distance_m + 0.02, d_now - 0.05))

    def schedule_one(self, i: int, done: dict[int, _Plan]) -> _Plan | None:
        """Vessel i's schedule against the fixed obstacles and the vessels in ``done``."""
        cfg = self.cfg
        obs = [self.fixed[k] for k in self.fixed_near[i]]
        for j, pj in done.items():
            if self.near[i, j]:
                obs.append(_Obstacle(pj, None, self.pair_radius(i, j, cfg.separation_moving_m),
                                     self.pair_radius(i, j, cfg.separation_static_m)))
        path = self.paths[i]
        assert path is not None
        res = schedule_along_path(path, self.s_now[i], self.t_now,
                                  float(self.max_speed_mps[i]), obs, cfg)
        return None if res is None else _Plan(path, self.targets[i], res[0], res[1])

    def attempt(self, order: list[int]) -> tuple[dict[int, _Plan], int | None]:
        """Schedule in ``order``: the plans, and the first vessel that failed (or None)."""
        done: dict[int, _Plan] = {}
        key = 0
        for i in order:
            mk = (key, i, self.paths[i], self.s_now[i])
            hit = self.memo.get(mk)
            if hit is None:
                hit = (len(self.memo) + 1, self.schedule_one(i, done))
                self.memo[mk] = hit
            key, plan = hit
            if plan is None:
                self.failed.add(i)
                if not done:
                    self.certain.add(i)
                return done, i
            done[i] = plan
        return done, None

    def alone(self, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Vessel i's schedule with no other vessel about."""
        mk = ("alone", i, self.paths[i], self.s_now[i])
        if mk not in self.memo:
            path = self.paths[i]
            assert path is not None
            self.memo[mk] = schedule_along_path(path, self.s_now[i], self.t_now,
                                                float(self.max_speed_mps[i]), [], self.cfg)
        return self.memo[mk]

    def best_effort(self, order: list[int]) -> tuple[dict[int, _Plan], set[int]]:
        """Last resort: schedule in ranking order, unschedulable vessels at full speed (once
        a vessel fails here, every later one is scheduled alone: the vessels before it would
        be scheduled again with it first, and it would fail again). Returns the plans and
        the vessels scheduled alone."""
        best = dict(self.attempt(order)[0])
        alone: set[int] = set()
        for i in order[len(best):]:
            alone.add(i)
            path = self.paths[i]
            assert path is not None
            res = self.alone(i)
            if res is None:  # beyond the schedule's horizon even alone: full speed
                res = _constant_speed_schedule(path, self.s_now[i], self.t_now,
                                               float(self.max_speed_mps[i]))
            best[i] = _Plan(path, self.targets[i], res[0], res[1])
        return best, alone


def _fixed_obstacles(
    cfg: EngagementConfig, paths: list[_Path | None], poses: np.ndarray, latched: np.ndarray
) -> tuple[list[_Obstacle], list[int]]:
    """Latched vessels (``separation_static_m``) and free ones without a path
    (``separation_moving_m``) as fixed points, and the vessel each belongs to."""
    fixed: list[_Obstacle] = []
    fixed_at: list[int] = []
    for i in range(len(paths)):
        if latched[i]:
            fixed.append(_Obstacle(None, poses[i, :2].copy(), 0.0, cfg.separation_static_m))
            fixed_at.append(i)
        elif paths[i] is None:
            fixed.append(_Obstacle(None, poses[i, :2].copy(), 0.0, cfg.separation_moving_m))
            fixed_at.append(i)
    return fixed, fixed_at


def _may_meet(
    cfg: EngagementConfig,
    paths: list[_Path | None],
    poses: np.ndarray,
    latched: np.ndarray,
    active: set[int],
) -> np.ndarray:
    """(n, n) which vessels can meet at all: bounding boxes of the paths (of the points, for
    fixed obstacles) closer than the largest separation. A pair that cannot is never handed
    to schedule_along_path (which would drop it unseen): a vessel is scheduled against its
    neighbours only, not against the whole fleet."""
    n = len(paths)
    reach = max(cfg.separation_moving_m, cfg.separation_static_m)
    lo = np.full((n, 2), np.nan)
    hi = np.full((n, 2), np.nan)
    for i in range(n):
        if i in active:
            lo[i], hi[i] = paths[i].bounds  # type: ignore[union-attr]
        elif latched[i] or paths[i] is None:
            lo[i] = hi[i] = poses[i, :2]
    near = np.all((lo[:, None, :] - reach <= hi[None, :, :])
                  & (hi[:, None, :] + reach >= lo[None, :, :]), axis=2)
    near |= np.isnan(lo).any(axis=1)[:, None] | np.isnan(lo).any(axis=1)[None, :]
    return near
