"""Smoke test of bench/bench_allocation.py: a small run where `optimal` must match the
HiGHS LP reference on every case and every closed-form case must check out (no timing
assertions: the machine may be busy)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_allocation.py"


def _load_bench():
    spec = importlib.util.spec_from_file_location("bench_allocation", _BENCH)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


def test_bench_run_small_matches_lp() -> None:
    bench = _load_bench()
    res = bench.run(cases=200, seed=1)
    assert res["cases"] == 200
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
    assert "| optimal (exact) |" in bench.format_report(res)
