"""The docking planner off the control tick (issue 12): a plan of 240 vessels takes tens of
seconds, a control tick 50 ms. Over MAVLink the mission hands each plan
(:class:`controllers.engagement.PlanJob`) to a :class:`WorkerPlanner`, which computes it on
a worker thread, and holds the fleet (heading holds) on every tick until it is ready. The
in-process mission uses :func:`controllers.engagement.plan_now` (the same code path, ready
when asked: deterministic).
"""

from __future__ import annotations

import threading
from typing import Any

from controllers.engagement import EngagementState, PlanJob


class WorkerPlanner:
    """Plans one job at a time on a daemon thread (a plan never keeps the ground station
    from exiting). Asked for a job it has not seen, it starts computing it and answers None;
    asked again, it answers the planned state once it is ready (an exception of the
    planning is raised there, on the mission's thread). A newer job replaces an older
    one that is still computing (its result is dropped)."""

    def __init__(self) -> None:
        self._job: PlanJob | None = None
        self._box: dict[str, Any] = {}
        self._done = threading.Event()
        self.started = 0  # jobs started (diagnostics, tests)

    def __call__(self, job: PlanJob) -> EngagementState | None:
        if job is not self._job:
            self._start(job)
            return None
        if not self._done.is_set():
            return None
        box = self._box
        self._job, self._box = None, {}
        if "error" in box:
            raise box["error"]
        return box["state"]

    def _start(self, job: PlanJob) -> None:
        box: dict[str, Any] = {}
        done = threading.Event()
        self._job, self._box, self._done = job, box, done
        self.started += 1

        def work() -> None:
            try:
                box["state"] = job.run()
            except BaseException as exc:  # handed to the mission's thread
                box["error"] = exc
            finally:
                done.set()

        threading.Thread(target=work, name="engagement-planner", daemon=True).start()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the current job is planned (tests); True if it is."""
        return self._done.wait(timeout_s)

    def __deepcopy__(self, memo: dict) -> WorkerPlanner:
        return WorkerPlanner()  # a copy of a mission plans afresh (no shared thread)
