"""One receive loop for every :class:`gcs.link.VesselLink` of the process (issue 12).

A :class:`LinkHub` runs a single thread (``mav-hub``) around a selector over every
registered link's socket (epoll on Linux): a readable link drains its datagrams into its
own pymavlink parser and dispatches them to its waiters, telemetry cache and listeners
(:meth:`gcs.link.VesselLink.hub_readable`); the same loop sends each link's heartbeats on
schedule (a heap of due times, :meth:`gcs.link.VesselLink.hub_heartbeat`). Instead of two
threads per link (receive + heartbeat) the ground station runs one, whatever the fleet's
size, and a message costs one ``recvfrom_into`` and one parse, with no thread hand-off.

Links register with :meth:`LinkHub.add` and leave with :meth:`LinkHub.remove` (which
returns once the loop no longer touches the link, so its connection can be closed). The
thread starts with the first link and ends when the last one leaves (no thread outlives
the links). A link without a selectable file descriptor is polled every
:data:`POLL_S`; one whose descriptor may change (a TCP link that reconnects) is
checked every round and registered again. :func:`default_hub` is the process-wide hub
that every link joins unless given one.

**Quiet while the control loop ticks** (:meth:`LinkHub.hold_receive` /
:meth:`LinkHub.release_receive`, called by the MAVLink transport around each tick, from
``observe`` to the end of ``apply``, for a fleet of more than :data:`HOLD_FROM_VESSELS`):
the loop does not serve sockets, nor send the heartbeats that come due, while a tick
runs, at most one wall-clock tick period and :data:`MAX_HOLD_S`; datagrams wait in the
sockets' kernel buffers, heartbeats go out after the tick (a heartbeat is a ``sendto``
too: each one handed the lock back and forth with the tick's own sends). With one
interpreter lock, a receive loop busy with ~10 000 messages/s at 240 vessels took the lock
at every ``sendto`` of the tick's 240 commands (each one a system call that releases it),
and the tick waited up to a switch interval (5 ms) per send to get it back: at 240
vessels the manipulation tick's p50 / p99 went 25 / 122 ms -> 13 / 22 ms with the hold
(``bench/fleet_scale.py``). A message is handled at most one tick later than it arrived,
and no later than it would be read anyway (the next tick's ``observe``).
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import logging
import selectors
import socket
import threading
import time
from collections import deque
from typing import Protocol, runtime_checkable

log = logging.getLogger("gcs.link")

MAX_WAIT_S = 0.05  # the loop wakes at least this often (fd changes, polled links)
POLL_S = 0.01  # links without a selectable descriptor are polled this often
REMOVE_TIMEOUT_S = 2.0
MAX_HOLD_S = 0.05  # the longest the loop stays quiet for one tick (a tick that never ends)
#: a fleet this large holds the receive loop during its ticks (a smaller one receives so
#: little that it costs the tick nothing, and a held loop only adds latency: at speedup 10
#: on a loaded machine the 4-vessel demo's object limit-cycled with the hold)
HOLD_FROM_VESSELS = 24


class HubLink(Protocol):
    """What the hub needs of a link (:class:`gcs.link.VesselLink` implements it)."""

    name: str

    def hub_fileno(self) -> int: ...

    def hub_fd_may_change(self) -> bool: ...

    def hub_readable(self) -> None: ...

    def hub_heartbeat(self) -> None: ...

    def hub_heartbeat_period_s(self) -> float: ...


@runtime_checkable
class ReceiveHub(Protocol):
    """What the links and the fleet transport need of a hub (:class:`LinkHub`; a stand-in
    that drives the links itself, as the benchmarks' and tests' idle hubs do, must have all
    of it - tests/test_link_hub.py checks them against this)."""

    def add(self, link: HubLink) -> None: ...

    def remove(self, link: HubLink) -> None: ...

    def serving(self, link: HubLink) -> bool: ...

    def hold_receive(self, max_s: float = ...) -> None: ...

    def release_receive(self) -> None: ...


class LinkHub:
    """A selector loop on one thread over many links; see the module docstring."""

    def __init__(self, name: str = "mav-hub") -> None:
        self.name = name
        self._lock = threading.Lock()
        self._ops: deque[tuple[bool, HubLink, threading.Event]] = deque()
        self._thread: threading.Thread | None = None
        self._links: dict[HubLink, int] = {}  # link -> registered fd (-1: polled)
        self._polled: list[HubLink] = []  # the links without a selectable descriptor
        self._rechecked: list[HubLink] = []  # descriptor may change (TCP reconnects)
        self._heap: list[tuple[float, int, HubLink]] = []
        self._seq = itertools.count()
        self._sel: selectors.BaseSelector | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.loops = 0  # selector rounds (for tests and benchmarks)
        self._open = threading.Event()  # clear while a control tick holds the receive side
        self._open.set()
        self._held_until = 0.0
        self.holds_waited = 0  # waits for a tick to end, to serve or to beat (tests, benchmarks)

    # --- called from any thread ----------------------------------------------------------
    def add(self, link: HubLink) -> None:
        """Serve ``link`` from now on: its first heartbeat goes out at once."""
        self._submit(True, link)

    def remove(self, link: HubLink) -> None:
        """Stop serving ``link``; returns when the loop no longer touches it (and, if it was
        the last link, when the thread has ended)."""
        if threading.current_thread() is self._thread:
            self._remove_now(link)
            return
        done = self._submit(False, link)
        if done is not None:
            done.wait(REMOVE_TIMEOUT_S)
        with self._lock:
            th = self._thread
        if th is not None and th.is_alive() and not self._links and not self._ops:
            th.join(REMOVE_TIMEOUT_S)  # the last link: the thread ends on its own

    def hold_receive(self, max_s: float = MAX_HOLD_S) -> None:
        """A control tick starts: serve no socket until :meth:`release_receive`, or for at
        most ``max_s`` (<= :data:`MAX_HOLD_S`) from the first hold since the last release
        (a caller that observes in a loop without applying never keeps the loop quiet for
        longer). See the module docstring."""
        if self._open.is_set() and max_s > 0:
            self._held_until = time.monotonic() + min(max_s, MAX_HOLD_S)
            self._open.clear()

    def release_receive(self) -> None:
        """The tick is over: serve the sockets again at once."""
        self._open.set()

    @property
    def thread(self) -> threading.Thread | None:
        return self._thread

    def serving(self, link: HubLink) -> bool:
        """Whether ``link`` is registered and the loop's thread is alive."""
        th = self._thread
        return link in self._links and th is not None and th.is_alive()

    def _submit(self, add: bool, link: HubLink) -> threading.Event | None:
        done = threading.Event()
        with self._lock:
            if not add and self._thread is None:
                self._links.pop(link, None)
                return None
            self._ops.append((add, link, done))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
                self._thread.start()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"\0")
        return done

    # --- the loop's thread ---------------------------------------------------------------
    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        self._sel = sel
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        try:
            while self._apply_ops():
                self._round(sel)
        finally:
            if self._sel is sel:
                self._sel = None
            sel.close()

    def _apply_ops(self) -> bool:
        """Registrations and removals; False (and the thread is done) once no link is left."""
        with self._lock:
            ops = list(self._ops)
            self._ops.clear()
            if not ops and not self._links:
                self._thread = None
                self._heap.clear()  # stale entries of removed links
                return False
        for add, link, done in ops:
            if add:
                self._add_now(link)
            else:
                self._remove_now(link)
            done.set()
        return True

    def _add_now(self, link: HubLink) -> None:
        if link in self._links:
            return
        self._links[link] = -1
        if link.hub_fd_may_change():
            self._rechecked.append(link)
        self._register(link)
        heapq.heappush(self._heap, (time.monotonic(), next(self._seq), link))

    def _remove_now(self, link: HubLink) -> None:
        fd = self._links.pop(link, None)
        if link in self._polled:
            self._polled.remove(link)
        if link in self._rechecked:
            self._rechecked.remove(link)
        if fd is not None and fd >= 0 and self._sel is not None:
            with contextlib.suppress(KeyError, ValueError, OSError):
                self._sel.unregister(fd)
        # its heap entries are skipped when they come up

    def _register(self, link: HubLink) -> None:
        sel = self._sel
        if sel is None:
            return
        old = self._links.get(link, -1)
        fd = link.hub_fileno()
        if fd == old and (fd >= 0 or link in self._polled):
            return
        if old >= 0:
            with contextlib.suppress(KeyError, ValueError, OSError):
                sel.unregister(old)
        if fd >= 0:
            try:
                sel.register(fd, selectors.EVENT_READ, link)
            except (KeyError, ValueError, OSError) as exc:
                log.debug("%s: cannot select on fd %d: %s (polled)", link.name, fd, exc)
                fd = -1
        self._links[link] = fd
        if fd < 0 and link not in self._polled:
            self._polled.append(link)
        elif fd >= 0 and link in self._polled:
            self._polled.remove(link)

    def _round(self, sel: selectors.BaseSelector) -> None:
        self.loops += 1
        now = time.monotonic()
        polled = self._polled
        wait = MAX_WAIT_S if not polled else POLL_S
        if self._heap:
            wait = min(wait, max(0.0, self._heap[0][0] - now))
        try:
            events = sel.select(wait)
        except (OSError, ValueError):  # a descriptor closed under us: register again
            events = []
            for lk in list(self._links):
                self._register(lk)
        is_open = self._open.is_set
        for key, _ in events:
            link = key.data
            if link is None:
                with contextlib.suppress(OSError):
                    self._wake_r.recv(4096)
                continue
            if not is_open():  # a tick began (before or during this round): wait for it
                self._wait_for_tick()
            self._serve(link)
        for link in list(polled) if polled else ():
            self._serve(link)
        for link in list(self._rechecked) if self._rechecked else ():
            if link in self._links:
                self._register(link)  # a new descriptor (a TCP link reconnected)?
        self._heartbeats(time.monotonic())

    def _wait_for_tick(self) -> None:
        left = self._held_until - time.monotonic()
        if left > 0:
            self.holds_waited += 1
            self._open.wait(left)

    def _serve(self, link: HubLink) -> None:
        try:
            link.hub_readable()
        except Exception:
            log.exception("%s: receive failed", link.name)

    def _heartbeats(self, now: float) -> None:
        heap = self._heap
        is_open = self._open.is_set
        while heap and heap[0][0] <= now:
            due, _, link = heapq.heappop(heap)
            if link not in self._links:
                continue
            if not is_open():  # a tick began: its sends first
                self._wait_for_tick()
            try:
                link.hub_heartbeat()
            except Exception:
                log.exception("%s: heartbeat failed", link.name)
            nxt = due + link.hub_heartbeat_period_s()
            if nxt < now:  # fell behind (suspended?): don't burst
                nxt = now + link.hub_heartbeat_period_s()
            heapq.heappush(heap, (nxt, next(self._seq), link))


_default_hub: LinkHub | None = None
_default_lock = threading.Lock()


def default_hub() -> LinkHub:
    """The process-wide hub (created on first use)."""
    global _default_hub
    with _default_lock:
        if _default_hub is None:
            _default_hub = LinkHub()
        return _default_hub


__all__ = ["HubLink", "LinkHub", "default_hub"]
