"""Space-time speed scheduling of one vessel along its fixed path ("Fleet schedule." in
:mod:`controllers.engagement`), and the initial docking order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.engagement.config import EngagementConfig
from controllers.engagement.docking_paths import _Path, _Plan


@dataclass(frozen=True, eq=False)
class _Obstacle:
    """Another vessel as seen by the scheduler: a plan (moving, then static on arrival) or
    a fixed point."""

    plan: _Plan | None
    point: np.ndarray | None
    d_moving: float
    d_static: float

    def reach_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of where this obstacle may ever be within its larger radius: its
        positions' bounding box (a plan's lie on its path) grown by that radius."""
        r = max(self.d_moving, self.d_static)
        if self.plan is None:
            assert self.point is not None, "an obstacle without a plan has a fixed point"
            a = b = self.point
        else:
            a, b = self.plan.path.bounds
        return a - r, b + r

    def may_reach(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether this obstacle may come within its radius of the box ``[lo, hi]``."""
        a, b = self.reach_box()
        return bool(a[0] <= hi[0] and b[0] >= lo[0] and a[1] <= hi[1] and b[1] >= lo[1])

    def positions_and_radii(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.plan is None:
            assert self.point is not None, "an obstacle without a plan has a fixed point"
            return np.broadcast_to(self.point, (len(t), 2)), np.full(len(t), self.d_static)
        pos = self.plan.position(t)
        r = np.where(t >= self.plan.arrival_t, self.d_static, self.d_moving)
        return pos, r


def _constant_speed_schedule(path: _Path, s_start: float, t_start: float,
                             max_speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """The schedule of a vessel that runs its path at its top speed (no deconfliction)."""
    rest = max(0.0, path.length_m - s_start)
    duration = rest / max(1e-6, max_speed_mps)
    return (np.array([t_start, t_start + duration]), np.array([s_start, path.length_m]))


def schedule_along_path(
    path: _Path,
    s_start: float,
    t_start: float,
    max_speed_mps: float,
    obstacles: list[_Obstacle],
    config: EngagementConfig,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Earliest-arrival speed profile along a fixed path avoiding the obstacles in space-time.

    Dynamic program over cells of arc length ``ds = v_max dt / m`` and steps ``dt``: a cell is
    reachable at step k+1 if one of the m+1 cells behind it (speed 0..v_max) was reachable at
    k and no obstacle is within its radius there and then. Inside the capture zone at the end
    of the path the vessel may not wait (it would latch there), and it may only arrive once no
    higher-ranked vessel will pass within ``separation_static_m`` of its attachment point
    any more (it is static from then on). Backtracking from the first step that reaches the
    goal gives ``(t, s)``; the last sample is the path end. None if infeasible.

    >>> p = _Path(np.array([0.0, 10.0]), np.array([[0.0, 0.0], [10.0, 0.0]]), np.zeros(2),
    ...           np.zeros(2), 0.0, "S")
    >>> t, s = schedule_along_path(p, 0.0, 0.0, 2.0, [], EngagementConfig())
    >>> round(float(t[-1]), 3), round(float(s[-1]), 3)  # free run: 10 m at 2 m/s
    (5.0, 10.0)
    """
    dt = config.schedule_dt_s
    m = max(1, int(config.schedule_cells_per_step))
    ds = max_speed_mps * dt / m
    length = path.length_m
    # only obstacles that ever come within their radius of this path's bounding box can
    # forbid a cell or hold the arrival back: the others are dropped unseen (the result is
    # the same; the cost no longer grows with every vessel of a large fleet)
    lo, hi = path.bounds
    obstacles = [ob for ob in obstacles if ob.may_reach(lo, hi)]
    t_clear = _arrival_clear_s(path.xy[-1], obstacles, t_start, dt)
    if t_clear is None:
        return None
    goal = max(s_start, length - 0.05)
    n_goal = max(0, int(math.ceil((goal - s_start) / ds - 1e-9)))
    if n_goal == 0 and t_start >= t_clear:
        return np.array([t_start]), np.array([length])
    k_max = int(config.schedule_horizon_s / dt)
    if n_goal > k_max * m:  # beyond the horizon even at full speed all the way (a far vessel)
        return None
    n_cells = n_goal + m + 1
    cell_s = s_start + ds * np.arange(n_cells)
    no_wait = cell_s >= length - config.capture_distance_m - 0.1
    no_wait[0] = False  # already there (a new schedule from inside the zone)
    if obstacles:
        history = _reachable_cells(path.at(cell_s), no_wait, obstacles, t_start, t_clear,
                                   n_goal, m, dt, k_max)
        if history is None:
            return None
        cells = _backtrack(history, no_wait, n_goal, m)
    else:
        cells = _free_run_cells(no_wait, n_goal, m)
    s = np.minimum(cell_s[np.array(cells)], length)
    s[-1] = length
    t = t_start + dt * np.arange(len(cells))
    return t, s


def _arrival_clear_s(
    end_xy: np.ndarray, obstacles: list[_Obstacle], t_start: float, dt: float
) -> float | None:
    """When a vessel may be static at its attachment point ``end_xy``: two steps after the
    last time a higher-ranked vessel passes within ``d_static`` of it (-inf if none does);
    None if an obstacle ends (or sits) that close to it for good."""
    t_clear = -math.inf
    for ob in obstacles:
        if ob.plan is None:
            if float(np.linalg.norm(ob.point - end_xy)) < ob.d_static:
                return None
            continue
        tt = np.arange(t_start, max(t_start, ob.plan.arrival_t) + dt, dt)
        pos, _ = ob.positions_and_radii(tt)
        near = np.linalg.norm(pos - end_xy, axis=1) < ob.d_static
        if near[-1] and float(np.linalg.norm(ob.plan.path.xy[-1] - end_xy)) < ob.d_static:
            return None  # its attachment point is too close to ours
        if near.any():
            t_clear = max(t_clear, float(tt[np.nonzero(near)[0][-1]]) + 2.0 * dt)
    return t_clear


def _reachable_cells(
    cell_xy: np.ndarray,
    no_wait: np.ndarray,
    obstacles: list[_Obstacle],
    t_start: float,
    t_clear: float,
    n_goal: int,
    m: int,
    dt: float,
    k_max: int,
) -> list[np.ndarray] | None:
    """The forward pass of the dynamic program: the reachable cells at each step, up to the
    first step (at or after ``t_clear``) that reaches a goal cell; None if none does within
    ``k_max`` steps or no cell stays reachable.

    Each obstacle is checked against the cells it can ever forbid only (those within its
    radius of its path's bounding box: the cost does not grow with the length of the
    path, e.g. a vessel far from the hull), and once every obstacle has arrived (static
    from then on) the forbidden cells no longer change: they are computed once, and a step
    that changes no reachable cell is a fixed point (None if it holds no goal cell: the
    goal would never be reached; the same verdict as stepping on to ``k_max``)."""
    n_cells = len(cell_xy)
    reach = np.zeros(n_cells, dtype=bool)
    reach[0] = True
    history = [reach]
    near = [(ob, idx) for ob in obstacles if len(idx := _cells_near(ob, cell_xy))]
    t_static = max((ob.plan.arrival_t for ob, _ in near if ob.plan is not None),
                   default=-math.inf)
    chunk = 100
    k = 0
    while k < k_max:
        ks = np.arange(k + 1, min(k + 1 + chunk, k_max + 1))
        times = t_start + ks * dt
        forb = _forbidden(near, cell_xy, times, t_static)
        for j in range(len(ks)):
            new = reach & ~no_wait
            for sh in range(1, m + 1):
                new[sh:] |= reach[:-sh]
            new &= ~forb[j]
            if not new.any():
                return None
            if times[j] >= t_static and not new[n_goal:].any() and np.array_equal(new, reach):
                return None  # a fixed point without a goal cell
            reach = new
            history.append(reach)
            k += 1
            if times[j] >= t_clear and reach[n_goal:].any():
                return history
    return None


def _cells_near(ob: _Obstacle, cell_xy: np.ndarray) -> np.ndarray:
    """The indices of the cells the obstacle may ever forbid (within its larger radius of
    the bounding box of its positions)."""
    return np.nonzero(_inside_box(cell_xy, *ob.reach_box()))[0]


def _inside_box(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which points (k, 2) lie in the box ``[lo, hi]`` (edges included)."""
    return ((xy[:, 0] >= lo[0]) & (xy[:, 0] <= hi[0])
            & (xy[:, 1] >= lo[1]) & (xy[:, 1] <= hi[1]))


def _forbidden(near: list[tuple[_Obstacle, np.ndarray]], cell_xy: np.ndarray,
               times: np.ndarray, t_static: float) -> np.ndarray:
    """(len(times), n_cells) the cells some obstacle is within its radius of, per time.
    Per obstacle only the cells within its radius of where it is over these times, once
    for all of them if it is static by then (it has arrived, or it is a fixed point)."""
    rows = 1 if times[0] >= t_static else len(times)
    forb = np.zeros((rows, len(cell_xy)), dtype=bool)
    for ob, idx in near:
        static = ob.plan is None or times[0] >= ob.plan.arrival_t
        pos, rad = ob.positions_and_radii(times[:1] if static else times[:rows])
        r = float(rad.max())
        sub = cell_xy[idx]
        keep = _inside_box(sub, pos.min(axis=0) - r, pos.max(axis=0) + r)
        if not keep.any():
            continue
        sel, sub = idx[keep], sub[keep]
        d2 = (sub[None, :, 0] - pos[:, None, 0]) ** 2 + (sub[None, :, 1] - pos[:, None, 1]) ** 2
        forb[:, sel] |= d2 < (rad**2)[:, None]
    return np.broadcast_to(forb, (len(times), len(cell_xy))) if rows == 1 else forb


def _free_run_cells(no_wait: np.ndarray, n_goal: int, m: int) -> list[int]:
    """:func:`_backtrack` of the dynamic program without obstacles, in closed form: after k
    steps exactly the cells 0 .. k m are reachable (no_wait cells are passed through), the
    goal is reached at step ceil(n_goal / m), and each step back goes to the furthest cell
    of the ``m`` behind that was reachable (not the same one in a no-wait cell).

    >>> _free_run_cells(np.array([False] * 8 + [True] * 3), 9, 4)  # 9 cells, 4 per step
    [0, 4, 8, 9]
    """
    k_goal = -(-n_goal // m)
    cells = [n_goal]
    c = n_goal
    for kk in range(k_goal - 1, -1, -1):
        c = min(c - 1 if no_wait[c] else c, kk * m)
        cells.append(c)
    cells.reverse()
    return cells


def _backtrack(history: list[np.ndarray], no_wait: np.ndarray, n_goal: int, m: int) -> list[int]:
    """The cells of the fastest feasible profile, from the first goal cell reached back to
    the start: at each step the furthest reachable cell at most ``m`` behind (not the same
    one in a no-wait cell)."""
    found = len(history) - 1
    c = n_goal + int(np.argmax(history[found][n_goal:]))
    cells = [c]
    for kk in range(found - 1, -1, -1):
        lo = max(0, c - m)
        window = history[kk][lo : c + 1].copy()
        if no_wait[c]:
            window[-1] = False  # did not wait in a no-wait cell
        idx = np.nonzero(window)[0]
        c = lo + int(idx[-1])
        cells.append(c)
    cells.reverse()
    return cells


def _blocks(path: _Path, point: np.ndarray, radius: float) -> bool:
    """True if ``path`` passes within ``radius`` of ``point`` (a latched vessel there would
    block it)."""
    d = np.linalg.norm(path.xy[:-1] - point, axis=1)
    return bool(np.any(d < radius))


def _initial_ranking(
    paths_only: list[_Path | None],
    targets: np.ndarray,
    speeds: np.ndarray,
    radius: float,
) -> list[int]:
    """Earliest nominal arrival first, subject to: if target j blocks i's path, i goes first."""
    idx = [i for i, p in enumerate(paths_only) if p is not None]
    nominal = {i: paths_only[i].length_m / speeds[i] for i in idx}  # type: ignore[union-attr]
    before: dict[int, set[int]] = {i: set() for i in idx}  # j in before[i]: j must precede i
    tg = np.asarray(targets, float)[idx, :2]
    for i in idx:
        lo, hi = paths_only[i].bounds  # type: ignore[union-attr]
        # a target outside the path's bounding box (+ radius) cannot block it
        inside = np.all((tg >= lo - radius) & (tg <= hi + radius), axis=1)
        for j in (idx[k] for k in np.flatnonzero(inside)):
            if i != j and _blocks(paths_only[i], targets[j, :2], radius):  # type: ignore[arg-type]
                before[j].add(i)
    order: list[int] = []
    remaining = set(idx)
    while remaining:
        free = [i for i in remaining if not (before[i] & remaining)]
        if not free:  # cycle: cannot be honoured, fall back to nominal order
            free = list(remaining)
        nxt = min(free, key=lambda i: (nominal[i], i))
        order.append(nxt)
        remaining.remove(nxt)
    return order
