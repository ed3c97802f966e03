"""The simulator keeps a requested telemetry rate (issue 12): 20 vessels, each asked for
GLOBAL_POSITION_INT at 20 Hz, over real UDP on 127.0.0.1 (ephemeral ports). Counted over a
fixed span of *simulation* time (the messages' own time_boot_ms), so a busy machine slows
the run but cannot fail it; speed targets are in bench/sim_rates.py."""

from __future__ import annotations

import select
import socket
import struct
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from asv_interface.config import load_config
from tests.bench_support import load_bench
from vehicle_sim.mavlink_server import SimulatorServer

pytestmark = pytest.mark.integration

N_VESSELS = 20
RATE_HZ = 20.0
WINDOW_MS = (1000, 4000)  # boot time: 3 s of simulation time, 60 messages per vessel
GPI = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


def _gpi_boot_ms(buf: bytes) -> int | None:
    """time_boot_ms of a MAVLink 2 GLOBAL_POSITION_INT datagram (None: another message)."""
    if len(buf) < 14 or buf[0] != 0xFD or (buf[7] | buf[8] << 8 | buf[9] << 16) != GPI:
        return None
    return int(struct.unpack_from("<I", buf, 10)[0])


def _client(ports: list[int]) -> tuple[list[socket.socket], list[M.MAVLink]]:
    socks, encs = [], []
    for port in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.connect(("127.0.0.1", port))
        s.setblocking(False)
        socks.append(s)
        encs.append(M.MAVLink(None, srcSystem=255, srcComponent=190))
    return socks, encs


def _say(socks: list[socket.socket], encs: list[M.MAVLink], request: bool) -> None:
    for k, (s, enc) in enumerate(zip(socks, encs, strict=True)):
        s.send(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc))
        if request:
            cmd = enc.command_long_encode(k + 1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, GPI,
                                          1e6 / RATE_HZ, 0, 0, 0, 0, 0)
            s.send(cmd.pack(enc))


def _count(socks: list[socket.socket], counts: list[int], newest: list[int],
           window_ms: tuple[int, int] = WINDOW_MS,
           sysids: list[set[int]] | None = None) -> None:
    """Count each socket's GLOBAL_POSITION_INTs with time_boot_ms in ``window_ms`` and keep
    its newest time_boot_ms (and, with ``sysids``, every sender system id it heard)."""
    ready, _, _ = select.select(socks, [], [], 0.02)
    for s in ready:
        k = socks.index(s)
        while True:
            try:
                buf = s.recv(512)
            except BlockingIOError:
                break
            if sysids is not None:
                sysids[k].add(buf[5])
            ms = _gpi_boot_ms(buf)
            if ms is None:
                continue
            newest[k] = max(newest[k], ms)
            if window_ms[0] <= ms < window_ms[1]:
                counts[k] += 1


def test_twenty_vessels_get_gpi_at_twenty_hz(tmp_path: Path) -> None:
    bench = load_bench("fleet_scale")
    path = tmp_path / "fleet.toml"
    path.write_text(bench.config_toml(N_VESSELS))
    srv = SimulatorServer(load_config(path), base_port=0, host="127.0.0.1",
                          startup_delay_s=0.0)
    srv.start()
    ports = srv.ports()
    socks, encs = _client([ports[f"asv{i + 1}"] for i in range(N_VESSELS)])
    counts, newest = [0] * N_VESSELS, [0] * N_VESSELS
    try:
        deadline = time.monotonic() + 120.0
        next_say = 0.0
        while min(newest) < WINDOW_MS[1] + 200:  # every vessel past the window
            now = time.monotonic()
            assert now < deadline, f"sim time {srv.sim_time_s:.2f} s, newest {newest}"
            if now >= next_say:  # heartbeats; the request until every stream runs
                _say(socks, encs, request=srv.sim_time_s * 1000 < WINDOW_MS[0] - 300)
                next_say = now + 0.25
            _count(socks, counts, newest)
        stats = srv.telemetry_stats()
    finally:
        for s in socks:
            s.close()
        srv.stop()
    assert srv.errors == []
    expected = RATE_HZ * (WINDOW_MS[1] - WINDOW_MS[0]) / 1000.0
    assert sum(counts) >= 0.95 * expected * N_VESSELS, counts
    assert min(counts) >= 0.9 * expected, counts
    assert max(counts) <= expected + 1, counts  # the rate asked for, not more
    assert stats["delivered_of_requested_sim"] >= 0.95, stats
