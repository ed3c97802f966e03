"""Attachment pose generator, eq. (5) (controllers/attachment/): the paper case, the corner
rule (NOTES P8/P9), sigma (P10), monotone V (P6), the global method (issue 5) and the
vectorised hull walk."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controllers.angles import wrap_angle_rad
from controllers.attachment import (
    DEFAULT_ACHIEVABLE_CONE_RAD,
    CapabilityMeasure,
    achievable_thrust_angle,
    attachment_gradient_step,
    attachment_starts,
    generate_attachment_poses,
    generate_attachment_poses_global,
    generate_attachment_poses_many,
    initial_phantoms,
    min_pairwise_distance_m,
    pairwise_distances_m,
    spread_phantoms,
    thrust_angle_is_achievable,
)
from controllers.attachment import pairs as pairs_module
from controllers.attachment import sweep as sweep_module
from controllers.attachment.climb import _Climber
from controllers.attachment.pairs import arc_window_m, find_pairs, reach_m
from controllers.attachment.sweep import _sweep
from controllers.capability import (
    ellipsoid_volume,
    task_compatibility,
    task_compatibility_literal,
    thrust_jacobian,
)
from controllers.hull import ConvexHull

M, IZ = 1000.0, 1083.0
CONE = DEFAULT_ACHIEVABLE_CONE_RAD
SIGMA = 0.5


def paper_start(cone: float = CONE) -> tuple[ConvexHull, np.ndarray, np.ndarray]:
    hull = ConvexHull.rectangle(3.0, 2.0)
    s0, th0 = initial_phantoms(hull, np.array([[10, -0.1], [15, 0], [13, 0.1], [7, 0.5]]),
                               np.array([np.pi, np.pi, np.pi, np.pi + 0.1]), cone)
    return hull, s0, th0


def assert_feasible(hull: ConvexHull, poses: np.ndarray, arcs: np.ndarray, cone: float,
                    sigma: float) -> None:
    """Every pose on the hull at its arc length, every thrust angle within the cone of a face
    there (either face on a corner, NOTES P9), every pair sigma apart (NOTES P10); checked
    with the scalar ConvexHull methods, independently of the climb's vectorised walk."""
    for (x, y, th), s in zip(poses, arcs, strict=True):
        assert np.allclose(hull.point_at(s), [x, y], atol=1e-9)
        errs = [abs(float(wrap_angle_rad(th - math.atan2(nv[1], nv[0]))))
                for nv in hull.inward_normals_at(s)]
        assert min(errs) <= cone + 1e-7, (s, th, errs)
    assert min_pairwise_distance_m(poses[:, :2]) >= sigma - 1e-9


def assert_monotone(history: np.ndarray) -> None:
    d = np.diff(history)
    assert np.all(d >= -1e-12 * np.abs(history[:-1])), d.min()


# --- the paper case ------------------------------------------------------------------------
def test_paper_case_climb_turns_the_corners() -> None:
    hull, s0, th0 = paper_start()
    r = generate_attachment_poses(hull, s0, th0, M, IZ)
    assert_monotone(r.measure_history)
    assert r.monotone and r.converged
    assert r.measure_initial == pytest.approx(3.0047e-12, rel=1e-3)
    assert r.measure_final > 5.3e-9  # the strict rule stops at 2.59e-9
    assert r.measure_final == pytest.approx(
        CapabilityMeasure().value(r.poses_body, M, IZ), rel=1e-9)
    assert_feasible(hull, r.poses_body, r.arc_positions_m, CONE, SIGMA)
    # the paper's text: the phantoms moved along the two horizontal edges
    on_horizontal = np.isclose(np.abs(r.poses_body[:, 1]), 1.0) & (r.poses_body[:, 0] < 1.4)
    assert on_horizontal.sum() >= 2


def test_paper_case_strict_rule_reproduces_the_old_climb() -> None:
    hull, s0, th0 = paper_start()
    r = generate_attachment_poses(hull, s0, th0, M, IZ, corner_rule="strict")
    assert_monotone(r.measure_history)
    assert r.measure_final == pytest.approx(2.585e-9, rel=2e-3)  # before: 2.5852e-9
    assert np.all(r.poses_body[:, 0] == 1.5)  # all four stuck on the +x face
    assert np.allclose(np.sort(r.poses_body[:, 1]), [-1.0, -0.5, 0.5, 1.0], atol=1e-2)
    assert_feasible(hull, r.poses_body, r.arc_positions_m, CONE, SIGMA)


def test_corner_rule_is_checked() -> None:
    hull, s0, th0 = paper_start()
    with pytest.raises(ValueError, match="corner_rule"):
        generate_attachment_poses(hull, s0, th0, M, IZ, corner_rule="loose")


def test_corner_turn_from_where_the_strict_rule_stops() -> None:
    """From the strict rule's end state (two phantoms on the corners (1.5, +-1) thrusting
    inside the +x face's cone only, whose D points onto the horizontal faces), the transfer
    rule turns both corners and raises V; the strict rule cannot move (NOTES P8, P9)."""
    hull, s0, th0 = paper_start()
    strict = generate_attachment_poses(hull, s0, th0, M, IZ, corner_rule="strict")
    s1, th1 = strict.arc_positions_m, strict.poses_body[:, 2]
    corner = [hull.vertex_at(s) is not None for s in s1]
    assert sum(corner) == 2
    again = generate_attachment_poses(hull, s1, th1, M, IZ, corner_rule="strict")
    assert again.measure_final == pytest.approx(strict.measure_final, rel=1e-6)
    turn = generate_attachment_poses(hull, s1, th1, M, IZ)
    assert_monotone(turn.measure_history)
    assert turn.measure_final > 1.5 * strict.measure_final
    assert_feasible(hull, turn.poses_body, turn.arc_positions_m, CONE, SIGMA)
    # the phantoms that sat on the corners left the +x face along the horizontal edges
    moved = turn.poses_body[np.array(corner)]
    assert np.all(moved[:, 0] < 1.5 - 1e-3)
    assert np.allclose(np.abs(moved[:, 1]), 1.0)


def test_union_of_cones_on_a_corner() -> None:
    hull = ConvexHull.rectangle(3.0, 2.0)  # corner (1.5, 1) at s = 2: faces +x (pi), +y
    assert achievable_thrust_angle(hull, 2.0, math.radians(200), CONE) == pytest.approx(
        float(wrap_angle_rad(math.radians(200))))  # both cones
    assert achievable_thrust_angle(hull, 2.0, math.radians(-40), CONE) == pytest.approx(
        math.radians(-40))  # +y face only
    assert achievable_thrust_angle(hull, 1.9, math.radians(-40), CONE) == pytest.approx(
        math.radians(-120))  # just before the corner: +x face only


def test_sigma_restart_when_the_start_is_clustered() -> None:
    hull, s0, _ = paper_start()
    th = np.full(4, np.pi)  # identical headings: J singular at the start, V = 0
    r = generate_attachment_poses(hull, s0 + np.array([0, 0.001, 0.002, 0.003]), th, M, IZ)
    assert_monotone(r.measure_history)
    assert_feasible(hull, r.poses_body, r.arc_positions_m, CONE, SIGMA)


# --- the global method ---------------------------------------------------------------------
def test_global_paper_case() -> None:
    hull, s0, th0 = paper_start()
    paper = generate_attachment_poses(hull, s0, th0, M, IZ)
    g = generate_attachment_poses_global(hull, s0, th0, M, IZ, seed=3)
    assert g.method == "global" and g.starts > 64
    assert g.measure_final >= paper.measure_final
    assert g.measure_final >= 6.55e-9  # the corners, thrust diagonal (100-start search: 6.56e-9)
    # the reported V is V of the returned poses, eq. (3) and sqrt(det(J J^T)) written out here
    x, y, th = g.poses_body.T
    J = np.vstack([np.cos(th) / M, np.sin(th) / M, (x * np.sin(th) - y * np.cos(th)) / IZ])
    assert g.measure_final == pytest.approx(math.sqrt(np.linalg.det(J @ J.T)), rel=1e-9)
    assert_monotone(g.measure_history)
    assert_feasible(hull, g.poses_body, g.arc_positions_m, CONE, SIGMA)
    corners = np.array([[1.5, -1.0], [1.5, 1.0], [-1.5, 1.0], [-1.5, -1.0]])
    d = np.linalg.norm(g.poses_body[:, None, :2] - corners[None], axis=2)
    assert np.allclose(d.min(axis=1), 0.0, atol=1e-6)
    # deterministic for a seed
    again = generate_attachment_poses_global(hull, s0, th0, M, IZ, seed=3)
    assert np.array_equal(again.poses_body, g.poses_body)


def test_global_is_never_below_the_paper_climb() -> None:
    hull, s0, th0 = paper_start()
    paper = generate_attachment_poses(hull, s0, th0, M, IZ)
    g = generate_attachment_poses_global(hull, s0, th0, M, IZ, starts=0, refine=0)
    assert g.measure_final == paper.measure_final and g.best_start == 0


# --- stacked climbs and measures -----------------------------------------------------------
def test_stacked_climb_equals_single_climbs() -> None:
    hull = ConvexHull.from_vertices([[2.0, -1.0], [2.5, 1.0], [-1.0, 1.5], [-2.0, -0.5]])
    S, TH = attachment_starts(hull, 5, 6, CONE, 0.4, np.random.default_rng(2))
    many = generate_attachment_poses_many(hull, S, TH, M, IZ, min_separation_m=0.4)
    for row, r in enumerate(many):
        one = generate_attachment_poses(hull, S[row], TH[row], M, IZ, min_separation_m=0.4)
        assert one.measure_final == pytest.approx(r.measure_final, rel=1e-9)
        assert np.allclose(one.poses_body, r.poses_body, atol=1e-9)
        assert_monotone(r.measure_history)


@pytest.mark.parametrize("measure", [
    CapabilityMeasure(),
    CapabilityMeasure(normalised_jacobian=True),
    CapabilityMeasure("task_compatibility", (1.0, 0.5, 0.2)),
    CapabilityMeasure("task_compatibility", (0.0, 1.0, 0.0), literal_task_compatibility=True),
    CapabilityMeasure("task_compatibility", (0.3, 0.0, 1.0), normalised_jacobian=True),
])
def test_stacked_measures_match_capability_module(measure: CapabilityMeasure) -> None:
    rng = np.random.default_rng(1)
    poses = np.column_stack([rng.uniform(-2, 2, (7, 2)), rng.uniform(-np.pi, np.pi, 7)])
    stack = np.stack([poses, poses[::-1] * [1.0, -1.0, 0.5]])
    vals = measure.values(stack, M, IZ)
    grads = measure.log_gradients(stack, M, IZ)
    for b in range(2):
        v = measure.value(stack[b], M, IZ)
        assert vals[b] == pytest.approx(v, rel=1e-9)
        assert np.allclose(grads[b], measure.gradient(stack[b], M, IZ) / v, rtol=1e-7,
                           atol=1e-9)
    J = thrust_jacobian(poses, M, IZ)
    if measure == CapabilityMeasure():
        assert vals[0] == pytest.approx(ellipsoid_volume(J), rel=1e-9)
    if measure.kind == "task_compatibility" and not measure.normalised_jacobian:
        f = task_compatibility_literal if measure.literal_task_compatibility else \
            task_compatibility
        assert vals[0] == pytest.approx(f(J, np.array(measure.direction_body)), rel=1e-9)


def test_task_compatibility_climb_is_monotone() -> None:
    hull, s0, th0 = paper_start()
    meas = CapabilityMeasure("task_compatibility", (1.0, 0.0, 0.0))
    r = generate_attachment_poses(hull, s0, th0, M, IZ, measure=meas)
    assert_monotone(r.measure_history)
    assert r.measure_final > r.measure_initial
    assert_feasible(hull, r.poses_body, r.arc_positions_m, CONE, SIGMA)


# --- property tests over random convex hulls -----------------------------------------------
@st.composite
def hull_cases(draw: st.DrawFn) -> dict:
    k = draw(st.integers(3, 9))
    gaps = np.array(draw(st.lists(st.floats(0.3, 1.0), min_size=k, max_size=k)))
    rot = draw(st.floats(0.0, 2 * np.pi))
    a = draw(st.floats(1.0, 3.0))
    b = a * draw(st.floats(0.4, 1.0))
    ang = rot + 2 * np.pi * np.cumsum(gaps) / gaps.sum()
    pts = np.column_stack([a * np.cos(ang), b * np.sin(ang)])
    pts -= pts.mean(axis=0)
    hull = ConvexHull.from_vertices(pts)
    n = draw(st.integers(3, 8))
    cone = math.radians(draw(st.floats(30.0, 90.0)))
    sigma = min(0.5, 0.1 * hull.perimeter_m / n)
    s0 = np.array(draw(st.lists(st.floats(0.0, 0.999), min_size=n, max_size=n))) \
        * hull.perimeter_m
    th0 = np.array(draw(st.lists(st.floats(-np.pi, np.pi), min_size=n, max_size=n)))
    return dict(hull=hull, s0=s0, th0=th0, cone=cone, sigma=sigma)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hull_cases())
def test_property_random_hulls(case: dict) -> None:
    hull, cone, sigma = case["hull"], case["cone"], case["sigma"]
    kw = dict(cone_half_angle_rad=cone, min_separation_m=sigma)
    r = generate_attachment_poses(hull, case["s0"], case["th0"], M, IZ, **kw)
    assert_monotone(r.measure_history)
    assert r.monotone
    assert_feasible(hull, r.poses_body, r.arc_positions_m, cone, sigma)
    g = generate_attachment_poses_global(hull, case["s0"], case["th0"], M, IZ, starts=6,
                                         refine=2, rounds=1, grid_points=24, grid_thetas=5,
                                         **kw)
    assert g.measure_final >= r.measure_final
    assert_monotone(g.measure_history)
    assert_feasible(hull, g.poses_body, g.arc_positions_m, cone, sigma)


@settings(max_examples=40, deadline=None)
@given(hull_cases(), st.lists(st.floats(-20.0, 40.0), min_size=1, max_size=12))
def test_property_vectorised_hull_walk(case: dict, s_list: list[float]) -> None:
    hull = case["hull"]
    s = np.array(s_list + hull.cumulative_s_m.tolist())  # include every vertex exactly
    pts = hull.points_at(s)
    verts = hull.vertex_indices(s)
    ccw, cw = hull.distances_to_corners_m(s)
    for i, si in enumerate(s):
        if hull.wrap_s(si) >= hull.perimeter_m:
            continue  # the scalar methods' wrap can round up to P (then disagree)
        assert np.allclose(pts[i], hull.point_at(si), atol=1e-12)
        v = hull.vertex_at(si)
        assert verts[i] == (-1 if v is None else v)
        assert ccw[i] == pytest.approx(hull.distance_to_corner_m(si, +1), abs=1e-12)
        if hull.wrap_s(si) > 1e-7:  # the scalar method gives 0 CW from vertex 0
            assert cw[i] == pytest.approx(hull.distance_to_corner_m(si, -1), abs=1e-12)


def test_spread_phantoms_raises_when_impossible() -> None:
    with pytest.raises(ValueError, match="too small"):
        spread_phantoms(ConvexHull.rectangle(1.0, 1.0), np.zeros(6), 0.9)


def test_gradient_step_is_the_climbs_first_accepted_step() -> None:
    """attachment_gradient_step (eq. 5's update rule) is exactly the step the climb takes
    first when it raises the measure."""
    hull = ConvexHull.rectangle(3.0, 2.0)
    s0, th0 = np.array([1.0, 3.5, 6.0]), np.array([np.pi, -np.pi / 2 + 0.3, 0.2])
    for h in (0.002, 0.01, 0.05):
        s1, th1, v1 = attachment_gradient_step(hull, s0, th0, M, IZ, h)
        r = generate_attachment_poses(hull, s0, th0, M, IZ, max_iterations=1, initial_step=h)
        assert v1 > r.measure_initial
        assert r.measure_final == v1
        np.testing.assert_array_equal(r.arc_positions_m, s1)
        np.testing.assert_array_equal(r.poses_body[:, 2], th1)


# --- large fleets on large hulls (issue 12) ------------------------------------------------
def _ring_start(hull: ConvexHull, n: int, offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """n vessels on a ring ``offset_m`` outside ``hull``, bows to its centre (NOTES P7)."""
    ring = ConvexHull(hull.vertices_m * (1.0 + offset_m / np.abs(hull.vertices_m).max()))
    pts = ring.points_at((np.arange(n) + 0.5) / n * ring.perimeter_m)
    heads = np.arctan2(-pts[:, 1], -pts[:, 0]) + 0.05 * np.sin(1.7 * np.arange(n))
    return initial_phantoms(hull, pts, heads, CONE)


@settings(max_examples=25, deadline=None)
@given(hull_cases(), st.integers(24, 60), st.floats(3.0, 30.0), st.integers(0, 2**31 - 1))
def test_property_pair_finder_finds_every_close_pair(case: dict, n: int, scale: float,
                                                     seed: int) -> None:
    """The sort along the boundary finds every pair closer than sigma (NOTES P10), and its
    per-phantom reductions equal the dense n x n ones."""
    hull = ConvexHull.from_vertices(case["hull"].vertices_m * scale)
    rng = np.random.default_rng(seed)
    sigma = SIGMA
    window = arc_window_m(hull.vertices_m, reach_m(sigma))
    S = rng.random((3, n)) * hull.perimeter_m
    S[1, : n // 2] = S[1, 0] + rng.random(n // 2) * 2.0  # a cluster
    S = np.mod(S, hull.perimeter_m)
    pts = hull.points_at(S)
    d = pairwise_distances_m(pts) + np.eye(n) * 1e9
    pairs = find_pairs(S, hull.perimeter_m, window)
    if pairs.order is None:
        return  # dense: nothing to compare
    got = np.zeros((3, n, n), dtype=bool)
    rows = np.arange(3)[:, None, None]
    got[rows, pairs.a[:, :, None], pairs.b] = True
    got |= np.swapaxes(got, 1, 2)
    assert np.all(got[d < reach_m(sigma)])
    dp = pairs.dist(pts)
    assert np.array_equal(pairs.any_of(dp < sigma), np.any(d < sigma, axis=-1))
    assert np.array_equal(pairs.min_of(np.where(dp < sigma, dp, np.inf)),
                          np.min(np.where(d < sigma, d, np.inf), axis=-1))


def test_arc_window_needs_edges_apart() -> None:
    thin = ConvexHull.rectangle(20.0, 0.4)  # its long edges 0.4 m apart: no window
    assert arc_window_m(thin.vertices_m, reach_m(SIGMA)) is None
    assert find_pairs(np.zeros((1, 40)), thin.perimeter_m, None).order is None


def test_large_fleet_climb_is_the_dense_climb(monkeypatch: pytest.MonkeyPatch) -> None:
    """40 phantoms on the 60 m x 40 m barge: the sorted pairs give the dense form's climb,
    bit for bit (the separation rule sees the same pairs, by the same formulas)."""
    hull = ConvexHull.rectangle(60.0, 40.0)
    s0, th0 = _ring_start(hull, 40, 12.0)
    s0[1::2] = s0[::2] + 0.05  # pairs closer than sigma: the rule acts from the start
    kw = dict(max_iterations=300)
    sparse = generate_attachment_poses(hull, s0, th0, 5e4, 2.17e7, **kw)
    monkeypatch.setattr(pairs_module, "_DENSE_BELOW", 10**9)
    dense = generate_attachment_poses(hull, s0, th0, 5e4, 2.17e7, **kw)
    np.testing.assert_array_equal(sparse.poses_body, dense.poses_body)
    np.testing.assert_array_equal(sparse.measure_history, dense.measure_history)
    assert_feasible(hull, sparse.poses_body, sparse.arc_positions_m, CONE, SIGMA)


def test_large_fleet_sweep_matches_the_general_sweep(monkeypatch: pytest.MonkeyPatch) -> None:
    """The sweep's large-fleet path (rank-one V, sigma against the near phantoms only)
    reaches the same V as the general path from the same states."""
    hull = ConvexHull.rectangle(60.0, 40.0)
    climber = _Climber(hull, 5e4, 2.17e7, CapabilityMeasure(), CONE, SIGMA, 10, 0.05, 1e-9,
                       "transfer")
    S, TH = attachment_starts(hull, 32, 3, CONE, SIGMA, np.random.default_rng(4))
    grid = climber.boundary.grid(48, 5)

    def swept() -> np.ndarray:
        s, th, changed = _sweep(climber, S.copy(), TH.copy(), grid, 5)
        assert changed.all()
        _, e, _ = climber.boundary.locate(s)
        p = climber.boundary.points(s, e)
        assert all(min_pairwise_distance_m(p[r]) >= SIGMA for r in range(len(p)))
        return climber.evaluator.evaluate(p[..., 0], p[..., 1], th)[0]

    fast = swept()
    monkeypatch.setattr(sweep_module, "_DENSE_BELOW", 10**9)
    np.testing.assert_allclose(fast, swept(), rtol=1e-9)


def test_large_hull_climb_converges() -> None:
    """Issue 12: on the 60 m x 40 m barge the climb converges well before its iteration cap
    (it stopped at the 2000-iteration cap with the step rule of small hulls)."""
    hull = ConvexHull.rectangle(60.0, 40.0)
    s0, th0 = _ring_start(hull, 32, 12.0)
    r = generate_attachment_poses(hull, s0, th0, 5e4, 2.17e7)
    assert r.converged and r.iterations < 2000
    assert_monotone(r.measure_history)
    assert_feasible(hull, r.poses_body, r.arc_positions_m, CONE, SIGMA)


def test_large_fleet_global_search_keeps_its_invariants() -> None:
    """Issue 12, the global method's large-fleet path (32 phantoms on the 60 m x 40 m barge:
    pruned start climbs, the 250-iteration cap, the incremental sweep): every pose on the
    hull with an achievable thrust angle, every pair sigma apart, the measure that of the
    poses and never below the paper climb from the same start."""
    hull = ConvexHull.rectangle(60.0, 40.0)
    s0, th0 = _ring_start(hull, 32, 12.0)
    m, iz = 5e4, 2.17e7
    paper = generate_attachment_poses(hull, s0, th0, m, iz)
    g = generate_attachment_poses_global(hull, s0, th0, m, iz, starts=12, rounds=3, kicks=1,
                                         kick_starts=6)
    assert g.method == "global" and g.starts > 13 and g.monotone
    assert g.measure_final >= paper.measure_final
    assert g.measure_final == pytest.approx(CapabilityMeasure().value(g.poses_body, m, iz),
                                            rel=1e-9)
    assert_feasible(hull, g.poses_body, g.arc_positions_m, CONE, SIGMA)
    assert all(thrust_angle_is_achievable(hull, s, th, CONE)
               for s, th in zip(g.arc_positions_m, g.poses_body[:, 2], strict=True))
    if g.best_start > 0:  # a stacked climb won: it stopped by the cap at the latest
        assert g.iterations <= 250


@settings(max_examples=8, deadline=None)
@given(st.floats(0.0, 200.0), st.sampled_from([0.75, 0.8]), st.integers(0, 2**32 - 1))
def test_spread_keeps_each_phantom_near_where_it_was(offset_m: float, sigma_m: float,
                                                     seed: int) -> None:
    """240 phantoms round a 60 m x 40 m barge, crowded enough that the spread falls back to
    even spacing: each phantom moves at most about one spacing, never across the hull (the
    fallback's phase was the plain mean of arc positions, ~P/2, and sent every phantom
    100 m round the hull: every docking target across the barge from its vessel)."""
    hull = ConvexHull.rectangle(60.0, 40.0)
    P, n = hull.perimeter_m, 240
    rng = np.random.default_rng(seed)
    s = offset_m + (np.arange(n) + rng.uniform(-0.3, 0.3, n)) * P / n
    rng.shuffle(s)
    out = spread_phantoms(hull, s, sigma_m)
    moved = np.abs(np.mod(out - s + P / 2, P) - P / 2)
    assert float(np.max(moved)) <= 1.5 * P / n
    assert min_pairwise_distance_m(hull.points_at(out)) >= sigma_m - 1e-9
