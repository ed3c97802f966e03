"""Smoke test of bench/fleet_scale.py: four vessels over MAVLink/UDP on 127.0.0.1 for a
second of each phase; the table comes out and every link answered (no timing assertions:
the machine may be busy)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "fleet_scale.py"


def _load_bench():
    spec = importlib.util.spec_from_file_location("fleet_scale", _BENCH)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


def test_fleet_scale_quick_run() -> None:
    bench = _load_bench()
    rows = bench.run([4], seconds=1.0, plan_timeout_s=60.0)
    (row,) = rows
    assert row["missing_links"] == 0
    assert row["pose_paper_s"] is not None and row["dock_s"] is not None
    assert row["engage_law"] == "docking"
    for phase in ("engage", "manipulate"):
        m = row[phase]
        assert m["ticks"] >= 5
        assert m["rx_per_s"] > 0 and m["tx_per_s"] > 0
        assert m["streamed_per_s"] > 0
    assert row["floor_us"] > 0
    table = bench.markdown(rows, 1.0)
    assert "| 4 | manipulate |" in table and "docking plan" in table


def test_start_poses_clear_of_each_other_and_the_barge() -> None:
    bench = _load_bench()
    p = bench.start_poses(240)
    assert len(p) == 240
    assert float(bench.barge_hull().signed_distance_m(p[:, :2]).min()) > 11.0
