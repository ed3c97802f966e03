"""Exact thrust allocation: the largest achievable fraction of the demand, then least norm.

This is an exact allocator (beyond the paper; compare eq. 8). Eq. (8) shrinks one
pseudo-inverse thrust vector uniformly until it fits (NOTES P16), and the null-space
redistribution (NOTES P15) only tries to get there first. Here we solve the problem they
approximate: for a body-frame demand A, among all thrusts inside every vessel's own limits
``tau_i in [-reverse_limit_n[i], +forward_limit_n[i]]`` find

1. the largest s in [0, 1] such that J q = s A (the direction of the demand is kept), and
2. among those thrusts the one of least 2-norm.

How (pure numpy, nothing from scipy in the control path):

* Rows of J are normalised and whitened (inline 3x3 Cholesky of the Gram matrix; an SVD
  when J is rank deficient or not well conditioned), so the constraints read M q = s a
  with M having orthonormal rows. J+ A = M^T a; if it fits the box, s = 1 and q = J+ A.
* The reachable accelerations form a zonotope Z = {M q : q in box}. The largest s with
  s a in Z (ignoring s <= 1) is, by LP duality, min h(y) over the plane y . a = 1, where
  h(y) = sum_i max(hi_i y.g_i, lo_i y.g_i) is the support function of Z (g_i = column i).
  h is convex, piecewise linear, with kinks on the lines y . g_i = 0. We walk the vertices
  of that line arrangement: a dual simplex on the 3-row LP, a vertex being the basis
  {s, i, j}, whose two basic thrusts and s come from three dot products. If a basic thrust
  is outside its box we move along the other basic line to the exact minimiser of h on
  it (a long step: every breakpoint crossed flips a thrust to its other bound). Every step
  strictly lowers h, so the walk stops, exactly, at the optimum; degenerate vertices (more
  than two lines through them, e.g. identical vessels) switch to a walk that tests every
  line through the vertex. Where it starts: with up to 18 vessels h is evaluated at every
  vertex of the arrangement at once (one vectorised pass, max(hi b, lo b) as
  ((hi + lo) b + (hi - lo) |b|) / 2, two matrix products), which *is* the optimum, so the
  walk only confirms it; with more, at the 153 vertices of the 18 lines nearest to
  y = a / |a|^2 (where beta = J+ A / |a|^2, already computed), whose best is the optimum
  in most cases and otherwise 1-2 steps from it. Before that (more than 18 vessels),
  h(a / |a|^2) < 1 (three numpy calls) shows most saturated demands to be saturated; the
  others are tried as reachable first (a few Newton steps of the least-norm solve below).
* Thrusts whose line misses the optimal vertex sit at the bound given by sign(y . g_i) in
  every solution reaching s*; at a non-degenerate vertex the other two are then fixed
  too, otherwise they solve a small least-norm problem on the facet. If s* >= 1 (or the
  candidate vertices say the demand is probably reachable, tried first) the least-norm problem
  min |q|^2, M q = a, box is solved: a semismooth Newton method on its dual
  (q = clip(M^T lambda), lambda in 3 dimensions) with an exact line search, checked to the
  KKT conditions, and an exact primal active-set method as the fallback.
* Many demands for one swarm: :func:`allocate_optimal_batch` computes Z's facets once
  (one per pair of vessels and sign) and every demand's s_free as the gauge of Z, then the
  facet thrusts and a batched Newton solve for the reachable ones (demands it cannot
  settle that way go through :func:`allocate_optimal`).

>>> import numpy as np
>>> J = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 0.0]]) / 100.0
>>> r = allocate_optimal(J, np.array([10.0, 0.0, 0.0]), np.full(3, 400.0), np.full(3, 400.0))
>>> (r.thrust_n.round(6) + 0.0).tolist(), round(r.scale, 12), r.method
([400.0, 400.0, 0.0], 0.8, 'optimal')
>>> r = allocate_optimal(J, np.array([4.0, 0.0, 0.0]), np.full(3, 400.0), np.full(3, 400.0))
>>> r.thrust_n.round(6).tolist(), r.scale
([200.0, 200.0, 0.0], 1.0)
"""

from controllers.allocation_optimal.batch import BatchAllocation, allocate_optimal_batch
from controllers.allocation_optimal.solve import allocate_optimal

__all__ = ["BatchAllocation", "allocate_optimal", "allocate_optimal_batch"]
