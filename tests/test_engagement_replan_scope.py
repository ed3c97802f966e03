"""New passes re-plan only what their trigger concerns (issue 12): a vessel without a
path that retries from where it was finds none again without a new search, and the rest
of the fleet keeps its schedules; once it has moved, the fleet is re-scheduled as before.
"""

from __future__ import annotations

import math

import numpy as np

import controllers.engagement.replanning as replanning
from controllers.engagement import EngagementConfig, start_engagement
from controllers.hull import ConvexHull

HULL = ConvexHull.rectangle(3.0, 2.0).vertices_m


def _fleet():
    """Vessel 0 docks on the +x face; vessel 1 sits inside the hull: no path."""
    poses = np.array([[10.0, 0.0, math.pi], [0.0, 0.0, 0.0]])
    targets = np.array([[1.5, 0.0, math.pi], [-1.5, 0.0, 0.0]])
    st = start_engagement(EngagementConfig(), poses, targets, HULL, np.full(2, 2.0),
                          np.full(2, 1.414), np.ones(2))
    assert st.status == ("planned", "stuck")
    return st, poses, targets


def _counting(monkeypatch) -> list[int]:
    calls: list[int] = []
    real = replanning._plan_pass

    def plan_pass(state, i, *args, **kwargs):
        calls.append(i)
        return real(state, i, *args, **kwargs)

    monkeypatch.setattr(replanning, "_plan_pass", plan_pass)
    return calls


def test_a_retry_from_the_same_place_keeps_the_fleet_schedule(monkeypatch):
    st, poses, targets = _fleet()
    calls = _counting(monkeypatch)
    again = replanning._replan(st, 1.0, poses, np.zeros(2, bool), [1], targets)
    assert calls == []  # the same inputs as the failed search: not searched again
    assert again.plans[0] is st.plans[0]  # vessel 0 keeps its schedule
    assert again.plans[1] is None and again.status[1] == "stuck"
    assert again.passes == (1, 2)  # the retry still counts as a pass


def test_a_retry_after_moving_searches_and_reschedules(monkeypatch):
    st, poses, targets = _fleet()
    calls = _counting(monkeypatch)
    moved = poses.copy()
    moved[1, 0] += 0.2
    again = replanning._replan(st, 1.0, moved, np.zeros(2, bool), [1], targets)
    assert calls == [1]
    assert again.plans[0] is not st.plans[0]  # re-scheduled from where it is now
    assert again.plans[0] is not None and again.plans[0].sched_t[0] == 1.0


def test_a_small_drift_searches_again_but_keeps_the_fleet_schedule(monkeypatch):
    st, poses, targets = _fleet()
    calls = _counting(monkeypatch)
    moved = poses.copy()
    moved[1, 1] += 0.01
    again = replanning._replan(st, 1.0, moved, np.zeros(2, bool), [1], targets)
    assert calls == [1]
    assert again.plans[0] is st.plans[0]
