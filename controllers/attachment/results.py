"""What a climb produces: :class:`AttachmentResult`, and the stacked climb's rows and states.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class AttachmentResult:
    """Output of the generator: body-frame poses [x_i, y_i, theta_i] and the climb.

    For :func:`generate_attachment_poses_global` the history, iterations and initial poses
    are those of the winning climb; ``method``, ``starts`` (climbs run), ``best_start`` and
    ``final_measures`` (one per climb, index 0 = the paper climb) describe the search.
    """

    poses_body: np.ndarray
    arc_positions_m: np.ndarray
    measure_history: np.ndarray  # measure value per accepted iteration (starts at the start)
    iterations: int
    converged: bool
    restarted_spread: bool = False
    initial_poses_body: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    method: str = "paper"
    starts: int = 1
    best_start: int = 0
    final_measures: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def measure_initial(self) -> float:
        return float(self.measure_history[0])

    @property
    def measure_final(self) -> float:
        return float(self.measure_history[-1])

    @property
    def monotone(self) -> bool:
        h = self.measure_history
        return bool(np.all(np.diff(h) >= -1e-12 * np.abs(h[:-1]).clip(1e-300)))


# --- the stacked climb ---------------------------------------------------------------------
@dataclass
class _ClimbStack:
    """A stack of B finished climbs (each row one start)."""

    s: np.ndarray  # (B, n)
    poses: np.ndarray  # (B, n, 3), theta wrapped to (-pi, pi]
    history: np.ndarray  # (B, max_iterations + 1), valid up to count
    count: np.ndarray  # (B,)
    iterations: np.ndarray  # (B,)
    converged: np.ndarray  # (B,)
    initial_poses: np.ndarray  # (B, n, 3)

    @property
    def final_values(self) -> np.ndarray:
        return self.history[np.arange(len(self.count)), self.count - 1]

    def result(self, b: int, order: np.ndarray | None = None) -> AttachmentResult:
        """Row b as an AttachmentResult; ``order`` reassigns phantoms to vessels."""
        idx = np.arange(self.s.shape[1]) if order is None else np.asarray(order)
        return AttachmentResult(
            self.poses[b, idx].copy(), self.s[b, idx].copy(),
            self.history[b, : self.count[b]].copy(), int(self.iterations[b]),
            bool(self.converged[b]), False, self.initial_poses[b, idx].copy(),
        )


@dataclass
class _State:
    """Phantoms of a stack of climbs: arc lengths, edges, corners, thrust angles, points,
    the measure and the evaluator's cache for its gradient."""

    s: np.ndarray
    e: np.ndarray
    v: np.ndarray
    th: np.ndarray
    pts: np.ndarray
    value: np.ndarray
    cache: tuple

    @staticmethod
    def pick(mask: np.ndarray, a: _State, b: _State) -> _State:
        """Row-wise: rows of ``a`` where ``mask``, else rows of ``b``."""
        def sel(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return np.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y)
        cache = tuple(None if x is None else sel(x, y)
                      for x, y in zip(a.cache, b.cache, strict=True))
        return _State(sel(a.s, b.s), sel(a.e, b.e), sel(a.v, b.v), sel(a.th, b.th),
                      sel(a.pts, b.pts), sel(a.value, b.value), cache)

    def take(self, idx: np.ndarray) -> _State:
        if len(idx) == len(self.s) and (len(idx) == 0 or (idx[0] == 0 and idx[-1] == len(idx) - 1
                                                          and np.all(np.diff(idx) == 1))):
            return self  # every row, in order (read-only use)
        cache = None if self.cache is None else tuple(
            None if a is None else a[idx] for a in self.cache)
        return _State(self.s[idx], self.e[idx], self.v[idx], self.th[idx], self.pts[idx],
                      self.value[idx], cache)

    def put_mask(self, mask: np.ndarray, other: _State, other_mask: np.ndarray) -> None:
        """Rows ``mask`` of self become rows ``other_mask`` of other (equal counts)."""
        if not mask.any():
            return
        if mask.all() and other_mask.all() and len(other.s) == len(self.s):
            self.s, self.e, self.v, self.th = other.s, other.e, other.v, other.th
            self.pts, self.value, self.cache = other.pts, other.value, other.cache
            return
        self.s[mask], self.e[mask], self.v[mask] = (other.s[other_mask], other.e[other_mask],
                                                    other.v[other_mask])
        self.th[mask], self.pts[mask] = other.th[other_mask], other.pts[other_mask]
        self.value[mask] = other.value[other_mask]
        for mine, theirs in zip(self.cache, other.cache, strict=True):
            if mine is not None:
                mine[mask] = theirs[other_mask]

    def put(self, idx: np.ndarray, other: _State) -> None:
        if len(idx) == 0:
            return
        if len(idx) == len(self.s) == len(other.s) and np.all(idx == np.arange(len(idx))):
            self.s, self.e, self.v, self.th = other.s.copy(), other.e.copy(), other.v.copy(), \
                other.th.copy()
            self.pts, self.value = other.pts.copy(), other.value.copy()
            self.cache = tuple(None if a is None else a.copy() for a in other.cache)
            return
        self.s[idx], self.e[idx], self.v[idx] = other.s, other.e, other.v
        self.th[idx], self.pts[idx], self.value[idx] = other.th, other.pts, other.value
        if self.cache is None:
            self.cache = tuple(None if a is None else np.zeros((len(self.s),) + a.shape[1:])
                               for a in other.cache)
        for mine, theirs in zip(self.cache, other.cache, strict=True):
            if mine is not None:
                mine[idx] = theirs
