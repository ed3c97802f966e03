"""The docking planner in a worker process (gcs.planner.ProcessPlanner) and the runner's
off-tick planner (gcs.planner.OffTickPlanner): answers, supersede, a killed or hung worker
(fallback to the thread planner with a warning), no process left behind, a small plan
answered within the tick and a large one never waited for beyond the budget."""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asv_interface.config import load_config
from controllers.engagement import PlanJob, plan_now
from gcs import planner as planner_mod
from gcs.mission import Mission
from gcs.planner import OffTickPlanner, ProcessPlanner, WorkerPlanner, off_tick_planner
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG, ROOT
from tests.planner_jobs import SlowJob
from tests.test_engagement_planner import Deferred, _start

pytestmark = pytest.mark.integration  # starts worker processes


def _job() -> PlanJob:
    job = _start(Deferred()).plan_job
    assert job is not None
    return job


def _slow(job: PlanJob, delay_s: float) -> SlowJob:
    return SlowJob(**{f.name: getattr(job, f.name) for f in dataclasses.fields(job)},
                   delay_s=delay_s)


def _lengths(state: Any) -> list[float]:
    return [p.path.length_m for p in state.plans]


def _gone(pid: int) -> bool:
    """The process has exited (a zombie waiting for a reaper that is not us counts)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return "State:\tZ" in status


def _children() -> set[int]:
    """This process's live child processes (from /proc: every process's parent pid)."""
    me, out = os.getpid(), set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
        if int(fields[1]) == me and fields[0] != "Z":
            out.add(int(stat.parent.name))
    return out


def _poll(predicate: Any, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


@pytest.fixture
def process_planner():
    planner = ProcessPlanner()
    yield planner
    planner.close()


def test_the_process_plans_and_answers_when_ready(process_planner: ProcessPlanner) -> None:
    job = _job()
    assert process_planner(job) is None  # sent, not ready
    assert process_planner.wait(60.0)
    got = process_planner(job)
    assert got is not None and _lengths(got) == _lengths(job.run())
    assert process_planner.started == 1 and process_planner.fallback is None
    # the tracking table (not pickled) built on the reader thread, not by the tick
    assert got.track_table is not None and got.track_table.fits(got.plans)


def test_an_error_of_the_planning_reaches_the_caller(process_planner: ProcessPlanner) -> None:
    job = _job()
    broken = PlanJob(job.state, 0.0, job.poses[:1], job.latched, (0, 1), job.targets)
    assert process_planner(broken) is None and process_planner.wait(60.0)
    with pytest.raises(IndexError):
        process_planner(broken)
    assert process_planner(job) is None and process_planner.wait(60.0)  # the worker lives on
    assert process_planner(job) is not None


def test_a_newer_job_supersedes_the_one_computing(process_planner: ProcessPlanner) -> None:
    job = _job()
    process_planner.start()
    first = process_planner.pid
    slow = _slow(job, 600.0)
    assert process_planner(slow) is None
    assert process_planner(job) is None  # the worker on the slow job is replaced
    assert process_planner.restarts == 1 and process_planner.pid != first
    assert process_planner.wait(60.0)
    got = process_planner(job)
    assert got is not None and _lengths(got) == _lengths(job.run())
    assert first is not None
    _poll(lambda: _gone(first))


def test_a_killed_worker_falls_back_to_the_thread_planner(
        process_planner: ProcessPlanner, caplog: pytest.LogCaptureFixture) -> None:
    job = _job()
    process_planner.start()
    pid = process_planner.pid
    assert pid is not None
    slow = _slow(job, 600.0)
    assert process_planner(slow) is None
    os.kill(pid, signal.SIGKILL)
    assert process_planner.wait(30.0)  # the loss wakes the waiter
    with caplog.at_level(logging.WARNING, logger="gcs.planner"):
        assert process_planner(slow) is None  # now on a thread
    assert isinstance(process_planner.fallback, WorkerPlanner)
    assert "planner process died" in caplog.text and "thread" in caplog.text
    assert process_planner(job) is None and process_planner.wait(60.0)
    got = process_planner(job)
    assert got is not None and _lengths(got) == _lengths(job.run())


def test_a_hung_worker_falls_back_to_the_thread_planner(
        caplog: pytest.LogCaptureFixture) -> None:
    planner = ProcessPlanner(hang_timeout_s=1.0, heartbeat_s=0.05)
    try:
        job = _job()
        assert planner(job) is None
        assert planner.wait(60.0)
        assert planner(job) is not None  # a healthy worker first
        pid = planner.pid
        assert pid is not None
        os.kill(pid, signal.SIGSTOP)  # hung: no answer, no heartbeat
        job2 = _job()
        with caplog.at_level(logging.WARNING, logger="gcs.planner"):
            _poll(lambda: planner(job2) is not None or planner.fallback is not None)
        assert "has not answered" in caplog.text
        assert planner.wait(60.0)
        got = planner(job2)
        assert got is not None and _lengths(got) == _lengths(job2.run())
    finally:
        planner.close()
    assert _gone(pid)


def test_the_worker_runs_at_a_lower_priority(process_planner: ProcessPlanner) -> None:
    assert process_planner.wait_ready(60.0)
    pid = process_planner.pid

    def nice(p: int | str) -> int:
        return int(Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[16])

    assert nice(pid) == min(19, nice("self") + process_planner.nice)  # type: ignore[arg-type]


def test_close_leaves_no_process_behind() -> None:
    before = _children()
    planner = ProcessPlanner()
    planner.start()
    pid = planner.pid
    assert pid in _children()
    assert planner(_slow(_job(), 600.0)) is None  # busy: close must still end it
    planner.close(timeout_s=0.5)
    assert _children() <= before and _gone(pid)


def test_the_worker_does_not_outlive_a_killed_ground_station(tmp_path: Path) -> None:
    code = textwrap.dedent("""
        import os, sys, time
        from gcs.planner import ProcessPlanner
        p = ProcessPlanner()
        p.start()
        print(p.pid, flush=True)
        sys.stdin.readline()
        os.kill(os.getpid(), 9)
    """)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    gcs = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    assert gcs.stdout is not None and gcs.stdin is not None
    pid = int(gcs.stdout.readline())
    assert not _gone(pid)
    gcs.stdin.write("\n")
    gcs.stdin.flush()
    assert gcs.wait(30.0) == -signal.SIGKILL
    _poll(lambda: _gone(pid))


class _FailingTransport:
    """A wall-clock transport whose first observation fails (the runner's finally runs)."""

    plans_off_tick = True
    speedup = 1.0

    def observe(self) -> Any:
        raise RuntimeError("the link went away")

    def apply(self, commands: Any) -> None:
        pass

    def advance(self, period_s: float) -> None:
        pass

    def close(self) -> None:
        pass


def test_the_runner_starts_the_worker_ahead_and_closes_it(monkeypatch) -> None:
    monkeypatch.setattr(planner_mod, "INLINE_MAX_VESSELS", 2)  # the paper's 4 use the worker
    before = _children()
    mission = Mission(load_config(PAPER_CONFIG))
    with pytest.raises(RuntimeError, match="link went away"):
        run_mission(mission, _FailingTransport())  # type: ignore[arg-type]
    assert isinstance(mission.planner, OffTickPlanner)
    backend = mission.planner.backend
    assert isinstance(backend, ProcessPlanner) and backend.workers == 1  # started ahead
    assert backend.started == 0 and backend.pid is None  # no job came; closed
    assert _children() <= before


def test_a_small_fleet_plans_inline_and_starts_no_process() -> None:
    before = _children()
    planner = off_tick_planner(4, 0.05)
    assert _children() <= before and planner.backend.pid is None  # type: ignore[attr-defined]
    got = planner(_job())
    assert got is not None  # answered when asked: no held tick
    planner.close()


def test_the_demo_fleet_holds_no_tick_for_its_plan() -> None:
    """The paper (demo) mission over the runner's off-tick planner: every plan answered in
    the tick that asks for it, and the same mission as with the synchronous planner."""
    cfg = load_config(PAPER_CONFIG)
    asked: list[bool] = []
    planner = off_tick_planner(len(cfg.vessels), cfg.mission.control_period_s / 10.0)

    def counting(job: PlanJob) -> Any:
        got = planner(job)
        asked.append(got is not None)
        return got

    mission = Mission(cfg)
    mission.planner = counting
    try:
        off = run_mission(mission, InProcessTransport(cfg))
    finally:
        planner.close()
    sync = run_mission(Mission(cfg), InProcessTransport(cfg))
    assert asked and all(asked)
    assert off == sync


def test_a_small_plan_through_the_worker_is_answered_within_the_budget() -> None:
    planner = OffTickPlanner(ProcessPlanner(), budget_s=30.0, inline_max_vessels=0)
    planner.prepare(2)
    try:
        job = _job()
        got = planner(job)  # one ask: sent, waited for, answered
        assert got is not None and _lengths(got) == _lengths(job.run())
    finally:
        planner.close()


def test_a_large_plan_is_not_waited_for_beyond_the_budget() -> None:
    backend = ProcessPlanner()
    planner = OffTickPlanner(backend, budget_s=0.01, inline_max_vessels=0)
    planner.prepare(2)
    try:
        job = _slow(_job(), 600.0)
        assert planner(job) is None  # waited 10 ms at most, the job still computing
        assert not backend.wait(0.0)
        assert planner(job) is None and backend.started == 1  # asked again: no new job
    finally:
        planner.close()


def test_a_copied_planner_starts_afresh() -> None:
    import copy

    planner = OffTickPlanner(ProcessPlanner(), inline_max_vessels=0)
    twin = copy.deepcopy(planner)
    assert twin.backend is not planner.backend and twin.backend.pid is None  # type: ignore
    assert np.isfinite(planner.budget_s)
    assert plan_now(_job()) is not None
