"""Fault hooks of the simulator (vehicle_sim/faults.py) and what ArduPilot does when the
ground station goes away (RC_OVERRIDE_TIME, FS_GCS_*): in process, over UDP, and the CLI.

Every wait is on simulation time or polls a condition; nothing sleeps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_interface.config import ConfigError
from asv_interface.fault_specs import parse_fault, parse_faults
from gcs.mission import Mission
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from vehicle_sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    MODE_HOLD,
    MODE_INITIALISING,
    MODE_MANUAL,
)
from vehicle_sim.faults import FaultSchedule

try:
    from tests.test_sim_autopilot import Fleet, place_object_for_latch
    from tests.test_sim_support import (
        Link,
        modified_config,
        paper_config,
        running_server,
        wait_sim_time,
    )
except ImportError:  # pragma: no cover
    from test_sim_autopilot import Fleet, place_object_for_latch  # type: ignore[no-redef]
    from test_sim_support import (  # type: ignore[no-redef]
        Link,
        modified_config,
        paper_config,
        running_server,
        wait_sim_time,
    )

pytestmark = pytest.mark.integration


CMD_PREFLIGHT_REBOOT = 246


# --- parsing --------------------------------------------------------------------------------
@pytest.mark.parametrize(("text", "kind", "vessel", "trigger", "seconds"), [
    ("kill:asv2@latched+5", "kill", "asv2", "latched", 5.0),
    ("reboot:asv1@t=12.5", "reboot", "asv1", "t", 12.5),
    ("reboot: 3 @ t = 0", "reboot", "3", "t", 0.0),
    ("kill:asv4@latched+0", "kill", "asv4", "latched", 0.0),
])
def test_fault_specs_parse(text: str, kind: str, vessel: str, trigger: str,
                           seconds: float) -> None:
    spec = parse_fault(text)
    assert (spec.kind, spec.vessel, spec.trigger, spec.seconds) == (kind, vessel, trigger,
                                                                    seconds)


@pytest.mark.parametrize(("text", "needle"), [
    ("explode:asv1@t=1", "unknown fault kind"),
    ("kill:asv1", "expected KIND:VESSEL@"),
    ("kill:asv1@soon", "trigger must be"),
    ("kill:asv1@t=-1", ">= 0"),
    ("kill:asv1@t=1e999", "finite"),
    ("kill:asv1@t=nan", "trigger must be"),
    ("kill:asv9@t=1", "no vessel 'asv9'"),
    ("kill:4@t=1", "no vessel '4'"),
])
def test_bad_fault_specs_say_why(text: str, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        parse_faults([text], ["asv1", "asv2", "asv3", "asv4"])


def test_known_param_names_are_the_autopilots() -> None:
    from asv_interface.ardupilot_params import SIMULATED_PARAM_NAMES
    from vehicle_sim.autopilot import known_param_names

    f = Fleet()
    assert set(f.aps[0].params.names()) == known_param_names()
    # the config loader checks [sim] params against the neutral layer's list of names
    assert known_param_names() == SIMULATED_PARAM_NAMES


def test_config_faults_and_params_validated() -> None:
    cfg = modified_config(lambda raw: raw["sim"].update(
        faults=["kill:asv2@latched+5", "reboot:0@t=3"], reboot_silence_s=1.5,
        params={"RC_OVERRIDE_TIME": -1, "FS_GCS_ENABLE": 0}))
    assert cfg.sim.faults == ("kill:asv2@latched+5", "reboot:0@t=3")
    assert cfg.sim.reboot_silence_s == 1.5
    assert dict(cfg.sim.params) == {"RC_OVERRIDE_TIME": -1.0, "FS_GCS_ENABLE": 0.0}
    t = InProcessTransport(cfg)
    assert t.autopilots[2].params["RC_OVERRIDE_TIME"] == -1
    assert [p.index for p in t.faults.pending] == [1, 0]
    for edit, field in (
        (lambda r: r["sim"].update(faults=["kill:nobody@t=1"]), "sim.faults[0]"),
        (lambda r: r["sim"].update(faults="kill:asv1@t=1"), "sim.faults"),
        (lambda r: r["sim"].update(params={"NOT_A_PARAM": 1}), "sim.params.NOT_A_PARAM"),
        (lambda r: r["sim"].update(params={"RC_OVERRIDE_TIME": -5}),
         "sim.params.RC_OVERRIDE_TIME"),
        (lambda r: r["sim"].update(params={"FS_GCS_ENABLE": "yes"}), "sim.params.FS_GCS_ENABLE"),
    ):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.").replace("[", r"\[")):
            modified_config(edit)


# --- ArduPilot's GCS-loss behaviour (issue 11, part 3) --------------------------------------
def _pushing(f: Fleet) -> None:
    """Vessel 0 latched, MANUAL, full throttle from the GCS, GCS heartbeats seen."""
    ap = f.ready(0, MODE_MANUAL)
    place_object_for_latch(f.world, 0, 0.1)
    assert ap.command_gripper(True, f.t)[0] == MAV_RESULT_ACCEPTED
    ap.gcs_heartbeat(255, f.t)
    f.run(1.0, each=lambda: ap.manual_control(1000, 0, 255, f.t))
    assert f.world.vessel_thrust(0) == pytest.approx(500.0)


def _gcs_gone(f: Fleet, horizon_s: float) -> tuple[float | None, float | None, float | None]:
    """Sim seconds from now, with no GCS input at all, until the throttle override lapses
    (RC3 back at trim), the thrust reaches 0 (MOT_SLEWRATE 100 %/s: 1 s from full) and
    the boat is in HOLD (None: never within ``horizon_s``)."""
    t0 = f.t
    times: list[float | None] = [None, None, None]
    while f.t - t0 < horizon_s:
        f.run(0.01)
        now = (f.aps[0].channel_pwm(3) == 1500, f.world.vessel_thrust(0) == 0.0,
               f.aps[0].mode == MODE_HOLD)
        for k, hit in enumerate(now):
            if hit and times[k] is None:
                times[k] = f.t - t0
    return times[0], times[1], times[2]


def test_gcs_crash_while_pushing_override_lapses_then_failsafe_holds() -> None:
    f = Fleet()
    _pushing(f)
    t_lapse, t_zero, t_hold = _gcs_gone(f, 8.0)
    # the last MANUAL_CONTROL came just before now (it also counts as GCS contact)
    assert t_lapse == pytest.approx(3.0, abs=0.02)  # RC_OVERRIDE_TIME
    assert t_zero == pytest.approx(4.0, abs=0.02)  # then MOT_SLEWRATE's 1 s down from 100 %
    assert t_hold == pytest.approx(5.0, abs=0.02)  # FS_GCS_TIMEOUT
    assert f.aps[0].failsafe_active
    assert f.world.is_latched(0)  # the gripper stays closed


def test_unsafe_params_leave_a_boat_pushing_when_the_gcs_dies() -> None:
    f = Fleet(params={"RC_OVERRIDE_TIME": -1, "FS_GCS_ENABLE": 0})
    _pushing(f)
    assert _gcs_gone(f, 10.0) == (None, None, None)  # the reason for the pre-flight check
    assert f.world.vessel_thrust(0) == pytest.approx(500.0)
    g = Fleet(params={"RC_OVERRIDE_TIME": -1})  # overrides never lapse, but the failsafe
    _pushing(g)  # clears them and holds
    t_lapse, t_zero, t_hold = _gcs_gone(g, 8.0)
    assert t_hold == pytest.approx(5.0, abs=0.02) and t_zero == t_lapse == t_hold


def test_rc_override_time_zero_disables_overrides() -> None:
    f = Fleet(params={"RC_OVERRIDE_TIME": 0})
    ap = f.ready(0, MODE_MANUAL)
    f.run(0.5, each=lambda: ap.manual_control(1000, 0, 255, f.t))
    assert ap.channel_pwm(3) == 1500 and ap.servo_outputs()[1] == 1500


# --- faults in process ------------------------------------------------------------------------
def test_kill_silences_the_radio_and_the_autopilot_acts_alone() -> None:
    f = Fleet()
    _pushing(f)
    sched = FaultSchedule([parse_fault(f"kill:asv1@t={f.t + 0.5:.2f}")],
                          [v.name for v in f.cfg.vessels])
    ap = f.aps[0]
    t_kill = None
    while ap.radio_up(f.t):  # the GCS keeps pushing and heartbeating until the kill
        if ap.radio_up(f.t):
            ap.manual_control(1000, 0, 255, f.t)
            ap.gcs_heartbeat(255, f.t)
        sched.step(f.t, f.world, f.aps)
        f.run(0.01)
        t_kill = f.t
    assert ap.radio_killed and t_kill is not None
    assert [s.kind for _t, s in sched.fired] == ["kill"]
    t_lapse, t_zero, t_hold = _gcs_gone(f, 7.0)
    assert (t_lapse, t_zero, t_hold) == pytest.approx((3.0, 4.0, 5.0), abs=0.02)
    assert not ap.radio_up(f.t + 1e6)


def test_reboot_comes_back_fresh() -> None:
    f = Fleet()
    _pushing(f)
    ap = f.aps[0]
    assert ap.ekf_origin_world is not None and f.world.is_latched(0)
    t_boot = f.t
    ap.reboot(f.t, silence_s=2.0)
    assert not ap.radio_up(f.t + 1.99) and ap.radio_up(t_boot + 2.0)
    assert not ap.armed and ap.mode == MODE_INITIALISING and not f.world.is_latched(0)
    assert ap.boot_count == 1 and ap.counters["reboots"] == 1
    assert ap.time_boot_ms(t_boot) == 0
    assert ap.ekf_origin_world is None  # set afresh at the new GPS fix
    f.run(2.0)
    assert ap.mode == MODE_MANUAL and not ap.armed
    np.testing.assert_allclose(ap.ekf_origin_world, f.world.vessel_pose(0)[:2], atol=0.5)
    assert ap.time_boot_ms(f.t) == pytest.approx(2000, abs=20)
    assert f.world.vessel_thrust(0) == 0.0
    assert ap.gripper_servo() == (9, 1100)  # a servo gripper boots at GRIP_RELEASE
    # the GCS is not seen after the reboot: no failsafe until a heartbeat arrives
    f.run(6.0)
    assert ap.mode == MODE_MANUAL and not ap.failsafe_active


def test_preflight_reboot_command_only_when_disarmed() -> None:
    f = Fleet()
    ap = f.ready(0, MODE_MANUAL)
    assert ap.command_reboot(1.0, f.t) == MAV_RESULT_FAILED  # armed
    ap.command_arm(False, False, f.t)
    assert ap.command_reboot(0.0, f.t) == MAV_RESULT_UNSUPPORTED
    assert ap.command_reboot(2.0, f.t) == MAV_RESULT_UNSUPPORTED  # shutdown: not simulated
    assert ap.command_reboot(1.0, f.t) == MAV_RESULT_ACCEPTED


def test_inprocess_transport_kill_after_latch_ends_safe() -> None:
    """The mission over the in-process transport with asv2's radio killed 2 s into the
    manipulation: whatever the mission does about it, the boat itself ends at zero thrust
    (override lapse) and in HOLD (GCS failsafe)."""
    cfg = paper_config()
    transport = InProcessTransport(cfg, faults=["kill:asv2@latched+2"])
    summary = run_mission(Mission(cfg), transport)
    fired = transport.faults.fired
    assert [str(s) for _t, s in fired] == ["kill:asv2@latched+2"]
    t_kill = fired[0][0]
    assert transport.faults.all_latched_at_s == pytest.approx(t_kill - 2.0, abs=0.011)
    # (with [mission] degraded_mode the other three may finish the move: not asserted here)
    assert "success" in summary
    ap = transport.autopilots[1]
    # let the world run on with nobody talking to asv2 until its own timers have acted
    while transport.world.time_s < t_kill + 5.5:
        transport.advance(0.05)
    assert ap.mode == MODE_HOLD and ap.failsafe_active
    assert transport.world.vessel_thrust(1) == 0.0
    state = transport.observe()
    assert state.vessels[1].link_healthy is False
    assert state.vessels[1].telemetry_age_s >= 5.0
    assert all(v.link_healthy for k, v in enumerate(state.vessels) if k != 1)


def test_inprocess_transport_reboot_is_seen_and_the_latch_forgotten() -> None:
    cfg = paper_config()
    # silent longer than gcs.link_timeout_s: the link counts as lost once the last telemetry
    # is that old (the MAVLink transport's rule), until the vessel is heard again
    silence_s = 3.0
    transport = InProcessTransport(cfg, faults=["reboot:asv3@latched+1"],
                                   reboot_silence_s=silence_s)
    mission = Mission(cfg)
    seen: list[tuple[float, bool, bool, int]] = []

    def watch(_m: Mission, state, _c) -> None:  # noqa: ANN001
        v = state.vessels[2]
        seen.append((state.time_s, v.link_healthy, v.latched, v.boot_count))

    run_mission(mission, transport, on_tick=watch)
    t_reboot = transport.faults.fired[0][0]
    silent = [s for s in seen if not s[1]]
    assert silent and silent[0][0] >= t_reboot + cfg.gcs.link_timeout_s - 0.06
    assert silent[-1][0] < t_reboot + silence_s + 0.06
    back = [s for s in seen if s[0] >= t_reboot + silence_s]
    if back:  # the mission may have ended before it came back
        assert back[0][1] and back[0][3] == 1 and not back[0][2]  # boot seen, latch forgotten
    assert not transport.world.is_latched(2)
    assert transport.autopilots[2].counters["reboots"] == 1


# --- faults over MAVLink --------------------------------------------------------------------
def test_reboot_over_mavlink_like_a_fresh_ardupilot() -> None:
    cfg = paper_config()
    with running_server(cfg, speedup=5.0, reboot_silence_s=2.0) as srv:
        link = Link(srv.ports()["asv1"], target=1)
        try:
            link.wait_ready(srv)  # armed
            assert link.command(CMD_PREFLIGHT_REBOOT, 1) == MAV_RESULT_FAILED  # armed: refused
            assert link.command(400, 0) == 0  # disarm
            assert link.set_interval(33, 20.0) == 0  # GLOBAL_POSITION_INT at 20 Hz
            link.wait("GLOBAL_POSITION_INT", keepalive=True)
            assert link.command(CMD_PREFLIGHT_REBOOT, 0) == MAV_RESULT_UNSUPPORTED
            assert link.command(CMD_PREFLIGHT_REBOOT, 1) == MAV_RESULT_ACCEPTED
            t_reboot = srv.sim_time_s
            with srv.lock:
                assert not srv.autopilots[0].radio_up(srv.world.time_s)
            # the first message after the silence: sequence restarted, boot clock restarted
            first = link.wait(("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT",
                               "VFR_HUD", "SERVO_OUTPUT_RAW"), keepalive=True, timeout=4.0)
            assert srv.sim_time_s - t_reboot >= 1.9
            assert first.get_seq() < 10
            hb = link.wait("HEARTBEAT", keepalive=True)
            assert hb.base_mode & 128 == 0  # disarmed
            att = link.wait("ATTITUDE", keepalive=True)
            assert 1900 <= att.time_boot_ms <= 4000
            # default stream rates again: GLOBAL_POSITION_INT at 1 Hz, not the 20 Hz asked
            link.wait("GLOBAL_POSITION_INT", keepalive=True, timeout=4.0)
            n0, t0 = srv.counters["asv1"]["tx.GLOBAL_POSITION_INT"], srv.sim_time_s
            wait_sim_time(srv, t0 + 4.0, link)
            assert srv.counters["asv1"]["tx.GLOBAL_POSITION_INT"] - n0 <= 6
            assert srv.counters["asv1"]["reboots"] == 1
            # a fresh boot's EKF origin, sent as a fresh boot sends it
            link.wait("GPS_GLOBAL_ORIGIN", keepalive=True, timeout=12.0)
        finally:
            link.close()


def test_fault_spec_kill_over_mavlink_silences_one_vessel() -> None:
    cfg = paper_config()
    with running_server(cfg, speedup=5.0, faults=["kill:asv2@t=1.0"]) as srv:
        a1, a2 = Link(srv.ports()["asv1"], target=1), Link(srv.ports()["asv2"], target=2)
        try:
            a2.wait("HEARTBEAT", keepalive=True)
            while srv.sim_time_s < 1.2:
                a1.heartbeat()
                a2.heartbeat()
                a1.poll(0.02)
                a2.poll(0.0)
            before = {k: srv.counters[k]["tx"] for k in ("asv1", "asv2")}
            t0 = srv.sim_time_s
            while srv.sim_time_s - t0 < 2.0:  # 2 s of sim time: asv1 talks, asv2 does not
                a1.heartbeat()
                a2.heartbeat()
                a1.poll(0.02)
            assert srv.counters["asv2"]["tx"] == before["asv2"]
            assert srv.counters["asv1"]["tx"] > before["asv1"]
            assert srv.counters["asv2"]["rx_radio_down"] > 0
            with srv.lock:
                assert srv.autopilots[1].radio_killed
                assert srv.autopilots[1].counters["gcs_heartbeats"] > 0  # heard before 1.0

        finally:
            a1.close()
            a2.close()


@pytest.mark.parametrize(("flags", "needle"), [
    (["--fault", "kill:asv9@t=1"], "--fault: kill:asv9@t=1: no vessel 'asv9'"),
    (["--fault", "reboot:asv1@whenever"], "--fault: "),
    (["--reboot-silence", "-1"], "--reboot-silence: "),
])
def test_cli_bad_fault_flags_one_line_exit_2(flags: list[str], needle: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from tests.conftest import PAPER_CONFIG
    from vehicle_sim.__main__ import main

    assert main(["--config", str(PAPER_CONFIG), *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: " + needle) and err.count("\n") == 1, err


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["kill", "reboot"]), st.integers(0, 3),
       st.floats(min_value=0, max_value=1e6, allow_nan=False), st.booleans())
def test_fault_spec_round_trips(kind: str, vessel: int, seconds: float, latched: bool) -> None:
    text = f"{kind}:{vessel}@{'latched+' if latched else 't='}{seconds!r}"
    spec = parse_fault(text)
    assert (spec.kind, spec.vessel, spec.seconds) == (kind, str(vessel), seconds)
    assert spec.trigger == ("latched" if latched else "t")
    assert parse_fault(str(spec)).trigger == spec.trigger
