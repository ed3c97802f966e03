"""Python's cyclic garbage collector, paced to a wall-clock control loop.

Left automatic, the collector runs whenever enough container objects have been allocated,
on whichever thread allocated them: inside a control tick, or on the receive thread while
a tick waits for the interpreter lock. At 240 vessels a full (generation 2) collection
walks every object of the process and took ~50 ms, a whole missed tick, two or three times
in 20 s (``bench/fleet_scale.py``, BENCHMARKS.md section 7, sixth pass); young
collections cost ~0.7 ms each, at any point of a tick.

:class:`TickCollector` takes the collector off its allocation trigger while a wall-clock
transport is open and runs the same collections at the loop's safe point instead, between
one tick's ``apply`` and the next tick's ``observe`` (the transport's ``advance``):

- on :meth:`TickCollector.start`, a collection of the young generations, then
  :func:`gc.freeze` (every object alive then, i.e. the configuration, links, caches and the
  mission built before the loop, is never walked again) and :func:`gc.disable`. Garbage
  already in the oldest generation is frozen with it, until the stop (a one-off, bounded
  amount; a full collection first would walk the whole heap, ~50 ms at 240 vessels and
  more in a large test process);
- on each :meth:`TickCollector.between_ticks`, what the automatic collector would have run
  by now, by the same counters and thresholds (:func:`gc.get_count`,
  :func:`gc.get_threshold`): generation 0 once more than 700 objects were allocated, 1
  after more than 10 of those, 2 after more than 10 of those (CPython also puts off a full
  collection while few objects have survived into the oldest generation; that ratio is
  not visible from Python, so here generation 2 runs at least as often, and cheaply: the
  frozen objects are not walked). A tick with no slack before its deadline skips it, unless
  the young generation has grown to :data:`OVERDUE_FACTOR` times its threshold (memory
  stays bounded under sustained overload);
- on :meth:`TickCollector.stop`, the collector as it was (enabled or not, thresholds
  untouched, the frozen objects back in the oldest generation).

The collector state is the process's, so starts and stops are counted: only the first
start freezes and disables, only the last stop restores. Nothing here changes what is
collected, only when.
"""

from __future__ import annotations

import gc
import threading
import time

OVERDUE_FACTOR = 20
"""Young objects (in units of generation 0's threshold) after which a collection runs even
in a tick with no slack."""

_lock = threading.Lock()
_users = 0
_was_enabled = True


class TickCollector:
    """The collector paced to one control loop (see the module docstring)."""

    def __init__(self) -> None:
        self.started = False
        self.collections = [0, 0, 0]
        """Collections run by :meth:`between_ticks`, per generation."""
        self.skipped = 0
        """Due collections put off because the tick had no slack."""
        self.pause_max_s = 0.0
        """The longest collection :meth:`between_ticks` ran (wall seconds)."""

    def start(self) -> None:
        """Collect the young generations, freeze what is left and switch the automatic trigger off
        (the first start in the process; later ones only count). Idempotent."""
        global _users, _was_enabled
        if self.started:
            return
        with _lock:
            if _users == 0:
                _was_enabled = gc.isenabled()
                gc.disable()
                gc.collect(1)  # the young garbage; a full walk is what freezing avoids
                gc.freeze()
            _users += 1
        self.started = True

    def stop(self) -> None:
        """Undo :meth:`start` (the last stop in the process restores the collector).
        Idempotent."""
        global _users
        if not self.started:
            return
        self.started = False
        with _lock:
            _users -= 1
            if _users == 0:
                gc.unfreeze()
                if _was_enabled:
                    gc.enable()

    def between_ticks(self, slack_s: float) -> int | None:
        """Run the collection that is due, if any; the generation collected, else None.

        ``slack_s``: wall seconds until the next tick is due (<= 0: none left, so only an
        overdue young generation is collected)."""
        if not self.started:
            return None
        counts, thresholds = gc.get_count(), gc.get_threshold()
        generation = due_generation(counts, thresholds)
        if generation is None:
            return None
        if slack_s <= 0 and counts[0] < OVERDUE_FACTOR * max(1, thresholds[0]):
            self.skipped += 1
            return None
        t0 = time.perf_counter()
        gc.collect(generation)
        self.pause_max_s = max(self.pause_max_s, time.perf_counter() - t0)
        self.collections[generation] += 1
        return generation


def due_generation(counts: tuple[int, int, int], thresholds: tuple[int, ...],
                   ) -> int | None:
    """The generation CPython's automatic collector would collect now, else None.

    ``counts`` as :func:`gc.get_count` (allocations minus deallocations since the last
    generation-0 collection; generation-0 collections since the last generation-1 one;
    generation-1 collections since the last generation-2 one), ``thresholds`` as
    :func:`gc.get_threshold`. A threshold of 0 means never (as ``gc.set_threshold(0)``).

    >>> due_generation((10, 0, 0), (700, 10, 10)) is None
    True
    >>> due_generation((701, 3, 0), (700, 10, 10))
    0
    >>> due_generation((701, 11, 2), (700, 10, 10))
    1
    >>> due_generation((701, 4, 11), (700, 10, 10))
    2
    """
    t0 = thresholds[0] if thresholds else 0
    if t0 <= 0 or counts[0] <= t0:
        return None
    for g in (2, 1):  # the oldest generation over its threshold, as gc_collect_generations
        t = thresholds[g] if len(thresholds) > g else 0
        if t > 0 and counts[g] > t:
            return g
    return 0


__all__ = ["OVERDUE_FACTOR", "TickCollector", "due_generation"]
