"""Smoke tests of bench/sim_rates.py and bench/sim_step_cost.py: four vessels, a second of
counting; the numbers come out and the simulator reported its own count (no timing
assertions: the machine may be busy)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration


def test_sim_rates_quick_run(tmp_path: Path) -> None:
    bench = load_bench("sim_rates")
    r = bench.run_child(4, 1.0, 20.0, tmp_path)
    assert r["received"] > 0 and r["sim_s"] > 0
    assert r["sim_stats"] is not None and r["sim_stats"]["delivered"] > 0
    assert "| 4 |" in bench._row("this tree", r)


def test_sim_step_cost_quick_run(tmp_path: Path) -> None:
    bench = load_bench("sim_step_cost")
    r = bench.measure(bench._ROOT, 4, tmp_path)
    assert r["step_s"] > 0 and r["telemetry_s"] > 0


def test_sim_rates_with_two_workers(tmp_path: Path) -> None:
    bench = load_bench("sim_rates")
    r = bench.run_child(4, 1.0, 20.0, tmp_path, workers=2)
    assert r["received"] > 0 and r["workers"] == 2
    assert len(r["cpu_per_sim_s_each"]) == 3  # the owner and two workers
    assert r["sim_stats"] is not None and r["sim_stats"]["workers"] == 2
    assert "| 4 | this tree | 2 |" in bench._row("this tree", r)
