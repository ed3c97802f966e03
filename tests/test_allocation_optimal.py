"""The exact allocator (controllers/allocation_optimal/) against independent references.

* the largest scale s: scipy's HiGHS LP on a row- and column-scaled problem;
* the least norm: brute force over every active set (small n, exact) and a local search
  by SLSQP from our answer (larger n, one-sided: nothing feasible is shorter);
* closed-form cases (symmetric arrangements, duplicated vessels, rank-deficient J);
* a hypothesis property: limits never exceeded, and never worse than eq. (8) alone
  (pinv + scale) or the paper's redistribution (NOTES P15, P16).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog, minimize

from controllers.allocation import (
    allocate_null_space_redistribution,
    allocate_pinv_scaled,
    pseudo_inverse,
)
from controllers.allocation_optimal import allocate_optimal, allocate_optimal_batch
from controllers.attachment import DEFAULT_ACHIEVABLE_CONE_RAD
from controllers.capability import thrust_jacobian

# --- references -------------------------------------------------------------------------


def highs_scale(J: np.ndarray, A: np.ndarray, fwd: np.ndarray, rev: np.ndarray) -> float:
    """max s in [0, 1] with J q = s A, -rev <= q <= fwd, by HiGHS on a well-scaled LP.

    Columns: q = span * u (u in [-rev/span, fwd/span]); rows: divided by their norms, so
    the 1/m and r/I_z rows are comparable; s = t / sigma with a unit-norm column for t.
    """
    n = J.shape[1]
    span = fwd + rev
    Jc = J * span
    rn = np.linalg.norm(Jc, axis=1)
    keep = rn > 0
    if np.any(~keep & (A != 0)):
        return 0.0  # a demanded component no thruster produces
    Js = Jc[keep] / rn[keep, None]
    As = A[keep] / rn[keep]
    sigma = float(np.linalg.norm(As))
    if sigma == 0.0:
        return 1.0
    A_eq = np.hstack([Js, -(As / sigma)[:, None]])
    c = np.zeros(n + 1)
    c[-1] = -1.0
    bounds = [(-r / s, f / s) for f, r, s in zip(fwd, rev, span, strict=True)] + [(0.0, sigma)]
    res = linprog(
        c,
        A_eq=A_eq,
        b_eq=np.zeros(A_eq.shape[0]),
        bounds=bounds,
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    if res.status != 0:
        raise AssertionError(f"reference LP failed: status {res.status}: {res.message}")
    return float(res.x[-1] / sigma)


def brute_force_least_norm(
    J: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float = 1e-9
) -> np.ndarray:
    """min |q| s.t. J q = b, lo <= q <= hi by trying every (lower, upper, free) pattern.

    The optimum is the least-norm point of the affine set its own active set defines, so
    the shortest feasible candidate over all 3^n patterns is the exact answer.
    """
    n = J.shape[1]
    W = np.linalg.norm(J, axis=1)
    Jw, bw = J / W[:, None], b / W
    scale = max(float(np.max(hi)), float(-np.min(lo)))
    best, best_norm = None, math.inf
    for pattern in itertools.product((0, 1, 2), repeat=n):
        pat = np.array(pattern)
        q = np.where(pat == 0, lo, hi).astype(float)
        free = pat == 2
        rhs = bw - Jw[:, ~free] @ q[~free]
        if free.any():
            qf = np.linalg.lstsq(Jw[:, free], rhs, rcond=None)[0]
            q[free] = qf
            resid = Jw[:, free] @ qf - rhs
        else:
            resid = rhs
        if np.linalg.norm(resid) > tol * scale * np.linalg.norm(Jw):
            continue
        if np.any(q > hi + tol * scale) or np.any(q < lo - tol * scale):
            continue
        nq = float(np.linalg.norm(q))
        if nq < best_norm:
            best, best_norm = q, nq
    assert best is not None, "no feasible pattern: b is not reachable"
    return best


# --- case generators ----------------------------------------------------------------------


def random_case(rng: np.random.Generator, n_max: int = 20):
    """Random swarm: poses on a rectangle's boundary (thrust inward +-60 deg) or random body
    points (any thrust angle); asymmetric limits; demand from 1e-3x to 100x reachable."""
    n = int(rng.integers(3, n_max + 1))
    lx, ly = rng.uniform(1.0, 8.0, 2)
    mass = rng.uniform(200.0, 5000.0)
    inertia = mass * (lx**2 + ly**2) / 12.0
    if rng.random() < 0.5:
        side = rng.integers(0, 4, n)
        u = rng.uniform(-0.5, 0.5, n)
        x = np.select(
            [side == 0, side == 1, side == 2], [lx / 2 + 0 * u, u * lx, -lx / 2 + 0 * u], u * lx
        )
        y = np.select(
            [side == 0, side == 1, side == 2], [u * ly, ly / 2 + 0 * u, u * ly], -ly / 2 + 0 * u
        )
        inward = np.select([side == 0, side == 1, side == 2], [np.pi, -np.pi / 2, 0.0], np.pi / 2)
        th = inward + rng.uniform(-DEFAULT_ACHIEVABLE_CONE_RAD, DEFAULT_ACHIEVABLE_CONE_RAD, n)
    else:
        x = rng.uniform(-lx / 2, lx / 2, n)
        y = rng.uniform(-ly / 2, ly / 2, n)
        th = rng.uniform(-np.pi, np.pi, n)
    J = thrust_jacobian(np.column_stack([x, y, th]), mass, inertia)
    fwd = rng.uniform(50.0, 2000.0, n)
    rev = fwd * rng.uniform(0.05, 1.0, n)
    w = np.array([mass, mass, inertia])
    u = rng.normal(size=3)
    direction = (u / np.linalg.norm(u)) / w  # unit in the (m, m, I_z)-weighted space
    reach = highs_scale(J, direction * 1e9, fwd, rev) * 1e9  # reachable multiple of it
    A = direction * reach * 10.0 ** rng.uniform(-3.0, 2.0)
    return J, A, fwd, rev, w


def weighted_residual(J, q, s, A, w) -> float:
    """|W (J q - s A)| / |W A| with W = diag(m, m, I_z): one unit for all three rows."""
    return float(np.linalg.norm(w * (J @ q - s * A)) / max(np.linalg.norm(w * A), 1e-300))


def check_feasible(r, J, A, fwd, rev, w, tol=1e-9):
    q = r.thrust_n
    assert np.all(q <= fwd + tol * fwd) and np.all(q >= -rev - tol * rev), "limit exceeded"
    assert 0.0 <= r.scale <= 1.0
    assert weighted_residual(J, q, r.scale, A, w) <= tol, "J q != s A"
    assert r.method == "optimal"


# --- HiGHS: the largest s -----------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_scale_matches_highs_on_random_cases(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    for case in range(50):
        J, A, fwd, rev, w = random_case(rng)
        r = allocate_optimal(J, A, fwd, rev)
        s_ref = highs_scale(J, A, fwd, rev)
        assert abs(r.scale - s_ref) <= 1e-6 * s_ref, (seed, case, r.scale, s_ref, r.extra)
        check_feasible(r, J, A, fwd, rev, w)
        assert r.extra.get("converged", True), r.extra


def test_scale_matches_highs_for_large_swarms() -> None:
    rng = np.random.default_rng(7)
    for case in range(40):
        J, A, fwd, rev, w = random_case(rng, n_max=64)
        r = allocate_optimal(J, A, fwd, rev)
        s_ref = highs_scale(J, A, fwd, rev)
        assert abs(r.scale - s_ref) <= 1e-6 * s_ref, (case, r.scale, s_ref, r.extra)
        check_feasible(r, J, A, fwd, rev, w)


# --- least norm ---------------------------------------------------------------------------


def test_least_norm_matches_brute_force_on_small_cases() -> None:
    rng = np.random.default_rng(11)
    paths = set()
    for case in range(60):
        J, A, fwd, rev, w = random_case(rng, n_max=6)
        r = allocate_optimal(J, A, fwd, rev)
        paths.add(r.extra["path"])
        q_ref = brute_force_least_norm(J, r.scale * A, -rev, fwd)
        scale = float(np.max(np.maximum(fwd, rev)))
        assert np.max(np.abs(r.thrust_n - q_ref)) <= 1e-7 * scale, (case, r.thrust_n, q_ref)
    assert {"pinv", "inside", "facet"} <= paths  # every branch was exercised


def test_least_norm_cannot_be_improved_locally() -> None:
    """SLSQP from our answer, constrained to J q = s A and the box, finds nothing shorter."""
    rng = np.random.default_rng(12)
    for _ in range(25):
        J, A, fwd, rev, w = random_case(rng, n_max=12)
        r = allocate_optimal(J, A, fwd, rev)
        q0 = r.thrust_n
        wJ = w[:, None] * J
        b = w * (r.scale * A)

        def eq(z, wJ=wJ, b=b):
            return wJ @ z - b

        def eq_jac(z, wJ=wJ):
            return wJ

        res = minimize(
            lambda z: 0.5 * float(z @ z),
            q0,
            jac=lambda z: z,
            method="SLSQP",
            bounds=list(zip(-rev, fwd, strict=True)),
            constraints=[{"type": "eq", "fun": eq, "jac": eq_jac}],
            options={"ftol": 1e-14, "maxiter": 500},
        )
        z = np.clip(res.x, -rev, fwd)
        if weighted_residual(J, z, r.scale, A, w) <= 1e-9:
            assert np.linalg.norm(z) >= np.linalg.norm(q0) * (1 - 1e-7)


def test_inside_and_pinv_within_limits_gives_pinv() -> None:
    rng = np.random.default_rng(3)
    J, _, fwd, rev, w = random_case(rng)
    small = 0.01 * np.minimum(fwd, rev)  # |J+ J q| <= |q|: J+ A is well inside the box
    A = J @ (small * rng.choice([-1.0, 1.0], J.shape[1]))
    r = allocate_optimal(J, A, fwd, rev)
    assert r.scale == 1.0
    np.testing.assert_allclose(r.thrust_n, pseudo_inverse(J) @ A, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(r.raw_thrust_n, pseudo_inverse(J) @ A, rtol=1e-10, atol=1e-9)


def test_demand_on_the_boundary_of_the_reachable_set() -> None:
    """A = J q for a bang-bang q (a vertex of the reachable zonotope, or a point on one of
    its edges): s = 1 exactly and, at a zonotope vertex, q is the only preimage."""
    rng = np.random.default_rng(21)
    for k in range(90):
        n = int(rng.integers(3, 30))
        poses = np.column_stack(
            [rng.uniform(-2, 2, n), rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n)]
        )
        J = thrust_jacobian(poses, 1000.0, 1200.0)
        fwd = rng.uniform(50, 500, n)
        rev = fwd * rng.uniform(0.1, 1, n)
        q = np.where(rng.normal(size=3) @ J > 0, fwd, -rev)
        if k % 2:
            i = rng.integers(n)
            q[i] = rng.uniform(-rev[i], fwd[i])  # on an edge: one unit in between
        A = J @ q
        r = allocate_optimal(J, A, fwd, rev)
        assert r.scale == pytest.approx(1.0, abs=1e-12)
        check_feasible(r, J, A, fwd, rev, np.array([1000.0, 1000.0, 1200.0]))
        if k % 2 == 0:
            np.testing.assert_allclose(r.thrust_n, q, atol=1e-7 * fwd.max())


def test_internal_least_norm_solvers_agree_with_brute_force() -> None:
    """The Newton (dual) solver and the primal active-set fallback, on their own."""
    from controllers.allocation_optimal.least_norm import _least_norm, _primal_active_set

    rng = np.random.default_rng(31)
    for _ in range(40):
        p, k = int(rng.integers(3, 7)), int(rng.integers(1, 4))
        k = min(k, p - 1)
        E = np.linalg.qr(rng.normal(size=(p, k)))[0].T  # orthonormal rows
        hi = rng.uniform(0.5, 2.0, p)
        lo = -rng.uniform(0.1, 2.0, p)
        x_feas = rng.uniform(lo, hi)
        e = E @ x_feas
        ref = brute_force_least_norm(E, e, lo, hi)
        x1, _, ok1, _ = _least_norm(E, e, lo, hi, e.copy())
        x2, _, ok2 = _primal_active_set(E, e, lo, hi, x_feas)
        assert ok1 and ok2
        np.testing.assert_allclose(x1, ref, atol=1e-8)
        np.testing.assert_allclose(x2, ref, atol=1e-8)


# --- closed-form cases --------------------------------------------------------------------


def water_fill(limits: np.ndarray, total: float) -> np.ndarray:
    """Least-norm q with sum q = total, 0 <= q <= limits: q = min(limits, c)."""
    lo_c, hi_c = 0.0, float(np.max(limits))
    for _ in range(200):
        c = 0.5 * (lo_c + hi_c)
        if np.minimum(limits, c).sum() < total:
            lo_c = c
        else:
            hi_c = c
    return np.minimum(limits, 0.5 * (lo_c + hi_c))


def square_arrangement(rng: np.random.Generator, pairs: int, symmetric_limits: bool = False):
    """Surge thrusters at (-L, +-y_j) with theta = 0 and sway thrusters at (+-x_j, -L) with
    theta = pi/2, in mirror pairs with equal limits within each pair. Full rank J."""
    L = 2.0
    ys = rng.uniform(0.2, 1.8, pairs)
    xs = rng.uniform(0.2, 1.8, pairs)
    poses = np.vstack(
        [
            np.column_stack([np.full(pairs, -L), ys, np.zeros(pairs)]),
            np.column_stack([np.full(pairs, -L), -ys, np.zeros(pairs)]),
            np.column_stack([xs, np.full(pairs, -L), np.full(pairs, np.pi / 2)]),
            np.column_stack([-xs, np.full(pairs, -L), np.full(pairs, np.pi / 2)]),
        ]
    )
    f_pair = rng.uniform(100.0, 800.0, 2 * pairs)
    r_pair = f_pair if symmetric_limits else f_pair * rng.uniform(0.1, 1.0, 2 * pairs)
    fwd = np.concatenate([f_pair[:pairs], f_pair[:pairs], f_pair[pairs:], f_pair[pairs:]])
    rev = np.concatenate([r_pair[:pairs], r_pair[:pairs], r_pair[pairs:], r_pair[pairs:]])
    mass, inertia = 1500.0, 2000.0
    return poses, fwd, rev, mass, inertia


@pytest.mark.parametrize("pairs", [1, 2, 3, 5])
@pytest.mark.parametrize("fraction", [0.3, 0.999, 1.7, 40.0])
def test_square_surge_closed_form(pairs: int, fraction: float) -> None:
    """Pure surge: only the surge thrusters help; mirror pairs cancel their torque, so
    s = min(1, sum fwd / (m a)) and the least-norm thrust water-fills the surge units."""
    rng = np.random.default_rng(pairs)
    poses, fwd, rev, mass, inertia = square_arrangement(rng, pairs)
    J = thrust_jacobian(poses, mass, inertia)
    k = 2 * pairs
    total_fwd = fwd[:k].sum()
    for sign, total in ((1.0, total_fwd), (-1.0, rev[:k].sum())):
        a = sign * fraction * total / mass
        r = allocate_optimal(J, np.array([a, 0.0, 0.0]), fwd, rev)
        s_expected = min(1.0, 1.0 / fraction)
        assert r.scale == pytest.approx(s_expected, rel=1e-9)
        lim = fwd[:k] if sign > 0 else rev[:k]
        q_surge = sign * water_fill(lim, s_expected * fraction * total)
        np.testing.assert_allclose(r.thrust_n[:k], q_surge, atol=1e-7 * lim.max())
        np.testing.assert_allclose(r.thrust_n[k:], 0.0, atol=1e-7 * lim.max())


@pytest.mark.parametrize("pairs", [1, 2, 4])
@pytest.mark.parametrize("fraction", [0.5, 3.0])
def test_square_pure_rotation_closed_form(pairs: int, fraction: float) -> None:
    """Symmetric limits, pure yaw: the largest torque is sum(|arm| limit) with zero net
    force (each mirror pair pushes and pulls), so s = min(1, T_max / (I alpha)); at s < 1
    every unit is at its limit, which fixes the thrust uniquely."""
    rng = np.random.default_rng(10 + pairs)
    poses, fwd, rev, mass, inertia = square_arrangement(rng, pairs, symmetric_limits=True)
    J = thrust_jacobian(poses, mass, inertia)
    arms = np.abs(J[2] * inertia)
    t_max = float(arms @ fwd)
    alpha = fraction * t_max / inertia
    r = allocate_optimal(J, np.array([0.0, 0.0, alpha]), fwd, rev)
    assert r.scale == pytest.approx(min(1.0, 1.0 / fraction), rel=1e-9)
    if fraction > 1.0:
        np.testing.assert_allclose(r.thrust_n, np.sign(J[2]) * fwd, atol=1e-7 * fwd.max())
    else:
        q_pinv = pseudo_inverse(J) @ np.array([0.0, 0.0, alpha])
        if np.all(q_pinv <= fwd) and np.all(q_pinv >= -rev):
            np.testing.assert_allclose(r.thrust_n, q_pinv, atol=1e-7 * fwd.max())


@pytest.mark.parametrize("copies", [2, 3])
def test_duplicated_vessels_share_equally(copies: int) -> None:
    """Identical vessels (same pose, same limits) are a degenerate LP: the least-norm
    answer splits each thrust equally, and equals the single-vessel answer with the
    limits multiplied by the number of copies."""
    rng = np.random.default_rng(copies)
    for _ in range(30):
        J, A, fwd, rev, w = random_case(rng, n_max=6)
        Jd = np.repeat(J, copies, axis=1)
        r1 = allocate_optimal(J, A * copies, fwd * copies, rev * copies)
        rd = allocate_optimal(Jd, A * copies, np.repeat(fwd, copies), np.repeat(rev, copies))
        assert rd.scale == pytest.approx(r1.scale, rel=1e-9)
        np.testing.assert_allclose(
            rd.thrust_n, np.repeat(r1.thrust_n / copies, copies), atol=1e-7 * fwd.max()
        )


def test_rank_deficient_all_parallel() -> None:
    """All thrust along x through the centre line: J has rank 1."""
    n = 5
    poses = np.column_stack([np.linspace(-2, 2, n), np.zeros(n), np.zeros(n)])
    mass, inertia = 1000.0, 1200.0
    J = thrust_jacobian(poses, mass, inertia)
    fwd = np.array([100.0, 200.0, 300.0, 400.0, 500.0])
    rev = fwd / 2
    r = allocate_optimal(J, np.array([3.0, 0.0, 0.0]), fwd, rev)  # 3000 N of 1500 N
    assert r.scale == pytest.approx(0.5, rel=1e-12)
    np.testing.assert_allclose(r.thrust_n, fwd, atol=1e-9)
    r = allocate_optimal(J, np.array([-0.5, 0.0, 0.0]), fwd, rev)  # 500 N of 750 N reverse
    assert r.scale == 1.0
    np.testing.assert_allclose(r.thrust_n, -water_fill(rev, 500.0), atol=1e-6)
    for A in ([0.0, 1.0, 0.0], [1.0, 0.1, 0.0], [0.0, 0.0, 0.2]):
        r = allocate_optimal(J, np.array(A), fwd, rev)  # not producible at all
        assert r.scale == 0.0
        np.testing.assert_array_equal(r.thrust_n, 0.0)


def test_rank_deficient_two_rows_matches_highs() -> None:
    """All thrust along x (rank 2: a_x and yaw only), asymmetric limits."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        n = int(rng.integers(2, 9))
        poses = np.column_stack(
            [rng.uniform(-2, 2, n), rng.uniform(-1, 1, n), rng.choice([0.0, np.pi], n)]
        )
        J = thrust_jacobian(poses, 800.0, 900.0)
        fwd = rng.uniform(50, 500, n)
        rev = fwd * rng.uniform(0.1, 1.0, n)
        A = np.array([rng.normal(), 0.0, rng.normal()]) * 10.0 ** rng.uniform(-3, 1)
        r = allocate_optimal(J, A, fwd, rev)
        s_ref = highs_scale(J, A, fwd, rev)
        assert abs(r.scale - s_ref) <= 1e-6 * max(s_ref, 1e-12), (r.scale, s_ref)
        check_feasible(r, J, A, fwd, rev, np.array([800.0, 800.0, 900.0]))


def test_zero_demand_and_non_finite() -> None:
    J = thrust_jacobian(
        np.array([[1.0, 0.5, np.pi], [1.0, -0.5, np.pi], [-1.0, 0.0, 0.2]]), 1000.0, 1083.0
    )
    f, rv = np.full(3, 500.0), np.full(3, 300.0)
    r = allocate_optimal(J, np.zeros(3), f, rv)
    assert r.scale == 1.0 and not r.thrust_n.any()
    r = allocate_optimal(J, np.array([np.nan, 0.0, 0.0]), f, rv)
    assert r.scale == 0.0 and not r.thrust_n.any()
    with pytest.raises(ValueError):
        allocate_optimal(J, np.zeros(2), f, rv)


def test_paper_configuration() -> None:
    """The paper's 4 vessels on the 3 m x 2 m plate (NOTES P7), a saturating demand."""
    poses = np.array(
        [[1.5, 0.5, np.pi], [1.5, -0.5, np.pi], [-1.5, 0.5, 0.0], [-1.5, -0.5, np.pi + 0.1]]
    )
    J = thrust_jacobian(poses, 1000.0, 1083.0)
    fwd, rev = np.full(4, 500.0), np.full(4, 300.0)
    w = np.array([1000.0, 1000.0, 1083.0])
    for A in ([10.0, -5.0, 2.0], [0.1, 0.05, 0.0], [0.0, 0.0, 3.0], [-2.0, 0.0, 0.0]):
        A = np.array(A)
        r = allocate_optimal(J, A, fwd, rev)
        assert r.scale == pytest.approx(highs_scale(J, A, fwd, rev), rel=1e-9)
        check_feasible(r, J, A, fwd, rev, w)


# --- property: never worse than the paper's allocators ----------------------------------


def achieved_scale(J: np.ndarray, q: np.ndarray, A: np.ndarray, w: np.ndarray) -> float:
    """The component of J q along A (weighted by diag(m, m, I_z)) as a fraction of A."""
    wa = w * A
    return float((w * (J @ q)) @ wa / (wa @ wa))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(3, 12),
    seed=st.integers(0, 2**32 - 1),
    log_mag=st.floats(-3.0, 3.0),
    rect=st.booleans(),
)
def test_property_limits_and_dominance(n: int, seed: int, log_mag: float, rect: bool) -> None:
    rng = np.random.default_rng(seed)
    mass = rng.uniform(100.0, 5000.0)
    inertia = mass * rng.uniform(0.2, 10.0)
    if rect:
        side = rng.integers(0, 4, n)
        u = rng.uniform(-1, 1, n)
        x = np.choose(side, [np.full(n, 1.5), u * 1.5, np.full(n, -1.5), u * 1.5])
        y = np.choose(side, [u, np.full(n, 1.0), u, np.full(n, -1.0)])
    else:
        x, y = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    th = rng.uniform(-np.pi, np.pi, n)
    J = thrust_jacobian(np.column_stack([x, y, th]), mass, inertia)
    w = np.array([mass, mass, inertia])
    assume(np.linalg.cond(w[:, None] * J) < 1e6)
    fwd = rng.uniform(1.0, 3000.0, n)
    rev = fwd * rng.uniform(0.01, 1.0, n)
    A = rng.normal(size=3) / w * 10.0**log_mag * float(fwd.sum())
    r = allocate_optimal(J, A, fwd, rev)
    q = r.thrust_n
    assert np.all(q <= fwd) and np.all(q >= -rev)  # exactly: the result is clipped
    assert 0.0 <= r.scale <= 1.0
    assert weighted_residual(J, q, r.scale, A, w) <= 1e-9
    pinv = allocate_pinv_scaled(J, A, fwd, rev)
    paper = allocate_null_space_redistribution(J, A, fwd, rev)
    # dominance up to the 1e-6 relative agreement the exact allocator promises (a square,
    # ill-conditioned J leaves ~1e-8 relative rounding in either side's scale)
    for other in (pinv.scale, achieved_scale(J, paper.thrust_n, A, w),
                  achieved_scale(J, pinv.thrust_n, A, w)):
        assert r.scale >= other * (1 - 1e-6) - 1e-12


# --- saturated demands (s < 1), every n the bench times, both vertex searches -------------


def highspy_least_norm(J: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """min |q|^2 s.t. J q = b, lo <= q <= hi by HiGHS's QP solver (highspy): an oracle for
    the least-norm thrust at any n (rows of J normalised, as for the LP)."""
    import highspy

    n = J.shape[1]
    W = np.linalg.norm(J, axis=1)
    Jw, bw = J / W[:, None], b / W
    model = highspy.HighsModel()
    lp = model.lp_
    lp.num_col_, lp.num_row_ = n, J.shape[0]
    lp.col_cost_ = np.zeros(n)
    lp.col_lower_, lp.col_upper_ = lo, hi
    lp.row_lower_, lp.row_upper_ = bw, bw
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = np.arange(0, J.shape[0] * (n + 1), J.shape[0], dtype=np.int32)
    lp.a_matrix_.index_ = np.tile(np.arange(J.shape[0], dtype=np.int32), n)
    lp.a_matrix_.value_ = Jw.T.ravel()
    hess = model.hessian_
    hess.dim_ = n
    hess.format_ = highspy.HessianFormat.kTriangular
    hess.start_ = np.arange(n + 1, dtype=np.int32)
    hess.index_ = np.arange(n, dtype=np.int32)
    hess.value_ = np.ones(n)
    h = _qp_highs()
    h.passModel(model)
    h.run()
    assert h.getModelStatus() == highspy.HighsModelStatus.kOptimal
    return np.array(h.getSolution().col_value)


_HIGHS: list = []


def _qp_highs():
    """One highspy.Highs for the module, default tolerances (its banner goes to pytest's
    captured stdout)."""
    if not _HIGHS:
        import highspy

        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        _HIGHS.append(h)
    return _HIGHS[0]


def saturated_case(rng: np.random.Generator, n: int, over: float):
    """A random_case-like swarm of exactly n vessels whose demand is ``over`` (> 1) times
    what the thrusters can deliver along its direction: the LP's s is 1 / over."""
    while True:
        J, _, fwd, rev, w = random_case(rng, n_max=n)
        if J.shape[1] == n:
            break
        # random_case draws n in 3..n_max: redraw the poses at exactly n
        poses = np.column_stack(
            [rng.uniform(-2, 2, n), rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n)]
        )
        J = thrust_jacobian(poses, w[0], w[2])
        fwd = rng.uniform(50.0, 2000.0, n)
        rev = fwd * rng.uniform(0.05, 1.0, n)
        if np.linalg.cond(w[:, None] * J) < 1e6:
            break
    u = rng.normal(size=3)
    direction = (u / np.linalg.norm(u)) / w
    reach = highs_scale(J, direction * 1e9, fwd, rev) * 1e9
    return J, direction * reach * over, fwd, rev, w


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.sampled_from([4, 8, 16, 64]),
    seed=st.integers(0, 2**32 - 1),
    log_over=st.floats(1e-6, 2.0),
)
def test_property_saturated_matches_lp_and_qp(n: int, seed: int, log_over: float) -> None:
    """Demands the swarm cannot meet: s equals HiGHS's LP optimum, and q the least-norm
    thrust at that s by HiGHS's QP solver (an oracle independent of our vertex walk)."""
    rng = np.random.default_rng(seed)
    J, A, fwd, rev, w = saturated_case(rng, n, 10.0**log_over)
    r = allocate_optimal(J, A, fwd, rev)
    s_ref = highs_scale(J, A, fwd, rev)
    assert s_ref < 1.0
    assert abs(r.scale - s_ref) <= 1e-6 * s_ref, (r.scale, s_ref, r.extra)
    check_feasible(r, J, A, fwd, rev, w)
    # At s itself the feasible set is a face of the box's image (a thin, exact-boundary QP
    # that the QP solver could call infeasible); if so, 1e-12 inside it the least-norm
    # thrust moves by ~1e-8 of the limits at most in these cases.
    try:
        q_ref = highspy_least_norm(J, r.scale * A, -rev, fwd)
    except AssertionError:
        q_ref = highspy_least_norm(J, r.scale * (1 - 1e-12) * A, -rev, fwd)
    scale = float(np.max(np.maximum(fwd, rev)))
    assert np.max(np.abs(r.thrust_n - q_ref)) <= 1e-6 * scale, r.extra


@pytest.mark.parametrize("n", [4, 8, 16, 64])
def test_saturated_and_reachable_at_each_bench_size(n: int) -> None:
    """The bench's grid sizes, on both sides of s = 1 (including within 1e-9 of it)."""
    rng = np.random.default_rng(100 + n)
    for over in (1e-9 + 1.0, 1.05, 3.0, 100.0, 1.0 - 1e-9, 0.9, 0.5):
        for _ in range(6):
            J, A, fwd, rev, w = saturated_case(rng, n, over)
            r = allocate_optimal(J, A, fwd, rev)
            s_ref = highs_scale(J, A, fwd, rev)
            assert abs(r.scale - s_ref) <= 1e-6 * s_ref, (over, r.scale, s_ref, r.extra)
            check_feasible(r, J, A, fwd, rev, w)
            assert r.extra.get("converged", True), r.extra


def test_both_vertex_searches_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every vertex at once (n <= 18) and the candidate vertices near the guess, then the
    walk (forced for every n here) give the same s and q."""
    from controllers.allocation_optimal import solve, vertex_walk

    rng = np.random.default_rng(77)
    cases = [saturated_case(rng, int(rng.integers(4, 19)), float(rng.choice([0.7, 1.3, 8.0])))
             for _ in range(60)]
    exact = [allocate_optimal(J, A, f, rv) for J, A, f, rv, _ in cases]
    monkeypatch.setattr(solve, "_ALL_PAIRS_MAX", 2)  # every module that reads them
    monkeypatch.setattr(solve, "_CANDIDATE_LINES", 3)
    monkeypatch.setattr(vertex_walk, "_CANDIDATE_LINES", 3)
    for (J, A, f, rv, _), r0 in zip(cases, exact, strict=True):
        r1 = allocate_optimal(J, A, f, rv)
        assert r1.scale == pytest.approx(r0.scale, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(r1.thrust_n, r0.thrust_n, atol=1e-7 * f.max())


# --- the batched path ---------------------------------------------------------------------


def batch_demands(rng: np.random.Generator, J, fwd, rev, w, m: int) -> np.ndarray:
    """m demands: random weighted directions, 0.1x-100x of what the swarm reaches along
    the first one, a few pure surge / yaw and an all-zero row."""
    u = rng.normal(size=(m, 3))
    u[: m // 10, :] = 0.0
    u[: m // 10, rng.integers(0, 3, m // 10)] = 1.0
    u /= np.maximum(np.linalg.norm(u, axis=1), 1e-300)[:, None]
    reach = highs_scale(J, (u[-1] / w) * 1e9, fwd, rev) * 1e9
    D = (u / w) * reach * (10.0 ** rng.uniform(-1.0, 2.0, m))[:, None]
    D[m // 2] = 0.0
    return D


def assert_batch_equals_single(J, D, fwd, rev) -> list[str]:
    b = allocate_optimal_batch(J, D, fwd, rev)
    assert b.thrust_n.shape == (D.shape[0], J.shape[1]) and b.scale.shape == (D.shape[0],)
    lim = float(np.max(np.maximum(fwd, rev)))
    for k, d in enumerate(D):
        r = allocate_optimal(J, d, fwd, rev)
        assert b.scale[k] == pytest.approx(r.scale, rel=1e-9, abs=1e-12), (k, b.path[k])
        np.testing.assert_allclose(b.thrust_n[k], r.thrust_n, atol=1e-7 * lim, err_msg=b.path[k])
        np.testing.assert_allclose(b.raw_thrust_n[k], r.raw_thrust_n, atol=1e-9 * lim)
        assert np.all(b.thrust_n[k] <= np.maximum(fwd, 0.0))
        assert np.all(b.thrust_n[k] >= np.minimum(-rev, 0.0))
    return b.path


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.sampled_from([3, 4, 8, 16, 64]), seed=st.integers(0, 2**32 - 1))
def test_property_batch_equals_single_and_lp(n: int, seed: int) -> None:
    """allocate_optimal_batch row by row equals allocate_optimal (which the tests above tie
    to HiGHS), and on saturated rows the LP itself."""
    rng = np.random.default_rng(seed)
    J, _, fwd, rev, w = saturated_case(rng, n, 1.0)
    D = batch_demands(rng, J, fwd, rev, w, 40)
    paths = assert_batch_equals_single(J, D, fwd, rev)
    b = allocate_optimal_batch(J, D, fwd, rev)
    for k in np.flatnonzero(np.array(paths) == "facet")[:5]:
        s_ref = highs_scale(J, D[k], fwd, rev)
        assert abs(b.scale[k] - s_ref) <= 1e-6 * s_ref


def test_batch_takes_most_demands_vectorised() -> None:
    rng = np.random.default_rng(5)
    J, _, fwd, rev, w = saturated_case(rng, 16, 1.0)
    D = batch_demands(rng, J, fwd, rev, w, 300)
    paths = assert_batch_equals_single(J, D, fwd, rev)
    assert {"pinv", "facet", "inside"} <= set(paths)
    assert paths.count("single") <= 0.05 * len(paths)  # the zero row, degenerate vertices


def test_batch_hands_other_inputs_to_the_single_path() -> None:
    """Rank-deficient J, limits that exclude 0, degenerate (duplicated) vessels, a
    non-finite demand: the same answers as one by one."""
    n = 5
    J1 = thrust_jacobian(
        np.column_stack([np.linspace(-2, 2, n), np.zeros(n), np.zeros(n)]), 1000.0, 1200.0
    )
    f1 = np.array([100.0, 200.0, 300.0, 400.0, 500.0])
    D1 = np.array([[3.0, 0.0, 0.0], [-0.5, 0.0, 0.0], [1.0, 0.1, 0.0]])
    assert set(assert_batch_equals_single(J1, D1, f1, f1 / 2)) == {"single"}
    rng = np.random.default_rng(8)
    J, _, fwd, rev, w = saturated_case(rng, 6, 1.0)
    D = batch_demands(rng, J, fwd, rev, w, 20)
    assert set(assert_batch_equals_single(J, D, fwd, -0.1 * rev)) == {"single"}
    Jd = np.repeat(J, 2, axis=1)
    assert_batch_equals_single(Jd, D, np.repeat(fwd, 2), np.repeat(rev, 2))
    Dn = D.copy()
    Dn[3, 1] = np.nan
    b = allocate_optimal_batch(J, Dn, fwd, rev)
    assert b.scale[3] == 0.0 and not b.thrust_n[3].any()
    with pytest.raises(ValueError):
        allocate_optimal_batch(J, D[:, :2], fwd, rev)
    assert allocate_optimal_batch(J, np.zeros((0, 3)), fwd, rev).thrust_n.shape == (0, 6)
