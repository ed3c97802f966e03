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
their physics, timing and telemetry run in simulation time as before. ``--cpu-policy
normal`` sets the default policy; without the flag the simulator keeps the policy it was
started under (``chrt``'s, a service manager's). Batch is not the default: in interleaved
60 s runs at 240 vessels (BENCHMARKS.md section 7, "Ninth pass") it made no measurable
difference to the ground station's p99 tick, and on a machine whose every core is busy it
makes the simulator wait for a slice where it used to preempt.
"""

from __future__ import annotations

import contextlib
import os

CPU_POLICIES = ("batch", "normal")


def current_cpu_policy() -> str:
    """The calling thread's scheduling policy by name (``"normal"``, ``"batch"``,
    ``"idle"``, ``"fifo"``, ``"rr"``; ``"unsupported"`` where the platform cannot say).

    >>> current_cpu_policy() in ("normal", "batch", "idle", "fifo", "rr", "unsupported")
    True
    """
    getter = getattr(os, "sched_getscheduler", None)
    if getter is None:
        return "unsupported"
    names = {getattr(os, k): v for k, v in (("SCHED_OTHER", "normal"), ("SCHED_BATCH", "batch"),
                                            ("SCHED_IDLE", "idle"), ("SCHED_FIFO", "fifo"),
                                            ("SCHED_RR", "rr")) if hasattr(os, k)}
    try:
        return names.get(getter(0), "unsupported")
    except OSError:
        return "unsupported"


def apply_cpu_policy(policy: str | None) -> str:
    """Set this process's scheduling policy, for its threads running now and (called
    before they start) for the threads and worker processes to come, which inherit it:
    ``"batch"`` SCHED_BATCH, ``"normal"`` SCHED_OTHER; None changes nothing (the policy
    the process was started under, ``chrt`` or a service manager's, stays). Returns the
    policy that holds now (:func:`current_cpu_policy`): the one asked for, or, where the
    system refuses it or has no such call, the one there was. Raises ValueError on an
    unknown policy.

    >>> apply_cpu_policy(None) == current_cpu_policy()
    True
    >>> apply_cpu_policy("fast")
    Traceback (most recent call last):
    ...
    ValueError: cpu policy must be one of batch, normal (got 'fast')
    """
    if policy is not None and policy not in CPU_POLICIES:
        raise ValueError(f"cpu policy must be one of {', '.join(CPU_POLICIES)} (got {policy!r})")
    setter = getattr(os, "sched_setscheduler", None)
    batch = getattr(os, "SCHED_BATCH", None)
    if policy is None or setter is None or batch is None:
        return current_cpu_policy()
    want = batch if policy == "batch" else os.SCHED_OTHER
    try:  # the calling thread, then every thread already running (a BLAS pool, say)
        setter(0, want, os.sched_param(0))
    except OSError:  # refused (from SCHED_IDLE without the right, a sandbox): unchanged
        return current_cpu_policy()
    try:
        threads = os.listdir("/proc/self/task")
    except OSError:
        threads = []
    for tid in threads:
        with contextlib.suppress(OSError, ValueError):  # gone meanwhile
            setter(int(tid), want, os.sched_param(0))
    return current_cpu_policy()


__all__ = ["CPU_POLICIES", "apply_cpu_policy", "current_cpu_policy"]
