"""Docking paths: Dubins to a standoff pose (optionally via a pose beside the hull), then a
straight terminal run to the attachment point ("Path." in :mod:`controllers.engagement`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from controllers.dubins import DubinsPath, dubins_all, sample_segments
from controllers.engagement.config import EngagementConfig
from controllers.engagement.geometry import _unit, stop_back_m
from controllers.engagement.screening import (
    FIRST_PIECE_M,
    AvoidGrid,
    _signed_distances,
    may_be_clear,
    may_keep_away,
)
from controllers.hull import ConvexHull


@dataclass(frozen=True, eq=False)
class _Path:
    """A planned path, sampled: arc length, points, unwrapped heading, curvature."""

    s: np.ndarray
    xy: np.ndarray
    psi: np.ndarray
    kappa: np.ndarray
    s_terminal: float  # where the straight terminal run starts
    description: str
    stop_back_m: float = 0.0  # the vessel stops this far before the end (stop_margin_m)

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    @functools.cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounding box ``(min_xy, max_xy)`` of the path (every point of it)."""
        return self.xy.min(axis=0), self.xy.max(axis=0)

    def at(self, s_m: float | np.ndarray) -> np.ndarray:
        s = np.clip(s_m, 0.0, self.length_m)
        return np.stack(
            [np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], -1
        )

    def heading_at(self, s_m: float) -> float:
        return float(np.interp(min(max(s_m, 0.0), self.length_m), self.s, self.psi))


@dataclass(frozen=True, eq=False)
class _Plan:
    path: _Path
    target: np.ndarray  # (3,) the target the path was planned for
    sched_t: np.ndarray  # plan-time stamps (s); the vessel is at sched_s[k] at sched_t[k]
    sched_s: np.ndarray

    @property
    def arrival_t(self) -> float:
        return float(self.sched_t[-1])

    def s_ref(self, t: float | np.ndarray) -> np.ndarray:
        return np.interp(t, self.sched_t, self.sched_s, right=self.path.length_m)

    def position(self, t: np.ndarray) -> np.ndarray:
        return self.path.at(self.s_ref(t))


def _via_poses(hull: ConvexHull, clearance: float, offsets: tuple[float, ...]) -> list[np.ndarray]:
    """Poses beside the hull (off corners along the bisector, off edge midpoints), heading
    tangentially both ways: the places a path may pass to go round the object."""
    v = hull.vertices_m
    n_out = -hull.edge_inward_normals  # outward normal of edge i (v_i -> v_{i+1})
    k = len(v)
    poses: list[np.ndarray] = []
    for i in range(k):
        b = n_out[i] + n_out[(i - 1) % k]
        b = b / np.linalg.norm(b)
        mid = v[i] + 0.5 * hull.edge_vectors_m[i]
        for off in offsets:
            for base, out in ((v[i], b), (mid, n_out[i])):
                p = base + out * (clearance + off)
                tang = math.atan2(out[1], out[0]) + math.pi / 2.0  # CCW round the hull
                poses.append(np.array([p[0], p[1], tang]))
                poses.append(np.array([p[0], p[1], tang + math.pi]))
    return poses


CLEARANCE_SPACING_M = 0.1  # a path's Dubins part keeps the clearance at samples this far apart


def _part_points(path: DubinsPath, s_m: np.ndarray) -> np.ndarray:
    """The points of a Dubins part at arc lengths ``s_m`` (0 .. its length), closed form.

    >>> from controllers.dubins import dubins_shortest
    >>> p = dubins_shortest(np.zeros(3), np.array([0.0, 2.0, np.pi]), 1.0)  # a U-turn
    >>> _part_points(p, np.array([0.0, np.pi / 2, np.pi])).round(6).tolist()
    [[0.0, 0.0], [1.0, 1.0], [0.0, 2.0]]
    """
    return _segment_points(_segment_starts(path), s_m)


def _segment_starts(path: DubinsPath) -> np.ndarray:
    """Per segment of the part: ``[s0, x0, y0, theta0, curvature]`` where it starts."""
    x0, y0, th0 = (float(v) for v in path.start_pose)
    rows = []
    s0 = 0.0
    for k, ln in path.segments:
        rows.append((s0, x0, y0, th0, k))
        if abs(k) < 1e-12:
            x0, y0 = x0 + ln * math.cos(th0), y0 + ln * math.sin(th0)
        else:
            r = 1.0 / k
            th1 = th0 + k * ln
            x0 = x0 + r * (math.sin(th1) - math.sin(th0))
            y0 = y0 - r * (math.cos(th1) - math.cos(th0))
            th0 = th1
        s0 += ln
    return np.array(rows)


def _segment_points(starts: np.ndarray, s_m: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s_m`` of the chain of segments ``starts``
    (:func:`_segment_starts`)."""
    j = np.maximum(np.searchsorted(starts[:, 0], s_m, side="right") - 1, 0)
    s0, x0, y0, th0, k = starts[j].T
    u = s_m - s0
    straight = np.abs(k) < 1e-12
    r = np.where(straight, 0.0, 1.0 / np.where(straight, 1.0, k))
    th = th0 + k * u
    x = np.where(straight, x0 + u * np.cos(th0), x0 + r * (np.sin(th) - np.sin(th0)))
    y = np.where(straight, y0 + u * np.sin(th0), y0 - r * (np.cos(th) - np.cos(th0)))
    return np.column_stack([x, y])


def _hull_clear_bound(path: DubinsPath, hull: ConvexHull, clearance: float) -> bool | None:
    """Whether the part's samples at :data:`CLEARANCE_SPACING_M` all keep ``clearance``
    from the hull, decided without sampling where a bound settles it, else None.

    The signed distance changes by at most the arc length along the path (1-Lipschitz),
    and every point of the part is within half the spacing of a sample: a piece of half
    length h around a point at distance d is clear if ``d - h >= clearance``; a point with
    ``d + spacing / 2 < clearance`` means some sample fails. Pieces are halved (branch
    and bound) until each is settled, or too short to settle (None: sample it).

    >>> from controllers.dubins import dubins_shortest
    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> far = dubins_shortest(np.array([10.0, -5.0, 0.0]), np.array([10.0, 5.0, np.pi]), 2.0)
    >>> through = dubins_shortest(np.array([-5.0, 0.0, 0.0]), np.array([5.0, 0.0, 0.0]), 2.0)
    >>> _hull_clear_bound(far, h, 0.5), _hull_clear_bound(through, h, 0.5)
    (True, False)
    """
    tol = 1e-9
    starts = _segment_starts(path)
    pieces = max(1, math.ceil(path.length_m / FIRST_PIECE_M))
    half = 0.5 * path.length_m / pieces
    centres = (2.0 * np.arange(pieces) + 1.0) * half
    fail_margin = 0.5 * CLEARANCE_SPACING_M * (1.0 + 1e-9) + tol
    while len(centres):
        sd = _signed_distances(hull, _segment_points(starts, centres))
        if float(sd.min()) + fail_margin < clearance:
            return False
        open_ = sd - half < clearance + tol
        if not open_.any():
            return True
        if half < 0.25 * CLEARANCE_SPACING_M:
            return None
        half *= 0.5
        c = centres[open_]
        centres = np.concatenate([c - half, c + half])
    return True


def _path_clear(
    path: DubinsPath,
    hull: ConvexHull,
    clearance: float,
    avoid_points: np.ndarray | None = None,
    avoid_radius_m: float = 0.0,
) -> bool:
    """Whether the part keeps ``clearance`` from the hull at its samples (every
    :data:`CLEARANCE_SPACING_M`) and, if given, ``avoid_radius_m`` from ``avoid_points``
    (:func:`_hull_clear_bound` decides the hull test where it can, without sampling)."""
    verdict = _hull_clear_bound(path, hull, clearance)
    if verdict is False:
        return False
    has_avoid = avoid_points is not None and len(avoid_points) > 0
    if verdict and not has_avoid:
        return True
    _, xy, _, _ = sample_segments(np.asarray(path.start_pose), path.segments,
                                  CLEARANCE_SPACING_M)
    if verdict is None:
        sd = np.atleast_1d(hull.signed_distance_m(xy))
        if sd.min() < clearance:
            return False
    if has_avoid:
        assert avoid_points is not None
        # only points within the radius of the samples' bounding box can be near a sample
        lo, hi = xy.min(axis=0) - avoid_radius_m, xy.max(axis=0) + avoid_radius_m
        near = avoid_points[np.all((avoid_points >= lo) & (avoid_points <= hi), axis=1)]
        if len(near):
            d = np.linalg.norm(xy[:, None, :] - near[None, :, :], axis=2)
            if d.min() < avoid_radius_m:
                return False
    return True


def _standoff_offsets_m(
    tgt: np.ndarray, hull: ConvexHull, clearance: float, distances_m: tuple[float, ...]
) -> list[float]:
    """The terminal run lengths to try: ``distances_m``, each at least the shortest run
    whose standoff pose (on the approach line, behind the attachment point) keeps the hull
    clearance + 2 cm; empty if no point within 20 m of the line does.

    >>> _standoff_offsets_m(np.array([1.5, 0.0, np.pi]), ConvexHull.rectangle(3.0, 2.0), 0.5,
    ...                     (0.3, 1.0))
    [0.52, 1.0]
    """
    out = -_unit(float(tgt[2]))
    d = np.arange(0.0, 20.0, 0.02)
    sd_line = np.atleast_1d(hull.signed_distance_m(tgt[:2] + d[:, None] * out))
    ok = np.nonzero(sd_line >= clearance + 0.02)[0]
    if len(ok) == 0:
        return []
    d_min = float(d[ok[0]])
    return sorted({round(max(d_min, x), 6) for x in distances_m})


class _Clearance:
    """The clearance verdicts of one path search's parts: the exact test
    (:func:`_path_clear`, once per part) and the batch screen (:func:`may_be_clear`) that
    rejects most failing parts before it; a path's first part keeps ``first_clearance``."""

    def __init__(self, hull: ConvexHull, clearance: float, first_clearance: float,
                 avoid: np.ndarray | None, avoid_radius_m: float) -> None:
        self.hull, self.avoid, self.avoid_radius_m = hull, avoid, avoid_radius_m
        self.clearances = (first_clearance, clearance)
        # by (id(part), which clearance): every part stays alive in .parts; a part may be
        # shared by searches and by two places of one search (:func:`_solve`'s cache)
        self.verdict: dict[tuple[int, int], bool] = {}
        self.parts: list[DubinsPath] = []
        self.grid = (AvoidGrid(avoid, avoid_radius_m, CLEARANCE_SPACING_M)
                     if avoid is not None and len(avoid) else None)

    def screen(self, parts: list[DubinsPath], j: int) -> list[bool]:
        """Whether each part (the path's ``j``-th) may be clear; the rejected are known
        to fail (the exact test is not run for them)."""
        ok = may_be_clear(parts, self.hull, self.clearances[min(j, 1)], CLEARANCE_SPACING_M)
        if self.grid is not None and ok.any():  # and the obstacles, for the parts left
            ok[ok] = may_keep_away([p for p, fine in zip(parts, ok, strict=True) if fine],
                                   self.grid)
        for part, fine in zip(parts, ok, strict=True):
            if not fine:
                self.parts.append(part)
                self.verdict[(id(part), min(j, 1))] = False
        return ok.tolist()

    def clear(self, parts: tuple[DubinsPath, ...]) -> bool:
        """Whether every part of a candidate keeps its clearance (exact)."""
        for j, part in enumerate(parts):
            key = (id(part), min(j, 1))
            if key not in self.verdict:
                self.parts.append(part)
                if self.grid is not None and not may_keep_away([part], self.grid)[0]:
                    self.verdict[key] = False  # (certainly too close to an obstacle)
                    return False
                self.verdict[key] = _path_clear(part, self.hull, self.clearances[min(j, 1)],
                                                self.avoid, self.avoid_radius_m)
            if not self.verdict[key]:
                return False
        return True


def _solve(cache: dict | None, start: np.ndarray, end: np.ndarray,
           radius_m: float) -> list[DubinsPath]:
    """:func:`dubins_all`, remembered in ``cache`` (if given) by the exact inputs: the
    searches of one re-plan solve the same parts again (a vessel's alternative path search
    after its first; the via -> standoff parts of every search for one target)."""
    if cache is None:
        return dubins_all(start, end, radius_m)
    key = (start.tobytes(), end.tobytes(), radius_m)
    hit = cache.get(key)
    if hit is None:
        hit = cache[key] = dubins_all(start, end, radius_m)
    return hit


def _candidates(
    pose: np.ndarray,
    offs: list[float],
    standoffs: list[np.ndarray],
    vias: list[np.ndarray],
    radius_m: float,
    check: _Clearance,
    cache: dict | None = None,
) -> list[tuple[float, tuple[DubinsPath, ...], float]]:
    """Candidate paths ``(length, Dubins parts, terminal run)``, shortest first: Dubins to
    each standoff pose, and via each via pose that could still beat the shortest clear
    direct one. A via candidate with a part the screen rejects is left out (it could not be
    chosen; the order of the others is the same), and so are the via -> standoff parts of
    a via none of whose pose -> via parts may be clear (they are not solved)."""
    cand: list[tuple[float, tuple[DubinsPath, ...], float]] = []
    first_parts = [_solve(cache, pose, so, radius_m)[:4] for so in standoffs]
    for o, parts in zip(offs, first_parts, strict=True):
        cand.extend((p.length_m + o, (p,), o) for p in parts)
    cand.sort(key=lambda c: c[0])
    if cand and not check.clear(cand[0][1]):  # (the shortest is usually clear: no screen)
        check.screen([p for parts in first_parts for p in parts], 0)
    # the shortest clear direct candidate bounds the rest: a path via a pose is at least as
    # long as the straight lines through it, so a via whose straight-line bound is not
    # shorter cannot win (ties go to direct candidates, listed first) and is not solved
    best_direct = next((c[0] for c in cand if check.clear(c[1])), math.inf)
    a_by_via: list[tuple[np.ndarray, list[DubinsPath]]] = []
    for via in vias:
        bound = math.hypot(via[0] - pose[0], via[1] - pose[1]) + min(
            math.hypot(so[0] - via[0], so[1] - via[1]) + o
            for o, so in zip(offs, standoffs, strict=True))
        if bound < best_direct and (a_parts := _solve(cache, pose, via, radius_m)[:3]):
            a_by_via.append((via, a_parts))
    ok = iter(check.screen([pa for _, a_parts in a_by_via for pa in a_parts], 0))
    live = [(via, kept) for via, a_parts in a_by_via
            if (kept := [pa for pa in a_parts if next(ok)])]
    b_by_via = [[_solve(cache, via, so, radius_m)[:3] for so in standoffs] for via, _ in live]
    ok = iter(check.screen([pb for bs in b_by_via for b in bs for pb in b], 1))
    for (_, a_parts), bs in zip(live, b_by_via, strict=True):
        for o, b_parts in zip(offs, bs, strict=True):
            b_kept = [pb for pb in b_parts if next(ok)]
            cand.extend((pa.length_m + pb.length_m + o, (pa, pb), o)
                        for pa in a_parts for pb in b_kept)
    cand.sort(key=lambda c: c[0])
    return cand


def plan_docking_path(
    pose_world: np.ndarray,
    target_world: np.ndarray,
    hull: ConvexHull,
    radius_m: float,
    config: EngagementConfig,
    avoid_points: np.ndarray | None = None,
    avoid_radius_m: float = 0.0,
    cache: dict | None = None,
) -> _Path | None:
    """Shortest candidate path (Dubins to a standoff pose, optionally via one pose beside the
    hull, then a straight terminal run) whose Dubins part keeps the hull clearance (and, if
    given, ``avoid_radius_m`` from ``avoid_points``: other vessels, for an alternative path
    when the fleet schedule is infeasible). ``cache``: a dict the searches of one re-plan
    share, of what depends only on exact inputs (Dubins parts, terminal run lengths); the
    path is the same with or without it.

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> p = plan_docking_path(np.array([10.0, 0.0, np.pi]), np.array([1.5, 0.0, np.pi]), h,
    ...                       1.6, EngagementConfig())
    >>> round(p.length_m, 3), p.xy[-1].round(6).tolist()  # straight in
    (8.5, [1.5, 0.0])
    """
    pose = np.asarray(pose_world, float)
    tgt = np.asarray(target_world, float)
    clearance = config.hull_clearance_m
    if avoid_points is not None and len(avoid_points):
        avoid = np.asarray(avoid_points, float).reshape(-1, 2)
        avoid = avoid[np.linalg.norm(avoid - pose[:2], axis=1) > avoid_radius_m]
    else:
        avoid = None
    sd0 = float(hull.signed_distance_m(pose[:2]))
    first_clearance = min(clearance, sd0 - 0.02)  # a new pass may start inside the margin
    if first_clearance < 0.0:
        return None
    okey = ("offsets", tgt.tobytes(), hull.vertices_m.tobytes(), clearance,
            config.standoff_distances_m)
    offs = None if cache is None else cache.get(okey)
    if offs is None:
        offs = _standoff_offsets_m(tgt, hull, clearance, config.standoff_distances_m)
        if cache is not None:
            cache[okey] = offs
    if not offs:
        return None
    out = -_unit(float(tgt[2]))
    standoffs = [np.array([*(tgt[:2] + o * out), tgt[2]]) for o in offs]
    vias = _via_poses(hull, clearance, config.via_offsets_m)

    check = _Clearance(hull, clearance, first_clearance, avoid, avoid_radius_m)
    path = _first_clear(_candidates(pose, offs, standoffs, vias, radius_m, check, cache),
                        check, pose, tgt, hull, config)
    if path is None and config.via_poses_max >= 2:
        path = _first_clear(
            _two_via_candidates(pose, offs, standoffs, vias, radius_m, check, cache), check,
            pose, tgt, hull, config)
    return path


def _first_clear(
    cand: list[tuple[float, tuple[DubinsPath, ...], float]], check: _Clearance,
    pose: np.ndarray, tgt: np.ndarray, hull: ConvexHull, config: EngagementConfig,
) -> _Path | None:
    """The first clear candidate, sampled as a path (and its terminal run), or None."""
    for _, parts, o in cand:
        if check.clear(parts):
            segs = [sg for part in parts for sg in part.segments] + [(0.0, o)]
            s, xy, psi, kap = sample_segments(pose, segs, config.path_spacing_m)
            xy[-1] = tgt[:2]  # exact end (round-off)
            desc = " + ".join(p.word for p in parts) + f" + S{o:.2f}"
            back = min(stop_back_m(tgt, hull, config), 0.5 * o) if o > 0 else 0.0
            return _Path(s, xy, np.unwrap(psi), kap, float(s[-1] - o), desc, back)
    return None


def _two_via_candidates(
    pose: np.ndarray,
    offs: list[float],
    standoffs: list[np.ndarray],
    vias: list[np.ndarray],
    radius_m: float,
    check: _Clearance,
    cache: dict | None = None,
) -> list[tuple[float, tuple[DubinsPath, ...], float]]:
    """Candidates pose -> via -> another via -> standoff (``via_poses_max = 2``: round two
    corners of the hull), shortest first; each stage solved only from the via poses the
    screen leaves reachable by the stage before."""
    first = _screened(check, {i: _solve(cache, pose, via, radius_m)[:3]
                              for i, via in enumerate(vias)}, 0)
    middle = _screened(check, {(i, j): _solve(cache, vias[i], vias[j], radius_m)[:3]
                               for i in first for j in range(len(vias)) if j != i}, 1)
    last = _screened(check, {(j, k): _solve(cache, vias[j], so, radius_m)[:3]
                             for j in sorted({j for _, j in middle})
                             for k, so in enumerate(standoffs)}, 1)
    cand: list[tuple[float, tuple[DubinsPath, ...], float]] = [
        (pa.length_m + pm.length_m + pb.length_m + offs[k], (pa, pm, pb), offs[k])
        for (i, j), pms in middle.items() for k in range(len(offs)) for pb in last.get((j, k), [])
        for pa in first[i] for pm in pms]
    cand.sort(key=lambda c: c[0])
    return cand


def _screened(check: _Clearance, groups: dict, j: int) -> dict:
    """Per key, the parts (a path's ``j``-th) the screen leaves (one batch; keys with none
    left are dropped)."""
    flat = [p for parts in groups.values() for p in parts]
    ok = iter(check.screen(flat, j))
    kept = {key: [p for p in parts if next(ok)] for key, parts in groups.items()}
    return {key: parts for key, parts in kept.items() if parts}
