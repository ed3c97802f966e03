"""Smoke test of bench/engagement_late_ticks.py: the paced engage-phase run over the
runner's planner process (a re-plan asked for), its summary, and the hand-over timing."""

from __future__ import annotations

import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration  # starts the planner's worker process


def test_bench_engagement_late_ticks_smoke():
    bench = load_bench("engagement_late_ticks")
    got = bench.run(16, 0.5, 1e9, False, replan_every_s=0.2, pace=False)
    assert len(got["ticks"]) == 10 and got["profiles"] == []
    assert any("ask" in x["tags"] for x in got["ticks"])  # the moved target: a re-plan
    assert "10 ticks: CPU p50" in bench.summary(got, 20.0)
    times = bench.handover(16, 2)
    assert len(times["handover"]) == 2 and len(times["held"]) == 2
