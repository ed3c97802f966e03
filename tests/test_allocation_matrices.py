"""The allocation's matrices made once (issue 12): the redistribution with precomputed
:func:`controllers.allocation.allocation_matrices` and its shortened "done" test are bit
for bit the loop they replaced; from FACTORED_PROJECTOR_MIN_VESSELS vessels on the factored
projector agrees to rounding; :class:`gcs.allocation_cache.AllocationCache` is made again
whenever what it depends on changes."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.allocation import (
    FACTORED_PROJECTOR_MIN_VESSELS,
    AllocationResult,
    allocate_null_space_redistribution,
    allocate_pinv_scaled,
    allocation_matrices,
    clip_thrust,
    pseudo_inverse,
    uniform_thrust_scale,
)
from controllers.capability import thrust_jacobian
from gcs.allocation_cache import AllocationCache


def _reference(J: np.ndarray, A: np.ndarray, fwd: np.ndarray, rev: np.ndarray, *,
               null_space_gain_K_N: float = 1.0, max_iterations: int = 50,
               literal_max_scale: bool = False) -> AllocationResult:
    """The redistribution as it was before the matrices were cached (d24c3da)."""
    Jp = pseudo_inverse(J)
    N = np.eye(J.shape[1]) - Jp @ J
    raw = Jp @ A
    n = J.shape[1]
    v, q = np.zeros(n), raw
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007
        nv = N @ v
        if null_space_gain_K_N != 1.0:
            nv = nv * null_space_gain_K_N
        q = raw + nv
        step = np.clip(q, -rev, fwd) - q
        if np.all(np.abs(step) <= (np.abs(q) + 1.0) * 1e-9):
            break
        v = v + step
    s = uniform_thrust_scale(q, fwd, rev, literal_max=literal_max_scale)
    thrust = q * s if literal_max_scale else clip_thrust(q * s, fwd, rev)
    return AllocationResult(thrust, s, raw, iterations, "paper")


def _case(rng: np.random.Generator, n: int, kind: int) -> tuple:
    poses = np.c_[rng.uniform(-30, 30, n), rng.uniform(-20, 20, n), rng.uniform(-3.1, 3.1, n)]
    if kind == 0:  # every vessel on one line, pushing along it: rank 2
        poses[:, 1], poses[:, 2] = 0.0, 0.3
    J = thrust_jacobian(poses, rng.uniform(1e2, 1e5), rng.uniform(1e3, 1e8))
    A = rng.normal(size=3) * 10 ** rng.uniform(-4, 1)
    if kind == 1:
        A[rng.integers(3)] = np.nan
    if kind == 2:
        A[rng.integers(3)] = np.inf * rng.choice([-1.0, 1.0])
    fwd, rev = rng.uniform(0, 500, n), rng.uniform(0, 300, n)
    if kind == 3:
        fwd[: n // 2], rev[n // 3:] = 0.0, 0.0
    if kind == 4:
        A = A * 1e-6  # within the limits: converges at once
    kw = dict(null_space_gain_K_N=1.0 if rng.random() < 0.6 else float(rng.uniform(0.2, 1.5)),
              max_iterations=int(rng.choice([0, 1, 2, 5, 50, 120])),
              literal_max_scale=bool(rng.random() < 0.2))
    return J, A, fwd, rev, kw


def _same(a: AllocationResult, b: AllocationResult) -> bool:
    return (a.thrust_n.tobytes() == b.thrust_n.tobytes()
            and a.raw_thrust_n.tobytes() == b.raw_thrust_n.tobytes()
            and a.iterations == b.iterations
            and np.float64(a.scale).tobytes() == np.float64(b.scale).tobytes())


def test_redistribution_is_the_loop_it_replaced_bit_for_bit() -> None:
    """Below the factored size (and for rank-deficient J at any size): NaN / inf demands,
    zero limits, K_N != 1, 0-120 iterations, the literal max; with and without matrices."""
    rng = np.random.default_rng(12)
    for k in range(400):
        n = int(rng.choice([1, 2, 3, 4, 7, 16, 40, FACTORED_PROJECTOR_MIN_VESSELS - 1]))
        kind = int(rng.integers(0, 6))
        if k % 20 == 0:
            n, kind = 2 * FACTORED_PROJECTOR_MIN_VESSELS, 0  # rank 2: the matrix form
        J, A, fwd, rev, kw = _case(rng, n, kind)
        with np.errstate(all="ignore"):
            ref = _reference(J, A, fwd, rev, **kw)
            got = allocate_null_space_redistribution(J, A, fwd, rev, **kw)
            m = allocation_matrices(J)
            again = allocate_null_space_redistribution(J, A, fwd, rev, matrices=m, **kw)
            p0, p1 = (allocate_pinv_scaled(J, A, fwd, rev),
                      allocate_pinv_scaled(J, A, fwd, rev, matrices=m))
        assert m.projector is not None
        assert _same(ref, got), (k, n, kind, kw)
        assert _same(got, again)
        assert p0.thrust_n.tobytes() == p1.thrust_n.tobytes()


@pytest.mark.parametrize("n", [FACTORED_PROJECTOR_MIN_VESSELS, 240])
def test_factored_projector_agrees_to_rounding(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(12):
        J, A, fwd, rev, kw = _case(rng, n, 5)
        kw.update(max_iterations=50, literal_max_scale=False)
        A = A * 1e3  # saturated: every iteration runs
        m = allocation_matrices(J)
        assert m.projector is None
        ref = _reference(J, A, fwd, rev, **kw)
        got = allocate_null_space_redistribution(J, A, fwd, rev, matrices=m, **kw)
        assert got.iterations == ref.iterations
        scale = max(1.0, float(np.max(np.abs(ref.thrust_n))))
        assert float(np.max(np.abs(got.thrust_n - ref.thrust_n))) <= 1e-9 * scale
        assert got.raw_thrust_n.tobytes() == ref.raw_thrust_n.tobytes()
        assert np.all(got.thrust_n <= fwd) and np.all(got.thrust_n >= -rev)


def test_allocation_cache_is_made_again_when_its_inputs_change() -> None:
    rng = np.random.default_rng(3)
    n = 6
    latched: list[np.ndarray | None] = [
        np.array([rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-3, 3)]) for _ in range(n)]
    fwd, rev = np.full(n, 400.0), np.full(n, 300.0)
    asked: list[list[int]] = []

    def full_rank(active: list[int]) -> bool:
        asked.append(list(active))
        return True

    cache = AllocationCache()
    active = list(range(n))
    first = cache.get(active, latched, 1000.0, 1083.0, fwd, rev, full_rank)
    assert cache.get(list(active), latched, 1000.0, 1083.0, fwd, rev, full_rank) is first
    assert len(asked) == 1
    J = thrust_jacobian(np.array(latched), 1000.0, 1083.0)
    assert first.matrices.jacobian.tobytes() == J.tobytes()
    assert first.matrices.pinv.tobytes() == pseudo_inverse(J).tobytes()
    assert first.index.tolist() == active

    latched[2] = latched[2] + 0.0  # a new latch: a new array, even with the same values
    second = cache.get(active, latched, 1000.0, 1083.0, fwd, rev, full_rank)
    assert second is not first and len(asked) == 2
    third = cache.get([0, 1, 3, 4, 5], latched, 1000.0, 1083.0, fwd, rev, full_rank)
    assert third.active == [0, 1, 3, 4, 5] and third.forward_limit_n.shape == (5,)
    assert third.matrices.jacobian.shape == (3, 5)
    fwd[1] = 10.0  # limits changed in place
    fourth = cache.get([0, 1, 3, 4, 5], latched, 1000.0, 1083.0, fwd, rev, full_rank)
    assert fourth is not third and fourth.forward_limit_n[1] == 10.0
    assert cache.get([0, 1, 3, 4, 5], latched, 1000.0, 2000.0, fwd, rev, full_rank) is not fourth
    assert len(asked) == 5
