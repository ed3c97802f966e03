"""Interleaved CPU timing of several methods on the same cases, for honest speed ratios.

Timing each method over all cases in its own pass lets the machine's load (other
processes, frequency scaling, cache state) differ between the methods, so the ratio of two
passes follows the load, not the code. Here every case is timed for every method in the
same moment:

* per case, the methods run one after the other, the order alternating between rounds
  (forward on even rounds, reversed on odd ones), for ``rounds`` rounds;
* each call is timed in CPU time of the whole process (``time.process_time_ns``: counts
  every thread a solver may start, not the time the process waits for a core);
* a method's time on a case is the minimum (default) or the median over its rounds;
* a speed ratio is taken per case (``t_baseline / t_method`` on the same case), and its
  distribution is reported (p10 / p50 / p90), next to the ratio of the median times.

The first round of each case is a warm-up when ``rounds > 1`` is not enough (caches,
lazily built tables): callers pass ``warmup`` cases that are run once per method, untimed.

>>> calls = []
>>> times = time_interleaved(
...     {"a": lambda c: calls.append(("a", c)), "b": lambda c: calls.append(("b", c))},
...     [1, 2], rounds=2)
>>> calls
[('a', 1), ('b', 1), ('b', 1), ('a', 1), ('a', 2), ('b', 2), ('b', 2), ('a', 2)]
>>> sorted(times), times["a"].shape
(['a', 'b'], (2,))
>>> r = ratio_stats(np.array([2.0, 4.0, 8.0]), np.array([1.0, 1.0, 1.0]))
>>> r["p50"], r["ratio_of_medians"], r["n"]
(4.0, 4.0, 3)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["HOW_MEASURED", "cpu_timed", "format_ratio", "ratio_stats", "time_interleaved"]

HOW_MEASURED = (
    "interleaved per case (alternating order), CPU time of the process "
    "(time.process_time_ns), per-case {stat} of {rounds} rounds"
)


def time_interleaved(
    methods: Mapping[str, Callable[[Any], object]],
    cases: Sequence[Any],
    rounds: int = 3,
    stat: str = "min",
    warmup: int = 0,
    on_result: Callable[[str, int, object], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Time every method on every case, interleaved; returns seconds per (method, case).

    ``methods`` maps a name to a callable taking one case. ``on_result(name, k, value)``
    receives each method's return value on case ``k`` from its first round (so a caller
    can check answers without a separate, differently loaded pass). ``stat`` is ``"min"``
    (the least disturbed run) or ``"median"``.
    """
    if rounds < 1:
        raise ValueError("rounds must be >= 1")
    if stat not in ("min", "median"):
        raise ValueError("stat must be 'min' or 'median'")
    names = list(methods)
    clock = time.process_time_ns
    for c in cases[:warmup]:
        for name in names:
            methods[name](c)
    out = {name: np.empty(len(cases)) for name in names}
    samples = np.empty((len(names), rounds))
    for k, c in enumerate(cases):
        for r in range(rounds):
            order = names if r % 2 == 0 else names[::-1]
            for name in order:
                fn = methods[name]
                t0 = clock()
                value = fn(c)
                t1 = clock()
                samples[names.index(name), r] = (t1 - t0) * 1e-9
                if r == 0 and on_result is not None:
                    on_result(name, k, value)
        red = samples.min(axis=1) if stat == "min" else np.median(samples, axis=1)
        for i, name in enumerate(names):
            out[name][k] = red[i]
        if progress is not None:
            progress(k + 1, len(cases))
    return out


def cpu_timed(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[Any, float]:
    """``(fn(*args, **kwargs), CPU seconds of the process it took)``: for benchmarks whose
    methods run once per case (seconds each), where only wall time would follow the load.

    >>> out, t = cpu_timed(sum, [1, 2, 3])
    >>> out, t >= 0.0
    (6, True)
    """
    t0 = time.process_time_ns()
    out = fn(*args, **kwargs)
    return out, (time.process_time_ns() - t0) * 1e-9


def ratio_stats(t_baseline: np.ndarray, t_method: np.ndarray) -> dict[str, float]:
    """Per-case speed ratios t_baseline / t_method: p10, p50, p90, min, and the ratio of
    the two median times (``ratio_of_medians``).

    >>> s = ratio_stats(np.array([10.0, 20.0]), np.array([1.0, 4.0]))
    >>> s["min"], s["ratio_of_medians"]
    (5.0, 6.0)
    """
    t_baseline = np.asarray(t_baseline, dtype=float)
    t_method = np.asarray(t_method, dtype=float)
    if t_baseline.shape != t_method.shape or t_baseline.size == 0:
        raise ValueError("need two equally long, non-empty time arrays")
    # A CPU clock tick of 0 (a very fast call on a coarse clock) would divide by zero.
    floor = 1e-9
    r = np.maximum(t_baseline, floor) / np.maximum(t_method, floor)
    p10, p50, p90 = np.percentile(r, [10, 50, 90])
    return {
        "p10": float(p10),
        "p50": float(p50),
        "p90": float(p90),
        "min": float(r.min()),
        "ratio_of_medians": float(np.median(t_baseline) / max(np.median(t_method), floor)),
        "n": int(r.size),
    }


def format_ratio(stats: Mapping[str, float]) -> str:
    """One line: ``p50 12.3x (p10 9.8x, p90 15.1x; min 4.2x; medians 12.0x; 1000 cases)``.

    >>> format_ratio({"p10": 2, "p50": 3, "p90": 4, "min": 1, "ratio_of_medians": 3, "n": 5})
    'p50 3.0x (p10 2.0x, p90 4.0x; min 1.0x; ratio of medians 3.0x; 5 cases)'
    """
    return (
        f"p50 {stats['p50']:.1f}x (p10 {stats['p10']:.1f}x, p90 {stats['p90']:.1f}x; "
        f"min {stats['min']:.1f}x; ratio of medians {stats['ratio_of_medians']:.1f}x; "
        f"{int(stats['n'])} cases)"
    )
