"""Smoke test of bench/bench_engagement.py: a few docking trials, both engines agree, the
link rows (latency, MAVLink-like telemetry) run."""

from __future__ import annotations

import numpy as np
import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration


def test_bench_docking_smoke():
    bench = load_bench("bench_engagement")
    r = bench.run(trials=5, seed=0, method="docking")
    assert r["trials"] == 5 and r["vessels"] == 20
    assert r["latched"] == 20 and r["trials_all_latched"] == 5
    assert r["trials_with_intrusion"] == 0 and r["max_intrusion_m"] == 0.0
    assert r["contact_events"] == 0
    assert r["median_ratio"] <= 1.3
    table = bench.markdown_table([r])
    assert "| docking |" in table


def test_bench_batch_engine_matches_world():
    """The vectorised engine replays vehicle_sim.world.World: same latches, same scores (the
    paper's law intrudes and collides, so its scoring is exercised too)."""
    bench = load_bench("bench_engagement")
    pairs = []
    for method, trials, seed in (("docking", 1, 7), ("paper", 1, 3)):
        a = bench.run(trials=trials, seed=seed, method=method, engine="batch")
        b = bench.run(trials=trials, seed=seed, method=method, engine="world")
        pairs.extend(zip(a["per_trial"], b["per_trial"], strict=True))
    for ra, rb in pairs:
        assert np.allclose(ra["latch_t"], rb["latch_t"], equal_nan=True)
        assert ra["contact_events"] == rb["contact_events"]
        assert abs(ra["max_intrusion_m"] - rb["max_intrusion_m"]) < 1e-9


def test_bench_paper_method_runs():
    bench = load_bench("bench_engagement")
    r = bench.run(trials=1, seed=1, method="paper")
    assert r["method"] == "paper" and r["vessels"] == 4
    assert 0.0 <= r["latch_rate"] <= 1.0


def test_bench_engines_agree_through_a_delayed_link():
    bench = load_bench("bench_engagement")
    a = bench.run(trials=1, seed=7, method="docking", command_latency_s=0.1,
                  telemetry_latency_s=0.15)
    b = bench.run(trials=1, seed=7, method="docking", engine="world", command_latency_s=0.1,
                  telemetry_latency_s=0.15)
    for ra, rb in zip(a["per_trial"], b["per_trial"], strict=True):
        assert np.allclose(ra["latch_t"], rb["latch_t"], equal_nan=True)
        assert ra["contact_events"] == rb["contact_events"]
        assert abs(ra["max_intrusion_m"] - rb["max_intrusion_m"]) < 1e-9


def test_bench_link_rows_and_table():
    bench = load_bench("bench_engagement")
    rows = [
        bench.run(trials=2, seed=0, method="docking", command_latency_s=0.25,
                  telemetry_latency_s=0.25),
        bench.run(trials=2, seed=0, method="docking", command_latency_s=0.1,
                  telemetry_latency_s=0.1, mavlink_like=True),
    ]
    for r in rows:
        assert r["latched"] == r["vessels"] and r["trials_with_intrusion"] == 0
        assert r["contact_events"] == 0
    table = bench.markdown_table(rows)
    assert "| docking | 0.25 / 0.25 |" in table and "0.1 / 0.1 + MAVLink-like" in table
    specs = bench._parse_latencies("0.1,0.25m")
    assert specs == [bench.LinkSpec(0.1, 0.1, False), bench.LinkSpec(0.25, 0.25, True)]


def test_bench_fleet_engagement_runs_one_small_size():
    """bench/bench_fleet_engagement.py (issue 12) end to end at N = 4: the plan and a few
    ticks timed in its child process, the table printed."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, str(root / "bench" / "bench_fleet_engagement.py"), "--sizes", "4",
         "--ticks", "3", "--rounds", "1"],
        capture_output=True, text=True, cwd=root, timeout=240, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "| N | version | docking plan (CPU s) |" in out.stdout
    assert "| 4 | this |" in out.stdout
