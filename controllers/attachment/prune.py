"""Early pruning of a stack of climbs (issue 12: the global method's many starts on large
fleets): which rows of a stacked climb stop before they converge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Prune:
    """Every ``every`` iterations a row whose measure is below ``fraction`` of the stack's
    best stops; at the first check (iteration ``every``) also every row outside the ``keep``
    best (0: no such cut).

    >>> p = Prune(25, 0.9, keep=2)
    >>> p.stops(25, np.array([1.0, 3.0, 2.0, 2.9]), 3.0).tolist()
    [True, False, True, False]
    >>> p.stops(50, np.array([1.0, 3.0, 2.0, 2.9]), 3.0).tolist()
    [True, False, True, False]
    >>> Prune(25, 0.9).stops(25, np.array([1.0, 3.0, 2.0, 2.9]), 3.0).tolist()
    [True, False, True, False]
    >>> Prune(25, 0.5, keep=3).stops(25, np.array([1.0, 3.0, 2.0, 2.9]), 3.0).tolist()
    [True, False, False, False]
    """

    every: int
    fraction: float
    keep: int = 0
    cap: int = 0

    def stops(self, k: int, values: np.ndarray, best: float) -> np.ndarray:
        """Which rows (measures ``values``, the stack's best so far ``best``) stop at
        iteration k (a multiple of ``every``)."""
        stop = values < self.fraction * best
        if k == self.every and 0 < self.keep < len(values):
            stop |= values < np.sort(values)[-self.keep]
        if 0 < self.cap <= k:
            stop[:] = True
        return stop
