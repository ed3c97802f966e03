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
values in :class:`MissionLog`, not reductions over a history.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Iterator
from itertools import islice
from typing import Any, Generic, NamedTuple, TypeVar

import numpy as np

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


class LogRow(NamedTuple):
    time_s: float
    phase: str
    object_pose: np.ndarray  # nan if unknown
    vessel_poses: np.ndarray  # (n, 3), nan if unknown
    target_pose: np.ndarray


class ManipRow(NamedTuple):
    time_s: float
    raw_thrust_n: np.ndarray
    applied_thrust_n: np.ndarray
    scale: float


class MissionLog:
    """Per-tick history for the summary and the figures, bounded in memory.

    Every tick is recorded in full in the MCAP (the figures are drawn from it); here the
    rows are a :class:`~gcs.history.DecimatedHistory` (exact up to ``cap`` rows, evenly
    thinned beyond, always ending with the newest), the newest ``recent`` rows for the
    recorder, and running values for the summary (last object pose, overshoot, the
    allocator's saturated ticks). The list attributes (``times_s`` ...) are views of the
    kept rows."""

    def __init__(self, cap: int = HISTORY_CAP, recent: int = 64) -> None:
        self.ticks: DecimatedHistory[LogRow] = DecimatedHistory(cap)
        self.manip: DecimatedHistory[ManipRow] = DecimatedHistory(cap)
        self.recent_ticks: deque[tuple[int, LogRow]] = deque(maxlen=recent)
        self.recent_manip: deque[tuple[int, ManipRow]] = deque(maxlen=recent)
        self.last_object_pose: np.ndarray | None = None  # the newest finite one
        self.saturated_ticks = 0
        self.overshoot_m: float | None = None  # running, since the manipulation started

    def add_tick(self, row: LogRow) -> None:
        self.recent_ticks.append((self.ticks.count, row))
        self.ticks.append(row)
        if np.all(np.isfinite(row.object_pose)):
            self.last_object_pose = row.object_pose

    def add_manip(self, row: ManipRow) -> None:
        self.recent_manip.append((self.manip.count, row))
        self.manip.append(row)
        self.saturated_ticks += bool(row.scale < 1 - 1e-9)

    def note_overshoot(self, past_m: float) -> None:
        self.overshoot_m = past_m if self.overshoot_m is None else max(self.overshoot_m,
                                                                      past_m)

    @property
    def last_time_s(self) -> float | None:
        last = self.ticks.last
        return None if last is None else last.time_s

    # views of the kept rows (oldest first, ending with the newest row)
    times_s = property(lambda self: [r.time_s for r in self.ticks])
    phases = property(lambda self: [r.phase for r in self.ticks])
    object_poses = property(lambda self: [r.object_pose for r in self.ticks])
    vessel_poses = property(lambda self: [r.vessel_poses for r in self.ticks])
    target_poses = property(lambda self: [r.target_pose for r in self.ticks])
    manip_times_s = property(lambda self: [r.time_s for r in self.manip])
    raw_thrust_n = property(lambda self: [r.raw_thrust_n for r in self.manip])
    applied_thrust_n = property(lambda self: [r.applied_thrust_n for r in self.manip])
    scale = property(lambda self: [r.scale for r in self.manip])
