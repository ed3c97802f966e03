"""A sped-up simulator runs no faster than real time while the ground station's setpoints are
computed on stale telemetry (``vehicle_sim.pacing.GCS_VIEW_LAG_SIM_S``), even when they come
on time: the 10x demo whose GCS fell 0.36 s of wall time behind on its receive side kept
streaming, and its boats ran on 3.6 s of simulation time between two of its ticks (into the
hull). Setpoints carry the vehicle's ``time_boot_ms`` of the newest telemetry the GCS had.
A stale view slows the simulation for ``GCS_VIEW_HOLD_MAX_SIM_S`` at most.

Over real UDP on 127.0.0.1 (an ephemeral port); judged on the simulator's own counters and
clock, so a busy machine cannot fail it (a late sender only adds real-time steps, which the
stale phase expects anyway).
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from asv_interface.config import load_config
from tests.conftest import PAPER_CONFIG
from vehicle_sim.mavlink_server import SimulatorServer
from vehicle_sim.pacing import GCS_VIEW_HOLD_MAX_SIM_S, GCS_VIEW_LAG_SIM_S

pytestmark = pytest.mark.integration

SENDER_PERIOD_WALL_S = 0.005  # a 20 Hz GCS at 10x: one setpoint per 5 ms of wall time


def _stream(server: SimulatorServer, sock: socket.socket, enc: M.MAVLink, sysid: int,
            sim_span_s: float, view_lag_s: float | None) -> float:
    """Stream velocity setpoints for ``sim_span_s`` of simulation time, stamped with the
    vehicle's clock ``view_lag_s`` behind its own (None: 0, not said); the fraction of the
    world steps meanwhile that ran at real time."""
    ap = server.autopilots[0]
    t0, steps0 = server.sim_time_s, server.real_time_steps
    while server.sim_time_s - t0 < sim_span_s:
        now = server.sim_time_s
        stamp = 0 if view_lag_s is None else int((now - ap.boot_time_s - view_lag_s) * 1000)
        sock.send(enc.set_position_target_local_ned_encode(
            stamp, sysid, 1, M.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0, 0.5, 0.0, 0, 0, 0, 0, 0,
            0).pack(enc))
        sock.send(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc))
        time.sleep(SENDER_PERIOD_WALL_S)  # the stream's own pace, not a wait for a state
    steps = (server.sim_time_s - t0) / server.dt_s
    return (server.real_time_steps - steps0) / steps


def test_a_sped_up_simulator_waits_for_a_gcs_streaming_on_a_stale_view() -> None:
    cfg = load_config(PAPER_CONFIG)
    server = SimulatorServer(cfg, speedup=10.0, base_port=0).start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", 0))
        sock.connect(("127.0.0.1", server.ports()[cfg.vessels[0].name]))
        enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        sysid = cfg.vessels[0].sysid
        deadline = time.monotonic() + 60
        while server.sim_time_s < 3.0:  # a boot clock with room for a stamp 2 s back
            assert time.monotonic() < deadline, "the simulator did not run"
            time.sleep(0.01)
        # on time, on a view 0.05 s old (a GCS that keeps up): full speed (lenient: a late
        # sender on a busy machine adds real-time steps by the older rule)
        fresh = _stream(server, sock, enc, sysid, 0.5, view_lag_s=0.05)
        assert fresh < 0.5, fresh
        # streaming on time on a view 2 s old: the world waits (real time) throughout ...
        stale = _stream(server, sock, enc, sysid, 1.0, view_lag_s=2.0)
        assert stale >= 0.9, stale
        assert GCS_VIEW_LAG_SIM_S < 2.0
        # ... but for GCS_VIEW_HOLD_MAX_SIM_S at most: a stamp that stays as stale (another
        # ground station's uptime at 1x) does not hold the simulation at real time for good
        _stream(server, sock, enc, sysid, GCS_VIEW_HOLD_MAX_SIM_S, view_lag_s=2.0)
        spent = _stream(server, sock, enc, sysid, 1.0, view_lag_s=2.0)
        assert spent < 0.5, spent
        assert not server.errors, server.errors
    finally:
        sock.close()
        server.stop()
