"""Each equation of the paper pinned by a test (eqs. 1-4, 7-8 and the capability measures)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from controllers.allocation import (
    allocate_null_space_redistribution,
    allocate_pinv_scaled,
    pseudo_inverse,
    uniform_thrust_scale,
)
from controllers.capability import (
    ellipsoid_volume,
    ellipsoid_volume_gradient,
    task_compatibility,
    task_compatibility_gradient,
    task_compatibility_literal,
    thrust_jacobian,
)
from controllers.kinematics import (
    heading_rates_toward_radps,
    integrate_vessel_pose,
    min_turn_radius_m,
    open_water_velocity_tracker,
    rudders_for_turn_rates_rad,
    step_vessels,
    vessel_pose_rates,
    vessel_turn_rates_radps,
)
from controllers.manipulation import PdGains, body_acceleration_demand, pd_world_acceleration_demand
from controllers.object_dynamics import object_world_acceleration

M, IZ = 1000.0, 1083.0
PAPER_POSES = np.array([[1.5, 0.6, math.pi], [1.5, -0.6, math.pi], [-0.6, 1.0, -math.pi / 2],
                        [0.6, -1.0, math.pi / 2]])


# --- eqs. (1)-(2) ---------------------------------------------------------------------------
def test_eq1_rates_and_turn_radius() -> None:
    r = vessel_pose_rates(np.array([0, 0, math.pi / 2]), 2.0, math.pi / 4, 0.5)
    assert r == pytest.approx([0.0, 2.0, 2.0 * math.sin(math.pi / 4)], abs=1e-12)
    assert min_turn_radius_m(0.5, math.pi / 4) == pytest.approx(2 * 0.5 / math.sin(math.pi / 4))


@given(st.floats(0.1, 2.0), st.floats(-0.7, 0.7), st.floats(-3.1, 3.1))
@settings(max_examples=50, deadline=None)
def test_eq1_exact_integration_matches_fine_euler(u: float, delta: float, th: float) -> None:
    pose = np.array([1.0, -2.0, th])
    exact = integrate_vessel_pose(pose, u, delta, 0.5, 0.5)
    p = pose.copy()
    for _ in range(5000):
        p = p + 1e-4 * vessel_pose_rates(p, u, delta, 0.5)
    assert exact[:2] == pytest.approx(p[:2], abs=1e-3)
    assert math.remainder(exact[2] - p[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-3)


def test_eq2_tracker_saturates_rudder_and_caps_speed() -> None:
    u, d = open_water_velocity_tracker(np.array([-5.0, 0.0]), 0.0, heading_gain_K_u=1.0,
                                       length_L_m=0.5, max_speed_mps=2.0)
    assert u == 2.0  # NOTES P3: min(|v_d|, max_speed)
    assert abs(d) == pytest.approx(math.pi / 4)  # error pi: saturated
    # small error: delta = asin(2 L K_u e / u)
    u, d = open_water_velocity_tracker(np.array([math.cos(0.1), math.sin(0.1)]), 0.0,
                                       heading_gain_K_u=1.0, length_L_m=0.5, max_speed_mps=2.0)
    assert d == pytest.approx(math.asin(2 * 0.5 * 0.1 / 1.0))
    # heading error wraps: desired at +179 deg, heading -179 deg -> turn right (negative), 2 deg
    u, d = open_water_velocity_tracker(np.array([math.cos(math.radians(179)),
                                                 math.sin(math.radians(179))]),
                                       math.radians(-179), heading_gain_K_u=1.0,
                                       length_L_m=0.5, max_speed_mps=2.0)
    assert d == pytest.approx(math.asin(0.5 * 2 * math.radians(-2) / 1.0))


def test_eqs1_2_vectorised_against_the_equations_written_out() -> None:
    """The N-vessel kinematics (the one implementation: the simulator's world, the planner's
    predictor, the benchmark's batch world and the one-vessel functions all run it) against
    eqs. (1)-(2) written out here by hand: speed min(|v_d|, u_max), rudder
    asin(2 L K_u wrap(atan2(v_d) - theta) / u) saturated, and the pose from a fine Euler
    integration of xdot = u cos, ydot = u sin, thetadot = u sin(delta) / 2L."""
    rng = np.random.default_rng(12)
    n = 60
    poses = np.c_[rng.normal(size=(n, 2)) * 5.0, rng.uniform(-math.pi, math.pi, n)]
    setpoints = rng.normal(size=(n, 2)) * rng.choice([0.0, 0.3, 3.0], (n, 1))
    k_u, length, u_max, d_max, dt = 1.3, 0.5, 2.0, 0.7, 0.05
    kw = dict(heading_gain_K_u=k_u, length_L_m=length, max_speed_mps=u_max,
              max_rudder_rad=d_max)
    new, speed, rudder = step_vessels(poses, setpoints, dt, **kw)
    for i in range(n):
        vx, vy = setpoints[i]
        demand = math.hypot(vx, vy)
        u = min(demand, u_max) if demand > 1e-12 else 0.0
        if u == 0.0:
            d = 0.0
        else:
            err = math.remainder(math.atan2(vy, vx) - poses[i, 2], 2 * math.pi)
            ratio = 2 * length * k_u * err / u
            d = math.copysign(d_max, ratio) if abs(ratio) > math.sin(d_max) else math.asin(ratio)
        assert (speed[i], rudder[i]) == pytest.approx((u, d), abs=1e-12)
        assert open_water_velocity_tracker(setpoints[i], float(poses[i, 2]), **kw) == \
            pytest.approx((u, d), abs=1e-12)
        x, y, th = poses[i]
        h = dt / 2000
        for _ in range(2000):
            x, y, th = (x + h * u * math.cos(th), y + h * u * math.sin(th),
                        th + h * u * math.sin(d) / (2 * length))
        assert new[i][:2] == pytest.approx([x, y], abs=1e-5)
        assert math.remainder(new[i][2] - th, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
        one = integrate_vessel_pose(poses[i], u, d, length, dt)
        assert one == pytest.approx(new[i], abs=1e-12)  # one vessel: a stack of one
    # eq. (2)'s heading response in turn-rate form: K_u times the wrapped error, clipped at
    # u / R_min = u sin(delta_max) / 2L, is the rate the rudder of eq. (2) gives
    r_min = min_turn_radius_m(length, d_max)
    rate = heading_rates_toward_radps(np.arctan2(setpoints[:, 1], setpoints[:, 0]),
                                      poses[:, 2], k_u, speed / r_min)
    np.testing.assert_allclose(rate, vessel_turn_rates_radps(speed, rudder, length), atol=1e-12)
    # and the rudder law alone, eq. (1) inverted: the rudder that turns at that rate
    np.testing.assert_allclose(rudders_for_turn_rates_rad(speed, rate, length_L_m=length,
                                                          max_rudder_rad=d_max),
                               rudder, atol=1e-9)


# --- eq. (3) --------------------------------------------------------------------------------
def test_eq3_columns_and_torque_sign() -> None:
    J = thrust_jacobian(PAPER_POSES, M, IZ)
    assert J.shape == (3, 4)
    for i, (x, y, th) in enumerate(PAPER_POSES):
        assert J[:, i] == pytest.approx([math.cos(th) / M, math.sin(th) / M,
                                         (x * math.sin(th) - y * math.cos(th)) / IZ])
    # pushing west (theta = pi) at a point north of the centre (y > 0) turns the object CCW
    J1 = thrust_jacobian(np.array([[0.0, 1.0, math.pi]]), M, IZ)
    assert J1[2, 0] > 0
    # pushing north at a point east of the centre turns it CCW too
    J2 = thrust_jacobian(np.array([[1.0, 0.0, math.pi / 2]]), M, IZ)
    assert J2[2, 0] > 0


def _fd_gradient(f, poses: np.ndarray, h: float = 1e-6) -> np.ndarray:
    g = np.zeros_like(poses)
    for i in range(poses.shape[0]):
        for k in range(3):
            p, q = poses.copy(), poses.copy()
            p[i, k] += h
            q[i, k] -= h
            g[i, k] = (f(p) - f(q)) / (2 * h)
    return g


@given(st.integers(3, 8), st.integers(0, 10_000))
@settings(max_examples=40, deadline=None)
def test_capability_gradients_match_finite_differences(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1, 1, n),
                             rng.uniform(-math.pi, math.pi, n)])
    J = thrust_jacobian(poses, M, IZ)
    if np.linalg.cond(J @ J.T) > 1e8:
        return
    u = rng.normal(size=3)
    V = lambda p: ellipsoid_volume(thrust_jacobian(p, M, IZ))  # noqa: E731
    g = ellipsoid_volume_gradient(poses, M, IZ)
    assert np.allclose(g, _fd_gradient(V, poses), rtol=1e-4, atol=1e-6 * np.abs(g).max())
    for literal, f in ((False, task_compatibility), (True, task_compatibility_literal)):
        a = lambda p, f=f: f(thrust_jacobian(p, M, IZ), u)  # noqa: E731
        g = task_compatibility_gradient(poses, M, IZ, u, literal=literal)
        fd = _fd_gradient(a, poses)
        assert np.allclose(g, fd, rtol=1e-4, atol=1e-6 * max(np.abs(g).max(), 1e-30))


@given(st.integers(3, 8), st.integers(0, 10_000))
@settings(max_examples=40, deadline=None)
def test_alpha_is_distance_to_reachable_ellipsoid(n: int, seed: int) -> None:
    """NOTES P5: alpha(u) = max t such that t u = J q for some |q| <= 1."""
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1, 1, n),
                             rng.uniform(-math.pi, math.pi, n)])
    J = thrust_jacobian(poses, M, IZ)
    if np.linalg.cond(J @ J.T) > 1e8:
        return
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    alpha = task_compatibility(J, u)
    q = pseudo_inverse(J) @ (alpha * u)  # least-norm thrust reaching alpha u
    assert np.linalg.norm(q) == pytest.approx(1.0, rel=1e-8)
    # and no unit thrust reaches further along u: the reachable set {J q : |q| <= 1} is the
    # ellipsoid {A : A^T (J J^T)^-1 A <= 1}, so t u is reachable up to t = alpha and no
    # further. (A sampled check, unit q landing within 1e-3 of the ray, was flaky: where the
    # ray meets the ellipsoid obliquely a point that close to it reaches 6 % further.)
    M_inv = np.linalg.inv(J @ J.T)
    for t, inside in ((alpha * (1 - 1e-6), True), (alpha * (1 + 1e-6), False)):
        assert bool((t * u) @ M_inv @ (t * u) <= 1.0) is inside
    # literal form is the inverse ellipsoid's distance: 1 / sqrt(u^T J J^T u)
    assert task_compatibility_literal(J, u) == pytest.approx(1 / math.sqrt(u @ J @ J.T @ u))


def test_volume_is_rotation_invariant_and_scales() -> None:
    J = thrust_jacobian(PAPER_POSES, M, IZ)
    rot = PAPER_POSES.copy()
    rot[:, 2] += 0.7  # rotating every thrust angle rotates the (a_x, a_y) plane only...
    c, s = math.cos(0.7), math.sin(0.7)
    rot[:, :2] = PAPER_POSES[:, :2] @ np.array([[c, s], [-s, c]])  # ...with the points
    assert ellipsoid_volume(thrust_jacobian(rot, M, IZ)) == pytest.approx(ellipsoid_volume(J))


# --- eq. (4) --------------------------------------------------------------------------------
def test_eq4_damping_reading_and_literal() -> None:
    v = np.array([1.0, -2.0, 0.5])
    a = object_world_acceleration(np.zeros(3), np.zeros(3), v, 0.25, 0.25)
    assert a == pytest.approx([-0.25, 0.5, -0.125])  # NOTES P4
    lit = object_world_acceleration(np.zeros(3), np.zeros(3), v, 0.25, 0.25, literal_damping=True)
    assert lit == pytest.approx([-0.0625, 0.125, -0.03125])
    # R rotates body accelerations into the world
    a = object_world_acceleration(np.array([1.0, 0.0, 0.3]), np.array([0, 0, math.pi / 2]),
                                  np.zeros(3), 0.25, 0.25)
    assert a == pytest.approx([0.0, 1.0, 0.3], abs=1e-12)


# --- eq. (7) --------------------------------------------------------------------------------
def test_eq7_pd_and_body_frame() -> None:
    g = PdGains(2.0, 3.0, 4.0, 5.0)
    d = pd_world_acceleration_demand(np.array([1.0, 2.0, 0.5]), np.zeros(3),
                                     np.array([0.1, 0.0, -0.2]), g)
    assert d == pytest.approx([2 * 1 - 3 * 0.1, 2 * 2, 4 * 0.5 + 5 * 0.2])
    # NOTES P14: the angle error is wrapped: target pi from -3.0 is a -0.14 rad error
    d = pd_world_acceleration_demand(np.array([0, 0, math.pi]), np.array([0, 0, -3.0]),
                                     np.zeros(3), g)
    assert d[2] == pytest.approx(4 * (math.pi + 3.0 - 2 * math.pi))
    body = body_acceleration_demand(np.array([0.0, 1.0, 0.2]), np.array([0, 0, math.pi / 2]))
    assert body == pytest.approx([1.0, 0.0, 0.2], abs=1e-12)


def test_eq7_redistribution_keeps_body_acceleration() -> None:
    """NOTES P15: with K_N = 1, J q_k = A at every iteration."""
    J = thrust_jacobian(PAPER_POSES, M, IZ)
    A = np.array([-0.8, -0.6, 0.3])
    fwd = np.array([500.0, 500.0, 250.0, 250.0])
    rev = np.full(4, 300.0)
    for iters in range(1, 12):
        r = allocate_null_space_redistribution(J, A, fwd, rev, max_iterations=iters)
        q_unscaled = r.thrust_n / r.scale
        assert J @ q_unscaled == pytest.approx(A, rel=1e-9, abs=1e-12)


# --- eq. (8) --------------------------------------------------------------------------------
def test_eq8_scale_is_min_ratio_and_keeps_direction() -> None:
    J = thrust_jacobian(PAPER_POSES, M, IZ)
    A = np.array([-3.0, -2.0, 1.0])
    fwd = np.array([500.0, 500.0, 250.0, 250.0])
    rev = np.full(4, 300.0)
    r = allocate_pinv_scaled(J, A, fwd, rev)
    assert np.all(r.thrust_n <= fwd + 1e-9) and np.all(r.thrust_n >= -rev - 1e-9)
    achieved = J @ r.thrust_n
    assert achieved == pytest.approx(r.scale * A, rel=1e-9)  # same direction as the demand
    assert np.isclose(np.max(np.where(r.thrust_n >= 0, r.thrust_n / fwd, -r.thrust_n / rev)), 1.0)
    # the paper's printed max leaves a thrust over its limit in this case (NOTES P16)
    s_max = uniform_thrust_scale(r.raw_thrust_n, fwd, rev, literal_max=True)
    q = r.raw_thrust_n * s_max
    assert np.any(q > fwd + 1e-6) or np.any(q < -rev - 1e-6)


@given(st.integers(3, 10), st.integers(0, 100_000), st.floats(0.01, 50.0))
@example(3, 2262, 2.0)  # cond(J J^T) = 3.3e8
@settings(max_examples=80, deadline=None)
def test_no_allocator_exceeds_a_limit(n: int, seed: int, demand_scale: float) -> None:
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1, 1, n),
                             rng.uniform(-math.pi, math.pi, n)])
    J = thrust_jacobian(poses, M, IZ)
    if np.linalg.cond(J @ J.T) > 1e10:
        return
    fwd = rng.uniform(50, 600, n)
    rev = rng.uniform(50, 600, n)
    A = rng.normal(size=3) * demand_scale * np.array([1.0, 1.0, 0.5])
    # the allocators solve with (J J^T)^-1: their relative error is bounded by its condition
    # number times a few hundred machine epsilons, not by a fixed 1e-6 (Hypothesis found
    # cond 3.3e8 giving 1.01e-6)
    tolerance = max(1e-6, 1e-14 * float(np.linalg.cond(J @ J.T)))
    for r in (allocate_pinv_scaled(J, A, fwd, rev),
              allocate_null_space_redistribution(J, A, fwd, rev)):
        assert np.all(r.thrust_n <= fwd * (1 + 1e-9))
        assert np.all(r.thrust_n >= -rev * (1 + 1e-9))
        err = np.linalg.norm(J @ r.thrust_n - r.scale * A)
        assert err <= tolerance * np.linalg.norm(r.scale * A)  # the demand's direction kept
        assert 0 < r.scale <= 1
