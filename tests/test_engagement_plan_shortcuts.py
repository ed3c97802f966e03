"""The plan's shortcuts give the plans of the full search (issue 12): the speed schedule's
dynamic program that checks each obstacle against the cells it can reach and stops at a
fixed point, and the fleet schedule that skips what a vessel failing ranked first makes
hopeless (other rankings, alternative paths for the others), against the full loops on
random small fleets (Hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import controllers.engagement.fleet_schedule as fleet_schedule
import controllers.engagement.replanning as replanning
import controllers.engagement.scheduling as scheduling
from controllers.engagement import EngagementConfig, start_engagement
from controllers.engagement.scheduling import _Obstacle
from controllers.hull import ConvexHull

HULL = ConvexHull.rectangle(3.0, 2.0).vertices_m
FACES = [  # (x, y) of a point on the face as a function of u in [0, 1], thrust heading
    (lambda u: (1.5, -0.9 + 1.8 * u), math.pi),
    (lambda u: (-1.5, -0.9 + 1.8 * u), 0.0),
    (lambda u: (-1.4 + 2.8 * u, 1.0), -math.pi / 2),
    (lambda u: (-1.4 + 2.8 * u, -1.0), math.pi / 2),
]


def _reference_reachable_cells(
    cell_xy: np.ndarray,
    no_wait: np.ndarray,
    obstacles: list[_Obstacle],
    t_start: float,
    t_clear: float,
    n_goal: int,
    m: int,
    dt: float,
    k_max: int,
) -> list[np.ndarray] | None:
    """The forward pass of the dynamic program: the reachable cells at each step, up to the
    first step (at or after ``t_clear``) that reaches a goal cell; None if none does within
    ``k_max`` steps or no cell stays reachable."""
    n_cells = len(cell_xy)
    reach = np.zeros(n_cells, dtype=bool)
    reach[0] = True
    history = [reach]
    chunk = 100
    k = 0
    while k < k_max:
        ks = np.arange(k + 1, min(k + 1 + chunk, k_max + 1))
        times = t_start + ks * dt
        forb = np.zeros((len(ks), n_cells), dtype=bool)
        for ob in obstacles:
            pos, rad = ob.positions_and_radii(times)
            d2 = (cell_xy[None, :, 0] - pos[:, None, 0]) ** 2 + (
                cell_xy[None, :, 1] - pos[:, None, 1]
            ) ** 2
            forb |= d2 < (rad**2)[:, None]
        for j in range(len(ks)):
            new = reach & ~no_wait
            for sh in range(1, m + 1):
                new[sh:] |= reach[:-sh]
            new &= ~forb[j]
            if not new.any():
                return None
            reach = new
            history.append(reach)
            k += 1
            if times[j] >= t_clear and reach[n_goal:].any():
                return history
    return None


class _NeverSure(set):
    """A ``certain`` set that never learns anything (the full loops)."""

    def add(self, item: object) -> None:
        pass


@st.composite
def fleets(draw):
    n = draw(st.integers(2, 5))
    face = draw(st.integers(0, 3))  # most targets on one face: they crowd each other
    targets, poses = [], []
    for _ in range(n):
        f = face if draw(st.booleans()) else draw(st.integers(0, 3))
        xy, th = FACES[f]
        targets.append([*xy(draw(st.floats(0.0, 1.0))), th])
        if draw(st.integers(0, 3)) == 0:
            # parked just inside the hull by a face: no path, a fixed point that may sit
            # too close to a target or a path (those vessels fail ranked first)
            x, y = FACES[face][0](draw(st.floats(0.0, 1.0)))
            inward = draw(st.floats(0.05, 0.4))
            poses.append([x - math.copysign(inward, x) if abs(x) == 1.5 else x,
                          y - math.copysign(inward, y) if abs(y) == 1.0 else y, 0.0])
        else:
            r, a = draw(st.floats(4.0, 10.0)), draw(st.floats(-math.pi, math.pi))
            poses.append([r * math.cos(a), r * math.sin(a), draw(st.floats(-math.pi, math.pi))])
    speeds = [draw(st.sampled_from([1.0, 2.0])) for _ in range(n)]
    return np.array(poses), np.array(targets), np.array(speeds)


def _plan(fleet):
    poses, targets, speeds = fleet
    n = len(poses)
    return start_engagement(EngagementConfig(halt_to_replan=False), poses, targets, HULL,
                            speeds, np.full(n, 1.414), np.ones(n))


def _same_plans(a, b) -> None:
    assert a.status == b.status and a.ranking == b.ranking and a.passes == b.passes
    for pa, pb in zip(a.plans, b.plans, strict=True):
        assert (pa is None) == (pb is None)
        if pa is not None:
            assert pa.path.description == pb.path.description
            np.testing.assert_array_equal(pa.sched_t, pb.sched_t)
            np.testing.assert_array_equal(pa.sched_s, pb.sched_s)


@settings(max_examples=40, deadline=None)
@given(fleets())
def test_the_shortcuts_plan_what_the_full_loops_plan(fleet):
    fast = _plan(fleet)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scheduling, "_reachable_cells", _reference_reachable_cells)
        mp.setattr(replanning, "_certain_failures", lambda *args, **kwargs: set())
        real_init = fleet_schedule._FleetScheduler.__init__

        def init(self, *args, **kwargs):
            real_init(self, *args, **kwargs)
            self.certain = _NeverSure()

        mp.setattr(fleet_schedule._FleetScheduler, "__init__", init)
        full = _plan(fleet)
    _same_plans(fast, full)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_the_dynamic_program_gives_the_full_one_s_cells(data):
    """Random obstacles (fixed points and straight-line plans that arrive and stay) about
    a straight path: the same reachable cells step by step, or the same None."""
    length = data.draw(st.floats(2.0, 30.0))
    ds = 0.05
    cell_s = np.arange(0.0, length + 5 * ds, ds)
    cell_xy = np.column_stack([cell_s, np.zeros_like(cell_s)])
    no_wait = cell_s >= length - 0.3
    obstacles = []
    for _ in range(data.draw(st.integers(0, 4))):
        end = np.array([data.draw(st.floats(-1.0, length + 1.0)), data.draw(st.floats(-1, 1))])
        if data.draw(st.booleans()):
            obstacles.append(_Obstacle(None, end, 0.0, data.draw(st.floats(0.2, 0.8))))
            continue
        start = end + np.array([data.draw(st.floats(-5, 5)), data.draw(st.floats(-5, 5))])
        t_arr = data.draw(st.floats(0.5, 20.0))
        path = scheduling._Path(np.array([0.0, float(np.hypot(*(end - start))) + 1e-3]),
                                np.array([start, end]), np.zeros(2), np.zeros(2), 0.0, "S")
        plan = scheduling._Plan(path, np.array([*end, 0.0]), np.array([0.0, t_arr]),
                                np.array([0.0, path.length_m]))
        obstacles.append(_Obstacle(plan, None, 0.7, data.draw(st.floats(0.2, 0.8))))
    n_goal = len(cell_s) - 5
    t_clear = data.draw(st.sampled_from([-math.inf, 1.0, 15.0]))
    args = (cell_xy, no_wait, obstacles, 0.0, t_clear, n_goal, 4, 0.1, 600)
    got = scheduling._reachable_cells(*args)
    want = _reference_reachable_cells(*args)
    assert (got is None) == (want is None)
    if got is not None:
        assert len(got) == len(want)
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 400), st.integers(1, 6), st.integers(0, 30))
def test_the_free_run_is_the_dynamic_program_without_obstacles(n_goal, m, capture):
    """No obstacle near the path: the closed-form cells are the dynamic program's."""
    n_cells = n_goal + m + 1
    no_wait = np.arange(n_cells) >= max(1, n_goal - capture)
    history = _reference_reachable_cells(np.zeros((n_cells, 2)), no_wait, [], 0.0,
                                         -math.inf, n_goal, m, 0.1, 10_000)
    assert history is not None
    assert scheduling._free_run_cells(no_wait, n_goal, m) == scheduling._backtrack(
        history, no_wait, n_goal, m)
