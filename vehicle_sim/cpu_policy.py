"""How the simulator shares a machine with the ground station (issue 12): ``--cpu-policy``.

Real boats run their autopilots on their own processors; the bundled simulator stands in
for them on the ground station's machine. Under Linux's default policy a simulator thread
that wakes (every world step, every datagram a ground station sends it) may preempt the
ground station's control tick on its CPU. At 240 vessels ``perf sched`` showed such ticks:
the tick thread runnable for a few ms while the simulator ran on its CPU and the other
CPU was idle.

``--cpu-policy batch`` (``SCHED_BATCH``; any user may choose it for their own process;
threads and child processes inherit it) keeps the simulator's full share of the CPU but
never lets its wakeups preempt a running task. It changes nothing the simulated boats do:
their physics, timing and telemetry run in simulation time as before. It is not the
default: in interleaved 60 s runs at 240 vessels (BENCHMARKS.md section 7, "Ninth pass")
it made no measurable difference to the ground station's p99 tick, and on a machine
whose every core is busy it makes the simulator wait for a slice where it used to preempt.
"""

from __future__ import annotations

import contextlib
import os

CPU_POLICIES = ("batch", "normal")


def apply_cpu_policy(policy: str) -> str:
    """Set this process's scheduling policy, for its threads running now and (called
    before they start) for the threads and worker processes to come, which inherit it:
    ``"batch"`` SCHED_BATCH, ``"normal"`` SCHED_OTHER. Returns what holds
    now: the policy's name, or ``"unsupported"`` where the platform has no such call
    (then nothing changed). Raises ValueError on an unknown policy.

    >>> apply_cpu_policy("normal") in ("normal", "unsupported")
    True
    >>> apply_cpu_policy("fast")
    Traceback (most recent call last):
    ...
    ValueError: cpu policy must be one of batch, normal (got 'fast')
    """
    if policy not in CPU_POLICIES:
        raise ValueError(f"cpu policy must be one of {', '.join(CPU_POLICIES)} (got {policy!r})")
    setter = getattr(os, "sched_setscheduler", None)
    batch = getattr(os, "SCHED_BATCH", None)
    if setter is None or batch is None:
        return "unsupported"
    want = batch if policy == "batch" else os.SCHED_OTHER
    try:  # the calling thread, then every thread already running (a BLAS pool, say)
        setter(0, want, os.sched_param(0))
    except OSError:  # a sandbox that forbids it: the default policy stays
        return "unsupported"
    try:
        threads = os.listdir("/proc/self/task")
    except OSError:
        threads = []
    for tid in threads:
        with contextlib.suppress(OSError, ValueError):  # gone meanwhile
            setter(int(tid), want, os.sched_param(0))
    return policy


__all__ = ["CPU_POLICIES", "apply_cpu_policy"]
