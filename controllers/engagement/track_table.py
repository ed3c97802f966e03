"""What the fleet tracker reads of the plans every tick, as fleet-wide arrays built once per
set of plans (:class:`TrackTable`), and the searches and interpolations on them that
reproduce ``np.searchsorted`` / ``np.interp`` on each vessel's own arrays, for all vessels
in one numpy pass (issue 12: no per-vessel Python in the tick).

Every value is the one the per-vessel call computes (same bracket, same formula in the same
order): equal floats, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.engagement.docking_paths import _Plan


def _unbuilt() -> None:
    """What a pickled :class:`TrackTable` unpickles to: nothing (a cache, rebuilt on use)."""
    return None


@dataclass(frozen=True, eq=False)
class TrackTable:
    """Per vessel's plan (``plans``, None: no plan), concatenated over the fleet: the path's
    samples (arc length, points, heading), each sample's segment to the next (``abx``,
    ``aby``, and its squared length at least 1e-18), the path's length, stop-back and
    terminal run, the schedule's knots and the plan's target; ``start`` / ``count`` index
    each vessel's rows. Not pickled (a cache: a state sent to a planner process carries
    only the plans)."""

    plans: tuple[_Plan | None, ...]
    s: np.ndarray  # (p,)
    x: np.ndarray  # (p,)
    y: np.ndarray  # (p,)
    psi: np.ndarray  # (p,)
    abx: np.ndarray  # (p,) sample i -> i + 1 (zero after a path's last sample)
    aby: np.ndarray  # (p,)
    ab2: np.ndarray  # (p,)
    start: np.ndarray  # (n,) int
    count: np.ndarray  # (n,) int (0: no plan)
    length_m: np.ndarray  # (n,)
    stop_back_m: np.ndarray  # (n,)
    s_terminal: np.ndarray  # (n,)
    sched_t: np.ndarray  # (q,)
    sched_s: np.ndarray  # (q,)
    sched_start: np.ndarray  # (n,) int
    sched_count: np.ndarray  # (n,) int
    target: np.ndarray  # (n, 3) the target each plan was made for (nan: no plan)

    def __reduce__(self) -> tuple:
        return _unbuilt, ()

    @staticmethod
    def build(plans: tuple[_Plan | None, ...]) -> TrackTable:
        """The table of ``plans`` (one row group per vessel, empty for None).

        >>> from controllers.engagement.docking_paths import _Path
        >>> p = _Path(np.array([0.0, 1.0, 3.0]), np.array([[0, 0], [1, 0], [3, 0.0]]),
        ...           np.zeros(3), np.zeros(3), 1.0, "line")
        >>> tb = TrackTable.build((None, _Plan(p, np.zeros(3), np.array([0.0, 2.0]),
        ...                                     np.array([0.0, 3.0]))))
        >>> tb.start.tolist(), tb.count.tolist(), tb.ab2.tolist(), tb.length_m.tolist()
        ([0, 0], [0, 3], [1.0, 4.0, 1e-18], [nan, 3.0])
        """
        real = [p for p in plans if p is not None]
        paths = [p.path for p in real]
        count = np.array([0 if p is None else len(p.path.s) for p in plans], int)
        sched_count = np.array([0 if p is None else len(p.sched_t) for p in plans], int)
        start = np.cumsum(count) - count

        def cat(parts: list[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
            return np.concatenate(parts) if parts else np.zeros(shape)

        x = cat([q.xy[:, 0] for q in paths], (0,))
        y = cat([q.xy[:, 1] for q in paths], (0,))
        # each sample's segment to the next, the last of each path zero: one subtraction
        # over the whole fleet (the same element-wise differences as path by path)
        abx, aby = np.zeros_like(x), np.zeros_like(y)
        if len(x):
            np.subtract(x[1:], x[:-1], out=abx[:-1])
            np.subtract(y[1:], y[:-1], out=aby[:-1])
            ends = (start + count - 1)[count > 0]
            abx[ends] = 0.0
            aby[ends] = 0.0
        nan = float("nan")
        has = np.array([p is not None for p in plans], bool)
        per_plan = np.full((len(plans), 3), nan)  # length, stop-back, terminal start
        target = np.full((len(plans), 3), nan)
        if real:
            per_plan[has] = [(q.length_m, q.stop_back_m, q.s_terminal) for q in paths]
            target[has] = np.array(
                [np.asarray(p.target, float) for p in real], float).reshape(len(real), 3)
        return TrackTable(
            plans=plans, s=cat([q.s for q in paths], (0,)), x=x, y=y,
            psi=cat([q.psi for q in paths], (0,)), abx=abx, aby=aby,
            ab2=np.maximum(abx * abx + aby * aby, 1e-18), start=start, count=count,
            length_m=per_plan[:, 0].copy(), stop_back_m=per_plan[:, 1].copy(),
            s_terminal=per_plan[:, 2].copy(),
            sched_t=cat([np.asarray(p.sched_t, float) for p in real], (0,)),
            sched_s=cat([np.asarray(p.sched_s, float) for p in real], (0,)),
            sched_start=np.cumsum(sched_count) - sched_count, sched_count=sched_count,
            target=target)

    def fits(self, plans: tuple[_Plan | None, ...]) -> bool:
        """Built for exactly these plan objects."""
        return self.plans == plans  # the plans compare by identity


def search_rows(a: np.ndarray, lo: np.ndarray, hi: np.ndarray, q: np.ndarray, *,
                right: bool) -> np.ndarray:
    """Per row, ``lo + np.searchsorted(a[lo:hi], q, side)`` (``a`` sorted within each
    ``lo .. hi``; a nan query sorts last, as in ``np.searchsorted``): a binary search of all
    rows at once.

    >>> a = np.array([0.0, 1.0, 1.0, 2.0, 5.0, 6.0])
    >>> lo, hi = np.array([0, 0, 4, 4]), np.array([4, 4, 6, 6])
    >>> search_rows(a, lo, hi, np.array([1.0, 1.0, 9.0, np.nan]), right=False).tolist()
    [1, 1, 6, 6]
    >>> search_rows(a, lo, hi, np.array([1.0, -1.0, 5.0, 5.5]), right=True).tolist()
    [3, 0, 5, 5]
    """
    pos = np.asarray(lo, np.int64).copy()
    hi = np.asarray(hi, np.int64)
    if not len(pos):
        return pos
    nan = np.isnan(q)
    if nan.any():  # a nan sorts last: the row's end
        pos = np.where(nan, hi, pos)
    last = max(0, len(a) - 1)
    # pos moves on by each power of two (largest first) while the sample that step ends
    # at is still before q: the count of samples before q, in log2(width) passes
    step = 1 << max(0, int(np.max(hi - pos, initial=0)).bit_length() - 1)
    while step and len(a):
        probe = pos + (step - 1)
        v = a[np.minimum(probe, last)]
        before = (v <= q) if right else (v < q)
        pos = np.where(before & (probe < hi), pos + step, pos)
        step >>= 1
    return pos


def interp_rows(xp: np.ndarray, fp: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray,
                right: np.ndarray) -> np.ndarray:
    """Per row, ``np.interp(x, xp[lo:hi], fp[lo:hi], right=right)`` (the left value the
    first knot's), computed as numpy's own loop does: the last knot at or before ``x``,
    its value there or at the last knot, else ``slope * (x - x_j) + f_j`` (a nan ``x``:
    nan, or the value of a single knot).

    >>> xp, fp = np.array([0.0, 1.0, 0.0, 2.0, 2.0, 4.0]), np.array([0.0, 1.0, 5, 6, 7, 9.0])
    >>> lo, hi = np.array([0, 2, 2, 2, 2]), np.array([2, 6, 6, 6, 6])
    >>> got = interp_rows(xp, fp, lo, hi, np.array([0.25, -1.0, 2.0, 3.0, 5.0]), np.full(5, 9.5))
    >>> got.tolist() == [float(np.interp(q, xp[a:b], fp[a:b], right=9.5))
    ...                  for q, a, b in zip([0.25, -1.0, 2.0, 3.0, 5.0], lo, hi)]
    True
    """
    r = search_rows(xp, lo, hi, np.where(np.isnan(x), -np.inf, x), right=True)
    last = hi - 1
    jc = np.clip(r - 1, lo, last)
    j1 = np.minimum(jc + 1, last)
    xj, fj, f1 = xp[jc], fp[jc], fp[j1]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (f1 - fj) / (xp[j1] - xj)
        mid = slope * (x - xj) + fj
        alt = slope * (x - xp[j1]) + f1
    alt = np.where(np.isnan(alt) & (fj == f1), fj, alt)
    mid = np.where(np.isnan(mid), alt, mid)
    out = np.where((jc == last) | (xj == x), fj, mid)
    out = np.where(x > xp[last], right, out)
    out = np.where(r == lo, fp[lo], out)
    return np.where(np.isnan(x) & (hi - lo > 1), x, out)  # one knot: numpy gives its value
