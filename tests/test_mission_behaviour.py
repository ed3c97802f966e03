"""Mission behaviour beyond the happy path: new goals, a silent tracker, refusals."""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
import pytest

from asv_interface.config import load_config
from gcs.goals import GoalInbox, parse_goal, subscribe_goals
from gcs.mission import Mission
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from gcs.vessel import FleetState
from tests.conftest import PAPER_CONFIG

pytestmark = pytest.mark.integration


@pytest.fixture
def cfg():
    return load_config(PAPER_CONFIG)


def test_new_goal_mid_manipulation_keeps_vessels_latched(cfg) -> None:
    inbox = GoalInbox()
    new_goal = {"waypoints": [{"position_m": [-2.0, -4.0], "heading_deg": 90.0},
                              {"position_m": [3.0, -6.0], "heading_deg": 0.0}]}
    seen: dict[str, float] = {}
    latched_after_goal: list[bool] = []

    def on_tick(m: Mission, state: FleetState, _cmds) -> None:
        if m.phase == "manipulate" and "sent" not in seen:
            seen["sent"] = state.time_s
            inbox.submit({"position_m": "nonsense"})
            inbox.submit(new_goal)
        if "sent" in seen:
            latched_after_goal.append(all(v.latched for v in state.vessels))

    m = Mission(cfg)
    t = InProcessTransport(cfg)
    s = run_mission(m, t, on_tick=on_tick, goals=inbox)
    assert s["success"], s
    assert all(latched_after_goal)
    final = t.world.object_pose
    assert np.hypot(final[0] - 3.0, final[1] + 6.0) < 0.1
    assert abs(final[2]) < 0.05
    kinds = [e.kind for e in m.events]
    assert "goal_rejected" in kinds and "goal" in kinds and "waypoint" in kinds
    # settle time is measured from the newest goal
    assert s["manipulation"]["settle_time_s"] < m.log.times_s[-1] - seen["sent"]


def test_parse_goal_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match=r"goal\.position_m"):
        parse_goal({"position_m": [1.0], "heading_deg": 0})
    with pytest.raises(ValueError, match=r"waypoints\[1\]: give exactly one"):
        parse_goal({"waypoints": [{"position_m": [0, 0], "heading_deg": 0},
                                  {"position_m": [0, 0]}]})


def test_silent_tracker_object_pose_fused_from_latched_vessels(cfg) -> None:
    """Once vessels are latched the tracker goes silent; the mission fuses the object pose
    from the latched vessels and their attachment offsets and still finishes."""

    class SilentTracker(InProcessTransport):
        def observe(self) -> FleetState:
            s = super().observe()
            if any(v.latched for v in s.vessels):
                return FleetState(s.time_s, s.vessels, None)
            return s

    m = Mission(cfg)
    t = SilentTracker(cfg)
    sources: list[str] = []
    s = run_mission(m, t, on_tick=lambda mm, st, c: sources.append(
        "none" if st.object is None else st.object.source))
    assert s["success"], s
    assert "none" in sources  # the tracker really was silent
    assert np.hypot(*(t.world.object_pose[:2] - np.array([-5.0, -10.0]))) < 0.1


def test_arming_refusal_is_reported_by_name_with_the_reason(cfg) -> None:
    cfg = replace(cfg, gcs=replace(cfg.gcs, arm_timeout_s=3.0))
    m = Mission(cfg)
    s = run_mission(m, InProcessTransport(cfg, startup_delay_s=1000.0))
    assert not s["success"]
    assert s["phase"] == "failed"
    # named, with the autopilot's own STATUSTEXT
    assert "asv1: mode MANUAL, not armed (" in s["failure"]
    assert any(t in s["failure"] for t in ("Arm:", "PreArm", "Flight mode change failed"))


def test_operator_stop_leaves_vessels_safe(cfg) -> None:
    stop = threading.Event()
    t = InProcessTransport(cfg)

    def on_tick(m: Mission, state: FleetState, _c) -> None:
        if m.phase == "manipulate" and state.time_s - (m.manip_started_s or 0) > 2.0:
            stop.set()

    s = run_mission(Mission(cfg), t, on_tick=on_tick, stop_event=stop)
    assert s["phase"] == "aborted" and not s["success"]
    for i, ap in enumerate(t.autopilots):
        assert ap.mode == 4  # HOLD
        t.advance(0.1)
        assert t.world.vessel_thrust(i) == 0.0
        assert t.world.is_latched(i)


def test_goal_over_zenoh_reaches_the_inbox() -> None:
    import time

    import zenoh

    from gcs.bus import TelemetryBus, open_session

    with TelemetryBus("testgoal", listen=["tcp/127.0.0.1:0"]) as bus:
        inbox = GoalInbox()
        sub = subscribe_goals(bus, inbox)
        peer = open_session(listen=[], connect=bus.locators, require_connect=True)
        try:
            payload = b'{"position_m": [1.0, 2.0], "heading_deg": 45.0}'
            deadline = time.monotonic() + 10
            got = []
            while time.monotonic() < deadline and not got:
                peer.put("testgoal/mission/goal", zenoh.ZBytes(payload))
                for _ in range(20):
                    got = inbox.take()
                    if got:
                        break
                    time.sleep(0.01)
            assert got and got[0][1] == ""
            assert got[0][0][0].round(3).tolist() == [1.0, 2.0, 0.785]
        finally:
            sub.undeclare()
            peer.close()


def test_latch_race_on_the_hull_surface_is_not_an_intrusion(cfg) -> None:
    """Telemetry may show a boat snapped onto the hull before its gripper ACK: within the
    position grid and just after a grab, that is not counted; a real intrusion is."""
    from gcs.vessel import GripperCommand, ObjectState, VesselState

    m = Mission(cfg)
    obj = ObjectState(0.0, np.zeros(3), np.zeros(3))

    def state(t: float, x: float) -> FleetState:
        vs = tuple(VesselState(i, v.name, t, np.array([x if i == 0 else 10.0 + i, 0.0, np.pi]))
                   for i, v in enumerate(cfg.vessels))
        return FleetState(t, vs, obj)

    m._request(1.0, 0, GripperCommand(True))
    m._observe_geometry(state(1.2, 1.5 - 0.008), obj)  # 8 mm "inside", just after a grab
    assert m.max_hull_intrusion_m == 0.0
    m._observe_geometry(state(1.3, 1.5 - 0.05), obj)  # 5 cm inside: an intrusion
    assert m.max_hull_intrusion_m == pytest.approx(0.05)
    m2 = Mission(cfg)
    m2._observe_geometry(state(1.2, 1.5 - 0.008), obj)  # no grab pending: counted
    assert m2.max_hull_intrusion_m == pytest.approx(0.008)


def test_a_lost_link_mid_manipulation_stops_the_mission_safely(cfg) -> None:
    """Without degraded mode (``mission.degraded_mode = false``) a lost link stops the
    mission (tests/test_faults_degraded.py: with it, the others carry on)."""
    from gcs.vessel import VesselState

    cfg = replace(cfg, mission=replace(cfg.mission, degraded_mode=False))

    class FlakyLink(InProcessTransport):
        lose_at: float | None = None

        def observe(self) -> FleetState:
            s = super().observe()
            if self.lose_at is None or s.time_s < self.lose_at:
                return s
            age = s.time_s - self.lose_at  # asv2 silent since lose_at (mission time)
            healthy = age <= cfg.gcs.link_timeout_s  # as a transport judges it
            vs = tuple(VesselState(**{**v.__dict__, "telemetry_age_s": age,
                                      "link_healthy": healthy}) if v.index == 1
                       else v for v in s.vessels)
            return FleetState(s.time_s, vs, s.object)

    t = FlakyLink(cfg)

    def on_tick(m: Mission, state: FleetState, _c) -> None:
        if m.phase == "manipulate" and t.lose_at is None:
            t.lose_at = state.time_s + 1.0

    m = Mission(cfg)
    s = run_mission(m, t, on_tick=on_tick)
    assert s["phase"] == "failed" and "link lost: asv2" in s["failure"]
    failed_at = next(e.time_s for e in m.events if e.kind == "failed")
    lost_for = failed_at - t.lose_at
    timeout = cfg.gcs.link_timeout_s  # one clock, one timeout: mission time
    period = cfg.mission.control_period_s
    assert timeout - 1e-9 <= lost_for <= timeout + 2 * period
    # the object was braked before the stop (PD on zero velocity), and the summary says
    stop = s["manipulation"]["safe_stop"]
    assert stop["reason"].startswith("link lost: asv2") and stop["coast_m"] is not None
    t.advance(0.5)
    assert all(ap.mode == 4 for ap in t.autopilots)  # HOLD
    assert all(t.world.vessel_thrust(i) == 0.0 for i in range(4))


def test_simulate_ctrl_c_exits_130_with_a_summary(tmp_path) -> None:
    import json
    import signal
    import subprocess
    import sys

    from tests.conftest import ROOT

    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "simulate", "--config", str(PAPER_CONFIG), "--out",
         str(tmp_path), "--no-figures"], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
        text=True, cwd=ROOT)
    try:
        assert proc.stderr is not None
        for line in proc.stderr:  # progress lines: interrupt once docking has begun
            if "engage" in line:
                proc.send_signal(signal.SIGINT)
                break
        proc.stderr.read()
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["phase"] == "aborted" and s["failure"] == "stopped by the operator"


@pytest.mark.parametrize("window_s,settles", [(1.0, True), (0.0, False)])
def test_at_rest_is_judged_on_the_windowed_mean_speed(cfg, window_s: float, settles: bool,
                                                      ) -> None:
    """A resting object read through a tracker whose ~1 cm position steps make the PD nudge
    it: single readings jitter +-0.04 m/s (over the 0.03 m/s threshold), the mean over the
    window is ~0. With the window it is at rest; judged on single readings (window 0) it
    flips in and out, as the demo did under load (settle time 14 s one run, 31 s the next)."""
    from gcs.vessel import ObjectState

    m = Mission(replace(cfg, mission=replace(cfg.mission, settle_speed_window_s=window_s)))
    verdicts = []
    for k in range(40):  # 2 s at 20 Hz
        vy = 0.04 if (k // 3) % 2 else -0.04
        obj = ObjectState(k * 0.05, np.zeros(3), np.array([0.0, vy, 0.0]))
        verdicts.append(m._at_rest(obj, k * 0.05))
    assert all(verdicts[20:]) is settles
    # a steady drift at the same speed is never at rest, with or without the window
    m = Mission(cfg)
    drift = [m._at_rest(ObjectState(k * 0.05, np.zeros(3), np.array([0.0, 0.04, 0.0])),
                        k * 0.05) for k in range(40)]
    assert not any(drift)
