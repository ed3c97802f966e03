"""bench/timing.py: the interleaved CPU timing every method-comparing benchmark uses."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from tests.bench_support import load_bench


def test_doctests() -> None:
    result = doctest.testmod(load_bench("timing"))
    assert result.attempted > 0 and result.failed == 0


def test_order_alternates_and_answers_come_from_the_first_round() -> None:
    timing = load_bench("timing")
    calls: list[tuple[str, int]] = []
    seen: dict[tuple[str, int], object] = {}

    def method(name: str):
        def run(case: int) -> int:
            calls.append((name, case))
            return case * 10

        return run

    out = timing.time_interleaved(
        {"x": method("x"), "y": method("y"), "z": method("z")},
        [0, 1],
        rounds=3,
        stat="median",
        warmup=1,
        on_result=lambda name, k, value: seen.setdefault((name, k), value),
    )
    warm = [("x", 0), ("y", 0), ("z", 0)]
    per_case = lambda c: [("x", c), ("y", c), ("z", c), ("z", c), ("y", c), ("x", c),  # noqa: E731
                          ("x", c), ("y", c), ("z", c)]
    assert calls == warm + per_case(0) + per_case(1)
    assert seen == {(m, k): k * 10 for m in "xyz" for k in (0, 1)}
    assert all(v.shape == (2,) and np.all(v >= 0.0) for v in out.values())


def test_cpu_time_not_wall_time() -> None:
    """A method that sleeps costs (almost) no CPU time; one that spins does."""
    import time

    timing = load_bench("timing")

    def spin(_: object) -> None:
        t0 = time.process_time()
        while time.process_time() - t0 < 0.06:
            pass

    # (process CPU time: a stray thread elsewhere in the test process could add some CPU to
    # the sleep, never 30 ms of it in 20 ms)
    out = timing.time_interleaved({"sleep": lambda _: time.sleep(0.02), "spin": spin}, [0],
                                  rounds=1)
    assert out["spin"][0] >= 0.06
    assert out["sleep"][0] < 0.5 * out["spin"][0]


def test_ratio_stats_rejects_bad_input() -> None:
    timing = load_bench("timing")
    with pytest.raises(ValueError):
        timing.ratio_stats(np.array([]), np.array([]))
    with pytest.raises(ValueError):
        timing.time_interleaved({"a": lambda c: c}, [1], rounds=0)
