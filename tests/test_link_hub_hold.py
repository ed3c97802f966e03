"""The receive loop is quiet while a control tick runs (gcs.link_hub: hold_receive /
release_receive, called by the MAVLink transport from observe to the end of apply): it
serves no socket until the tick ends, and never for longer than MAX_HOLD_S however often a
caller observes without applying."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import pytest

from gcs import link_hub
from gcs.link_hub import LinkHub
from tests.test_link_fakes import poll

pytestmark = pytest.mark.integration


class _Link:
    """A hub link on a UDP socket of 127.0.0.1 that counts its reads."""

    name = "fake"

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.reads = 0
        self.read_event = threading.Event()

    def hub_fileno(self) -> int:
        return self.sock.fileno()

    def hub_fd_may_change(self) -> bool:
        return False

    def hub_readable(self) -> None:
        while True:
            try:
                self.sock.recv(2048)
            except BlockingIOError:
                break
            self.reads += 1
        self.read_event.set()

    def hub_heartbeat(self) -> None:
        pass

    def hub_heartbeat_period_s(self) -> float:
        return 10.0

    def poke(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"x", self.sock.getsockname())


@pytest.fixture
def hub_and_link() -> Iterator[tuple[LinkHub, _Link]]:
    hub, link = LinkHub("test-hub"), _Link()
    hub.add(link)
    yield hub, link
    hub.release_receive()
    hub.remove(link)
    link.sock.close()


def test_nothing_is_read_while_a_tick_holds_and_all_of_it_after(
        hub_and_link: tuple[LinkHub, _Link], monkeypatch: pytest.MonkeyPatch) -> None:
    hub, link = hub_and_link
    monkeypatch.setattr(link_hub, "MAX_HOLD_S", 30.0)  # this tick "never ends" by itself
    link.poke()
    poll(lambda: link.reads == 1)
    hub.hold_receive(30.0)
    link.poke()
    link.poke()
    poll(lambda: hub.holds_waited >= 1)  # the loop saw data and is waiting for the tick
    assert link.reads == 1
    hub.release_receive()
    poll(lambda: link.reads == 3)


def test_a_hold_ends_by_itself_and_repeated_holds_do_not_extend_it(
        hub_and_link: tuple[LinkHub, _Link]) -> None:
    hub, link = hub_and_link
    t0 = time.monotonic()
    hub.hold_receive()
    link.poke()
    done = threading.Event()

    def observe_in_a_loop() -> None:  # a caller polling observe() without apply()
        while not done.is_set():
            hub.hold_receive()
            done.wait(0.002)

    th = threading.Thread(target=observe_in_a_loop)
    th.start()
    try:
        poll(lambda: link.reads == 1)
    finally:
        done.set()
        th.join()
    assert time.monotonic() - t0 >= link_hub.MAX_HOLD_S * 0.9


@pytest.mark.parametrize("n", [4, 30])
def test_a_large_fleets_transport_holds_from_observe_to_the_end_of_apply(n: int) -> None:
    """A fleet of more than HOLD_FROM_VESSELS holds (a small one receives so little that a
    hold would only add latency: the sped-up demo limit-cycled with it on a loaded
    machine), for at most one wall-clock tick period."""
    from gcs.transport_mavlink import MavlinkFleetTransport
    from tests.test_link_hub import _fleet_config

    cfg = _fleet_config(n)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # nobody answers
    sink.bind(("127.0.0.1", 0))
    port = sink.getsockname()[1]
    hub = LinkHub("test-hub-transport")
    t = MavlinkFleetTransport(cfg, connections={v.name: f"udpout:127.0.0.1:{port}"
                                                for v in cfg.vessels},
                              tracker_connection=f"udpout:127.0.0.1:{port}",
                              close_timeout_s=0.2, hub=hub, speedup=2.0)
    large = n > link_hub.HOLD_FROM_VESSELS
    try:
        assert hub._open.is_set()
        t0 = time.monotonic()
        t.observe()
        assert hub._open.is_set() is not large
        if large:
            assert hub._held_until - t0 <= cfg.mission.control_period_s / 2.0 + 1e-3
        with pytest.raises(ValueError):  # a bad command still ends the tick's hold
            t.apply([(999, None)])  # type: ignore[list-item]
        assert hub._open.is_set()
        t.observe()
        t.apply([])
        assert hub._open.is_set()
    finally:
        t.close()
        sink.close()


class _BeatingLink(_Link):
    """A link whose heartbeat is due every 10 ms (and counted)."""

    def __init__(self) -> None:
        super().__init__()
        self.beats = 0

    def hub_heartbeat(self) -> None:
        self.beats += 1

    def hub_heartbeat_period_s(self) -> float:
        return 0.01


def test_a_heartbeat_due_during_a_tick_waits_for_its_end(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The loop's heartbeats are sends too (each one a system call that released the
    interpreter lock to the loop in the middle of the tick's own sends): one that comes due
    while a tick holds the loop goes out after the tick."""
    monkeypatch.setattr(link_hub, "MAX_HOLD_S", 30.0)
    hub, link = LinkHub("test-hub-beats"), _BeatingLink()
    hub.add(link)
    try:
        poll(lambda: link.beats >= 2)
        hub.hold_receive(30.0)
        poll(lambda: hub.holds_waited >= 1)  # no datagram: a heartbeat came due and waits
        beats = link.beats
        assert link.reads == 0
        assert hub._open.wait(0) is False and link.beats == beats
        hub.release_receive()
        poll(lambda: link.beats > beats)
    finally:
        hub.release_receive()
        hub.remove(link)
        link.sock.close()
