"""The simulator's realistic ("ardupilot") boat model: autopilot behaviour on the hull."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_interface.config import ConfigError, load_config
from controllers.hull import ConvexHull
from vehicle_sim import rover_control as rc
from vehicle_sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MODE_GUIDED,
    MODE_HOLD,
    MODE_MANUAL,
    RoverAutopilot,
)
from vehicle_sim.boat_model import SITL_MOTORBOAT, BoatState, HullParams
from vehicle_sim.scenario import vessel_specs
from vehicle_sim.world import LatchRules, ObjectSpec, VesselSpec, World

pytestmark = pytest.mark.integration


DT = 0.01


def _world(pose=(10.0, 0.0, math.pi / 2), gripper="sensing", **kw) -> tuple[World, RoverAutopilot]:
    obj = ObjectSpec(ConvexHull.rectangle(3, 2), 1000.0, 1083.0, 0.25, 0.25)
    spec = VesselSpec("a", np.array(pose, float), 500.0, 300.0, max_speed_mps=2.0,
                      model="ardupilot", gripper=gripper, **kw)
    w = World([spec], obj, LatchRules())
    ap = RoverAutopilot(w, 0, sysid=1, startup_delay_s=0.0, params={"FS_GCS_ENABLE": 0.0})
    assert ap.command_arm(True, False, 0.0)[0] == MAV_RESULT_ACCEPTED
    return w, ap


def _run(w: World, ap: RoverAutopilot, seconds: float, v_ned=None, manual=None,
         **guided) -> None:
    end = w.time_s + seconds
    next_cmd = w.time_s
    while w.time_s < end - 1e-9:
        if w.time_s >= next_cmd - 1e-9:
            next_cmd += 0.1
            if v_ned is not None:
                assert ap.guided_velocity_ned(v_ned[0], v_ned[1], w.time_s, **guided)
            if manual is not None:
                ap.manual_control(manual[0], manual[1], 255, w.time_s)
        ap.tick(w.time_s)
        w.step(DT)


def _heading_ned_deg(w: World) -> float:
    return (90.0 - math.degrees(w.vessel_pose(0)[2])) % 360.0


def test_speed_step_lags_and_overshoots_then_settles() -> None:
    w, ap = _world()
    ap.command_set_mode(MODE_GUIDED, 0.0)
    speeds = []
    for _ in range(200):
        _run(w, ap, 0.1, v_ned=(1.0, 0.0))
        speeds.append(float(np.hypot(*w.vessel_velocity(0))))
    assert speeds[2] < 0.5  # not there at once: ATC_ACCEL_MAX 1 m/s^2
    assert max(speeds) > 1.15  # overshoots like ArduPilot (SITL: 33 % at 1 m/s)
    assert np.mean(speeds[-50:]) == pytest.approx(1.0, abs=0.03)


def test_zero_setpoint_steers_north_while_braking() -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.0))  # facing east (NED 090)
    ap.command_set_mode(MODE_GUIDED, 0.0)
    _run(w, ap, 15.0, v_ned=(0.0, 1.5))
    assert _heading_ned_deg(w) == pytest.approx(90.0, abs=3.0)
    start = w.vessel_pose(0)[:2].copy()
    _run(w, ap, 20.0, v_ned=(0.0, 0.0))
    h = _heading_ned_deg(w)
    assert h < 60.0 or h > 300.0  # turned toward 000, it does not keep its heading
    assert float(np.linalg.norm(w.vessel_pose(0)[:2] - start)) > 0.3  # it does not stop dead


def test_velocity_and_yaw_with_zero_speed_brakes_toward_that_heading() -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.0))
    ap.command_set_mode(MODE_GUIDED, 0.0)
    _run(w, ap, 10.0, v_ned=(0.0, 1.5))
    _run(w, ap, 15.0, v_ned=(0.0, 0.0), yaw_ned_rad=math.radians(180.0))
    assert ap.guided_target is not None and ap.guided_target.kind == "heading"
    assert 100.0 < _heading_ned_deg(w) < 260.0  # turned toward south while stopping
    assert float(np.hypot(*w.vessel_velocity(0))) < 0.3


def test_velocity_and_yaw_rate_turns_at_the_rate() -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.0))
    ap.command_set_mode(MODE_GUIDED, 0.0)
    _run(w, ap, 10.0, v_ned=(0.0, 1.5), yaw_rate_radps=math.radians(20.0), reverse=False)
    rate_cw = -w.vessel_yaw_rate(0)
    assert math.degrees(rate_cw) == pytest.approx(20.0, abs=3.0)


def test_timeout_stops_then_loiters_within_the_radius() -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.0))
    ap.command_set_mode(MODE_GUIDED, 0.0)
    _run(w, ap, 10.0, v_ned=(0.0, 1.5))
    ap.pop_status_texts()
    last = w.time_s
    _run(w, ap, 3.5)
    texts = [t for _, t in ap.pop_status_texts()]
    assert "target not received last 3secs, stopping" in texts
    stop_point = w.vessel_pose(0)[:2].copy()
    _run(w, ap, 20.0)
    assert float(np.hypot(*w.vessel_velocity(0))) < 0.2
    assert float(np.linalg.norm(w.vessel_pose(0)[:2] - stop_point)) < 2.0 + 1.0
    assert ap.counters["guided_timeouts"] == 1 and w.time_s - last > 3.0


def test_hold_coasts_with_throttle_zero_and_rudder_centred() -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.0))
    ap.command_set_mode(MODE_GUIDED, 0.0)
    _run(w, ap, 10.0, v_ned=(0.0, 1.5))
    ap.command_set_mode(MODE_HOLD, w.time_s)
    start = w.vessel_pose(0)[:2].copy()
    _run(w, ap, 0.5)
    assert ap.servo_outputs() == (1500, 1500)
    v1 = float(np.hypot(*w.vessel_velocity(0)))
    _run(w, ap, 5.0)
    v2 = float(np.hypot(*w.vessel_velocity(0)))
    assert 0.0 < v2 < v1  # slows down through drag only
    assert float(np.linalg.norm(w.vessel_pose(0)[:2] - start)) > 2.0


def test_manual_throttle_step_reaches_the_plants_steady_speed() -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.0))
    ap.command_set_mode(MODE_MANUAL, 0.0)
    _run(w, ap, 15.0, manual=(600, 0))
    s1, s3 = ap.servo_outputs()
    assert (s1, s3) == (1500, 1785)  # RC3 1800 through the 30 us dead zone
    spec = w.vessel_spec(0)
    steady = spec.top_speed * math.sqrt((s3 - 1500) / 500.0)  # thrust = c u^2
    assert w.vessel_body_velocity(0)[0] == pytest.approx(steady, rel=0.01)


def test_manual_astern_reverses_the_steering_servo() -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.0))
    ap.command_set_mode(MODE_MANUAL, 0.0)
    _run(w, ap, 3.0, manual=(-600, 500))
    s1, s3 = ap.servo_outputs()
    assert s3 < 1500 and s1 < 1500  # right stick astern: servo1 shows left rudder
    assert w.vessel_yaw_rate(0) < 0.0  # and the boat still turns clockwise


def test_servo_outputs_are_what_the_hull_gets() -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.0))
    ap.command_set_mode(MODE_GUIDED, 0.0)
    _run(w, ap, 2.0, v_ned=(1.0, 1.0))
    s1, s3 = ap.servo_outputs()
    v = w._vessels[0]
    assert v.throttle == pytest.approx((s3 - 1500) / 500.0)
    assert v.steering == pytest.approx((s1 - 1500) / 500.0)


def test_params_show_the_rover_controllers() -> None:
    _w, ap = _world()
    for name, value in (("ATC_SPEED_P", 0.1), ("ATC_STR_RAT_FF", 0.75), ("LOIT_RADIUS", 2.0),
                        ("SCHED_LOOP_RATE", 50.0), ("CRUISE_SPEED", 2.0)):
        assert ap.params[name] == value
    assert ap.params["CRUISE_THROTTLE"] == pytest.approx(30.0)  # 1.2 x (2 / 4)^2


def test_a_param_change_takes_effect() -> None:
    def t_to(accel: float) -> float:
        w, ap = _world(pose=(10.0, 0.0, 0.0))
        ap.params.set("ATC_ACCEL_MAX", accel)
        ap.command_set_mode(MODE_GUIDED, 0.0)
        while float(np.hypot(*w.vessel_velocity(0))) < 1.0:
            _run(w, ap, 0.05, v_ned=(0.0, 1.5))
        return w.time_s

    assert t_to(0.5) > 1.5 * t_to(1.0)


def test_servo_gripper_acks_out_of_reach_without_latching() -> None:
    w, ap = _world(gripper="servo")
    result, _ = ap.command_gripper(True, 0.0)
    assert result == MAV_RESULT_ACCEPTED
    assert not w.is_latched(0)
    texts = [t for _, t in ap.pop_status_texts()]
    assert "Gripper load grabbing" in texts and "Gripper load grabbed" in texts


def test_servo_gripper_latches_when_in_reach() -> None:
    w, ap = _world(pose=(1.6, 0.0, math.pi), gripper="servo")
    assert ap.command_gripper(True, 0.0)[0] == MAV_RESULT_ACCEPTED
    assert w.is_latched(0)
    ap.command_set_mode(MODE_MANUAL, 0.0)
    _run(w, ap, 1.0, manual=(500, 0))
    assert w.vessel_thrust(0) > 0.0  # latched: thrust acts on the object as before


def test_sensing_gripper_fails_out_of_reach() -> None:
    w, ap = _world(gripper="sensing")
    result, text = ap.command_gripper(True, 0.0)
    assert result == MAV_RESULT_FAILED and "out of reach" in (text or "")
    assert not w.is_latched(0)


def test_ideal_model_is_unchanged_by_default() -> None:
    spec = VesselSpec("a", np.zeros(3), 500.0, 300.0)
    assert spec.model == "ideal" and spec.gripper == "sensing"
    with pytest.raises(ValueError, match="model"):
        VesselSpec("a", np.zeros(3), 500.0, 300.0, model="magic")


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(throttle=finite, steering=finite, u=st.floats(-50, 50), v=st.floats(-20, 20),
       dt=st.floats(1e-4, 0.2), mass=st.floats(0.1, 1e4), drag=st.floats(1e-3, 1e3),
       sway=st.floats(0.0, 100.0))
def test_hull_stays_finite(throttle, steering, u, v, dt, mass, drag, sway) -> None:
    hull = HullParams(mass, 100.0, 50.0, drag, 1.0, math.radians(35), sway)
    b = BoatState(0.0, 0.0, 0.0, u, v)
    for _ in range(50):
        b.step(throttle, steering, hull, dt)
    assert all(math.isfinite(x) for x in (b.x, b.y, b.theta, b.u, b.v, b.r))


@settings(max_examples=40, deadline=None)
@given(vn=finite, ve=finite, yaw=st.floats(-100, 100), rate=st.floats(-100, 100),
       kind=st.sampled_from(["velocity", "yaw", "yaw_rate"]), seconds=st.floats(0.1, 3.0))
def test_guided_outputs_stay_in_range(vn, ve, yaw, rate, kind, seconds) -> None:
    w, ap = _world(pose=(10.0, 0.0, 0.3))
    ap.command_set_mode(MODE_GUIDED, 0.0)
    extra = {"velocity": {}, "yaw": {"yaw_ned_rad": yaw}, "yaw_rate": {"yaw_rate_radps": rate}}
    _run(w, ap, seconds, v_ned=(vn, ve), **extra[kind])
    s1, s3 = ap.servo_outputs()
    assert 1000 <= s1 <= 2000 and 1000 <= s3 <= 2000
    assert -1.0 <= ap.throttle_fraction <= 1.0
    assert np.all(np.isfinite(w.vessel_pose(0))) and np.all(np.isfinite(w.vessel_velocity(0)))


@settings(max_examples=60, deadline=None)
@given(desired=finite, speed=st.floats(-50, 50), rate=st.floats(-50, 50), head=finite)
def test_controllers_stay_finite(desired, speed, rate, head) -> None:
    P = dict(rc.ROVER_DEFAULTS)
    sc, stc, m = rc.SpeedController(), rc.SteeringController(), rc.Motors()
    for k in range(20):
        t = 0.02 * k
        thr = sc.calc_throttle(desired, speed, 0.02, P, t=t)
        steer = stc.steering_for_heading(head, 0.0, rate, speed, 0.02, P, t=t)
        s1, s3 = m.output(thr, steer, speed, 0.02, {"MOT_SLEWRATE": 100.0})
        assert math.isfinite(thr) and -1.0 <= steer <= 1.0
        assert 1000 <= s1 <= 2000 and 1000 <= s3 <= 2000


def test_sitl_hull_constants() -> None:
    assert SITL_MOTORBOAT.top_speed_mps == pytest.approx(10.0)
    assert SITL_MOTORBOAT.forward_thrust_n / 500.0 == pytest.approx(0.1)  # N per us


# --- config: [sim] vessel_model / gripper and the per-vessel hull fields ------------------
SITL_TOML = Path(__file__).resolve().parent.parent / "configs" / "sitl_motorboat.toml"
PAPER_TOML = Path(__file__).resolve().parent.parent / "configs" / "paper.toml"


def _cfg(tmp_path: Path, text: str):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return load_config(p)


def _without_model_lines(text: str) -> str:
    return text.replace('vessel_model = "ardupilot"\n', "").replace('gripper = "servo"\n', "")


def test_parser_defaults_are_the_realistic_model_and_servo_gripper(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path, _without_model_lines(PAPER_TOML.read_text()))
    assert cfg.sim.vessel_model == "ardupilot" and cfg.sim.gripper == "servo"
    assert all(s.model == "ardupilot" and s.gripper == "servo" for s in vessel_specs(cfg))
    ideal = load_config(PAPER_TOML.parent / "paper_ideal.toml")
    assert all(s.model == "ideal" and s.gripper == "sensing" for s in vessel_specs(ideal))


def test_config_selects_the_realistic_model(tmp_path: Path) -> None:
    text = _without_model_lines(PAPER_TOML.read_text()).replace(
        "[sim]\n", '[sim]\nvessel_model = "ardupilot"\ngripper = "servo"\n', 1).replace(
        "max_speed_mps = 2.0\n", "max_speed_mps = 2.0\nhull_mass_kg = 80.0\n"
        "top_speed_mps = 3.0\ncruise_throttle_pct = 55.0\nsway_damping_per_s = 2.0\n"
        "turn_radius_full_m = 2.5\n", 1)
    specs = vessel_specs(_cfg(tmp_path, text))
    assert all(s.model == "ardupilot" and s.gripper == "servo" for s in specs)
    s0 = specs[0]
    h = s0.hull()
    assert (h.mass_kg, h.sway_damping_per_s, h.turn_radius_full_m) == (80.0, 2.0, 2.5)
    assert h.top_speed_mps == pytest.approx(3.0) and s0.cruise_throttle == 55.0
    assert specs[1].hull().mass_kg == 50.0 and specs[1].top_speed == 4.0  # defaults


@pytest.mark.parametrize(("old", "new", "message"), [
    ("[sim]\n", '[sim]\nvessel_model = "real"\n', r"sim\.vessel_model: must be one of"),
    ("[sim]\n", '[sim]\ngripper = "magnet"\n', r"sim\.gripper: must be one of"),
    ("max_speed_mps = 2.0\n", "max_speed_mps = 2.0\ntop_speed_mps = 1.5\n",
     r"vessels\[0\]\.top_speed_mps: must be > max_speed_mps"),
    ("max_speed_mps = 2.0\n", "max_speed_mps = 2.0\nhull_mass_kg = -1.0\n",
     r"vessels\[0\]\.hull_mass_kg: must be > 0"),
    ("max_speed_mps = 2.0\n", "max_speed_mps = 2.0\ncruise_throttle_pct = 120\n",
     r"vessels\[0\]\.cruise_throttle_pct: must be <= 100"),
    ("max_speed_mps = 2.0\n", "max_speed_mps = 2.0\nsway_damping_per_s = -1\n",
     r"vessels\[0\]\.sway_damping_per_s: must be >= 0"),
    ("max_speed_mps = 2.0\n", "max_speed_mps = 2.0\nturn_radius_full_m = 0\n",
     r"vessels\[0\]\.turn_radius_full_m: must be > 0"),
])
def test_bad_hull_or_model_values_name_the_field(tmp_path: Path, old, new, message) -> None:
    with pytest.raises(ConfigError, match=message):
        _cfg(tmp_path, _without_model_lines(PAPER_TOML.read_text()).replace(old, new, 1))


def test_the_shipped_sitl_config_loads() -> None:
    cfg = load_config(SITL_TOML)
    assert cfg.sim.vessel_model == "ardupilot" and cfg.sim.gripper == "servo"


# --- over MAVLink: the telemetry reports what the realistic model does -------------------
def test_mavlink_telemetry_reports_the_realistic_model() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

    from tests.test_sim_support import (
        CMD_DO_GRIPPER,
        Link,
        modified_config,
        running_server,
    )

    def edit(raw):
        raw["sim"]["vessel_model"] = "ardupilot"
        raw["sim"]["gripper"] = "servo"

    with running_server(modified_config(edit), speedup=4.0) as srv:
        link = Link(srv.ports()["asv1"], target=1)
        try:
            link.heartbeat()
            link.wait_ready(srv)
            assert link.set_mode(MODE_GUIDED) == 0
            link.wait_mode(MODE_GUIDED)
            for mid in (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_VFR_HUD,
                        M.MAVLINK_MSG_ID_ATTITUDE):
                assert link.set_interval(mid, 10) == 0
            t_end = srv.sim_time_s + 4.0
            while srv.sim_time_s < t_end:
                link.velocity_ned(0.0, 1.0)  # east; the boat starts facing west: it turns
                link.heartbeat()
                link.wait("ATTITUDE")
            servo = link.wait("SERVO_OUTPUT_RAW")
            hud = link.wait("VFR_HUD")
            att = link.wait("ATTITUDE")
            with srv.lock:
                ap = srv.autopilots[0]
                s1, s3 = ap.servo_outputs()
                u, _v, r = srv.world.vessel_body_velocity(0)
                assert not srv.world.is_latched(0)
            assert servo.servo3_raw != 1500 or servo.servo1_raw != 1500
            assert abs(servo.servo3_raw - s3) <= 40 and abs(servo.servo1_raw - s1) <= 500
            assert hud.groundspeed == pytest.approx(abs(u), abs=0.6)
            assert abs(att.yawspeed + r) < 1.0  # clockwise + on the wire, the model's rate
            # servo gripper: ACCEPTED out of reach, nothing held
            assert link.command(CMD_DO_GRIPPER, 1, 1) == 0
            with srv.lock:
                assert not srv.world.is_latched(0)
        finally:
            link.close()
