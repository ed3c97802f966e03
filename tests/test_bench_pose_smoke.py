"""Smoke test of bench/bench_pose.py: a small run where the global method must reach 99 % of
the brute-force best and never fall below the paper climb (no timing assertions: the machine
may be busy)."""

from __future__ import annotations

import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration


def test_bench_run_small() -> None:
    bench = load_bench("bench_pose")
    res = bench.run(cases=2, seed=1, brute_starts=150, global_starts=16)
    assert res["cases"] == 3
    assert res["all_monotone"]
    assert res["global_all_99"], [(r["name"], r["global_frac"]) for r in res["rows"]]
    for r in res["rows"]:
        assert r["v_global"] >= r["v_paper"]
        assert r["v_paper"] > r["v_start"]
    paper = res["rows"][0]
    assert paper["name"] == "paper"
    assert paper["v_global"] >= 6.55e-9 and paper["v_strict"] < paper["v_paper"]
    report = bench.format_report(res)
    assert "| paper | 4 | 4 |" in report and "global/brute" in report


def test_bench_pose_scale_small() -> None:
    """bench/bench_pose_scale.py: the barge scenario, one timed call in a CPU-limited child,
    the old code from git (skipped where the revision is not in the clone), the report."""
    bench = load_bench("bench_pose_scale")
    case = bench.scenario(24)
    assert case["s0"].shape == (24,) and case["hull"].perimeter_m == pytest.approx(200.0)
    import controllers.attachment as new

    res = bench.timed_call(new, "paper", case, 120.0)
    assert res is not None and res["converged"] and res["iterations"] < 2000
    assert bench.timed_call(new, "paper", case, 1e-3) is None  # over its CPU limit
    report = bench.format_report({"rows": [{"n": 24, "results": {
        "new_paper": [res], "new_global": [None]}}], "rounds": 1, "cpu_limit_s": 120.0,
        "baseline": None, "versions": ["new"]})
    assert "| 24 | paper | new |" in report and "> 120" in report
    old = bench.load_baseline(bench.BASELINE)
    if old is None:
        pytest.skip("baseline revision not in this clone")
    assert old.generate_attachment_poses is not new.generate_attachment_poses
