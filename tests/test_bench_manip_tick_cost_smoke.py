"""Smoke test of bench/manip_tick_cost.py: four vessels in process over real UDP sockets,
two ticks; every part of the tick is measured (no timing assertions: the machine may be
busy)."""

from __future__ import annotations

import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration


def test_manip_tick_cost_two_ticks() -> None:
    bench = load_bench("manip_tick_cost")
    got = bench.measure(4, 2)
    assert set(got) == set(bench.CASES)
    assert all(len(v) == 2 and all(x >= 0 for x in v) for v in got.values())
    assert all(v > 0 for v in got["tick"])
