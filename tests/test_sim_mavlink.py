"""The simulator over real UDP on 127.0.0.1 (ephemeral ports), with pymavlink as the GCS."""

from __future__ import annotations

import math
import random
from collections.abc import Iterator

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from asv_interface.frames import GeodeticOrigin, LocalNedFrame, e7_to_degrees
from vehicle_sim.mavlink_server import SimulatorServer

try:
    from tests.test_sim_support import (
        CMD_DO_GRIPPER,
        CMD_REQUEST_MESSAGE,
        MASK_VELOCITY_ONLY,
        MODE_GUIDED,
        MODE_HOLD,
        MODE_INITIALISING,
        MODE_MANUAL,
        Link,
        modified_config,
        running_server,
        wait_sim_time,
        world_xy_from_gpi,
    )
except ImportError:  # pragma: no cover
    from test_sim_support import (  # type: ignore[no-redef]
        CMD_DO_GRIPPER,
        CMD_REQUEST_MESSAGE,
        MASK_VELOCITY_ONLY,
        MODE_GUIDED,
        MODE_HOLD,
        MODE_INITIALISING,
        MODE_MANUAL,
        Link,
        modified_config,
        running_server,
        wait_sim_time,
        world_xy_from_gpi,
    )


pytestmark = pytest.mark.integration


@pytest.fixture
def srv() -> Iterator[SimulatorServer]:
    with running_server(speedup=4.0) as s:
        yield s


@pytest.fixture
def link(srv: SimulatorServer) -> Iterator[Link]:
    lk = Link(srv.ports()["asv1"], target=1)
    lk.heartbeat()
    try:
        yield lk
    finally:
        lk.close()


def _ready(link: Link, srv: SimulatorServer, mode: int) -> None:
    link.wait_ready(srv)
    assert link.set_mode(mode) == 0
    link.wait_mode(mode)


def test_heartbeat_identity_and_mode(srv: SimulatorServer, link: Link) -> None:
    hb = link.wait("HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == 11 and hb.autopilot == 3
    assert hb.custom_mode in (MODE_INITIALISING, MODE_MANUAL)
    assert hb.base_mode & 1  # CUSTOM_MODE_ENABLED
    assert not hb.base_mode & 128
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 on the wire (STX 0xFD; MAVLink 1: 0xFE)
    hb = link.wait_mode(MODE_MANUAL, timeout=5)
    assert link.set_mode(MODE_HOLD) == 0
    link.wait_mode(MODE_HOLD)
    # SET_MODE message too, acked with command = 11 like ArduPilot
    link.mav.set_mode_send(1, 1, MODE_MANUAL)
    ack = link.wait("COMMAND_ACK", lambda m: m.command == 11)
    assert ack.result == 0
    link.wait_mode(MODE_MANUAL)
    assert link.set_mode(10) == 4  # AUTO is not simulated: FAILED + text
    link.wait_text("Flight mode change failed")
    other = Link(srv.ports()["asv3"], target=3)
    try:
        other.heartbeat()
        assert other.wait("HEARTBEAT").get_srcSystem() == 3
    finally:
        other.close()


def test_arm_refused_during_startup_then_accepted() -> None:
    with running_server(startup_delay_s=1.5) as srv:
        link = Link(srv.ports()["asv2"], target=2)
        try:
            link.heartbeat()
            link.wait("HEARTBEAT")
            assert link.arm() == 4
            text = link.wait_text("PreArm: EKF3 waiting for GPS config data")
            assert text.startswith("PreArm")
            wait_sim_time(srv, 0.8, link)
            assert link.arm() == 4
            link.wait_text("Arm: Gyros/Accels inconsistent")
            wait_sim_time(srv, 1.55, link)
            assert link.arm() == 0
            hb = link.wait("HEARTBEAT", lambda m: m.base_mode & 128)
            assert hb.system_status == 4  # ACTIVE
            assert link.command(400, 0) == 0  # disarm
            link.wait("HEARTBEAT", lambda m: not m.base_mode & 128)
        finally:
            link.close()


@pytest.mark.parametrize(("vn", "ve"), [(1.0, 0.0), (0.0, 1.0)])
def test_guided_velocity_moves_the_boat_the_right_way(
    srv: SimulatorServer, link: Link, vn: float, ve: float
) -> None:
    _ready(link, srv, MODE_GUIDED)
    assert link.set_interval(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10) == 0
    start = link.wait("GLOBAL_POSITION_INT")
    t_end = srv.sim_time_s + 6.0
    while srv.sim_time_s < t_end:
        link.velocity_ned(vn, ve)
        link.heartbeat()
        link.wait("GLOBAL_POSITION_INT")
    end = link.wait("GLOBAL_POSITION_INT")
    dlat, dlon = end.lat - start.lat, end.lon - start.lon
    if vn > 0:
        assert dlat > 10  # > ~0.1 m north (1e-7 deg ~ 1.1 cm)
        assert end.vx > 50  # cm/s north
    else:
        assert dlon > 10
        assert end.vy > 50
    assert srv.counters["asv1"]["setpoints_accepted"] > 10
    # GPS_GLOBAL_ORIGIN + LOCAL_POSITION_NED (the boat's own EKF frame) = GLOBAL_POSITION_INT
    link.velocity_ned(0.0, 0.0)  # stop, so the two positions are of the same place
    link.wait("GLOBAL_POSITION_INT", lambda m: m.vx == 0 and m.vy == 0)
    assert link.command(CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == 0
    o = link.wait("GPS_GLOBAL_ORIGIN")
    assert link.command(CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED) == 0
    lp = link.wait("LOCAL_POSITION_NED")
    assert link.command(CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == 0
    gp = link.wait("GLOBAL_POSITION_INT")
    world = GeodeticOrigin(*srv.cfg.sim.geodetic_origin)
    frame = LocalNedFrame(world, e7_to_degrees(o.latitude), e7_to_degrees(o.longitude),
                          o.altitude / 1000)
    assert math.hypot(lp.x, lp.y) > 1.0
    np.testing.assert_allclose(frame.world_from_ned(np.array([lp.x, lp.y])),
                               world_xy_from_gpi(gp, world), atol=0.02)


def test_guided_body_frame_and_unsupported_masks(srv: SimulatorServer, link: Link) -> None:
    _ready(link, srv, MODE_GUIDED)
    before = dict(srv.counters["asv1"])
    link.velocity_ned(1.0, 0.0, frame=8)  # BODY_NED forward
    link.velocity_ned(1.0, 0.0, frame=6)  # GLOBAL_RELATIVE_ALT_INT: not for this message
    link.velocity_ned(1.0, 0.0, mask=0)  # position target: not simulated
    link.velocity_ned(1.0, 0.0, mask=2503, yaw=math.pi)  # velocity + yaw
    link.velocity_ned(1.0, 0.0, mask=1479, yaw_rate=0.1)  # velocity + yaw rate
    link.mav.set_position_target_local_ned_send(0, 9, 1, 1, MASK_VELOCITY_ONLY,
                                                0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)  # not ours
    link.mav.param_request_read_send(1, 1, b"SYSID_MYGCS", -1)
    link.wait("PARAM_VALUE")
    c = srv.counters["asv1"]
    assert c["setpoints_accepted"] - before.get("setpoints_accepted", 0) == 3
    assert c["setpoints_bad_frame"] >= 1 and c["setpoints_bad_mask"] >= 1
    assert c["rx_wrong_target"] >= 1


def test_guided_timeout_stops_the_boat(srv: SimulatorServer, link: Link) -> None:
    _ready(link, srv, MODE_GUIDED)
    assert link.set_interval(M.MAVLINK_MSG_ID_VFR_HUD, 10) == 0
    t_end = srv.sim_time_s + 2.0
    while srv.sim_time_s < t_end:
        link.velocity_ned(0.0, -1.0)
        link.heartbeat()
        link.wait("VFR_HUD")
    assert link.wait("VFR_HUD").groundspeed == pytest.approx(1.0, abs=0.05)
    t_last = srv.sim_time_s
    link.wait_text("target not received last 3secs, stopping", timeout=3.0 / 4 + 3)
    assert srv.sim_time_s - t_last == pytest.approx(3.0, abs=0.4)
    assert link.wait("VFR_HUD").groundspeed == pytest.approx(0.0, abs=1e-6)


def test_manual_control_throttle_and_servo(srv: SimulatorServer, link: Link) -> None:
    _ready(link, srv, MODE_MANUAL)
    assert link.set_interval(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 25) == 0
    t_end = srv.sim_time_s + 1.5
    while srv.sim_time_s < t_end:
        link.mav.manual_control_send(1, 0, 0, 300, 0, 0)
        link.wait("SERVO_OUTPUT_RAW")
    servo = link.wait("SERVO_OUTPUT_RAW")
    assert servo.servo3_raw == 1625  # the measured SITL value for z = 300
    assert servo.servo1_raw == 1500
    vfr = link.wait("VFR_HUD", timeout=3)
    assert vfr.groundspeed == pytest.approx(0.25 * 2.0, abs=0.01)
    assert srv.counters["asv1"]["manual_controls"] > 5


def test_manual_control_and_override_from_other_sysid_ignored(srv: SimulatorServer) -> None:
    port = srv.ports()["asv1"]
    gcs = Link(port, target=1)
    intruder = Link(port, sysid=42, target=1)
    try:
        _ready(gcs, srv, MODE_MANUAL)
        t_end = srv.sim_time_s + 1.0
        while srv.sim_time_s < t_end:
            intruder.mav.manual_control_send(1, 0, 0, 1000, 0, 0)
            intruder.mav.rc_channels_override_send(1, 1, 1500, 0, 2000, 0, 0, 0, 0, 0)
            intruder.poll(timeout=0.01)
        gcs.heartbeat()
        gcs.mav.command_long_send(1, 1, CMD_REQUEST_MESSAGE, 0, 36, 0, 0, 0, 0, 0, 0)
        servo = gcs.wait("SERVO_OUTPUT_RAW")
        assert servo.servo3_raw == 1500
        c = srv.counters["asv1"]
        assert c["manual_controls_ignored"] > 0 and c["rc_overrides_ignored"] > 0
        # MANUAL_CONTROL aimed at another boat is not ours either
        gcs.mav.manual_control_send(2, 0, 0, 1000, 0, 0)
        gcs.mav.param_request_read_send(1, 1, b"RC3_DZ", -1)
        gcs.wait("PARAM_VALUE")
        assert srv.counters["asv1"]["rx_wrong_target"] >= 1
    finally:
        gcs.close()
        intruder.close()


def _set_param(link: Link, name: str, value: float) -> None:
    link.mav.param_set_send(link.target, 1, name.encode(), value, 9)
    m = link.wait("PARAM_VALUE", lambda m: m.param_id == name)
    assert m.param_value == value


def test_throttle_slew_settles_like_measured(srv: SimulatorServer, link: Link) -> None:
    _ready(link, srv, MODE_MANUAL)
    _set_param(link, "MOT_SLEWRATE", 100.0)  # ArduPilot's default (the paper config sets 0)
    assert link.set_interval(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50) == 0
    samples: list[tuple[int, int]] = []
    t_end = srv.sim_time_s + 1.2
    t_start_us: int | None = None
    while srv.sim_time_s < t_end:
        link.mav.manual_control_send(1, 0, 0, 600, 0, 0)
        m = link.wait("SERVO_OUTPUT_RAW")
        if t_start_us is None:
            t_start_us = m.time_usec
        samples.append((m.time_usec, m.servo3_raw))
    assert samples[-1][1] == 1785  # the measured z = 600 value
    first_move = next(t for t, s in samples if s > 1500)
    settled = next(t for t, s in samples if s == 1785)
    assert 0.3 <= (settled - first_move) / 1e6 <= 0.6


def test_rc_override_and_lapse(srv: SimulatorServer, link: Link) -> None:
    _ready(link, srv, MODE_MANUAL)
    _set_param(link, "MOT_SLEWRATE", 100.0)
    assert link.set_interval(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 25) == 0
    t_set = srv.sim_time_s
    link.mav.rc_channels_override_send(1, 1, 1600, 0, 1800, 0, 0, 0, 0, 0)
    s = link.wait("SERVO_OUTPUT_RAW", lambda m: m.servo3_raw == 1785, timeout=3, keepalive=True)
    assert s.servo1_raw > 1500
    link.wait("SERVO_OUTPUT_RAW", lambda m: m.servo3_raw == 1500, timeout=3.5 / 4 + 3,
              keepalive=True)
    assert srv.sim_time_s - t_set == pytest.approx(3.0 + 0.57, abs=0.5)  # lapse + slew down


def test_gripper_latch_refusal_and_disabled() -> None:
    cfg = modified_config(lambda raw: raw["vessels"][3].update({"has_gripper": False}))
    with running_server(cfg, speedup=2.0) as srv:
        link = Link(srv.ports()["asv1"], target=1)
        no_grip = Link(srv.ports()["asv4"], target=4)
        try:
            link.heartbeat()
            link.wait("HEARTBEAT")
            with srv.lock:  # the object 1 m off asv1's bow: out of reach
                p = srv.world.vessel_pose(0)
                srv.world.object_pose = np.array([p[0] - 2.5, p[1], 0.0])
            assert link.command(CMD_DO_GRIPPER, 1, 1) == 4
            assert "out of reach" in link.wait_text("Gripper grab failed")
            with srv.lock:  # 0.1 m: within the 0.2 m capture distance, heading into the face
                srv.world.object_pose = np.array([p[0] - 1.6, p[1], 0.0])
            assert link.command(CMD_DO_GRIPPER, 1, 1) == 0
            link.wait_text("Gripper load grabbed")
            with srv.lock:
                assert srv.world.is_latched(0)
            assert link.command(CMD_DO_GRIPPER, 1, 2) == 4  # bad action
            assert link.command(CMD_DO_GRIPPER, 1, 0) == 0
            link.wait_text("Gripper load released")
            no_grip.heartbeat()
            assert no_grip.command(CMD_DO_GRIPPER, 1, 1) == 4  # GRIP_ENABLE = 0
        finally:
            link.close()
            no_grip.close()


def test_latched_manual_thrust_moves_object() -> None:
    with running_server(speedup=4.0) as srv:
        link = Link(srv.ports()["asv1"], target=1)
        tracker = Link(srv.ports()["tracker"], target=100)
        origin = GeodeticOrigin(*srv.cfg.sim.geodetic_origin)
        try:
            _ready(link, srv, MODE_MANUAL)
            with srv.lock:
                p = srv.world.vessel_pose(0)
                srv.world.object_pose = np.array([p[0] - 1.6, p[1], 0.0])
            assert link.command(CMD_DO_GRIPPER, 1, 1) == 0
            tracker.heartbeat()
            x0 = world_xy_from_gpi(tracker.wait("GLOBAL_POSITION_INT"), origin)
            t_end = srv.sim_time_s + 3.0
            while srv.sim_time_s < t_end:
                link.mav.manual_control_send(1, 0, 0, 1000, 0, 0)
                link.heartbeat()
                tracker.wait("GLOBAL_POSITION_INT")
            x1 = world_xy_from_gpi(tracker.wait("GLOBAL_POSITION_INT"), origin)
            assert x1[0] - x0[0] < -0.5  # asv1 faces west and pushes the object west
        finally:
            link.close()
            tracker.close()


def test_set_message_interval_changes_rate(srv: SimulatorServer, link: Link) -> None:
    link.wait("HEARTBEAT")

    def boot_times(mtype: str, n: int) -> np.ndarray:
        link.drain()
        return np.array([link.wait(mtype).time_boot_ms for _ in range(n)], dtype=float)

    t = boot_times("ATTITUDE", 3)
    assert np.diff(t).mean() == pytest.approx(1000, abs=30)  # the low default rate
    assert link.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 20) == 0
    t = boot_times("ATTITUDE", 41)
    assert 1000.0 / np.diff(t[1:]).mean() == pytest.approx(20.0, abs=0.5)
    assert set(np.diff(t[1:]).astype(int)) <= {40, 60}  # like ArduPilot's 50 Hz loop
    # off, then back to default
    assert link.command(511, M.MAVLINK_MSG_ID_ATTITUDE, -1) == 0
    link.drain()
    sent = srv.counters["asv1"].get("tx.ATTITUDE", 0)
    wait_sim_time(srv, srv.sim_time_s + 1.5, link)
    assert srv.counters["asv1"].get("tx.ATTITUDE", 0) == sent
    assert link.command(511, M.MAVLINK_MSG_ID_ATTITUDE, 0) == 0
    link.wait("ATTITUDE", timeout=2)
    assert link.command(511, 9999, 100000) == 4  # not a stream we have
    # REQUEST_DATA_STREAM for the POSITION group at 10 Hz
    link.mav.request_data_stream_send(1, 1, 6, 10, 1)
    t = boot_times("LOCAL_POSITION_NED", 11)
    assert np.diff(t[1:]).mean() == pytest.approx(100, abs=5)


def test_request_message_and_unknown_command(srv: SimulatorServer, link: Link) -> None:
    link.wait("HEARTBEAT")
    wait_sim_time(srv, 0.2, link)  # past the GPS fix (startup/4)
    for mid, mtype in ((M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, "GPS_GLOBAL_ORIGIN"),
                       (M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION"),
                       (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")):
        assert link.command(CMD_REQUEST_MESSAGE, mid) == 0
        msg = link.wait(mtype, timeout=2)
        if mtype == "GPS_GLOBAL_ORIGIN":
            origin = GeodeticOrigin(*srv.cfg.sim.geodetic_origin)
            xy = origin.enu_from_geodetic(e7_to_degrees(msg.latitude),
                                          e7_to_degrees(msg.longitude), 0.0)
            np.testing.assert_allclose(xy[:2], srv.cfg.vessels[0].start_pose_world[:2],
                                       atol=0.02)
    assert link.command(CMD_REQUEST_MESSAGE, 77777) == 4
    assert link.command(31000) == 3  # unknown command: UNSUPPORTED
    assert srv.counters["asv1"]["commands_unsupported"] >= 1


def test_parameter_protocol(srv: SimulatorServer, link: Link) -> None:
    link.wait("HEARTBEAT")
    link.mav.param_request_list_send(1, 1)
    first = link.wait("PARAM_VALUE")
    count = first.param_count
    got = {first.param_index: first}
    while len(got) < count:
        m = link.wait("PARAM_VALUE", timeout=2)
        assert m.param_count == count
        got[m.param_index] = m
    names = {m.param_id: m for m in got.values()}
    assert sorted(got) == list(range(count))
    assert all(m.param_type == 9 for m in got.values())  # MAV_PARAM_TYPE_REAL32
    for name, value in (("SYSID_THISMAV", 1), ("SYSID_MYGCS", 255), ("FS_GCS_TIMEOUT", 5),
                        ("RC_OVERRIDE_TIME", 3), ("RC3_DZ", 30),
                        ("MOT_SLEWRATE", srv.cfg.sim.mot_slewrate_pct_per_s),
                        ("GRIP_ENABLE", 1), ("FS_GCS_ENABLE", 1), ("SIM_THR_FWD_N", 500)):
        assert names[name].param_value == value, name
    link.mav.param_request_read_send(1, 1, b"RC3_DZ", -1)
    m = link.wait("PARAM_VALUE", lambda m: m.param_id == "RC3_DZ")
    assert m.param_value == 30 and m.param_index == names["RC3_DZ"].param_index
    link.mav.param_request_read_send(1, 1, b"", names["MOT_SLEWRATE"].param_index)
    assert link.wait("PARAM_VALUE").param_id == "MOT_SLEWRATE"
    link.mav.param_set_send(1, 1, b"MOT_SLEWRATE", 50.0, 9)
    m = link.wait("PARAM_VALUE", lambda m: m.param_id == "MOT_SLEWRATE")
    assert m.param_value == 50.0 and m.param_count == count
    assert srv.autopilots[0].params["MOT_SLEWRATE"] == 50.0
    link.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
    link.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    link.mav.param_request_read_send(1, 1, b"RC3_DZ", -1)
    assert link.wait("PARAM_VALUE").param_id == "RC3_DZ"
    assert srv.counters["asv1"]["param_unknown"] == 2


def test_gcs_failsafe_hold_after_timeout() -> None:
    with running_server(speedup=5.0) as srv:
        link = Link(srv.ports()["asv1"], target=1)
        try:
            _ready(link, srv, MODE_GUIDED)
            link.heartbeat()
            t_last = srv.sim_time_s
            hb = link.wait("HEARTBEAT", lambda m: m.custom_mode == MODE_HOLD, timeout=8 / 5 + 3)
            assert srv.sim_time_s - t_last == pytest.approx(5.0, abs=1.1)  # 1 Hz heartbeats
            assert hb.system_status == 5  # CRITICAL while the failsafe holds
            link.wait_text("GCS Failsafe")
            mark = len(link.texts)
            link.heartbeat()
            link.wait_text("GCS Failsafe Cleared", since=mark)
        finally:
            link.close()


def test_side_by_side_boats_have_their_own_ekf_origin() -> None:
    def edit(raw: dict) -> None:  # asv2 8 m north of asv1, same heading
        raw["vessels"][1]["start_position_m"] = [10.0, 7.9]
        raw["vessels"][1]["start_heading_rad"] = math.pi

    with running_server(modified_config(edit)) as srv:
        links = [Link(srv.ports()[n], target=k) for n, k in (("asv1", 1), ("asv2", 2))]
        origin = GeodeticOrigin(*srv.cfg.sim.geodetic_origin)
        try:
            gpi, lpn, gpo = [], [], []
            for lk in links:
                lk.heartbeat()
                lpn.append(lk.wait("LOCAL_POSITION_NED", timeout=5))
                gpi.append(lk.wait("GLOBAL_POSITION_INT", timeout=5))
                assert lk.command(CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == 0
                gpo.append(lk.wait("GPS_GLOBAL_ORIGIN"))
            for m in lpn:
                assert abs(m.x) < 0.05 and abs(m.y) < 0.05
            a, b = (world_xy_from_gpi(m, origin) for m in gpi)
            assert np.linalg.norm(b - a) == pytest.approx(8.0, abs=0.05)
            assert gpi[1].lat > gpi[0].lat
            # GPS_GLOBAL_ORIGIN + LOCAL_POSITION_NED agree with GLOBAL_POSITION_INT (1 cm)
            for o, lp, gp in zip(gpo, lpn, gpi, strict=True):
                frame = LocalNedFrame(origin, e7_to_degrees(o.latitude),
                                      e7_to_degrees(o.longitude), o.altitude / 1000)
                np.testing.assert_allclose(frame.world_from_ned(np.array([lp.x, lp.y])),
                                           world_xy_from_gpi(gp, origin), atol=0.02)
        finally:
            for lk in links:
                lk.close()


def _random_valid_message(rng: random.Random, mav: M.MAVLink) -> bytes | None:
    """A random message of a random type with random fields, often aimed elsewhere."""
    cls = rng.choice(list(M.mavlink_map.values()))
    args = []
    for name, ftype, alen in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths,
                                 strict=True):
        def one(ftype: str = ftype) -> object:
            if ftype == "float":
                return rng.choice([rng.uniform(-1e6, 1e6), 0.0, 1.0, float("nan"),
                                   float("inf")])
            if ftype == "double":
                return rng.uniform(-1e9, 1e9)
            if ftype == "char":
                return b"X"
            bits = int("".join(c for c in ftype if c.isdigit()) or 8)
            if ftype.startswith("u"):
                return rng.randrange(0, 2 ** bits)
            return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))

        if ftype == "char":
            args.append(bytes(rng.randrange(32, 127) for _ in range(rng.randrange(alen + 1))))
        elif alen:
            args.append([one() for _ in range(alen)])
        else:
            v = one()
            if name == "target_system" and rng.random() < 0.5:
                v = rng.choice([0, 1, 2, 99])
            args.append(v)
    try:
        return cls(*args).pack(mav)
    except Exception:
        return None


@pytest.mark.slow
def test_fuzz_10000_datagrams_never_crash(srv: SimulatorServer) -> None:
    rng = random.Random(1234)
    port = srv.ports()["asv1"]
    link = Link(port, target=1)
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    other = M.MAVLink(None, srcSystem=17, srcComponent=1)
    tracker_port = srv.ports()["tracker"]
    try:
        link.heartbeat()
        link.wait("HEARTBEAT")
        sock = link.conn.port
        sent = 0
        while sent < 10_000:
            r = rng.random()
            if r < 0.35:
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
            elif r < 0.45:  # start byte + garbage
                data = b"\xfd" + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
            else:
                packed = _random_valid_message(rng, mav if rng.random() < 0.5 else other)
                if packed is None:
                    continue
                if rng.random() < 0.1:  # truncate or corrupt a valid message
                    packed = packed[: rng.randrange(1, len(packed))]
                elif rng.random() < 0.1:
                    b = bytearray(packed)
                    b[rng.randrange(len(b))] ^= 0xFF
                    packed = bytes(b)
                data = packed
            dest = tracker_port if sent % 10 == 9 else port
            sock.sendto(data, ("127.0.0.1", dest))
            sent += 1
            if sent % 250 == 0:  # pace and check it is alive
                link.heartbeat()
                link.mav.param_request_read_send(1, 1, b"RC3_DZ", -1)
                link.wait("PARAM_VALUE", lambda m: m.param_id == "RC3_DZ", timeout=5)
        assert srv.running
        c = srv.counters
        v = c["asv1"]
        assert v["rx"] > 8000
        assert v["rx_bad"] > 2000
        assert v.get("rx_wrong_target", 0) > 50
        assert v.get("rx_ignored", 0) + v.get("rx_unknown", 0) > 100
        assert c["tracker"]["rx"] > 800
        assert srv.errors == []
        # still behaving
        assert link.command(CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT) == 0
    finally:
        link.close()


def test_tracker_streams_object_pose() -> None:
    def edit(raw: dict) -> None:
        raw["object"]["start_position_m"] = [3.0, -2.0]
        raw["object"]["start_heading_deg"] = 30.0

    with running_server(modified_config(edit)) as srv:
        tr = Link(srv.ports()["tracker"], target=100)
        origin = GeodeticOrigin(*srv.cfg.sim.geodetic_origin)
        try:
            tr.heartbeat()
            hb = tr.wait("HEARTBEAT")
            assert hb.get_srcSystem() == srv.cfg.object.tracker_sysid == 100
            assert hb.type == 0 and hb.autopilot == 8
            gpi = [tr.wait("GLOBAL_POSITION_INT") for _ in range(5)]
            att = tr.wait("ATTITUDE")
            xy = world_xy_from_gpi(gpi[-1], origin)
            np.testing.assert_allclose(xy, [3.0, -2.0], atol=0.02)
            assert gpi[-1].hdg == 6000  # theta 30 deg CCW from east = 60 deg from north
            assert att.yaw == pytest.approx(math.radians(60.0), abs=1e-4)
            dt = np.diff([m.time_boot_ms for m in gpi[1:]])
            assert np.all(dt == 100)  # 10 Hz default
        finally:
            tr.close()


def test_the_server_runs_real_time_steps_only_while_a_setpoint_stream_lags() -> None:
    """One MANUAL_CONTROL at 10x, then silence: the world runs at real time from
    GCS_LAG_SIM_S to GCS_STREAMING_SIM_S after it (a step count fixed by sim time), then at
    full speed again (a GCS that stopped streaming meets the boats' own timeouts)."""
    from vehicle_sim.pacing import GCS_LAG_SIM_S, GCS_STREAMING_SIM_S

    with running_server(speedup=10.0) as srv:
        link = Link(srv.ports()["asv1"], target=1)
        try:
            wait_sim_time(srv, 1.0, link)
            assert srv.real_time_steps == 0  # heartbeats are no setpoint stream
            link.mav.manual_control_send(1, 0, 0, 0, 0, 0)
            wait_sim_time(srv, srv.sim_time_s + GCS_STREAMING_SIM_S + 0.5, link)
            expected = (GCS_STREAMING_SIM_S - GCS_LAG_SIM_S) / srv.dt_s
            assert abs(srv.real_time_steps - expected) <= 12, (srv.real_time_steps, expected)
        finally:
            link.close()
