"""MavlinkFleetTransport against fake autopilots (and the bundled simulator if present)."""

from __future__ import annotations

import dataclasses
import gc
import math
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asv_interface.config import MissionConfig, load_config
from asv_interface.frames import GeodeticOrigin
from gcs.commands import MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_GRIPPER, MAV_CMD_DO_SET_MODE
from gcs.gc_pacing import OVERDUE_FACTOR
from gcs.transport_mavlink import MavlinkFleetTransport
from gcs.vessel import (
    ArmCommand,
    FleetTransport,
    GripperCommand,
    ModeCommand,
    ThrustCommand,
    VelocityCommand,
)
from tests.test_link_fakes import FakeAutopilot, poll, refuse, silent

pytestmark = pytest.mark.integration


ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "paper.toml"


def make_config(**gcs: Any) -> MissionConfig:
    cfg = load_config(CONFIG)
    g = {"command_timeout_s": 0.15, "command_retries": 1, "heartbeat_hz": 10.0}
    g.update(gcs)
    vessels = list(cfg.vessels)
    vessels[3] = dataclasses.replace(vessels[3], has_gripper=False)
    return dataclasses.replace(cfg, gcs=dataclasses.replace(cfg.gcs, **g),
                               vessels=tuple(vessels))


class Fleet:
    def __init__(self, speedup: float = 1.0, **kw: Any) -> None:
        self.cfg = make_config()
        self.fakes = {v.name: FakeAutopilot(sysid=v.sysid, heartbeat_hz=10.0)
                      for v in self.cfg.vessels}
        self.tracker = FakeAutopilot(sysid=self.cfg.object.tracker_sysid, compid=1,
                                     mav_type=0, heartbeat_hz=10.0)
        args: dict[str, Any] = {"object_timeout_s": 0.3, "reconnect_silence_s": 0.3,
                                "close_timeout_s": 1.0}
        args.update(kw)
        self.t = MavlinkFleetTransport(
            self.cfg, speedup=speedup,
            connections={n: f.connection for n, f in self.fakes.items()},
            tracker_connection=self.tracker.connection, **args)

    def all_fakes(self) -> list[FakeAutopilot]:
        return [*self.fakes.values(), self.tracker]

    def close(self) -> None:
        self.t.close()
        for f in self.all_fakes():
            f.close()


@pytest.fixture
def fleet() -> Iterator[Fleet]:
    f = Fleet(speedup=2.0)
    yield f
    f.close()


def intervals(fake: FakeAutopilot) -> dict[int, float]:
    return {int(m.param1): m.param2 for m in fake.commands(511)}


def test_is_a_fleet_transport(fleet: Fleet) -> None:
    assert isinstance(fleet.t, FleetTransport)


def test_telemetry_rates_requested_on_connect_and_after_reconnect(fleet: Fleet) -> None:
    want = 1e6 / fleet.cfg.gcs.telemetry_hz  # in the autopilot's (simulation) clock
    for name, f in fleet.fakes.items():
        gripper = next(v for v in fleet.cfg.vessels if v.name == name).has_gripper
        n = 4 if gripper else 3
        got = poll(lambda f=f, n=n: iv if len(iv := intervals(f)) == n else None, 3.0,
                   f"{n} message intervals")
        # LOCAL_POSITION_NED (32), only the fallback, at a quarter of the rate; the gripper
        # servo's SERVO_OUTPUT_RAW (36) at 4 Hz for the latch check
        expected = {33: pytest.approx(want), 30: pytest.approx(want),
                    32: pytest.approx(want / 0.25)}
        if gripper:
            expected[36] = pytest.approx(1e6 / 4.0)
        assert got == expected
        poll(lambda f=f: [m for m in f.commands(512) if int(m.param1) == 49], 3.0,
             "GPS_GLOBAL_ORIGIN request")
    got = poll(lambda: iv if len(iv := intervals(fleet.tracker)) == 2 else None, 3.0,
               "tracker intervals")
    assert set(got) == {33, 30}
    # silence > reconnect_silence_s, then traffic again: rates requested again
    asv1 = fleet.fakes["asv1"]
    asv1.silent = True
    time.sleep(0.5)  # the silence under test
    asv1.clear()
    asv1.silent = False
    poll(lambda: len(intervals(asv1)) == 4, 3.0, "re-requested intervals")
    assert fleet.t.counters()["asv1"].reconnects == 1


def test_observe_vessel_states_and_tracker_object(fleet: Fleet) -> None:
    origin = GeodeticOrigin(*fleet.cfg.sim.geodetic_origin)
    asv2 = fleet.fakes["asv2"]
    asv2.custom_mode, asv2.armed = 15, True
    asv2.wait_for_gcs()
    lat, lon, _ = origin.geodetic_from_enu(np.array([3.0, 4.0, 0.0]))
    asv2.send_global_position(lat, lon, hdg_cdeg=0, vn_mps=1.0)  # heading north
    poll(lambda: fleet.t.observe().vessels[1].pose_world is not None, what="asv2 pose")
    st = fleet.t.observe()
    v = st.vessels[1]
    assert (v.index, v.name) == (1, "asv2")
    np.testing.assert_allclose(v.pose_world, [3.0, 4.0, math.pi / 2], atol=0.01)  # degE7
    np.testing.assert_allclose(v.velocity_world_mps, [0.0, 1.0], atol=1e-9)
    poll(lambda: fleet.t.observe().vessels[1].mode == "GUIDED", what="GUIDED")
    assert fleet.t.observe().vessels[1].armed
    assert st.vessels[0].pose_world is None
    assert all(s.link_healthy for s in fleet.t.observe().vessels)
    assert st.object is None  # tracker heard (heartbeats) but no position yet
    # mission clock: wall time x speedup
    t1 = fleet.t.observe().time_s
    time.sleep(0.1)
    t2 = fleet.t.observe().time_s
    assert 0.18 < t2 - t1 < 0.4
    # the tracker's pose is the object
    lat, lon, _ = origin.geodetic_from_enu(np.array([-1.0, 2.0, 0.0]))
    fleet.tracker.send_global_position(lat, lon, ve_mps=0.5)
    fleet.tracker.send_attitude(math.pi, yawspeed=-0.1)  # heading south, turning CCW
    obj = poll(lambda: (o := fleet.t.observe().object) is not None
               and o.pose_world[2] < -1.0 and o, what="object pose")
    np.testing.assert_allclose(obj.pose_world, [-1.0, 2.0, -math.pi / 2], atol=0.01)
    np.testing.assert_allclose(obj.velocity_world, [0.5, 0.0, 0.1], atol=1e-9)
    assert obj.source == "tracker"
    # tracker silent > object_timeout_s -> None (the mission fuses from latched vessels)
    poll(lambda: fleet.t.observe().object is None, 2.0, "object timeout")


def test_velocity_setpoint_enu_to_ned(fleet: Fleet) -> None:
    asv2 = fleet.fakes["asv2"]
    asv2.wait_for_gcs()
    fleet.t.apply([(1, VelocityCommand(np.array([1.0, 0.0])))])  # 1 m/s east
    sp = poll(lambda: asv2.messages("SET_POSITION_TARGET_LOCAL_NED"), what="setpoint")[0]
    assert sp.vx == 0.0 and sp.vy == 1.0  # NED: vx north, vy east
    assert sp.type_mask == 3527 and sp.coordinate_frame == 1
    assert (sp.target_system, sp.target_component) == (2, 1)
    assert sp.get_srcSystem() == 255
    assert not fleet.fakes["asv1"].messages("SET_POSITION_TARGET_LOCAL_NED")
    fleet.t.apply([(1, VelocityCommand(np.array([0.0, -0.5])))])  # south
    sp = poll(lambda: (m := asv2.messages("SET_POSITION_TARGET_LOCAL_NED")) and len(m) == 2
              and m[-1], what="second setpoint")
    assert sp.vx == -0.5 and sp.vy == 0.0
    assert fleet.t.counters()["asv2"].setpoints_sent == 2


def test_thrust_to_manual_control_z(fleet: Fleet) -> None:
    asv3 = fleet.fakes["asv3"]
    asv3.wait_for_gcs()
    v = fleet.cfg.vessels[2]
    # paper.toml's asv3: 250 N forward, 300 N reverse, the linear map, RC3_DZ 30 us
    assert (v.forward_thrust_limit_n, v.reverse_thrust_limit_n) == (250.0, 300.0)
    assert (v.throttle_map.kind, v.throttle_map.deadzone_us) == ("linear", 30.0)
    thrusts = [100.0, -150.0, 0.0]
    # by hand: f = thrust / limit; RC3 = 1500 + sign(f) (30 + |f| 470) us; z = 2 (RC3 - 1500)
    #   100 N: f = 0.4 -> 30 + 188 = 218 us -> z = 436; -150 N: f = -0.5 -> 265 us -> -530
    expected_z = [436, -530, 0]
    fleet.t.apply([(2, ThrustCommand(t)) for t in thrusts])
    msgs = poll(lambda: m if len(m := asv3.messages("MANUAL_CONTROL")) == 3 else None,
                what="3 MANUAL_CONTROL")
    for z, m in zip(expected_z, msgs, strict=True):
        assert m.z == z
        assert m.target == 3 and m.y == 0
        assert m.get_srcSystem() == 255
    assert msgs[0].z != 0 and msgs[1].z < 0 and msgs[2].z == 0
    assert fleet.t.link_stats()["asv3"]["manual_controls_sent"] == 3


def test_arm_refused_then_accepted(fleet: Fleet) -> None:
    asv1 = fleet.fakes["asv1"]
    asv1.wait_for_gcs()
    asv1.handlers[MAV_CMD_COMPONENT_ARM_DISARM] = refuse("Arm: Gyros/Accels inconsistent")
    fleet.t.apply([(0, ArmCommand(True))])
    poll(lambda: not fleet.t.observe().vessels[0].ready_to_arm, what="refusal")
    v = fleet.t.observe().vessels[0]
    assert v.status_text == "Arm: Gyros/Accels inconsistent" and not v.armed
    del asv1.handlers[MAV_CMD_COMPONENT_ARM_DISARM]
    fleet.t.apply([(0, ArmCommand(True))])
    poll(lambda: (v := fleet.t.observe().vessels[0]).armed and v.ready_to_arm, what="armed")


def test_mode_refusal_without_text(fleet: Fleet) -> None:
    asv2 = fleet.fakes["asv2"]
    asv2.wait_for_gcs()
    asv2.handlers[MAV_CMD_DO_SET_MODE] = refuse(None)
    fleet.t.apply([(1, ModeCommand("GUIDED"))])
    poll(lambda: fleet.t.observe().vessels[1].status_text == "mode change refused (result 4)",
         what="refusal note")
    del asv2.handlers[MAV_CMD_DO_SET_MODE]
    fleet.t.apply([(1, ModeCommand("GUIDED"))])
    poll(lambda: fleet.t.observe().vessels[1].mode == "GUIDED", what="GUIDED")
    fleet.t.apply([(1, ModeCommand("WARP"))])  # not a Rover mode: a note, nothing sent
    poll(lambda: "unknown Rover mode 'WARP'" in fleet.t.observe().vessels[1].status_text,
         what="unknown mode note")


def test_acked_commands_never_block_and_duplicates_are_dropped(fleet: Fleet) -> None:
    asv1 = fleet.fakes["asv1"]
    asv1.wait_for_gcs()
    poll(lambda: len(intervals(asv1)) == 4, what="stream setup done")
    time.sleep(0.05)
    asv1.handlers[MAV_CMD_DO_SET_MODE] = silent()
    t0 = time.monotonic()
    for _ in range(20):
        fleet.t.apply([(0, ModeCommand("GUIDED")), (0, VelocityCommand(np.zeros(2)))])
    assert time.monotonic() - t0 < 0.1  # ACK wait is on the worker thread
    # one request in flight: 1 + command_retries (1) attempts, the 19 duplicates dropped
    poll(lambda: "no response" in fleet.t.observe().vessels[0].status_text, 3.0, "timeout")
    assert len(asv1.commands(MAV_CMD_DO_SET_MODE)) == 2


def test_gripper_latch_release_and_no_gripper_vessel(fleet: Fleet) -> None:
    asv1, asv4 = fleet.fakes["asv1"], fleet.fakes["asv4"]
    asv1.wait_for_gcs()
    asv4.wait_for_gcs()
    fleet.t.apply([(0, GripperCommand(True))])
    poll(lambda: fleet.t.observe().vessels[0].latched, what="latched")
    (grab,) = asv1.commands(MAV_CMD_DO_GRIPPER)
    assert grab.param1 == 1 and grab.param2 == 1
    fleet.t.apply([(0, GripperCommand(False))])
    poll(lambda: not fleet.t.observe().vessels[0].latched, what="released")
    asv1.handlers[MAV_CMD_DO_GRIPPER] = refuse("Gripper grab failed: too far")
    fleet.t.apply([(0, GripperCommand(True))])
    poll(lambda: fleet.t.observe().vessels[0].status_text == "Gripper grab failed: too far",
         what="grab refused")
    assert not fleet.t.observe().vessels[0].latched
    # asv4 has no gripper: latched at once, nothing sent
    fleet.t.apply([(3, GripperCommand(True))])
    assert fleet.t.observe().vessels[3].latched
    fleet.t.apply([(3, GripperCommand(False))])
    assert not fleet.t.observe().vessels[3].latched
    time.sleep(0.05)
    assert not asv4.commands(MAV_CMD_DO_GRIPPER)


def test_local_position_fallback_per_vessel_origin(fleet: Fleet) -> None:
    origin = GeodeticOrigin(*fleet.cfg.sim.geodetic_origin)
    a, b = fleet.fakes["asv1"], fleet.fakes["asv2"]
    # two boats 8 m apart, each with its own EKF origin where it started
    a.origin = origin.geodetic_from_enu(np.array([10.0, 0.0, 0.0]))
    b.origin = origin.geodetic_from_enu(np.array([2.0, 0.0, 0.0]))
    for f in (a, b):
        poll(lambda f=f: [m for m in f.commands(512) if int(m.param1) == 49], 3.0,
             "origin request")
    # the first request was refused (no origin then) or answered; ask again to be sure
    for f in (a, b):
        f.send_origin()
        f.send_local_position(0.0, 0.0)
        f.send_attitude(0.0)
    poll(lambda: all(fleet.t.observe().vessels[i].pose_world is not None for i in (0, 1)),
         what="local poses")
    st = fleet.t.observe()
    np.testing.assert_allclose(st.vessels[0].pose_world[:2], [10.0, 0.0], atol=0.01)
    np.testing.assert_allclose(st.vessels[1].pose_world[:2], [2.0, 0.0], atol=0.01)


def test_advance_keeps_the_tick_and_drops_debt() -> None:
    f = Fleet(speedup=4.0)
    try:
        t0 = time.monotonic()
        for _ in range(8):
            f.t.advance(0.1)  # 0.1 s mission = 25 ms wall at speedup 4
        assert 0.19 < time.monotonic() - t0 < 0.35
        time.sleep(0.2)  # late by 8 periods
        t1 = time.monotonic()
        f.t.advance(0.1)
        f.t.advance(0.1)  # at most one period of catch-up: the second one waits
        f.t.advance(0.1)
        assert 0.02 < time.monotonic() - t1 < 0.12
        # the cyclic collector runs in advance, between ticks (gcs.gc_pacing)
        runs = sum(f.t.gc.collections)
        # (overdue, so it runs even on a machine too busy to leave the tick any slack)
        keep = [[] for _ in range((OVERDUE_FACTOR + 1) * gc.get_threshold()[0])]
        f.t.advance(0.1)
        assert sum(f.t.gc.collections) == runs + 1
        del keep
    finally:
        f.close()


def test_close_zero_throttle_and_hold(fleet: Fleet) -> None:
    for f in fleet.all_fakes():
        f.wait_for_gcs()
    fleet.fakes["asv3"].handlers[MAV_CMD_DO_SET_MODE] = silent()  # bounded wait
    assert not gc.isenabled()  # while the transport is open: collections between ticks
    t0 = time.monotonic()
    fleet.t.close()
    assert time.monotonic() - t0 < 2.0
    assert gc.isenabled() and gc.get_freeze_count() == 0  # gcs.gc_pacing restored
    for name, f in fleet.fakes.items():
        zs = [m.z for m in f.messages("MANUAL_CONTROL")]
        assert zs and all(z == 0 for z in zs) and len(zs) >= 3, name
        holds = [m for m in f.commands(MAV_CMD_DO_SET_MODE) if m.param2 == 4]
        assert holds, name
        assert not f.commands(MAV_CMD_DO_GRIPPER)  # the gripper is left as it is
    assert not fleet.tracker.messages("MANUAL_CONTROL")
    fleet.t.close()  # idempotent
    fleet.t.apply([(0, ThrustCommand(100.0))])  # ignored after close
    time.sleep(0.05)
    assert all(m.z == 0 for m in fleet.fakes["asv1"].messages("MANUAL_CONTROL"))
    # the link threads end after close (polled: on a loaded machine joining takes a while)
    deadline = time.monotonic() + 10.0
    while True:
        names = [t.name for t in threading.enumerate()]
        if not any(n.startswith(("mav-", "gcs-")) for n in names) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not any(n.startswith(("mav-", "gcs-")) for n in names), names


def test_wait_for_links_reports_missing() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    dead_port = s.getsockname()[1]
    s.close()
    cfg = make_config()
    fakes = {v.name: FakeAutopilot(sysid=v.sysid, heartbeat_hz=10.0) for v in cfg.vessels[:3]}
    conns = {n: f.connection for n, f in fakes.items()}
    conns["asv4"] = f"udpout:127.0.0.1:{dead_port}"
    t = MavlinkFleetTransport(cfg, connections=conns,
                              tracker_connection=f"udpout:127.0.0.1:{dead_port}",
                              close_timeout_s=0.5)
    try:
        assert t.wait_for_links(0.2, include_tracker=False) == ["asv4"]
        assert t.wait_for_links(0.0) == ["asv4", "tracker"]
        st = t.observe()
        assert not st.vessels[3].link_healthy and st.vessels[0].link_healthy
        assert t.counters()["asv4"].messages_rx == 0
        assert t.counters()["asv4"].seconds_since_last == float("inf")
    finally:
        t0 = time.monotonic()
        t.close()
        assert time.monotonic() - t0 < 1.5
        for f in fakes.values():
            f.close()


# --- against the bundled simulator (skipped until it exists) -----------------------------------
def _simulator_server() -> Any:
    try:
        from vehicle_sim import mavlink_server
    except ImportError:
        return None
    return getattr(mavlink_server, "SimulatorServer", None)


@pytest.mark.skipif(_simulator_server() is None, reason="vehicle_sim.mavlink_server not there")
def test_against_the_bundled_simulator() -> None:
    speedup = 4.0
    cfg = load_config(CONFIG)
    server = _simulator_server()(cfg, speedup=speedup, base_port=0, host="127.0.0.1",
                                 startup_delay_s=3.0).start()
    t: MavlinkFleetTransport | None = None
    try:
        ports = server.ports()
        t = MavlinkFleetTransport(
            cfg, speedup=speedup,
            connections={v.name: f"udpout:127.0.0.1:{ports[v.name]}" for v in cfg.vessels},
            tracker_connection=f"udpout:127.0.0.1:{ports['tracker']}")
        assert t.wait_for_links(3.0) == []
        assert t.wait_for_links(3.0, require_pose=True) == []
        st = t.observe()
        for v, vc in zip(st.vessels, cfg.vessels, strict=True):
            np.testing.assert_allclose(v.pose_world[:2], vc.start_pose_world[:2], atol=0.02)
            assert abs(math.remainder(v.pose_world[2] - vc.start_pose_world[2], 2 * math.pi)) \
                < 0.01
        obj = poll(lambda: t.observe().object, what="tracker object")
        np.testing.assert_allclose(obj.pose_world[:2], cfg.object.start_pose_world[:2],
                                   atol=0.02)
        n = len(cfg.vessels)
        # GUIDED, then arm through the start-up refusal ("Arm: ..." / "PreArm: ...")
        poll(lambda: (t.apply([(i, ModeCommand("GUIDED")) for i in range(n)]) or
                      all(v.mode == "GUIDED" for v in t.observe().vessels)),
             8.0, "GUIDED on all")
        refusals: set[str] = set()

        def armed() -> bool:
            st = t.observe()
            for v in st.vessels:
                if not v.ready_to_arm:
                    refusals.add(v.status_text)
            t.apply([(v.index, ArmCommand(True)) for v in st.vessels if not v.armed])
            t.advance(0.05)
            return all(v.armed for v in st.vessels)

        poll(armed, 10.0, "all armed")
        assert any(r.startswith(("Arm:", "PreArm:")) for r in refusals), refusals
        # asv1 (heading west) goes west; asv2 is sent north
        start = t.observe()
        t0 = start.time_s
        while t.observe().time_s - t0 < 4.0:
            t.apply([(0, VelocityCommand(np.array([-1.0, 0.0]))),
                     (1, VelocityCommand(np.array([0.0, 1.0])))])
            t.advance(0.05)
        end = t.observe()
        dx0 = end.vessels[0].pose_world[:2] - start.vessels[0].pose_world[:2]
        dx1 = end.vessels[1].pose_world[:2] - start.vessels[1].pose_world[:2]
        assert dx0[0] < -1.5 and abs(dx0[1]) < 0.5, dx0
        assert dx1[1] > 0.5, dx1
        assert end.vessels[0].velocity_world_mps[0] < -0.5
        assert abs(math.remainder(end.vessels[0].pose_world[2] - math.pi, 2 * math.pi)) < 0.1
        assert abs(end.vessels[1].pose_world[2] - math.pi / 2) < 0.2  # turned to north
        truth = server.call(lambda: [server.world.vessel_pose(i).copy() for i in range(n)])
        for v, p in zip(t.observe().vessels, truth, strict=True):  # telemetry is fresh
            assert np.hypot(*(v.pose_world[:2] - p[:2])) < 0.3
        c = t.counters()
        assert c["asv1"].setpoints_sent > 50 and c["asv1"].loss_percent == 0.0
        # telemetry at ~telemetry_hz of simulation time (GLOBAL_POSITION_INT, ATTITUDE, ...)
        assert c["asv1"].messages_rx > 3 * cfg.gcs.telemetry_hz * 3.0
        t.close()
        modes = server.call(lambda: [ap.mode for ap in server.autopilots])
        assert modes == [4] * n  # HOLD
        sc = server.counters
        assert all(sc[v.name].get("manual_controls", 0) >= 3 for v in cfg.vessels)
        assert not server.errors
    finally:
        if t is not None:
            t.close()
        server.stop()
