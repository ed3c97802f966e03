"""Bounded in-memory history of a mission: what summaries and figures need, at a fixed cap.

Every tick goes to the MCAP recording in full (:mod:`gcs.recorder`, :mod:`gcs.run_outputs`);
what stays in memory is bounded however long a mission runs:

* :class:`DecimatedHistory` keeps at most ``cap`` rows evenly spread over the whole run
  (every ``stride``-th row, the stride doubling whenever the cap is reached) plus always
  the newest row: exact for runs shorter than the cap, a faithful thinning beyond it;
* :class:`EventLog` keeps the newest ``cap`` events, the count of every kind, and a
  serial number per event so that a reader (the runner forwarding events to the recorder
  and the bus) can ask for everything since the last one it saw.

The summary's own numbers (last object pose, overshoot, saturated fraction) are running
values in :class:`gcs.mission.MissionLog`, not reductions over a history.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Iterator
from itertools import islice
from typing import Any, Generic, TypeVar

T = TypeVar("T")

#: rows of per-tick history kept in memory (20 Hz: 3.4 min exact, then thinned)
HISTORY_CAP = 4096
#: events kept in memory (all of them are in the recording and on the bus)
EVENTS_CAP = 1000


class DecimatedHistory(Generic[T]):
    """At most ``cap`` rows spread evenly over everything appended, and the newest one.

    >>> h = DecimatedHistory(cap=4)
    >>> for k in range(10):
    ...     h.append(k)
    >>> h.rows(), h.count, h.stride
    ([0, 4, 8, 9], 10, 4)
    >>> h2 = DecimatedHistory(cap=100)
    >>> for k in range(7):
    ...     h2.append(k)
    >>> h2.rows() == list(range(7))
    True
    """

    def __init__(self, cap: int = HISTORY_CAP) -> None:
        if cap < 2:
            raise ValueError(f"cap must be >= 2, got {cap}")
        self.cap = int(cap)
        self.stride = 1
        self.count = 0
        self._kept: list[T] = []
        self._last: T | None = None
        self._last_kept = False

    def append(self, row: T) -> None:
        keep = self.count % self.stride == 0
        if keep:
            self._kept.append(row)
            if len(self._kept) > self.cap:
                # kept rows are those k % stride == 0 (k from 0): every other one of them is
                # k % (2 stride) == 0
                self._kept = self._kept[::2]
                self.stride *= 2
                keep = self.count % self.stride == 0
        self._last = row
        self._last_kept = keep
        self.count += 1

    @property
    def last(self) -> T | None:
        return self._last

    def rows(self) -> list[T]:
        """The kept rows in order, ending with the newest row appended."""
        if self._last is None or self._last_kept:
            return list(self._kept)
        return [*self._kept, self._last]

    def __len__(self) -> int:
        return len(self._kept) + (0 if self._last is None or self._last_kept else 1)

    def __iter__(self) -> Iterator[T]:
        return iter(self.rows())


class EventLog(Generic[T]):
    """The newest ``cap`` events, the count of each kind, and serial numbers.

    Iterating gives the events still held (oldest first); ``total`` counts every event
    ever appended, and ``since(k)`` gives those with serial >= ``k`` still held.

    >>> log = EventLog(cap=2)
    >>> for kind in ("phase", "latched", "latched"):
    ...     log.append(kind)
    >>> list(log), log.total, log.dropped
    (['latched', 'latched'], 3, 1)
    >>> log.since(1), log.since(3)
    (['latched', 'latched'], [])
    """

    def __init__(self, cap: int = EVENTS_CAP) -> None:
        if cap < 1:
            raise ValueError(f"cap must be >= 1, got {cap}")
        self.cap = int(cap)
        self._events: deque[T] = deque(maxlen=self.cap)
        self.total = 0
        self.counts: Counter[str] = Counter()

    def append(self, event: T) -> None:
        self._events.append(event)
        self.total += 1
        self.counts[str(getattr(event, "kind", event))] += 1

    @property
    def dropped(self) -> int:
        return self.total - len(self._events)

    def since(self, serial: int) -> list[T]:
        """Events with serial number >= ``serial`` (0-based) that are still held."""
        first = self.total - len(self._events)  # serial of the oldest event held
        skip = max(0, serial - first)
        if skip >= len(self._events):
            return []
        return list(islice(self._events, skip, None))

    def __iter__(self) -> Iterator[T]:
        return iter(list(self._events))

    def __len__(self) -> int:
        return len(self._events)

    def __getitem__(self, index: int | slice) -> Any:
        """Indexing and slicing over the events still held (not serial numbers)."""
        if isinstance(index, slice):
            return list(self._events)[index]
        return self._events[index]

    def __bool__(self) -> bool:
        return bool(self._events)

    def summary(self) -> dict[str, Any]:
        return {"total": self.total, "held": len(self._events), "by_kind": dict(self.counts)}
