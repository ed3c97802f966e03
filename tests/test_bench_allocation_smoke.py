"""Smoke test of bench/bench_allocation.py: a small run where `optimal` must match the
HiGHS LP reference on every case and every closed-form case must check out (no timing
assertions: the machine may be busy)."""

from __future__ import annotations

import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration


def test_bench_run_small_matches_lp() -> None:
    bench = load_bench("bench_allocation")
    res = bench.run(cases=200, seed=1, rounds=2, grid_cases=12, batch_demands=30)
    assert res["cases"] == 200
    assert res["rounds"] == 2 and "interleaved" in res["how_measured"]
    for key in ("all", "saturated", "reachable"):
        st = res["ratios"][key]
        assert st["p10"] <= st["p50"] <= st["p90"] and st["n"] > 0
    assert set(res["grid"]) >= {"4/saturated", "64/saturated"}
    assert all(row["all_match"] for row in res["grid"].values()), res["grid"]
    assert all(row.get("highspy_match", True) for row in res["grid"].values())
    assert set(res["batch"]) == {4, 8, 16, 64}
    assert all(row["equal_single"] and row["matches_lp"] for row in res["batch"].values())
    opt = res["methods"]["optimal"]
    assert res["all_optimal_match"], res["mismatch_indices"]
    assert opt["frac_match"] == 1.0
    assert opt["max_rel_err"] <= 1e-6
    assert res["optimal_max_limit_violation_n"] <= 0.0
    assert res["optimal_max_rel_residual"] <= 1e-9
    assert res["closed_form_ok"], [row for row in res["closed_form"] if not row["ok"]]
    # never below the paper's allocators (they are feasible, the LP is the maximum)
    for m in ("pinv", "paper"):
        assert res["methods"][m]["mean_s"] <= opt["mean_s"] + 1e-12
    report = bench.format_report(res)
    assert "| optimal (exact) |" in report and "optimal vs scipy HiGHS, saturated" in report
    assert "| 64 | saturated (LP s < 1) |" in report
