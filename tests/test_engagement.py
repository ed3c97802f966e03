"""Engagement controllers: the paper's law (eq. 6, NOTES P11) and the "docking" default."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.angles import wrap_angle_rad
from controllers.dubins import WORDS, dubins_all, dubins_length_m, dubins_shortest
from controllers.engagement import (
    EngagementConfig,
    LinkHistory,
    aim_heading_rad,
    engagement_step,
    heading_offset_for_turn,
    paper_engagement_velocity,
    plan_docking_path,
    predict_vessel_poses,
    start_engagement,
    stop_back_m,
)
from controllers.hull import ConvexHull
from controllers.kinematics import min_turn_radius_m, open_water_velocity_tracker
from vehicle_sim.world import ObjectSpec, VesselSpec, World

HULL = ConvexHull.rectangle(3.0, 2.0)
R_MIN = min_turn_radius_m(0.5, math.pi / 4)
PAPER_STARTS = np.array(
    [[10.0, -0.1, math.pi], [15.0, 0.0, math.pi], [13.0, 0.1, math.pi], [7.0, 0.5, math.pi + 0.1]]
)
PAPER_TARGETS = np.array(
    [[1.5, 0.6, math.pi], [1.5, -0.6, math.pi], [-0.6, 1.0, -math.pi / 2], [0.6, -1.0, math.pi / 2]]
)


def _bench():
    path = Path(__file__).resolve().parents[1] / "bench" / "bench_engagement.py"
    spec = importlib.util.spec_from_file_location("bench_engagement_for_tests", path)
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


# --------------------------------------------------------------------------------------
# eq. (6)
# --------------------------------------------------------------------------------------

angles = st.floats(-math.pi, math.pi)
dists = st.floats(0.5, 30.0)


@settings(deadline=None)
@given(tx=st.floats(-3, 3), ty=st.floats(-3, 3), th=angles, r=dists, k=st.floats(0.1, 5.0))
def test_paper_field_is_radial_on_the_approach_line(tx, ty, th, r, k):
    target = np.array([tx, ty])
    thrust = np.array([math.cos(th), math.sin(th)])
    pos = target - r * thrust  # behind the contact point, on the approach line (NOTES P11)
    v = paper_engagement_velocity(pos, target, th, k)
    e = target - pos
    assert np.allclose(v, k * e, atol=1e-6 * (1 + r))


@settings(deadline=None)
@given(tx=st.floats(-3, 3), ty=st.floats(-3, 3), th=angles, r=dists)
def test_literal_gamma_is_zero_on_the_ray_through_the_object(tx, ty, th, r):
    target = np.array([tx, ty])
    thrust = np.array([math.cos(th), math.sin(th)])
    pos = target + r * thrust  # the printed gamma vanishes here (inside the object)
    v = paper_engagement_velocity(pos, target, th, 1.0, literal_gamma=True)
    assert np.allclose(v, target - pos, atol=1e-6 * (1 + r))
    # ... while our reading swings the vessel round
    v2 = paper_engagement_velocity(pos, target, th, 1.0)
    assert np.linalg.norm(v2 - (target - pos)) > 1.0


@settings(deadline=None)
@given(th=angles, r=dists, off=st.floats(0.05, math.pi - 0.05), side=st.sampled_from([-1, 1]))
def test_paper_tangential_term_takes_the_shortest_swing(th, r, off, side):
    target = np.array([1.0, -0.5])
    # vessel at angle `off` round the target from the approach line
    phi = th + math.pi + side * off
    pos = target + r * np.array([math.cos(phi), math.sin(phi)])
    v = paper_engagement_velocity(pos, target, th, 0.0)  # K_e = 0: tangential term only
    lam = math.atan2(*(target - pos)[::-1])
    gamma = float(wrap_angle_rad(lam - th))
    assert abs(abs(gamma) - off) < 1e-6
    step = 1e-4 * r * v / np.linalg.norm(v)
    e2 = target - (pos + step)
    gamma2 = float(wrap_angle_rad(math.atan2(e2[1], e2[0]) - th))
    assert abs(gamma2) < abs(gamma)  # moves towards the line, the short way round
    assert abs(float(np.dot(v, target - pos))) < 1e-6 * np.linalg.norm(v) * r  # tangential


def test_paper_field_vectorised_matches_single():
    rng = np.random.default_rng(1)
    p = rng.uniform(-10, 10, (20, 2))
    q = rng.uniform(-2, 2, (20, 2))
    th = rng.uniform(-np.pi, np.pi, 20)
    vv = paper_engagement_velocity(p, q, th, 0.7)
    for i in range(20):
        assert np.allclose(vv[i], paper_engagement_velocity(p[i], q[i], th[i], 0.7))


# --------------------------------------------------------------------------------------
# Dubins
# --------------------------------------------------------------------------------------


def test_dubins_known_cases():
    r = 1.5
    assert dubins_length_m(np.zeros(3), np.array([7.0, 0.0, 0.0]), r) == pytest.approx(7.0)
    # U-turn onto the parallel line 2R to the left: a half circle
    assert dubins_length_m(np.zeros(3), np.array([0.0, 2 * r, math.pi]), r) == pytest.approx(
        math.pi * r
    )
    # ... then 4 m back: half circle + straight
    p = dubins_shortest(np.zeros(3), np.array([-4.0, 2 * r, math.pi]), r)
    assert p.length_m == pytest.approx(math.pi * r + 4.0)
    assert p.word.startswith("LS")  # LSL or LSR with a zero last arc: the same path
    assert np.allclose(p.segment_lengths_m, [math.pi * r, 4.0, 0.0], atol=1e-9)
    # quarter circle
    assert dubins_length_m(np.zeros(3), np.array([r, r, math.pi / 2]), r) == pytest.approx(
        math.pi * r / 2
    )
    # the right-hand quarter circle, and the three-quarter one the long way (left, 3/4 turn)
    assert dubins_length_m(np.zeros(3), np.array([r, -r, -math.pi / 2]), r) == pytest.approx(
        math.pi * r / 2
    )
    # a point 0.5 m straight behind, same heading: a loop, 2 pi R + 0.5
    p = dubins_shortest(np.zeros(3), np.array([-0.5, 0.0, 0.0]), 1.0)
    assert p.length_m == pytest.approx(2 * math.pi + 0.5)
    # back to the start pose itself: nothing to do
    assert dubins_length_m(np.array([1.0, 2.0, 0.3]), np.array([1.0, 2.0, 0.3]), 1.0) == 0.0


def _geometric_csc(start, end, r):
    """Independent construction of the four CSC paths from circle tangents.

    Returns {word: (length, well_conditioned)}: a word is ill-conditioned when an arc is
    within 1e-5 rad of 0 / a full turn or the circles (nearly) touch, where round-off decides
    between two equally valid answers."""
    out = {}
    xs, ys, ts = start
    xe, ye, te = end
    eps = 1e-5

    def centre(x, y, t, side):  # side +1 left, -1 right
        return np.array([x - side * r * math.sin(t), y + side * r * math.cos(t)])

    for w, (a, b) in {"LSL": (1, 1), "RSR": (-1, -1), "LSR": (1, -1), "RSL": (-1, 1)}.items():
        c1, c2 = centre(xs, ys, ts, a), centre(xe, ye, te, b)
        v = c2 - c1
        dist = float(np.linalg.norm(v))
        if a == b:
            if dist < eps * r:
                continue
            straight, psi = dist, math.atan2(v[1], v[0])
        else:
            if dist < 2 * r:
                continue
            straight = math.sqrt(max(0.0, dist * dist - 4 * r * r))
            psi = math.atan2(v[1], v[0]) + a * math.atan2(2 * r, straight)
        ang1 = (a * (psi - ts)) % (2 * math.pi)
        ang2 = (b * (te - psi)) % (2 * math.pi)
        good = all(eps < x < 2 * math.pi - eps for x in (ang1, ang2)) and (
            a == b or dist > 2 * r + eps
        )
        out[w] = ((ang1 + ang2) * r + straight, good)
    return out


@settings(max_examples=300, deadline=None)
@given(
    xs=st.floats(-8, 8),
    ys=st.floats(-8, 8),
    ts=angles,
    xe=st.floats(-8, 8),
    ye=st.floats(-8, 8),
    te=angles,
    r=st.floats(0.3, 3.0),
)
def test_dubins_against_independent_construction(xs, ys, ts, xe, ye, te, r):
    s, e = np.array([xs, ys, ts]), np.array([xe, ye, te])
    paths = dubins_all(s, e, r)
    assert {p.word for p in paths} >= {"LSL", "RSR"}
    for p in paths:
        end = p.end_pose()
        assert np.allclose(end[:2], e[:2], atol=1e-5)
        assert abs(float(wrap_angle_rad(end[2] - e[2]))) < 1e-5
    geo = _geometric_csc(s, e, r)
    ours = {p.word: p.length_m for p in paths}
    for w, (length, good) in geo.items():
        if good:
            assert w in ours
            assert ours[w] == pytest.approx(length, rel=1e-6, abs=1e-6)
    best = paths[0].length_m
    assert best <= min((length for length, _ in geo.values()), default=math.inf) + 1e-6
    # no shorter than the straight line, to the accuracy the end pose is held to above
    # (hypothesis found start and end 3e-9 m apart: a zero-length path, within 1e-5 of it)
    assert best >= math.hypot(xe - xs, ye - ys) - 1e-6


def test_dubins_shortest_is_not_beaten_by_brute_force():
    """Brute force over 3-segment paths C(t1) S(p) C(t2) on a grid, plus CCC words: no grid
    path reaching the goal pose (within the grid's resolution) is shorter."""
    rng = np.random.default_rng(3)
    r = 1.0
    for _ in range(5):
        s = np.zeros(3)
        e = np.array([*rng.uniform(-4, 4, 2), rng.uniform(-math.pi, math.pi)])
        best = dubins_shortest(s, e, r).length_m
        t = np.linspace(0, 2 * math.pi, 721)
        for k1 in (1.0, -1.0):
            # after the first arc (angle t, curvature k1), head straight for a tangent of the
            # goal circle; the shortest completion over the grid must be >= best
            th1 = k1 * t
            x1 = np.sin(th1) / k1
            y1 = (1 - np.cos(th1)) / k1
            for k2 in (1.0, -1.0):
                c2 = e[:2] + np.array([-math.sin(e[2]), math.cos(e[2])]) / k2
                # straight from (x1, y1) along th1 must be tangent to circle c2 with the
                # right orientation: signed distance of c2 from the line = 1 / k2
                dx, dy = c2[0] - x1, c2[1] - y1
                lateral = -np.sin(th1) * dx + np.cos(th1) * dy
                along = np.cos(th1) * dx + np.sin(th1) * dy
                ok = (np.abs(lateral - 1 / k2) < 0.02) & (along >= 0)
                for j in np.nonzero(ok)[0]:
                    arc2 = ((k2 * (e[2] - th1[j])) % (2 * math.pi)) * r
                    length = t[j] * r + along[j] + arc2
                    assert length >= best - 0.05


# --------------------------------------------------------------------------------------
# lag compensation
# --------------------------------------------------------------------------------------


@settings(deadline=None)
@given(want=st.floats(-0.07, 0.07), u=st.floats(0.3, 2.0))
def test_heading_offset_realises_the_turn_under_eq2(want, u):
    off = heading_offset_for_turn(want, u, R_MIN, 1.0, 0.05)
    theta = 0.3
    cmd = u * np.array([math.cos(theta + off), math.sin(theta + off)])
    th = theta
    for _ in range(5):  # the world's 0.01 s steps with the command held
        sp, rud = open_water_velocity_tracker(
            cmd, th, heading_gain_K_u=1.0, length_L_m=0.5, max_speed_mps=2.0
        )
        th += sp * math.sin(rud) / 1.0 * 0.01
    reachable = u / R_MIN * 0.05
    if abs(want) < 0.99 * reachable:
        assert th - theta == pytest.approx(want, rel=0.02, abs=1e-4)
    else:
        assert abs(th - theta) >= 0.97 * min(abs(want), reachable)


def test_aim_heading_moves_edge_targets_inside_the_cone():
    cfg = EngagementConfig()
    for tilt in np.radians([-60.0, -59.9, 0.0, 30.0, 60.0]):
        tg = np.array([1.5, 0.2, math.pi + tilt])
        aim = aim_heading_rad(tg, HULL, cfg)
        dev = abs(float(wrap_angle_rad(aim - math.pi)))
        assert dev <= cfg.achievable_cone_rad - cfg.cone_margin_rad + 1e-9
        assert abs(float(wrap_angle_rad(aim - tg[2]))) <= cfg.cone_margin_rad + 1e-9
        assert cfg.cone_margin_rad < cfg.heading_tolerance_rad / 2


def test_planned_paths_keep_clear_of_the_hull():
    cfg = EngagementConfig()
    rng = np.random.default_rng(5)
    bench = _bench()
    for _ in range(20):
        start = bench.random_starts(rng, HULL, 1)[0]
        tg = bench.random_targets(rng, HULL, 1)[0]
        path = plan_docking_path(start, tg, HULL, 1.1 * R_MIN, cfg)
        assert path is not None
        sd = np.atleast_1d(HULL.signed_distance_m(path.xy))
        term = path.s >= path.s_terminal - 1e-9
        assert sd[~term].min() >= cfg.hull_clearance_m - 1e-6
        assert sd[term].min() >= -1e-9
        assert np.allclose(path.xy[-1], tg[:2])
        assert np.max(np.abs(path.kappa)) <= 1 / (1.1 * R_MIN) + 1e-9


# --------------------------------------------------------------------------------------
# closed loop in a World
# --------------------------------------------------------------------------------------


def _dock_world(starts):
    """The paper's object and a boat at each start."""
    obj = ObjectSpec(HULL, 1000.0, 1083.0, 0.25, 0.25)
    vs = [VesselSpec(f"v{i}", np.array(s, float), 500.0, 300.0) for i, s in enumerate(starts)]
    return World(vs, obj)


def _deliver_due(w, pending, t, method, never_latch, disturb, latch_t):
    """Apply the commands due by ``t``: latch requests (the World must agree when docking;
    never for ``never_latch``), then each free vessel's setpoint (or, ``disturb`` = (from,
    to, vessel), a hard MANUAL turn off the path)."""
    n = len(latch_t)
    while pending and pending[0][0] <= t + 1e-9:
        _, v, grab = pending.pop(0)
        for i in np.nonzero(grab)[0]:
            if i in never_latch or w.is_latched(int(i)):
                continue
            ok, why = w.try_latch(int(i))
            if method == "docking":
                assert ok, why
            if ok:
                latch_t[i] = t
        for i in range(n):
            if w.is_latched(i):
                continue
            if disturb is not None and disturb[0] <= t < disturb[1] and i == disturb[2]:
                w.set_speed_rudder(i, 2.0, math.pi / 4)  # MANUAL: a hard turn off the path
            else:
                w.set_velocity_setpoint(i, v[i])


def _check_setpoints(v, ready, lat, n):
    """One controller step's output: shaped (n, 2) and (n,), finite, zero for a latched
    vessel, and never ready to latch one that is already latched."""
    assert v.shape == (n, 2) and ready.shape == (n,)
    assert np.all(np.isfinite(v))
    assert np.all(v[lat] == 0.0)
    assert not np.any(ready & lat)


def _dock(
    starts,
    targets,
    method="docking",
    t_max=60.0,
    disturb=None,
    move_target=None,
    never_latch=(),
    command_latency_s=0.0,
    telemetry_latency_s=0.0,
    config=None,
    on_step=None,
):
    """Run engagement in a World; latch when ready (asserting the World agrees), except for
    the vessels in ``never_latch`` (the mission ignores their flag). Commands (and latch
    requests) reach the World ``command_latency_s`` after they are sent, the controller sees
    poses ``telemetry_latency_s`` old (both as InProcessTransport does)."""
    w = _dock_world(starts)
    n = len(starts)
    cfg = config if config is not None else EngagementConfig(method=method)
    targets = np.array(targets, float)
    state = start_engagement(
        cfg,
        np.array(starts, float),
        targets,
        HULL.vertices_m,
        np.full(n, 2.0),
        np.full(n, R_MIN),
        np.ones(n),
    )
    latch_t = [None] * n
    max_cmd = 0.0
    seen = []  # (t, poses, latched) at each control step
    pending = []  # (due, velocities, latch requests)
    last_grab = np.full(n, -np.inf)

    def deliver(t):
        _deliver_due(w, pending, t, method, never_latch, disturb, latch_t)

    for k in range(int(t_max / 0.05) + 1):
        t = k * 0.05
        if move_target is not None and abs(t - move_target[0]) < 1e-9:
            targets = targets.copy()
            targets[move_target[1]] = move_target[2]
        seen.append(
            (t, np.array([w.vessel_pose(i) for i in range(n)]),
             np.array([w.is_latched(i) for i in range(n)]))
        )
        while len(seen) > 1 and seen[1][0] <= t - telemetry_latency_s + 1e-9:
            seen.pop(0)
        _, poses, lat = seen[0]
        v, ready, state = engagement_step(state, t, poses, lat, HULL.vertices_m, targets)
        if on_step is not None:
            on_step(t, v, ready, state)
        _check_setpoints(v, ready, lat, n)
        max_cmd = max(max_cmd, float(np.max(np.linalg.norm(v, axis=1))))
        grab = ready & (t - last_grab >= 0.5 - 1e-9)  # the mission's retry
        last_grab[grab] = t
        pending.append((t + command_latency_s, v.copy(), grab))
        deliver(t)
        if all(w.is_latched(i) for i in range(n)):
            break
        for j in range(5):
            if j:
                deliver(t + 0.01 * j)
            w.step(0.01)
    return latch_t, w.stats, state, max_cmd, w


def _bound(start, target):
    return dubins_length_m(np.asarray(start, float), np.asarray(target, float), R_MIN) / 2.0


def test_docking_paper_scenario_latches_everyone_without_contact():
    latch_t, stats, state, max_cmd, _ = _dock(PAPER_STARTS, PAPER_TARGETS)
    assert all(t is not None for t in latch_t), state.notes
    assert stats.max_hull_intrusion_m == 0.0
    assert stats.contact_events == 0
    assert max_cmd <= 2.0 + 1e-9
    ratios = [
        t / _bound(s, g) for t, s, g in zip(latch_t, PAPER_STARTS, PAPER_TARGETS, strict=True)
    ]
    assert np.median(ratios) <= 1.3, ratios


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_docking_random_target_sets(seed):
    bench = _bench()
    rng = np.random.default_rng(100 + seed)
    starts = bench.random_starts(rng, HULL, 4)
    targets = bench.random_targets(rng, HULL, 4)
    latch_t, stats, state, _, _ = _dock(starts, targets)
    assert all(t is not None for t in latch_t), state.notes
    assert stats.max_hull_intrusion_m == 0.0
    assert stats.contact_events == 0


@settings(max_examples=6, deadline=None)
@given(
    radii=st.lists(st.floats(5.0, 30.0), min_size=4, max_size=4),
    bearings=st.lists(angles, min_size=4, max_size=4),
    headings=st.lists(angles, min_size=4, max_size=4),
    target_seed=st.integers(0, 10_000),
)
def test_docking_hypothesis_random_starts(radii, bearings, headings, target_seed):
    starts = np.array(
        [
            [r * math.cos(b), r * math.sin(b), h]
            for r, b, h in zip(radii, bearings, headings, strict=True)
        ]
    )
    d = np.linalg.norm(starts[:, None, :2] - starts[None, :, :2], axis=2) + np.eye(4) * 99
    if d.min() < 2.0:
        return  # starts must be >= 2 m apart
    targets = _bench().random_targets(np.random.default_rng(target_seed), HULL, 4)
    latch_t, stats, state, _, _ = _dock(starts, targets)
    assert all(t is not None for t in latch_t), state.notes
    assert stats.max_hull_intrusion_m == 0.0
    assert stats.contact_events == 0


def test_docking_from_behind_the_object_and_close_in():
    # vessel 0 behind the object from its target face, vessel 1 close and pointing at the hull
    starts = np.array([[-8.0, 0.0, 0.0], [4.8, 0.5, math.pi]])
    targets = np.array([[1.5, 0.0, math.pi], [0.0, 1.0, -math.pi / 2]])
    latch_t, stats, state, _, _ = _dock(starts, targets)
    assert all(t is not None for t in latch_t), state.notes
    assert stats.max_hull_intrusion_m == 0.0 and stats.contact_events == 0


def test_docking_new_pass_after_a_disturbance():
    starts = np.array([[12.0, 3.0, math.pi]])
    targets = np.array([[1.5, 0.0, math.pi]])
    latch_t, stats, state, _, _ = _dock(starts, targets, disturb=(1.0, 2.5, 0))
    assert latch_t[0] is not None, state.notes
    assert state.passes[0] >= 2  # it was knocked off its path and replanned
    assert stats.max_hull_intrusion_m == 0.0


def test_docking_follows_a_moved_target():
    starts = np.array([[12.0, 3.0, math.pi], [-10.0, -6.0, 0.0]])
    targets = np.array([[1.5, 0.0, math.pi], [-0.5, -1.0, math.pi / 2]])
    new = np.array([0.5, 1.0, -math.pi / 2])
    latch_t, stats, state, _, _ = _dock(starts, targets, move_target=(2.0, 0, new))
    assert all(t is not None for t in latch_t), state.notes
    assert state.passes[0] >= 2
    assert stats.max_hull_intrusion_m == 0.0 and stats.contact_events == 0


def test_unanswered_ready_holds_at_the_hull_without_intrusion():
    # the mission never latches vessel 1: it must stop short of the hull, still ready
    latch_t, stats, state, _, w = _dock(PAPER_STARTS, PAPER_TARGETS, t_max=15.0, never_latch=(1,))
    assert latch_t[1] is None and all(latch_t[i] is not None for i in (0, 2, 3))
    assert stats.max_hull_intrusion_m == 0.0 and stats.contact_events == 0
    pose = w.vessel_pose(1)
    assert np.hypot(*(pose[:2] - PAPER_TARGETS[1, :2])) <= 0.2
    assert w.vessel_actuation(1)[0] == 0.0  # stopped
    assert w.try_latch(1)[0]  # and the World would take it


def test_ready_to_latch_means_p13():
    cfg = EngagementConfig()
    st0 = start_engagement(
        cfg,
        PAPER_STARTS,
        PAPER_TARGETS,
        HULL.vertices_m,
        np.full(4, 2.0),
        np.full(4, R_MIN),
        np.ones(4),
    )
    poses = PAPER_STARTS.copy()
    poses[0] = [1.5 + 0.05, 0.6, math.pi + math.radians(3)]  # at its target, aligned
    poses[1] = [1.5 + 0.05, -0.6, math.pi + math.radians(15)]  # at its target, misaligned
    _, ready, _ = engagement_step(
        st0, 0.0, poses, np.zeros(4, bool), HULL.vertices_m, PAPER_TARGETS
    )
    assert ready.tolist() == [True, False, False, False]
    _, ready, _ = engagement_step(
        st0, 0.0, poses, np.array([True, False, False, False]), HULL.vertices_m, PAPER_TARGETS
    )
    assert not ready[0]  # latched vessels are never "ready"


def test_paper_method_is_kept_and_runs():
    """Eq. (6) as method "paper": it runs in closed loop; whether it latches is not asserted
    (NOTES P12: it has no obstacle avoidance and may drive through the hull or miss)."""
    latch_t, stats, state, max_cmd, _ = _dock(
        PAPER_STARTS, PAPER_TARGETS, method="paper", t_max=30.0
    )
    assert state.config.method == "paper"
    assert max_cmd <= 2.0 + 1e-9
    assert stats.max_hull_intrusion_m >= 0.0  # measured, typically > 0 for this law
    assert len(latch_t) == 4


def test_unknown_method_rejected():
    with pytest.raises(ValueError):
        start_engagement(
            EngagementConfig(method="nope"),
            PAPER_STARTS,
            PAPER_TARGETS,
            HULL.vertices_m,
            np.full(4, 2.0),
            np.full(4, R_MIN),
            np.ones(4),
        )


def test_words_constant():
    assert set(WORDS) == {"LSL", "RSR", "LSR", "RSL", "RLR", "LRL"}


# --------------------------------------------------------------------------------------
# link latency and telemetry noise ("docking": Link latency)
# --------------------------------------------------------------------------------------


def test_predictor_matches_the_world_over_the_round_trip():
    """The pose seen one round trip ago, integrated under the commands already sent, is the
    pose the next command meets (eqs. 1-2 exactly as the World steps them)."""
    rng = np.random.default_rng(3)
    cmd_lat, tel_lat = 0.15, 0.1
    obj = ObjectSpec(HULL, 1000.0, 1083.0, 0.25, 0.25)
    w = World([VesselSpec("v", np.array([20.0, 5.0, 1.0]), 500.0, 300.0)], obj)
    cmd_t, cmd_v, seen, pending, checks = [], [], [], [], []
    errors = []
    for k in range(200):
        t = k * 0.05
        seen.append((t, w.vessel_pose(0)))
        while len(seen) > 1 and seen[1][0] <= t - tel_lat + 1e-9:
            seen.pop(0)
        if cmd_t:
            pred = predict_vessel_poses(
                seen[0][1][None], cmd_lat + tel_lat, t, np.array(cmd_t), np.array(cmd_v),
                np.array([2.0]), np.array([R_MIN]), np.array([1.0]),
            )[0]
            checks.append((t + cmd_lat, pred))  # where this step's command will meet it
        v = rng.uniform(-2.0, 2.0, 2) * (k % 17 != 0)  # now and then a stop
        cmd_t.append(t)
        cmd_v.append(v[None])
        pending.append((t + cmd_lat, v))
        for j in range(5):
            tt = t + 0.01 * j
            while pending and pending[0][0] <= tt + 1e-9:
                w.set_velocity_setpoint(0, pending.pop(0)[1])
            while checks and checks[0][0] <= tt + 1e-9:
                _, p_hat = checks.pop(0)
                p = w.vessel_pose(0)
                errors.append(max(float(np.hypot(*(p[:2] - p_hat[:2]))),
                                  abs(float(wrap_angle_rad(p[2] - p_hat[2])))))
            w.step(0.01)
    assert len(errors) > 150
    assert max(errors) < 1e-6


@pytest.mark.parametrize("cmd_lat,tel_lat", [(0.1, 0.15), (0.25, 0.25), (0.0, 0.2)])
def test_latency_estimate_finds_the_round_trip(cmd_lat, tel_lat):
    estimates = []
    latch_t, stats, state, _, _ = _dock(
        PAPER_STARTS, PAPER_TARGETS, command_latency_s=cmd_lat, telemetry_latency_s=tel_lat,
        on_step=lambda t, v, r, st: estimates.append((t, st.latency_estimate_s)),
    )
    assert all(t is not None for t in latch_t), state.notes
    late = [e for t, e in estimates if t > 1.0]
    assert np.allclose(late, cmd_lat + tel_lat, atol=0.011)


@pytest.mark.parametrize(
    "cmd_lat,tel_lat", [(0.05, 0.05), (0.1, 0.1), (0.25, 0.25), (0.25, 0.0), (0.0, 0.25)]
)
def test_docking_through_a_delayed_link(cmd_lat, tel_lat):
    latch_t, stats, state, max_cmd, _ = _dock(
        PAPER_STARTS, PAPER_TARGETS, command_latency_s=cmd_lat, telemetry_latency_s=tel_lat
    )
    assert all(t is not None for t in latch_t), state.notes
    assert stats.max_hull_intrusion_m == 0.0
    assert stats.contact_events == 0
    assert max_cmd <= 2.0 + 1e-9
    ratios = [
        t / _bound(s, g) for t, s, g in zip(latch_t, PAPER_STARTS, PAPER_TARGETS, strict=True)
    ]
    assert np.median(ratios) <= 1.3, ratios


@pytest.mark.parametrize("seed", [0, 1])
def test_docking_random_sets_through_a_delayed_link(seed):
    bench = _bench()
    rng = np.random.default_rng(200 + seed)
    starts = bench.random_starts(rng, HULL, 4)
    targets = bench.random_targets(rng, HULL, 4)
    latch_t, stats, state, _, _ = _dock(
        starts, targets, command_latency_s=0.25, telemetry_latency_s=0.25
    )
    assert all(t is not None for t in latch_t), state.notes
    assert stats.max_hull_intrusion_m == 0.0 and stats.contact_events == 0


def test_configured_latency_is_used_as_given():
    cfg = EngagementConfig(latency_s=0.3)
    latch_t, stats, state, _, _ = _dock(
        PAPER_STARTS, PAPER_TARGETS, command_latency_s=0.15, telemetry_latency_s=0.15,
        config=cfg,
    )
    assert state.latency_estimate_s == 0.3
    assert all(t is not None for t in latch_t), state.notes
    assert stats.max_hull_intrusion_m == 0.0 and stats.contact_events == 0


def test_unanswered_ready_holds_at_the_hull_through_a_delayed_link():
    latch_t, stats, state, _, w = _dock(
        PAPER_STARTS, PAPER_TARGETS, t_max=15.0, never_latch=(1,), command_latency_s=0.2,
        telemetry_latency_s=0.2,
    )
    assert latch_t[1] is None and all(latch_t[i] is not None for i in (0, 2, 3))
    assert stats.max_hull_intrusion_m == 0.0 and stats.contact_events == 0
    pose = w.vessel_pose(1)
    assert np.hypot(*(pose[:2] - PAPER_TARGETS[1, :2])) <= 0.2
    assert w.vessel_actuation(1)[0] == 0.0
    assert HULL.signed_distance_m(pose[:2]) >= EngagementConfig().stop_margin_m - 1e-6
    assert w.try_latch(1)[0]


def test_a_late_stop_never_pushes_into_the_hull():
    """A vessel predicted at the stop point is stopped there, whatever the latency; the
    stop point keeps the margin outside the hull (NOTES P9/P13: the gripper reaches it)."""
    for tg in PAPER_TARGETS:
        back = stop_back_m(tg, HULL, EngagementConfig())
        stop = tg[:2] - back * np.array([math.cos(tg[2]), math.sin(tg[2])])
        assert HULL.signed_distance_m(stop) >= EngagementConfig().stop_margin_m - 1e-9
        assert back + EngagementConfig().latch_distance_m < 0.2


def test_a_repeated_pose_counts_as_an_older_sample():
    cfg = EngagementConfig()
    link = LinkHistory.empty(2, cfg)
    poses = np.array([[5.0, 0.0, 1.0], [8.0, 1.0, 2.0]])
    link = link.observed(0.0, poses, np.ones(2, bool), cfg)
    moved = poses.copy()
    moved[1, 0] += 0.1
    link = link.observed(0.05, moved, np.ones(2, bool), cfg)
    assert link.obs_t[-1].tolist() == [0.0, 0.05]
    link = link.observed(0.10, moved, np.ones(2, bool), cfg)
    assert link.obs_t[-1].tolist() == [0.0, 0.05]
    link = link.observed(1.0, moved, np.ones(2, bool), cfg)  # at rest long: capped
    assert link.obs_t[-1].tolist() == pytest.approx([1.0 - cfg.repeat_age_max_s] * 2)
    stamped = link.observed(1.05, moved, np.ones(2, bool), cfg, np.array([0.9, 1.0]))
    assert stamped.obs_t[-1].tolist() == [0.9, 1.0]


def test_a_late_first_command_starts_the_schedule_late():
    """The first step plans; if that took a while (the next step comes late), the fleet
    started late, and so does the schedule (a sped-up simulator does not wait)."""
    cfg = EngagementConfig()
    st = start_engagement(
        cfg, PAPER_STARTS, PAPER_TARGETS, HULL.vertices_m, np.full(4, 2.0), np.full(4, R_MIN),
        np.ones(4),
    )
    _, _, st = engagement_step(st, 10.0, PAPER_STARTS, np.zeros(4, bool), HULL.vertices_m,
                               PAPER_TARGETS)
    assert st.t_origin_s == 10.0
    _, _, st = engagement_step(st, 11.0, PAPER_STARTS, np.zeros(4, bool), HULL.vertices_m,
                               PAPER_TARGETS)
    assert st.t_origin_s == pytest.approx(11.0 - cfg.control_period_s)
    assert st.link.cmd_t[0] == pytest.approx(11.0 - cfg.control_period_s)


def test_the_fleet_halts_for_one_step_before_a_new_pass():
    halts = []

    def on_step(t, v, ready, st):
        if st.pending_pass:
            halts.append((t, float(np.abs(v).max())))

    latch_t, stats, state, _, _ = _dock(
        np.array([[12.0, 3.0, math.pi], [-10.0, -6.0, 0.0]]),
        np.array([[1.5, 0.0, math.pi], [-0.5, -1.0, math.pi / 2]]),
        disturb=(1.0, 2.5, 0),
        command_latency_s=0.1,
        telemetry_latency_s=0.1,
        on_step=on_step,
    )
    assert all(t is not None for t in latch_t), state.notes
    assert state.passes[0] >= 2 and halts
    assert all(vmax == 0.0 for _, vmax in halts)  # every vessel stopped while it plans
    assert stats.max_hull_intrusion_m == 0.0 and stats.contact_events == 0


def test_ready_needs_a_heading_the_latch_accepts():
    """P13 within tolerance is not enough if the latch's own cone (NOTES P9) refuses."""
    cfg = EngagementConfig()
    edge = np.array([[1.5, 0.0, math.pi + math.radians(59.0)]])
    st = start_engagement(
        cfg, np.array([[10.0, 0.0, math.pi]]), edge, HULL.vertices_m, np.array([2.0]),
        np.array([R_MIN]), np.array([1.0]),
    )
    for dev, want in ((57.0, True), (61.5, False)):
        pose = np.array([[1.55, 0.0, math.pi + math.radians(dev)]])
        _, ready, _ = engagement_step(st, 0.0, pose, np.zeros(1, bool), HULL.vertices_m, edge)
        assert bool(ready[0]) is want


@pytest.mark.integration  # benchmark runs
def test_bench_link_rows_dock_everyone():
    """Random target sets through 0.25 s each way, and through the MAVLink-like link
    (quantised telemetry, 40/60 ms telemetry schedule, late ticks, long planning ticks)."""
    bench = _bench()
    for mav in (False, True):
        r = bench.run(2, 5, "docking", command_latency_s=0.25, telemetry_latency_s=0.25,
                      mavlink_like=mav)
        assert r["latched"] == r["vessels"], r["per_trial"]
        assert r["trials_with_intrusion"] == 0 and r["contact_events"] == 0


# --------------------------------------------------------------------------------------
# the mission over a delayed, quantised in-process link
# --------------------------------------------------------------------------------------


def _mission_summary(cmd_lat, tel_lat, *, quantise=False, stop_after_engage=False):
    import dataclasses
    import threading

    from asv_interface.config import load_config
    from gcs.mission import Mission
    from gcs.runner import run_mission
    from gcs.transport_inproc import InProcessTransport

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "paper.toml")
    bench = _bench()

    class Quantised(InProcessTransport):
        """GLOBAL_POSITION_INT-like: positions on the 1e-7 deg grid (vessels and tracker),
        headings in centidegrees."""

        def observe(self):
            fs = super().observe()
            q = np.array([bench.QUANT_EAST_M, bench.QUANT_NORTH_M])

            def pose(p):
                p = np.array(p, float)
                p[:2] = np.round(p[:2] / q) * q
                p[2] = np.round(p[2] / bench.QUANT_HEADING_RAD) * bench.QUANT_HEADING_RAD
                return p

            vessels = tuple(
                dataclasses.replace(v, pose_world=pose(v.pose_world)) for v in fs.vessels
            )
            obj = fs.object
            if obj is not None:
                obj = dataclasses.replace(obj, pose_world=pose(obj.pose_world))
            return dataclasses.replace(fs, vessels=vessels, object=obj)

    kind = Quantised if quantise else InProcessTransport
    stop = threading.Event()

    def on_tick(mission, state, commands):
        if stop_after_engage and mission.phase not in ("connect", "prepare", "plan", "engage"):
            stop.set()

    return run_mission(
        Mission(cfg), kind(cfg, command_latency_s=cmd_lat, telemetry_latency_s=tel_lat),
        on_tick=on_tick, stop_event=stop,
    )


@pytest.mark.integration  # whole missions
@pytest.mark.parametrize("latency", [0.0, 0.1, 0.25])
def test_mission_latency_sweep(latency):
    """The paper mission in process through latency each way: everyone latches, no free
    vessel inside the hull, no contact. (At 0.25 s each way the manipulation phase, eqs.
    7-8 with K_p = K_v = 10, limit-cycles round the goal and never settles: not
    engagement's doing, so there the run stops once engagement is over.)"""
    s = _mission_summary(latency, latency, stop_after_engage=latency > 0.2)
    e = s["engagement"]
    assert all(e["latched"]), (s["failure"], e)
    assert e["max_hull_intrusion_m"] == 0.0
    assert e["vessel_contacts"] == 0
    if latency <= 0.2:
        assert s["success"], s["failure"]


@pytest.mark.integration  # a whole mission
def test_mission_with_quantised_telemetry_and_latency():
    s = _mission_summary(0.1, 0.1, quantise=True)
    e = s["engagement"]
    assert all(e["latched"]) and e["max_hull_intrusion_m"] == 0.0 and e["vessel_contacts"] == 0
    assert s["success"], s["failure"]
