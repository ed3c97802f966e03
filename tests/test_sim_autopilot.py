"""RoverAutopilot in process (no sockets): the behaviour the MAVLink server and the
in-process transport share."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle_sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MODE_GUIDED,
    MODE_HOLD,
    MODE_INITIALISING,
    MODE_MANUAL,
    ParamStore,
    RoverAutopilot,
)
from vehicle_sim.scenario import build_world
from vehicle_sim.world import World

try:
    from tests.test_sim_support import paper_config
except ImportError:  # pragma: no cover - pytest rootdir-less import mode
    from test_sim_support import paper_config  # type: ignore[no-redef]

DT = 0.01


class Fleet:
    def __init__(self, startup_delay_s: float = 0.5, params: dict[str, float] | None = None):
        self.cfg = paper_config()
        self.world: World = build_world(self.cfg)
        self.aps = [
            RoverAutopilot(self.world, i, sysid=v.sysid, startup_delay_s=startup_delay_s,
                           params=params)
            for i, v in enumerate(self.cfg.vessels)
        ]

    @property
    def t(self) -> float:
        return self.world.time_s

    def run(self, seconds: float, each: object = None) -> None:
        for _ in range(int(round(seconds / DT))):
            if callable(each):
                each()
            for ap in self.aps:
                ap.tick(self.world.time_s)
            self.world.step(DT)

    def ready(self, i: int = 0, mode: int = MODE_MANUAL) -> RoverAutopilot:
        self.run(0.6)
        ap = self.aps[i]
        assert ap.command_arm(True, False, self.t)[0] == MAV_RESULT_ACCEPTED
        assert ap.command_set_mode(mode, self.t)[0] == MAV_RESULT_ACCEPTED
        ap.pop_status_texts()
        return ap


def test_scenario_builds_world_from_config() -> None:
    cfg = paper_config()
    w = build_world(cfg)
    assert w.vessel_count == len(cfg.vessels)
    for i, v in enumerate(cfg.vessels):
        s = w.vessel_spec(i)
        assert s.name == v.name
        assert s.forward_thrust_limit_n == v.forward_thrust_limit_n
        assert s.reverse_thrust_limit_n == v.reverse_thrust_limit_n
        assert s.max_speed_mps == v.max_speed_mps
        np.testing.assert_allclose(w.vessel_pose(i), v.start_pose_world)
    assert w.latch_rules.capture_distance_m == cfg.engagement.capture_distance_m
    # the gripper's range: the planner's cone widened by the docking heading tolerance
    assert w.latch_rules.achievable_cone_rad == pytest.approx(
        cfg.attachment.achievable_cone_rad + cfg.engagement.heading_tolerance_rad)
    assert w.object_spec.mass_kg == cfg.object.mass_kg


def test_param_store_defaults() -> None:
    f = Fleet(params={"FS_GCS_ENABLE": 0})
    p = f.aps[2].params
    assert p["SYSID_THISMAV"] == 3 and p["SYSID_MYGCS"] == 255
    assert p["FS_GCS_ENABLE"] == 0 and p["FS_GCS_TIMEOUT"] == 5 and p["RC_OVERRIDE_TIME"] == 3
    assert p["RC3_DZ"] == 30 and p["MOT_SLEWRATE"] == 100 and p["GRIP_ENABLE"] == 1
    assert p["SIM_THR_FWD_N"] == 250 and p["SIM_THR_REV_N"] == 300
    assert isinstance(p, ParamStore) and p.name_at(p.index_of("RC3_DZ")) == "RC3_DZ"


def test_startup_sequence_and_arming() -> None:
    f = Fleet(startup_delay_s=2.0)
    ap = f.aps[0]
    assert ap.mode == MODE_INITIALISING
    ok, reason = ap.ready_to_arm(f.t)
    assert not ok and reason == "PreArm: EKF3 waiting for GPS config data"
    assert ap.command_set_mode(MODE_GUIDED, f.t) == (MAV_RESULT_FAILED, "Flight mode change failed")
    f.run(0.6)
    assert ap.mode == MODE_MANUAL and ap.gps_ok(f.t)
    assert ap.ready_to_arm(f.t) == (False, "Arm: Gyros/Accels inconsistent")
    assert ap.command_arm(True, False, f.t) == (MAV_RESULT_FAILED, "Arm: Gyros/Accels inconsistent")
    assert (4 - 2, "Arm: Gyros/Accels inconsistent") in ap.pop_status_texts()
    assert not ap.armed
    # GUIDED can be entered once there is a position, but does not drive yet
    assert ap.command_set_mode(MODE_GUIDED, f.t)[0] == MAV_RESULT_ACCEPTED
    assert not ap.guided_velocity_ned(1.0, 0.0, f.t)
    f.run(1.5)
    assert ap.ready_to_arm(f.t) == (True, "")
    assert ap.command_arm(True, False, f.t) == (MAV_RESULT_ACCEPTED, None)
    assert ap.armed
    assert ap.command_arm(False, False, f.t)[0] == MAV_RESULT_ACCEPTED and not ap.armed


def test_force_arm_during_startup() -> None:
    f = Fleet(startup_delay_s=5.0)
    f.run(0.1)
    assert f.aps[1].command_arm(True, True, f.t)[0] == MAV_RESULT_ACCEPTED


def test_zero_startup_delay_starts_in_manual() -> None:
    f = Fleet(startup_delay_s=0.0)
    assert f.aps[0].mode == MODE_MANUAL
    assert f.aps[0].ready_to_arm(0.0)[0]


def test_guided_velocity_moves_the_right_way_and_is_capped() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_GUIDED)
    p0 = f.world.vessel_pose(0).copy()
    assert ap.guided_velocity_ned(0.0, -5.0, f.t)  # west, the way asv1 already faces; 5 m/s asked
    f.run(1.0)
    p1 = f.world.vessel_pose(0)
    assert p1[0] - p0[0] == pytest.approx(-2.0, abs=0.05)  # capped at max speed 2 m/s
    assert abs(p1[1] - p0[1]) < 0.01


def test_guided_heading_and_turn_rate_targets() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_GUIDED)
    # velocity + yaw: heading north (yaw_ned 0) at 1 m/s
    for _ in range(40):
        ap.guided_velocity_ned(1.0, 0.0, f.t, yaw_ned_rad=0.0)
        f.run(0.1)
    assert f.world.vessel_pose(0)[2] == pytest.approx(math.pi / 2, abs=0.05)
    # velocity + yaw rate: clockwise 0.3 rad/s -> ENU theta decreasing
    th0 = f.world.vessel_pose(0)[2]
    for _ in range(10):
        ap.guided_velocity_ned(1.0, 0.0, f.t, yaw_rate_radps=0.3)
        f.run(0.1)
    assert f.world.vessel_pose(0)[2] - th0 == pytest.approx(-0.3, abs=0.03)


def test_guided_timeout_stops_after_3_s() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_GUIDED)
    assert ap.guided_velocity_ned(0.0, -1.0, f.t)
    f.run(2.9)
    assert f.world.vessel_actuation(0)[0] == pytest.approx(1.0)
    assert ap.pop_status_texts() == []
    f.run(0.2)
    assert f.world.vessel_actuation(0)[0] == 0.0
    assert (4, "target not received last 3secs, stopping") in ap.pop_status_texts()
    x = f.world.vessel_pose(0)[0]
    f.run(1.0)
    assert f.world.vessel_pose(0)[0] == pytest.approx(x)


def test_guided_ignored_outside_guided() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    assert not ap.guided_velocity_ned(1.0, 0.0, f.t)


MEASURED_SERVO3 = {-600: 1215, -300: 1375, 0: 1500, 300: 1625, 600: 1785, 1000: 2000}


@pytest.mark.parametrize(("z", "servo3"), sorted(MEASURED_SERVO3.items()))
def test_manual_throttle_matches_measured_table(z: int, servo3: int) -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    f.run(1.5, each=lambda: ap.manual_control(z, 0, 255, f.t))
    assert ap.servo_outputs()[1] == servo3
    speed = f.world.vessel_actuation(0)[0]
    assert speed == pytest.approx((servo3 - 1500) / 500 * 2.0, abs=1e-9)


def test_throttle_dead_zone() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    f.run(0.5, each=lambda: ap.manual_control(58, 0, 255, f.t))  # RC3 1529: inside RC3_DZ
    assert ap.servo_outputs()[1] == 1500
    assert f.world.vessel_actuation(0)[0] == 0.0


def test_throttle_slew_settling_time() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    times: list[tuple[float, int]] = []

    def each() -> None:
        ap.manual_control(600, 0, 255, f.t)
        times.append((f.t, ap.servo_outputs()[1]))

    t0 = f.t
    f.run(1.0, each=each)
    settled = next(t for t, s in times if s == 1785) - t0
    assert 0.3 <= settled <= 0.6  # MOT_SLEWRATE 100 %/s: 57 % takes 0.57 s


def test_manual_control_from_other_sysid_ignored() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    f.run(1.0, each=lambda: ap.manual_control(1000, 0, 42, f.t))
    assert ap.servo_outputs()[1] == 1500
    assert f.world.vessel_actuation(0)[0] == 0.0
    assert ap.counters["manual_controls_ignored"] > 0


def test_manual_steering_turns_clockwise_for_positive_y() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    th0 = f.world.vessel_pose(0)[2]
    f.run(1.0, each=lambda: ap.manual_control(600, 1000, 255, f.t))
    assert ap.servo_outputs()[0] == 2000
    assert float(np.sign(math.remainder(f.world.vessel_pose(0)[2] - th0, 2 * math.pi))) == -1.0


def test_rc_override_release_leave_and_lapse() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    assert ap.rc_override(1500, 1800, 255, f.t)
    f.run(1.0)
    assert ap.servo_outputs()[1] == 1785
    assert ap.rc_override(65535, 65535, 255, f.t)  # leave both
    assert ap.channel_pwm(3) == 1800
    assert ap.rc_override(65535, 0, 255, f.t)  # release ch3
    assert ap.channel_pwm(3) == 1500
    assert not ap.rc_override(1500, 1900, 7, f.t)  # wrong sender: ignored
    assert ap.channel_pwm(3) == 1500
    ap.rc_override(1500, 1800, 255, f.t)
    f.run(2.9)
    assert ap.channel_pwm(3) == 1800
    f.run(0.2)  # RC_OVERRIDE_TIME = 3 s without a refresh
    assert ap.channel_pwm(3) == 1500
    f.run(1.0)
    assert ap.servo_outputs()[1] == 1500


def test_manual_control_lapse() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    ap.manual_control(600, 0, 255, f.t)
    f.run(2.5)
    assert ap.servo_outputs()[1] == 1785
    f.run(1.5)
    assert ap.servo_outputs()[1] == 1500


def place_object_for_latch(world: World, i: int, gap_m: float) -> None:
    """Move the object so vessel i's bow is ``gap_m`` outside the object's +x face, the
    vessel (heading west) pointing into it."""
    p = world.vessel_pose(i)
    assert abs(math.remainder(p[2] - math.pi, 2 * math.pi)) < 0.2
    world.object_pose = np.array([p[0] - 1.5 - gap_m, p[1], 0.0])


def test_gripper_latch_within_tolerance() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    place_object_for_latch(f.world, 0, 0.1)
    result, text = ap.command_gripper(True, f.t)
    assert result == MAV_RESULT_ACCEPTED and text == "Gripper load grabbed"
    assert f.world.is_latched(0)
    texts = [t for _, t in ap.pop_status_texts()]
    assert texts == ["Gripper load grabbing", "Gripper load grabbed"]
    # latched + MANUAL: throttle becomes thrust on the object
    f.run(1.0, each=lambda: ap.manual_control(1000, 0, 255, f.t))
    assert f.world.vessel_thrust(0) == pytest.approx(500.0)
    assert np.linalg.norm(f.world.object_velocity[:2]) > 0.1
    # HOLD: no thrust
    ap.command_set_mode(MODE_HOLD, f.t)
    f.run(0.05)
    assert f.world.vessel_thrust(0) == 0.0
    assert ap.command_gripper(False, f.t)[0] == MAV_RESULT_ACCEPTED
    assert not f.world.is_latched(0)


def test_gripper_refused_out_of_reach() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    place_object_for_latch(f.world, 0, 1.0)
    result, text = ap.command_gripper(True, f.t)
    assert result == MAV_RESULT_FAILED and text is not None and "out of reach" in text
    assert not f.world.is_latched(0)
    assert any("out of reach" in t for _, t in ap.pop_status_texts())


def test_gripper_disabled_and_runtime_enable() -> None:
    f = Fleet(params={"GRIP_ENABLE": 0})
    ap = f.ready(0, MODE_MANUAL)
    place_object_for_latch(f.world, 0, 0.1)
    assert ap.command_gripper(True, f.t)[0] == MAV_RESULT_FAILED
    assert ap.params.set("GRIP_ENABLE", 1)  # enabled at run time: ACCEPTED, does nothing
    assert ap.command_gripper(True, f.t)[0] == MAV_RESULT_ACCEPTED
    assert not f.world.is_latched(0)


def test_gcs_failsafe_hold_after_timeout() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_GUIDED)
    ap.gcs_heartbeat(255, f.t)
    f.run(4.9)
    assert ap.mode == MODE_GUIDED
    f.run(0.2)
    assert ap.mode == MODE_HOLD and ap.failsafe_active
    assert (4, "GCS Failsafe") in ap.pop_status_texts()
    ap.gcs_heartbeat(255, f.t)
    f.run(0.05)
    assert (6, "GCS Failsafe Cleared") in ap.pop_status_texts()
    assert ap.mode == MODE_HOLD  # stays in HOLD until told otherwise


def test_gcs_failsafe_needs_my_gcs_and_enable() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_GUIDED)
    f.run(8.0)  # GCS never seen: never fires
    assert ap.mode == MODE_GUIDED
    ap.gcs_heartbeat(77, f.t)  # not SYSID_MYGCS
    f.run(6.0)
    assert ap.mode == MODE_GUIDED
    g = Fleet(params={"FS_GCS_ENABLE": 0})
    ap2 = g.ready(0, MODE_GUIDED)
    ap2.gcs_heartbeat(255, g.t)
    g.run(7.0)
    assert ap2.mode == MODE_GUIDED


def test_mode_changes() -> None:
    f = Fleet()
    f.run(0.6)
    ap = f.aps[3]
    assert ap.command_set_mode(MODE_HOLD, f.t)[0] == MAV_RESULT_ACCEPTED
    assert ap.command_set_mode(10, f.t) == (MAV_RESULT_FAILED, "Flight mode change failed")
    assert ap.mode == MODE_HOLD
    assert ap.command_set_mode(MODE_HOLD, f.t)[0] == MAV_RESULT_ACCEPTED


ACTIONS = st.one_of(
    st.tuples(st.just("tick"), st.floats(0.0, 2.0)),
    st.tuples(st.just("mode"), st.sampled_from([0, 1, 4, 10, 15, 16, 99])),
    st.tuples(st.just("arm"), st.booleans(), st.booleans()),
    st.tuples(st.just("grip"), st.booleans()),
    st.tuples(st.just("vel"), st.floats(-10, 10), st.floats(-10, 10),
              st.one_of(st.none(), st.floats(-7, 7)), st.one_of(st.none(), st.floats(-2, 2))),
    st.tuples(st.just("manual"), st.integers(-1200, 1200), st.integers(-1200, 1200),
              st.sampled_from([255, 1, 200])),
    st.tuples(st.just("rc"), st.sampled_from([0, 900, 1100, 1500, 1900, 2100, 65535]),
              st.sampled_from([0, 900, 1100, 1500, 1900, 2100, 65535]), st.sampled_from([255, 3])),
    st.tuples(st.just("hb"), st.sampled_from([255, 1])),
)


@settings(max_examples=40, deadline=None)
@given(st.lists(ACTIONS, max_size=25))
def test_random_command_sequences_keep_invariants(actions: list[tuple]) -> None:
    f = Fleet(startup_delay_s=0.3)
    ap = f.aps[0]
    for a in actions:
        kind = a[0]
        if kind == "tick":
            f.run(a[1])
        elif kind == "mode":
            ap.command_set_mode(a[1], f.t)
        elif kind == "arm":
            ap.command_arm(a[1], a[2], f.t)
        elif kind == "grip":
            ap.command_gripper(a[1], f.t)
        elif kind == "vel":
            ap.guided_velocity_ned(a[1], a[2], f.t, yaw_ned_rad=a[3], yaw_rate_radps=a[4])
        elif kind == "manual":
            ap.manual_control(a[1], a[2], a[3], f.t)
        elif kind == "rc":
            ap.rc_override(a[1], a[2], a[3], f.t)
        else:
            ap.gcs_heartbeat(a[1], f.t)
        ch1, ch3 = ap.servo_outputs()
        assert 1000 <= ch1 <= 2000 and 1000 <= ch3 <= 2000
        assert np.all(np.isfinite(f.world.vessel_pose(0)))
        speed, _ = f.world.vessel_actuation(0)
        assert abs(speed) <= f.world.vessel_spec(0).max_speed_mps + 1e-9
        if not ap.armed or ap.mode == MODE_HOLD:
            f.run(DT)
            assert f.world.vessel_actuation(0)[0] == 0.0 and f.world.vessel_thrust(0) == 0.0
        for _, text in ap.pop_status_texts():
            assert isinstance(text, str) and text
