"""gcs.gc_pacing: the cyclic collector off its allocation trigger while a wall-clock
transport is open, the same collections at the loop's safe point, everything restored."""

from __future__ import annotations

import gc
import weakref
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.gc_pacing import OVERDUE_FACTOR, TickCollector, due_generation


class _Node:
    def __init__(self) -> None:
        self.other: Any = self  # a reference cycle: only the cyclic collector frees it


@pytest.fixture
def collector() -> Iterator[TickCollector]:
    assert gc.isenabled()
    c = TickCollector()
    yield c
    c.stop()
    assert gc.isenabled() and gc.get_freeze_count() == 0


def _garbage_cycle() -> weakref.ref:
    node = _Node()
    ref = weakref.ref(node)
    del node
    return ref


def _allocate_past_generation_0() -> list:
    # kept, so the count stays up; 3x the threshold: the count is allocations minus
    # deallocations, and a thread another test left behind may be freeing objects meanwhile
    return [[] for _ in range(3 * gc.get_threshold()[0])]


def test_start_freezes_and_disables_stop_restores(collector: TickCollector) -> None:
    collector.start()
    assert not gc.isenabled() and gc.get_freeze_count() > 0
    collector.start()  # idempotent
    collector.stop()
    assert gc.isenabled() and gc.get_freeze_count() == 0
    collector.stop()  # idempotent
    assert gc.isenabled()


def test_the_last_of_two_users_restores(collector: TickCollector) -> None:
    other = TickCollector()
    collector.start()
    other.start()
    collector.stop()
    assert not gc.isenabled()  # the other loop still runs
    other.stop()
    assert gc.isenabled()


def test_a_disabled_collector_stays_disabled() -> None:
    gc.disable()
    try:
        c = TickCollector()
        c.start()
        c.stop()
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_no_automatic_collection_then_one_between_ticks(collector: TickCollector) -> None:
    collector.start()
    ref = _garbage_cycle()
    keep = _allocate_past_generation_0()
    assert ref() is not None  # the allocation trigger is off: the cycle is still there
    assert collector.between_ticks(0.02) == 0
    assert ref() is None and collector.collections[0] == 1
    assert collector.between_ticks(0.02) is None  # nothing due any more
    del keep


def test_no_slack_puts_a_collection_off_until_it_is_overdue(
        collector: TickCollector) -> None:
    collector.start()
    keep = _allocate_past_generation_0()
    assert collector.between_ticks(0.0) is None and collector.skipped == 1
    keep += [[] for _ in range(OVERDUE_FACTOR * gc.get_threshold()[0])]
    assert collector.between_ticks(-0.01) == 0  # overdue: collected even when late
    del keep


def test_not_started_does_nothing() -> None:
    c = TickCollector()
    keep = _allocate_past_generation_0()
    assert c.between_ticks(1.0) is None and gc.isenabled()
    del keep


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.integers(0, 2000), st.integers(0, 30), st.integers(0, 30)),
       st.tuples(st.integers(0, 1000), st.integers(0, 20), st.integers(0, 20)))
def test_due_generation_is_the_oldest_over_its_threshold(
        counts: tuple[int, int, int], thresholds: tuple[int, int, int]) -> None:
    g = due_generation(counts, thresholds)
    if thresholds[0] == 0 or counts[0] <= thresholds[0]:
        assert g is None
        return
    over = [k for k in (1, 2) if thresholds[k] > 0 and counts[k] > thresholds[k]]
    assert g == (max(over) if over else 0)


def test_due_generation_matches_cpythons_own_choice() -> None:
    """The automatic collector's choice, seen from its start callback, is what
    due_generation predicts from the same counts (generation 2 aside: CPython may put a
    full collection off while few objects have survived, never the other way round)."""
    seen: list[tuple[int, int | None]] = []

    def on_gc(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            seen.append((info["generation"], due_generation(gc.get_count(), gc.get_threshold())))

    old = gc.get_threshold()
    gc.set_threshold(100, 3, 3)
    gc.callbacks.append(on_gc)
    try:
        keep = []
        for _ in range(40):
            keep.append([[] for _ in range(150)])
    finally:
        gc.callbacks.remove(on_gc)
        gc.set_threshold(*old)
    assert len(seen) >= 20
    assert {g for g, _ in seen} >= {0, 1}
    for actual, predicted in seen:
        assert predicted is not None
        assert actual == predicted or (predicted == 2 and actual < 2)
    del keep
