"""VesselLink + TelemetryCache against a fake autopilot on real UDP."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from asv_interface.frames import GeodeticOrigin, LocalNedFrame
from gcs.link import VesselLink
from gcs.link_io import parse_connection
from tests.test_link_fakes import FakeAutopilot, poll

pytestmark = pytest.mark.integration


ORIGIN = GeodeticOrigin(38.9786, -76.4800, 0.0)


@pytest.fixture
def fake() -> Iterator[FakeAutopilot]:
    f = FakeAutopilot(sysid=3)
    yield f
    f.close()


def make_link(fake: FakeAutopilot, **kw: object) -> VesselLink:
    args: dict = {"target_sysid": fake.sysid, "name": "asv", "world_origin": ORIGIN,
                  "heartbeat_hz": 20.0}
    args.update(kw)
    return VesselLink(fake.connection, **args)


def test_gcs_heartbeats_identity_and_rate(fake: FakeAutopilot) -> None:
    with make_link(fake, heartbeat_hz=10.0):
        hbs = poll(lambda: h if len(h := fake.timed("HEARTBEAT")) >= 8 else None, 3.0,
                   "8 GCS heartbeats")
    for _, m in hbs:
        assert m.get_srcSystem() == 255
        assert m.get_srcComponent() == 190
        assert m.type == 6  # MAV_TYPE_GCS
        assert m.autopilot == 8  # MAV_AUTOPILOT_INVALID
        assert m.get_msgbuf()[0] == 0xFD  # MAVLink 2 frame
    times = [t for t, _ in hbs]
    mean_gap = (times[-1] - times[0]) / (len(times) - 1)
    assert 0.07 < mean_gap < 0.14


def test_mode_and_armed_decoding(fake: FakeAutopilot) -> None:
    with make_link(fake) as link:
        fake.wait_for_gcs()
        fake.send_heartbeat(custom_mode=15, armed=True)
        snap = poll(lambda: (s := link.telemetry.snapshot(time.monotonic())).heartbeat_time
                    and s, what="heartbeat")
        assert snap.mode == "GUIDED" and snap.armed and snap.mav_type == 11
        fake.send_heartbeat(custom_mode=4, armed=False)
        poll(lambda: link.telemetry.snapshot(0).mode == "HOLD", what="HOLD")
        assert not link.telemetry.snapshot(0).armed
        fake.send_heartbeat(custom_mode=2, armed=False)
        poll(lambda: link.telemetry.snapshot(0).mode == "MODE_2", what="unknown mode")
        # a heartbeat from another component (e.g. a companion computer) is not the autopilot
        fake.send_heartbeat(custom_mode=10, armed=True, compid=191)
        fake.send_statustext("marker")
        poll(lambda: link.telemetry.snapshot(0).last_status_text, what="marker")
        assert link.telemetry.snapshot(0).mode == "MODE_2"


def test_messages_from_other_systems_are_dropped(fake: FakeAutopilot) -> None:
    with make_link(fake) as link:
        fake.wait_for_gcs()
        fake.conn.mav.srcSystem = 9
        fake.send_heartbeat(custom_mode=15)
        fake.conn.mav.srcSystem = fake.sysid
        poll(lambda: link.stats().other_systems_rx == 1, what="foreign message counted")
        assert not link.heard
        assert link.telemetry.snapshot(0).mode == "UNKNOWN"


def test_global_position_to_world_enu_and_heading(fake: FakeAutopilot) -> None:
    with make_link(fake) as link:
        fake.wait_for_gcs()
        # 0.001 deg north and 0.001 deg east of the world origin
        lat, lon = ORIGIN.lat_deg + 0.001, ORIGIN.lon_deg + 0.001
        fake.send_global_position(lat, lon, hdg_cdeg=9000, vn_mps=0.5, ve_mps=-1.0)
        snap = poll(lambda: (s := link.telemetry.snapshot(0)).pose_world is not None and s,
                    what="pose")
        # independent check: WGS84 radii of curvature at the origin latitude
        a, e2 = 6378137.0, 6.69437999014e-3
        phi = math.radians(ORIGIN.lat_deg)
        m_radius = a * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
        n_radius = a / math.sqrt(1 - e2 * math.sin(phi) ** 2)
        expect_x = math.radians(0.001) * n_radius * math.cos(phi)
        expect_y = math.radians(0.001) * m_radius
        assert snap.pose_world[0] == pytest.approx(expect_x, abs=0.02)
        assert snap.pose_world[1] == pytest.approx(expect_y, abs=0.02)
        assert 86.0 < snap.pose_world[0] < 88.0 and 110.5 < snap.pose_world[1] < 111.5
        assert snap.pose_world[2] == pytest.approx(0.0, abs=1e-9)  # hdg 90 deg = east
        assert snap.position_source == "global"
        np.testing.assert_allclose(snap.velocity_world_mps, [-1.0, 0.5], atol=1e-9)
        # ATTITUDE yaw (newer) wins over hdg: yaw pi (south) -> theta -pi/2
        fake.send_attitude(math.pi, yawspeed=0.2)
        poll(lambda: abs(link.telemetry.snapshot(0).theta_rad + math.pi / 2) < 1e-6,
             what="heading from ATTITUDE")
        assert link.telemetry.snapshot(0).yaw_rate_enu_radps == pytest.approx(-0.2)


def test_no_fix_global_position_is_ignored(fake: FakeAutopilot) -> None:
    with make_link(fake) as link:
        fake.wait_for_gcs()
        fake.send_global_position(0.0, 0.0, hdg_cdeg=9000)
        fake.send_statustext("after")
        poll(lambda: link.telemetry.snapshot(0).last_status_text, what="statustext")
        assert link.telemetry.snapshot(0).pose_world is None


def test_local_position_with_own_origin_matches_global(fake: FakeAutopilot) -> None:
    # the vessel's EKF origin is its start point, 8 m east of the world origin
    fake.origin = ORIGIN.geodetic_from_enu(np.array([8.0, 0.0, 0.0]))
    true_world = np.array([10.0, 5.0])
    ekf = LocalNedFrame(ORIGIN, *fake.origin)
    ned = ekf.ned_from_world(true_world)
    assert abs(ned[0] - 5.0) < 0.01 and abs(ned[1] - 2.0) < 0.01  # near (5 N, 2 E)
    with make_link(fake) as link:
        fake.wait_for_gcs()
        fake.send_origin()
        fake.send_local_position(float(ned[0]), float(ned[1]), vn=1.0, ve=0.0)
        fake.send_attitude(math.pi / 2)
        snap = poll(lambda: (s := link.telemetry.snapshot(0)).pose_world is not None and s,
                    what="local pose")
        assert snap.position_source == "local"
        np.testing.assert_allclose(snap.pose_world[:2], true_world, atol=0.01)
        np.testing.assert_allclose(snap.velocity_world_mps, [0.0, 1.0], atol=1e-9)
        lat, lon, _ = ORIGIN.geodetic_from_enu(np.array([10.0, 5.0, 0.0]))
        fake.send_global_position(lat, lon)
        snap = poll(lambda: (s := link.telemetry.snapshot(0)).position_source == "global"
                    and s, what="global pose")
        np.testing.assert_allclose(snap.pose_world[:2], true_world, atol=0.01)


def test_local_position_without_origin_gives_no_pose(fake: FakeAutopilot) -> None:
    with make_link(fake) as link:
        fake.wait_for_gcs()
        fake.send_local_position(0.0, 0.0)
        fake.send_attitude(0.0)
        poll(lambda: link.telemetry.snapshot(0).local_time, what="local position")
        assert link.telemetry.snapshot(0).pose_world is None  # its own origin is unknown


def test_statustext_history_and_misc(fake: FakeAutopilot) -> None:
    with make_link(fake) as link:
        fake.wait_for_gcs()
        for i in range(12):
            fake.send_statustext(f"text {i}")
        fake.send(fake.mav.sys_status_encode(1, 1, 1, 500, 12000, 150, 80, 0, 0, 0, 0, 0, 0))
        fake.send(fake.mav.servo_output_raw_encode(0, 0, 1500, 1500, 1625, 0, 0, 0, 0, 0))
        poll(lambda: link.telemetry.snapshot(0).servo_outputs_us, what="servo outputs")
        snap = link.telemetry.snapshot(0)
        assert [t.text for t in snap.status_texts] == [f"text {i}" for i in range(4, 12)]
        assert snap.sys_status["voltage_battery_mv"] == 12000
        assert snap.servo_outputs_us[2] == 1625


def test_chunked_statustext_is_reassembled(fake: FakeAutopilot) -> None:
    long_text = "PreArm: " + "x" * 60 + " end"
    with make_link(fake) as link:
        fake.wait_for_gcs()
        fake.send_statustext(long_text)
        fake.send_statustext("next")
        poll(lambda: (t := link.telemetry.snapshot(0).last_status_text) and t.text == "next",
             what="texts")
        assert [t.text for t in link.telemetry.snapshot(0).status_texts] == [long_text, "next"]


def test_packet_loss_from_skipped_sequence_numbers(fake: FakeAutopilot) -> None:
    with make_link(fake) as link:
        fake.wait_for_gcs()
        for i in range(20):
            fake.send_heartbeat()
            if i % 5 == 4 and i < 19:
                fake.conn.mav.seq = (fake.conn.mav.seq + 2) % 256  # 2 "lost" packets
        poll(lambda: link.stats().messages_rx == 20, what="20 messages")
        s = link.stats()
        assert s.messages_lost == 6
        assert s.loss_percent == pytest.approx(100.0 * 6 / 26)
        assert s.seconds_since_last < 1.0 and link.healthy()


def test_sequence_wraparound_is_not_loss(fake: FakeAutopilot) -> None:
    fake.conn.mav.seq = 250
    with make_link(fake) as link:
        fake.wait_for_gcs()
        for _ in range(12):
            fake.send_heartbeat()
        poll(lambda: link.stats().messages_rx == 12, what="12 messages")
        assert link.stats().messages_lost == 0


def test_connect_and_reconnect_detection(fake: FakeAutopilot) -> None:
    events: list[bool] = []
    with make_link(fake, reconnect_silence_s=0.3) as link:
        link.add_connect_listener(events.append)
        assert link.seconds_since_last_message() == float("inf") and not link.healthy()
        fake.wait_for_gcs()
        fake.send_heartbeat()
        fake.send_heartbeat()
        assert link.wait_heard(2.0)
        poll(lambda: events == [False], what="first contact")
        time.sleep(0.45)  # the silence under test
        assert not link.healthy(0.3)
        fake.send_heartbeat()
        poll(lambda: events == [False, True], what="reconnect")
        assert link.stats().reconnects == 1


def test_close_is_idempotent_and_joins_threads(fake: FakeAutopilot) -> None:
    before = {t.name for t in threading.enumerate()}
    link = make_link(fake)
    fake.wait_for_gcs()
    link.close()
    link.close()
    assert link.closed
    assert not link.send_heartbeat()
    names = {t.name for t in threading.enumerate()} - before
    assert not any(n.startswith("mav-") for n in names)


def test_parse_connection_variants() -> None:
    assert parse_connection("tcp:10.0.0.2:5760") == ("tcp:10.0.0.2:5760", None)
    assert parse_connection("udpin:0.0.0.0:14550") == ("udpin:0.0.0.0:14550", None)
    assert parse_connection("COM3,115200") == ("COM3", 115200)
    with pytest.raises(ValueError):
        parse_connection("/dev/ttyUSB0,fast")
    with pytest.raises(ValueError):
        parse_connection("  ")
