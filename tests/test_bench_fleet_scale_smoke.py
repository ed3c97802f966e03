"""Smoke test of bench/fleet_scale.py: four vessels over MAVLink/UDP on 127.0.0.1 for a
second of each phase; the table comes out and every link answered (no timing assertions:
the machine may be busy)."""

from __future__ import annotations

import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration


def test_fleet_scale_quick_run() -> None:
    bench = load_bench("fleet_scale")
    # the global pose search is not what this checks (and most of its time): skipped
    rows = bench.run([4], seconds=1.2, plan_timeout_s=60.0, gc_mode="both", global_pose=False)
    (row,) = rows
    assert row["missing_links"] == 0
    assert row["pose_paper_s"] is not None and row["dock_s"] is not None
    assert row["pose_global_s"] == "skipped"
    assert row["engage_law"] == "docking"
    for phase, gc_mode in ((p, g) for p in ("engage", "manipulate")
                           for g in ("paced", "automatic")):
        m = row[phase][gc_mode]
        assert m["ticks"] >= 5
        assert m["rx_per_s"] > 0 and m["tx_per_s"] > 0
        assert m["streamed_per_s"] > 0
    assert row["floor_us"] > 0
    table = bench.markdown(rows, 1.2)
    assert "| 4 | manipulate, gc paced |" in table and "docking plan" in table
    assert "| 4 | manipulate, gc automatic |" in table
    assert "| skipped |" in table
    gc_table = table.split("cyclic GC collections")[1].split("time off CPU")[0]
    assert "| 4 | manipulate, gc paced | " in gc_table
    paced = row["manipulate"]["paced"]
    assert isinstance(paced["gc_in_tick_ms"], list) and isinstance(paced["gc_between_ms"], list)
    assert len(paced["cpu_ms"]) == len(paced["ticks_ms"]) == paced["ticks"]  # per tick
    assert sum(paced["cpu_ms"]) > 0  # in ms, and no more than the tick's wall time (+ a hair)
    assert all(0 <= c <= t + 1.0 for c, t in zip(paced["cpu_ms"], paced["ticks_ms"], strict=True))
    assert "| 4 | manipulate, gc paced | " in table.split("time off CPU")[1]


def test_start_poses_clear_of_each_other_and_the_barge() -> None:
    bench = load_bench("fleet_scale")
    p = bench.start_poses(240)
    assert len(p) == 240
    assert float(bench.barge_hull().signed_distance_m(p[:, :2]).min()) > 11.0
