"""Docking plans off the control tick (issue 12): the engagement hands each plan to a
planner; while it is not ready every vessel holds (a heading hold in the mission, never a
zero velocity vector) and the plan clock stands still; the plan, once ready, is the one the
synchronous planner makes. Re-plans go the same way; one asked for while another is
pending is planned after it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.engagement import (
    EngagementConfig,
    PlanJob,
    engagement_step,
    plan_now,
    start_engagement,
)
from controllers.hull import ConvexHull
from gcs.mission_control import guidance_command
from gcs.planner import WorkerPlanner
from gcs.vessel import HeadingSpeedCommand, VesselState

HULL = ConvexHull.rectangle(3.0, 2.0).vertices_m
POSES = np.array([[10.0, 0.0, math.pi], [-10.0, 0.5, 0.0]])
TARGETS = np.array([[1.5, 0.0, math.pi], [-1.5, 0.5, 0.0]])
FREE = np.zeros(2, bool)
DT = 0.05


class Deferred:
    """A planner whose plans are ready only once released (what a worker looks like from
    the mission's thread, deterministically)."""

    def __init__(self) -> None:
        self.jobs: list[PlanJob] = []
        self.released = False

    def __call__(self, job: PlanJob):
        if not self.jobs or self.jobs[-1] is not job:
            self.jobs.append(job)
        return job.run() if self.released else None


def _start(planner=None):
    # (halt_to_replan off, as the mission runs it: a re-plan is asked for at once)
    return start_engagement(EngagementConfig(halt_to_replan=False), POSES, TARGETS, HULL,
                            np.full(2, 2.0), np.full(2, 1.414), np.ones(2), planner=planner)


def test_a_plan_not_ready_holds_every_vessel_and_the_plan_clock():
    planner = Deferred()
    st = _start(planner)
    assert st.plan_job is not None and all(p is None for p in st.plans)
    t_origin = []
    for k in range(3):
        v, ready, st = engagement_step(st, k * DT, POSES, FREE, HULL, TARGETS, planner=planner)
        assert not v.any() and not ready.any()  # zero rows: heading holds
        assert st.plan_job is planner.jobs[0]
        t_origin.append(st.t_origin_s)
    assert t_origin == pytest.approx([0.0, DT, 2 * DT])  # plan time stands at 0
    assert len(planner.jobs) == 1  # asked again for the same job, not a new one


def test_the_plan_once_ready_is_the_synchronous_plan_at_its_plan_time():
    sync = _start()
    v_sync, _, sync = engagement_step(sync, 0.0, POSES, FREE, HULL, TARGETS)
    planner = Deferred()
    st = _start(planner)
    _, _, st = engagement_step(st, 0.0, POSES, FREE, HULL, TARGETS, planner=planner)
    planner.released = True
    v, _, st = engagement_step(st, 0.3, POSES, FREE, HULL, TARGETS, planner=planner)
    assert st.plan_job is None
    assert st.t_origin_s == pytest.approx(0.3)  # the schedules start now
    for a, b in zip(st.plans, sync.plans, strict=True):
        assert a is not None and b is not None
        assert a.path.length_m == b.path.length_m
        np.testing.assert_array_equal(a.sched_t, b.sched_t)
        np.testing.assert_array_equal(a.sched_s, b.sched_s)
    np.testing.assert_allclose(v, v_sync, atol=1e-9)
    kinds = {(i, k) for i, k, _ in st.events}
    assert (0, "planned") in kinds and (1, "planned") in kinds


def test_a_plan_handed_over_with_its_table_is_taken_in_without_building_one(monkeypatch):
    """The tick that takes in a plan made off the tick (``with_track_table``, as
    gcs.planner hands it over) builds no tracking table, and steps as the plan made inline."""
    from controllers.engagement import with_track_table
    from controllers.engagement.track_table import TrackTable

    inline = _start()
    v_in, r_in, inline = engagement_step(inline, 0.0, POSES, FREE, HULL, TARGETS)
    jobs: list[PlanJob] = []

    def off_tick(job: PlanJob):
        jobs.append(job)
        return with_track_table(job.run()) if len(jobs) > 1 else None

    st = _start(off_tick)
    builds = []
    real = TrackTable.build
    monkeypatch.setattr(TrackTable, "build", staticmethod(lambda p: builds.append(1) or real(p)))
    v, r, st = engagement_step(st, 0.0, POSES, FREE, HULL, TARGETS, planner=off_tick)
    assert st.plan_job is None and builds == [1]  # the planner's own build, no other
    assert v.tobytes() == v_in.tobytes() and r.tobytes() == r_in.tobytes()
    assert st.track_table is not None and st.track_table.fits(st.plans)


def test_the_synchronous_planner_is_the_default():
    a, b = _start(), _start(plan_now)
    for k in range(5):
        va, ra, a = engagement_step(a, k * DT, POSES, FREE, HULL, TARGETS)
        vb, rb, b = engagement_step(b, k * DT, POSES, FREE, HULL, TARGETS, planner=plan_now)
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_array_equal(ra, rb)
    assert a.plan_job is None and b.plan_job is None


def test_a_replan_asked_while_one_is_pending_comes_after_it():
    planner = Deferred()
    planner.released = True
    st = _start(planner)
    _, _, st = engagement_step(st, 0.0, POSES, FREE, HULL, TARGETS, planner=planner)
    planner.released = False
    moved = TARGETS.copy()
    moved[0, 1] += 0.3  # vessel 0's target moves: a re-plan
    v, _, st = engagement_step(st, DT, POSES, FREE, HULL, moved, planner=planner)
    assert not v.any() and st.plan_job is planner.jobs[-1]
    assert planner.jobs[-1].which == (0,)
    moved2 = moved.copy()
    moved2[1, 1] -= 0.3  # while it is pending, vessel 1's target moves too
    _, _, st = engagement_step(st, 2 * DT, POSES, FREE, HULL, moved2, planner=planner)
    assert len(planner.jobs) == 2  # still the first re-plan
    planner.released = True
    v, _, st = engagement_step(st, 3 * DT, POSES, FREE, HULL, moved2, planner=planner)
    # the first re-plan came; the second (vessel 1) was asked for at once, and is ready
    assert [j.which for j in planner.jobs[1:]] == [(0,), (1,)]
    assert st.plan_job is None
    assert np.allclose(st.plans[0].target, moved2[0]) and np.allclose(st.plans[1].target,
                                                                       moved2[1])


def test_held_vessels_get_heading_holds_not_zero_velocities():
    planner = Deferred()
    st = _start(planner)
    v, _, st = engagement_step(st, 0.0, POSES, FREE, HULL, TARGETS, planner=planner)
    for i in range(2):
        vs = VesselState(index=i, name=f"v{i}", time_s=0.0, pose_world=POSES[i].copy())
        cmd = guidance_command(vs, v[i], st.astern_speed_mps[i])
        assert isinstance(cmd, HeadingSpeedCommand)
        assert cmd.heading_world_rad == pytest.approx(POSES[i, 2]) and cmd.speed_mps == 0.0


def test_the_worker_plans_on_a_thread_and_answers_when_ready():
    job = _start(Deferred()).plan_job
    assert job is not None
    worker = WorkerPlanner()
    assert worker(job) is None  # started, not ready
    assert worker.wait(60.0)
    got = worker(job)
    assert got is not None
    want = job.run()
    assert [p.path.length_m for p in got.plans] == [p.path.length_m for p in want.plans]
    assert worker.started == 1
    # handed over with the plans' tracking table built off the tick
    assert got.track_table is not None and got.track_table.fits(got.plans)


def test_a_newer_job_replaces_the_one_computing_and_errors_reach_the_caller():
    worker = WorkerPlanner()
    job = _start(Deferred()).plan_job
    assert job is not None
    broken = PlanJob(job.state, 0.0, job.poses[:1], job.latched, (0, 1), job.targets)
    assert worker(broken) is None
    assert worker(job) is None  # replaces it
    assert worker.wait(60.0)
    assert worker(job) is not None and worker.started == 2
    assert worker(broken) is None and worker.wait(60.0)
    with pytest.raises(IndexError):
        worker(broken)
