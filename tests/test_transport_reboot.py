"""A rebooted autopilot is noticed from its own clock (time_boot_ms going back) at once:
boot counted, latch forgotten, telemetry rates and origin requested again; and the link's
round trip is measured (for the mission's object predictor)."""

from __future__ import annotations

import time

import pytest

from gcs.vessel import GripperCommand
from tests.test_link_fakes import poll
from tests.test_transport_mavlink import Fleet, intervals

pytestmark = pytest.mark.integration


@pytest.fixture
def fleet():
    f = Fleet(speedup=1.0)
    yield f
    f.close()


def _attitude(fake, boot_ms: int) -> None:
    fake.send(fake.mav.attitude_encode(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


def test_a_reboot_is_seen_on_the_first_message_after_it(fleet: Fleet) -> None:
    asv1 = fleet.fakes["asv1"]
    asv1.wait_for_gcs()
    poll(lambda: len(intervals(asv1)) == 4, 3.0, "rates requested on connect")
    fleet.t.apply([(0, GripperCommand(True))])
    poll(lambda: fleet.t.observe().vessels[0].latched, 3.0, "grab acknowledged")
    for ms in (50_000, 50_050, 50_100):  # 50 s since boot ...
        _attitude(asv1, ms)
    poll(lambda: fleet.t.observe().vessels[0].telemetry_age_s < 0.5, 3.0, "telemetry")
    assert fleet.t.observe().vessels[0].boot_count == 0
    asv1.clear()
    _attitude(asv1, 900)  # ... and then 0.9 s since a new boot
    v = poll(lambda: s if (s := fleet.t.observe().vessels[0]).boot_count == 1 else None,
             1.0, "reboot noticed")
    assert not v.latched  # a rebooted gripper servo is at its default: open
    # the new boot's default stream rates are replaced by ours again
    poll(lambda: len(intervals(asv1)) == 4, 3.0, "rates re-requested after the reboot")
    # and its new clock maps to mission time on its own: not silent, not in the future
    _attitude(asv1, 1000)
    time.sleep(0.05)
    assert fleet.t.observe().vessels[0].telemetry_age_s < 0.5
    assert fleet.t.observe().vessels[0].boot_count == 1
    assert fleet.t.observe().vessels[1].boot_count == 0


def test_the_round_trip_is_measured(fleet: Fleet) -> None:
    asv2 = fleet.fakes["asv2"]
    asv2.wait_for_gcs()
    rtt = poll(lambda: r if (r := fleet.t.observe().vessels[1].link_rtt_s) > 0 else None,
               6.0, "a round trip measured")
    assert 0.0 < rtt < 0.5  # loopback: a few ms (a busy host: more)


def test_the_gripper_servo_output_reaches_the_vessel_state(fleet: Fleet) -> None:
    asv1 = fleet.fakes["asv1"]
    asv1.wait_for_gcs()
    # SERVO_OUTPUT_RAW is requested (for the gripper check) with the other streams
    poll(lambda: 36 in intervals(asv1), 3.0, "SERVO_OUTPUT_RAW requested")

    def servo(pwm: int) -> None:
        asv1.send(asv1.mav.servo_output_raw_encode(0, 0, 1500, 0, 1500, 0, 0, 0, 0, 0, pwm))

    assert fleet.t.observe().vessels[0].gripper_servo_closed is None  # nothing heard yet
    servo(1900)
    poll(lambda: fleet.t.observe().vessels[0].gripper_servo_closed is True, 2.0, "grab PWM")
    servo(1100)
    poll(lambda: fleet.t.observe().vessels[0].gripper_servo_closed is False, 2.0, "release")


def test_the_safe_stop_never_sends_a_zero_velocity_vector() -> None:
    """Closing the transport stops boats still in GUIDED on their own heading (velocity +
    yaw, speed 0), then HOLD: a zero velocity vector would turn them north meanwhile."""
    import math

    import numpy as np

    from asv_interface.frames import GeodeticOrigin

    f = Fleet(speedup=1.0)
    try:
        asv1 = f.fakes["asv1"]
        asv1.wait_for_gcs()
        origin = GeodeticOrigin(*f.cfg.sim.geodetic_origin)
        lat, lon, _ = origin.geodetic_from_enu(np.array([3.0, 4.0, 0.0]))
        asv1.send_global_position(lat, lon, hdg_cdeg=9000)  # heading east
        asv1.send_attitude(math.pi / 2)
        poll(lambda: f.t.observe().vessels[0].pose_world is not None, 3.0, "asv1 pose")
        asv1.clear()
        f.t.close()
        sent = asv1.messages("SET_POSITION_TARGET_LOCAL_NED")
        assert sent, "a stop setpoint before HOLD"
        for m in sent:
            assert m.type_mask == 2503 and m.vx == 0.0  # velocity + yaw, speed 0
            assert abs(m.yaw - math.pi / 2) < 0.02  # its own heading (east), not north
    finally:
        f.close()
