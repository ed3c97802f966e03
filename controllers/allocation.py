"""Thrust allocation: pseudo-inverse, null-space redistribution (eq. 7, NOTES P15) and
uniform scaling (eq. 8, NOTES P16).

Thrust limits are per vessel: tau_i in [-reverse_limit_n[i], +forward_limit_n[i]]
(NOTES P2: tau > 0 pushes along the thrust angle, tau < 0 pulls).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# the ufunc np.clip calls (numpy/_core/_methods.py): the same values, without np.clip's
# Python-level dispatch (~4 us a call, 50 calls a tick at 240 vessels)
_CLIP = getattr(getattr(np, "_core", None), "umath", np).clip


@dataclass(frozen=True)
class AllocationResult:
    """What an allocator chose for one demand.

    ``thrust_n`` is what is applied (within limits); ``raw_thrust_n`` the unconstrained
    J+ A; ``scale`` the factor s with J thrust = s A (1 when the demand is met).
    """

    thrust_n: np.ndarray
    scale: float
    raw_thrust_n: np.ndarray
    iterations: int = 0
    method: str = ""
    extra: dict = field(default_factory=dict)


def pseudo_inverse(J: np.ndarray) -> np.ndarray:
    """J+ = J^T (J J^T)^-1 (eq. 7); for a J without full row rank (J J^T singular: e.g. the
    vessels left after a loss all push along one line) the Moore-Penrose pseudo-inverse,
    which eq. 7's formula equals at full rank: the least-squares thrust, never a crash.

    >>> (pseudo_inverse(np.array([[1.0, 1.0]])) * 2).tolist()
    [[1.0], [1.0]]
    >>> pseudo_inverse(np.array([[1.0], [0.0], [0.0]])).tolist()  # one thruster, rank 1
    [[1.0, 0.0, 0.0]]
    """
    try:
        Jp = J.T @ np.linalg.inv(J @ J.T)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(J)
    # nearly singular J J^T inverts to garbage instead of raising: J J+ is then not I
    if not np.allclose(J @ Jp, np.eye(J.shape[0]), atol=1e-6):
        return np.linalg.pinv(J)
    return Jp


def null_space_projector(J: np.ndarray) -> np.ndarray:
    """I - J+ J: thrust changes that leave the body acceleration unchanged (eq. 7).

    Four vessels, two pairs: only opposite changes within the second pair are invisible.

    >>> J = np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0], [1.0, -1.0, 0.0, 0.0]]) / 100
    >>> (null_space_projector(J).round(6) + 0.0).tolist()
    [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5, -0.5], [0.0, 0.0, -0.5, 0.5]]
    """
    return np.eye(J.shape[1]) - pseudo_inverse(J) @ J


# from this many vessels on, the redistribution applies the projector as v - J+ (J v) (two
# 3 x n products) instead of the n x n matrix (n^2 products): equal in exact arithmetic, not
# in the last bits (~1e-12 relative); below it the matrix form is kept, bit for bit what it
# was (50 iterations, CPU us, matrix / factored: 64 vessels 407 / 361, 96: 454 / 372,
# 240: 876 / 402)
FACTORED_PROJECTOR_MIN_VESSELS = 96


@dataclass(frozen=True)
class AllocationMatrices:
    """What the allocators use of one J (:func:`allocation_matrices`): J (3 x n), J+ (n x 3)
    and the projector I - J+ J (n x n; None from FACTORED_PROJECTOR_MIN_VESSELS vessels on
    if J has rank 3: it is then applied as v - J+ (J v))."""

    jacobian: np.ndarray
    pinv: np.ndarray
    projector: np.ndarray | None


def allocation_matrices(J: np.ndarray) -> AllocationMatrices:
    """J+ and the null-space projector of eq. (7), made once per J.

    >>> m = allocation_matrices(np.array([[1.0, 1.0]]))
    >>> (m.pinv * 2).tolist(), (m.projector * 2).tolist()
    ([[1.0], [1.0]], [[1.0, -1.0], [-1.0, 1.0]])
    """
    Jp = pseudo_inverse(J)
    n = J.shape[1]
    # factored only where J J+ = I (rank 3): without it the redistribution has no fixed
    # point to settle on, its v grows, and the two forms drift apart
    if n >= FACTORED_PROJECTOR_MIN_VESSELS and np.allclose(J @ Jp, np.eye(J.shape[0]),
                                                           atol=1e-6):
        return AllocationMatrices(J, Jp, None)
    return AllocationMatrices(J, Jp, np.eye(n) - Jp @ J)


def clip_thrust(
    thrust_n: np.ndarray, forward_limit_n: np.ndarray, reverse_limit_n: np.ndarray
) -> np.ndarray:
    """Each thrust clipped into its own [-reverse, +forward] interval.

    >>> clip_thrust(np.array([600.0, -500.0, 100.0]), np.full(3, 500.0), np.full(3, 300.0))
    array([ 500., -300.,  100.])
    """
    return np.clip(thrust_n, -np.asarray(reverse_limit_n), np.asarray(forward_limit_n))


def uniform_thrust_scale(
    thrust_n: np.ndarray,
    forward_limit_n: np.ndarray,
    reverse_limit_n: np.ndarray,
    *,
    literal_max: bool = False,
) -> float:
    """Eq. (8): the common factor S that brings violating thrusts within their limits.

    Over the units whose thrust exceeds its limit, the ratios limit/|tau| are taken;
    NOTES P16: S = min of them (every thrust then fits). ``literal_max=True`` gives the
    paper's printed max, which can leave a thrust over its limit. S = 1 if none violate.

    >>> uniform_thrust_scale(np.array([1000.0, -600.0, 100.0]),
    ...                      np.array([500.0, 500.0, 500.0]), np.array([300.0, 300.0, 300.0]))
    0.5
    >>> uniform_thrust_scale(np.array([1000.0, -600.0]), np.array([500.0, 500.0]),
    ...                      np.array([300.0, 400.0]), literal_max=True)
    0.6666666666666666
    """
    tau = np.asarray(thrust_n, dtype=float)
    limit = np.where(tau >= 0, np.asarray(forward_limit_n), np.asarray(reverse_limit_n))
    violating = np.abs(tau) > limit
    if not np.any(violating):
        return 1.0
    ratios = limit[violating] / np.abs(tau[violating])
    return float(np.max(ratios) if literal_max else np.min(ratios))


def allocate_pinv_scaled(
    J: np.ndarray,
    demand_body: np.ndarray,
    forward_limit_n: np.ndarray,
    reverse_limit_n: np.ndarray,
    *,
    matrices: AllocationMatrices | None = None,
) -> AllocationResult:
    """Plain pseudo-inverse J+ A, then the uniform scale of eq. (8); ``matrices``: J's
    :func:`allocation_matrices`, if already made (the same J+).

    >>> J = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 0.0]]) / 100.0
    >>> r = allocate_pinv_scaled(J, np.array([10.0, 0.0, 0.0]), np.full(3, 400.0),
    ...                          np.full(3, 400.0))
    >>> r.thrust_n.round(6).tolist(), r.scale
    ([400.0, 400.0, 0.0], 0.8)
    """
    Jp = pseudo_inverse(J) if matrices is None else matrices.pinv
    raw = Jp @ np.asarray(demand_body, dtype=float)
    s = uniform_thrust_scale(raw, forward_limit_n, reverse_limit_n)
    # the clip only removes floating-point residue: s already puts every thrust in range
    return AllocationResult(clip_thrust(raw * s, forward_limit_n, reverse_limit_n), s, raw, 0,
                            "pinv")


def allocate_null_space_redistribution(
    J: np.ndarray,
    demand_body: np.ndarray,
    forward_limit_n: np.ndarray,
    reverse_limit_n: np.ndarray,
    *,
    null_space_gain_K_N: float = 1.0,
    max_iterations: int = 50,
    literal_max_scale: bool = False,
    matrices: AllocationMatrices | None = None,
) -> AllocationResult:
    """Eq. (7) with the paper's redistribution (ref. [19], NOTES P15), then eq. (8).

    Iterates q_k = J+ A + K_N (I - J+ J) v_k, v_{k+1} = v_k + (clip(q_k) - q_k), starting
    from v_0 = 0, until every thrust is within limits or ``max_iterations`` is reached;
    then applies the uniform scale S. With K_N = 1, J q_k = A at every iteration.
    ``matrices``: J's :func:`allocation_matrices`, if already made (the same J+ and
    projector: a J that stays the same from tick to tick need not be inverted again).

    The pseudo-inverse asks 200 N of vessel 2 (limit 150 N); the null space moves the
    excess to vessel 3, the demand is met in full:

    >>> J = np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0], [1.0, -1.0, 0.0, 0.0]]) / 100
    >>> r = allocate_null_space_redistribution(J, np.array([8.0, 4.0, 0.0]),
    ...                                        np.array([400.0, 400.0, 150.0, 400.0]),
    ...                                        np.full(4, 400.0))
    >>> r.raw_thrust_n.round(3).tolist(), r.thrust_n.round(3).tolist(), round(r.scale, 6)
    ([400.0, 400.0, 200.0, 200.0], [400.0, 400.0, 150.0, 250.0], 1.0)
    """
    m = allocation_matrices(J) if matrices is None else matrices
    A = np.asarray(demand_body, dtype=float)
    raw = m.pinv @ A
    fwd = np.asarray(forward_limit_n, dtype=float)
    rev = np.asarray(reverse_limit_n, dtype=float)
    q, iterations = _redistribute(m, A, raw, -rev, fwd, null_space_gain_K_N,
                                  max_iterations)
    s = uniform_thrust_scale(q, fwd, rev, literal_max=literal_max_scale)
    thrust = q * s if literal_max_scale else clip_thrust(q * s, fwd, rev)  # residue only
    return AllocationResult(thrust, s, raw, iterations, "paper")


def _sure_not_converged_ss(low: np.ndarray, high: np.ndarray) -> float:
    """A bound on sum(step ** 2) over which some thrust is certainly outside its tolerance
    1e-9 (1 + |q|) (:func:`_redistribute`): a step is non-zero only where q was clipped to
    a limit L, so |q| <= B + |step| with B = max |L|, and a step over 9e-9 (1 + B) is
    over its tolerance; sum(step ** 2) > n (1e-8 (1 + B)) ** 2 means one step is (margins
    cover the rounding). inf or NaN (limits not finite): never sure."""
    if low.size == 0:
        return math.inf
    b = max(float(np.max(np.abs(low))), float(np.max(np.abs(high))))
    return low.size * (1e-8 * (1.0 + b)) ** 2


def _redistribute(m: AllocationMatrices, A: np.ndarray, raw: np.ndarray, low: np.ndarray,
                  high: np.ndarray, gain: float, max_iterations: int,
                  ) -> tuple[np.ndarray, int]:
    """The iteration of :func:`allocate_null_space_redistribution`: (q, iterations).

    Into buffers made once, the same arithmetic as q = raw + K_N (N v); d = clip(q) - q;
    done = all(|d| <= 1e-9 (1 + |q|)); v = v + d. The "done" test runs in full only when
    sum(d ** 2) does not already decide it: 0 (every d is 0: done) or finite and over
    :func:`_sure_not_converged_ss` (not done). Without the n x n projector (factored),
    with K_N = 1: :func:`_redistribute_projected`."""
    n = raw.shape[0]
    if max_iterations < 1:
        return raw, 0
    N, J, Jp = m.projector, m.jacobian, m.pinv
    if N is None and gain == 1.0:
        return _redistribute_projected(J, Jp, A, raw, low, high, max_iterations)
    v, q, nv, step, tol = np.zeros(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    w, ok = np.empty(J.shape[0]), np.empty(n, bool)
    sure = _sure_not_converged_ss(low, high)
    matmul, add, inf = np.matmul, np.add, math.inf
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007
        if N is not None:
            matmul(N, v, out=nv)
        else:  # N v = v - J+ (J v) (ndarray.dot: less dispatch than np.matmul for these)
            J.dot(v, out=w)
            Jp.dot(w, out=nv)
            np.subtract(v, nv, out=nv)
        if gain != 1.0:  # x * 1.0 is x, bit for bit
            nv *= gain
        add(raw, nv, out=q)
        _CLIP(q, low, high, out=step)
        step -= q
        ss = step.dot(step)
        if not sure < ss < inf and (ss == 0.0 or _within_tolerance(q, step, tol, ok)):
            break  # ss 0: every step 0 (a NaN or inf step makes ss NaN or inf)
        v += step
    return q, iterations


def _within_tolerance(q: np.ndarray, step: np.ndarray, tol: np.ndarray, ok: np.ndarray,
                      ) -> bool:
    """all(|step| <= 1e-9 (1 + |q|)), into the buffers ``tol`` and ``ok``."""
    np.abs(q, out=tol)
    tol += 1.0
    tol *= 1e-9
    np.less_equal(np.abs(step), tol, out=ok)
    return bool(np.count_nonzero(ok) == len(ok))


def _redistribute_projected(J: np.ndarray, Jp: np.ndarray, A: np.ndarray, raw: np.ndarray,
                            low: np.ndarray, high: np.ndarray, max_iterations: int,
                            ) -> tuple[np.ndarray, int]:
    """:func:`_redistribute` for K_N = 1 and J of rank 3 (J J+ = I), factored: with v
    gone, q_(k+1) = raw + N v_(k+1) = c_k + J+ (A - J c_k), c_k = clip(q_k) (J q_k = A),
    i.e. the clipped thrust projected back onto J q = A; the same test on d = c - q.
    Equal to the v form in exact arithmetic; the last bits differ (v grows while the
    limits bind, its N v loses them; here nothing grows)."""
    n = raw.shape[0]
    q, c, step, tol = raw.copy(), np.empty(n), np.empty(n), np.empty(n)
    w, ok = np.empty(J.shape[0]), np.empty(n, bool)
    sure = _sure_not_converged_ss(low, high)
    subtract, inf = np.subtract, math.inf
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007
        if iterations > 1:
            J.dot(c, out=w)
            subtract(A, w, out=w)
            Jp.dot(w, out=q)
            q += c
        _CLIP(q, low, high, out=c)
        subtract(c, q, out=step)
        ss = step.dot(step)
        if not sure < ss < inf and (ss == 0.0 or _within_tolerance(q, step, tol, ok)):
            break
    return q, iterations
