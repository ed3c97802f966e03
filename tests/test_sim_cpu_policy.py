"""The simulator's scheduling policy (issue 12, ``vehicle_sim.cpu_policy``): the one it was
started under unless asked; ``--cpu-policy normal`` the default policy; ``--cpu-policy
batch`` SCHED_BATCH for the simulator's process, every thread and every endpoint worker
(its wakeups never preempt a ground station's control tick on a shared machine); a bad
value is a one-line error, exit 2."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Iterator

import pytest

from gcs.sim_process import SimulatorProcess
from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not hasattr(os, "SCHED_BATCH") or not os.path.isdir("/proc/self/task"),
                       reason="Linux scheduling policies"),
]


def _policies(pid: int) -> set[int]:
    """The scheduling policy of every thread of process ``pid``."""
    out = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError):  # the thread ended meanwhile
            out.add(os.sched_getscheduler(int(tid)))
    return out


@contextlib.contextmanager
def _launched_under_batch() -> Iterator[None]:
    """This thread (and so the processes it starts) under SCHED_BATCH for the block."""
    before = os.sched_getscheduler(0)
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except OSError:
        pytest.skip("this sandbox does not allow a scheduling policy")
    try:
        yield
    finally:
        os.sched_setscheduler(0, before, os.sched_param(0))


def test_cpu_policy_batch_holds_for_every_thread_and_worker() -> None:
    with _launched_under_batch():  # (only to skip where the system refuses a policy)
        pass
    with SimulatorProcess(PAPER_CONFIG, workers=2, cpu_policy="batch") as sim:
        assert sim.ports["cpu_policy"] == "batch"
        assert sim.proc is not None
        pids = [sim.proc.pid, *sim.worker_pids]
        assert len(pids) == 3
        for pid in pids:
            assert _policies(pid) == {os.SCHED_BATCH}, pid


def test_normal_resets_an_inherited_policy() -> None:
    with _launched_under_batch(), SimulatorProcess(PAPER_CONFIG, cpu_policy="normal") as sim:
        assert sim.ports["cpu_policy"] == "normal"
        assert sim.proc is not None
        assert _policies(sim.proc.pid) == {os.SCHED_OTHER}


def test_without_the_flag_the_inherited_policy_stays() -> None:
    """No flag: no call (a policy chosen with chrt or by a service manager stays)."""
    with _launched_under_batch(), SimulatorProcess(PAPER_CONFIG) as sim:
        assert sim.ports["cpu_policy"] == "batch"
        assert sim.proc is not None
        assert _policies(sim.proc.pid) == {os.SCHED_BATCH}


def test_bad_cpu_policy_is_one_line_exit_2() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "vehicle_sim", "--config", str(PAPER_CONFIG),
                        "--base-port", "0", "--cpu-policy", "fast"],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=60)
    assert r.returncode == 2
    assert "--cpu-policy" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
