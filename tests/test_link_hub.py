"""One receive loop for all links (gcs.link_hub) and the shared command pool
(gcs.command_pool): a bounded number of threads whatever the number of links, heartbeats
at their rate from the shared loop, each vessel's jobs in order, no vessel's ACK wait
holding up another's (issue 12)."""

from __future__ import annotations

import contextlib
import dataclasses
import socket
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest

from asv_interface.config import load_config
from asv_interface.signing import SecureMAVLink
from gcs.command_pool import CommandPool
from gcs.link import VesselLink
from gcs.link_hub import LinkHub
from gcs.transport_mavlink import COMMAND_WORKERS, MavlinkFleetTransport
from tests.test_link_fakes import poll

pytestmark = pytest.mark.integration

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "paper.toml"
HB_HZ = 20.0


class Sink:
    """One UDP socket on 127.0.0.1 that every link sends to; counts heartbeats per sender."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.parsers: dict[Any, SecureMAVLink] = {}
        self.heartbeats: dict[Any, list[float]] = defaultdict(list)

    def pump(self) -> None:
        """Read what has arrived (a bounded number of datagrams)."""
        for _ in range(2000):
            try:
                data, addr = self.sock.recvfrom(4096)
            except (TimeoutError, BlockingIOError):
                return
            mav = self.parsers.setdefault(addr, SecureMAVLink(None, 255, 1))
            for m in mav.parse_buffer(data) or ():
                if m.get_type() == "HEARTBEAT":
                    self.heartbeats[addr].append(time.monotonic())

    def close(self) -> None:
        self.sock.close()


def _names() -> set[str]:
    return {t.name for t in threading.enumerate() if t.is_alive()}


def test_many_links_share_one_thread_and_keep_their_heartbeat_rate() -> None:
    n = 48
    sink = Sink()
    hub = LinkHub(name="mav-hub-test")
    before = threading.active_count()
    links = [VesselLink(f"udpout:127.0.0.1:{sink.port}", target_sysid=i + 1,
                        heartbeat_hz=HB_HZ, name=f"v{i}", hub=hub) for i in range(n)]
    t_start = time.monotonic()
    try:
        assert threading.active_count() - before <= 1  # the hub's thread, for all 48
        assert hub.thread is not None and hub.thread.name == "mav-hub-test"
        addrs = [lk._conn.port.getsockname() for lk in links]

        def enough() -> bool:
            sink.pump()
            return all(len(sink.heartbeats[a]) >= 5 for a in addrs)

        poll(enough, 20.0, "5 heartbeats from every link")
        elapsed = time.monotonic() - t_start
        for a in addrs:
            stamps = sink.heartbeats[a]
            # never faster than the rate (the first goes out at once, no catch-up bursts)
            assert len(stamps) <= HB_HZ * elapsed + 2, (a, len(stamps), elapsed)
        # the same loop receives: a heartbeat from each vehicle reaches its own link only
        mavs = [SecureMAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(n)]
        for mav, a in zip(mavs, addrs, strict=True):
            sink.sock.sendto(mav.heartbeat_encode(10, 3, 0, 4, 4).pack(mav), a)
        poll(lambda: all(lk.heard for lk in links), 10.0, "every link heard")
        assert [lk.stats().messages_rx for lk in links] == [1] * n
        assert all(lk.stats().other_systems_rx == 0 for lk in links)
        assert all(lk.receiving for lk in links)
        assert threading.active_count() - before <= 1
    finally:
        for lk in links:
            lk.close()
        sink.close()
    assert hub.thread is None  # the last link gone: the thread ended (joined in close)
    assert "mav-hub-test" not in _names()


def _fleet_config(n: int) -> Any:
    cfg = load_config(CONFIG)
    base = cfg.vessels[0]
    vessels = tuple(dataclasses.replace(base, name=f"asv{i + 1}", sysid=i + 1,
                                        start_pose_world=(3.0 * i, 0.0, 0.0))
                    for i in range(n))
    return dataclasses.replace(cfg, vessels=vessels)


@pytest.mark.parametrize("n", [4, 40])
def test_the_transport_runs_a_bounded_number_of_threads(n: int) -> None:
    sink = Sink()  # nobody answers: links that are never heard still heartbeat
    before = _names()
    cfg = _fleet_config(n)
    hub = LinkHub(name="mav-hub-fleet")
    t = MavlinkFleetTransport(cfg, connections={v.name: f"udpout:127.0.0.1:{sink.port}"
                                                for v in cfg.vessels},
                              tracker_connection=f"udpout:127.0.0.1:{sink.port}",
                              close_timeout_s=0.5, hub=hub)
    try:
        new = _names() - before
        ours = {x for x in new if x.startswith(("mav-", "gcs-"))}
        # one receive loop and the command pool, whatever n (was 3 threads per link)
        assert len(ours) == 1 + COMMAND_WORKERS, sorted(ours)
        assert len(new) <= 1 + COMMAND_WORKERS, sorted(new)

        def all_beat() -> bool:
            sink.pump()
            return len([a for a, s in sink.heartbeats.items() if len(s) >= 2]) == n + 1

        poll(all_beat, 20.0, "heartbeats from every link (vessels and tracker)")
    finally:
        t.close()
        sink.close()
    poll(lambda: not {x for x in _names() - before if x.startswith(("mav-", "gcs-"))},
         10.0, "no link or command thread left after close")


class _Client:
    """A PoolClient whose jobs are callables."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.jobs: list[Any] = []
        self.lock = threading.Lock()
        self.idle_passes = 0

    def pool_has_jobs(self) -> bool:
        with self.lock:
            return bool(self.jobs)

    def pool_retired(self) -> bool:
        return False

    def pool_run(self) -> None:
        with self.lock:
            job = self.jobs.pop(0) if self.jobs else None
        if job is None:
            self.idle_passes += 1
        else:
            job()

    def submit(self, pool: CommandPool, job: Any) -> None:
        with self.lock:
            self.jobs.append(job)
        pool.schedule(self)


def test_pool_keeps_each_vessels_order_and_no_wait_blocks_another() -> None:
    pool = CommandPool(size=2, max_size=16, idle_period_s=0.05, name="gcs-cmd-test")
    waiting = [_Client(f"slow{i}") for i in range(6)]  # more ACK waits than threads
    fast = _Client("fast")
    for c in (*waiting, fast):
        pool.add(c)
    pool.start()
    release = threading.Event()
    order: list[int] = []
    running: list[str] = []
    overlap: list[str] = []

    def job(c: _Client, k: int) -> Any:
        def run() -> None:
            if c.name in running:
                overlap.append(c.name)
            running.append(c.name)
            if c is not fast:
                release.wait(10.0)
            else:
                order.append(k)
            running.remove(c.name)
        return run

    try:
        for c in waiting:
            c.submit(pool, job(c, 0))
        for k in range(20):
            fast.submit(pool, job(fast, k))
        poll(lambda: len(order) == 20, 5.0, "the fast vessel's jobs while six wait")
        assert order == list(range(20))  # in order
        assert not release.is_set() and len(pool.threads()) <= 16
        release.set()
        poll(lambda: not any(c.jobs for c in waiting) and not running, 5.0, "the waits end")
        assert not overlap  # never two jobs of one vessel at once
        poll(lambda: fast.idle_passes >= 2, 5.0, "idle passes")
    finally:
        release.set()
        pool.shutdown(5.0)
    assert not [t for t in pool.threads() if t.is_alive()]


def test_a_tcp_link_is_served_by_the_hub_too() -> None:
    """Not UDP: the hub selects on the TCP socket and reads through pymavlink's recv_msg."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(10.0)
    hub = LinkHub(name="mav-hub-tcp")
    link = VesselLink(f"tcp:127.0.0.1:{server.getsockname()[1]}", target_sysid=3,
                      heartbeat_hz=HB_HZ, hub=hub)
    peer, _ = server.accept()
    try:
        peer.settimeout(0.05)
        rx = SecureMAVLink(None, 255, 1)
        got: list[Any] = []

        def heartbeat_in() -> bool:
            with contextlib.suppress(TimeoutError):
                got.extend(rx.parse_buffer(peer.recv(4096)) or ())
            return any(m.get_type() == "HEARTBEAT" for m in got)

        poll(heartbeat_in, 10.0, "the GCS heartbeat over TCP")
        mav = SecureMAVLink(None, srcSystem=3, srcComponent=1)
        peer.sendall(mav.heartbeat_encode(10, 3, 0, 4, 4).pack(mav))
        poll(lambda: link.heard, 10.0, "heard over TCP")
        assert link.receiving and link.stats().messages_rx == 1
    finally:
        link.close()
        peer.close()
        server.close()
    assert hub.thread is None
