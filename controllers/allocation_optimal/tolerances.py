"""Tolerances and size thresholds shared by the exact allocator's parts.
"""

from __future__ import annotations

_RANK_TOL = 1e-10  # singular values of the row-normalised J below this (relative) are zero


_RANGE_TOL = 1e-9  # demand component outside range(J) (relative) that makes s = 0


_ON_LINE_TOL = 1e-11  # |cos(y, g_i)| below this: vessel i lies on the facet


_SLOPE_TOL = 1e-12  # relative directional-derivative tolerance at a vertex


_KKT_TOL = 1e-12  # relative residual of M q = s a accepted as exact


_ALL_PAIRS_MAX = 18  # up to this many vessels every vertex of the LP is evaluated at once


_CANDIDATE_LINES = 18  # otherwise the vertices of this many lines near the guess are
