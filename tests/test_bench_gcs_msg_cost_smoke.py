"""Smoke test of bench/gcs_msg_cost.py: four vessels in process over real UDP sockets,
one round; every case is measured (no timing assertions: the machine may be busy)."""

from __future__ import annotations

import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration


def test_gcs_msg_cost_one_round() -> None:
    bench = load_bench("gcs_msg_cost")
    got = bench.measure(4, 1)
    assert set(got) == {"rx", "rx_floor", "tx", "tx_floor", "observe"}
    assert all(len(v) == 1 and v[0] > 0 for v in got.values())
