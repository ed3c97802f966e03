"""Plan jobs for tests/test_planner_process.py that a worker process can unpickle (a module
of their own, light to import): a job that takes a while before it plans."""

from __future__ import annotations

import time
from dataclasses import dataclass

from controllers.engagement import EngagementState, PlanJob


@dataclass(frozen=True, eq=False)
class SlowJob(PlanJob):
    """A :class:`PlanJob` that waits ``delay_s`` before it plans (a large plan, cheaply)."""

    delay_s: float = 0.0

    def run(self) -> EngagementState:
        time.sleep(self.delay_s)
        return super().run()
