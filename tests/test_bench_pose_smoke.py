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
