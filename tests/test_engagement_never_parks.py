"""Issue 8: an engagement that never parks a boat, and attachment kept honest.

- no zero velocity vector is ever sent to a boat that is not latched (ArduPilot reads (0, 0)
  as "steer north"): stops and waits are heading holds;
- a vessel that misses backs off astern and tries again, passes are bounded, and running out
  of passes fails the mission naming the vessel;
- a vessel with no path is never left without one (it backs off, then plans again);
- every engagement state change is a mission event;
- a latched vessel that drifts off its attachment point is reported and stops the mission.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from asv_interface.config import load_config
from gcs.mission import Mission
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from gcs.vessel import HeadingSpeedCommand, VelocityCommand
from tests.conftest import PAPER_CONFIG

pytestmark = pytest.mark.integration


class RecordingTransport(InProcessTransport):
    """Remembers every command with whether the vessel was latched (physically) then."""

    def __init__(self, cfg, **kw) -> None:
        super().__init__(cfg, **kw)
        self.sent: list[tuple[float, int, object, bool]] = []

    def _apply_now(self, commands) -> None:
        for i, c in commands:
            self.sent.append((self.world.time_s, i, c, self.world.is_latched(i)))
        super()._apply_now(commands)


@pytest.fixture(scope="module")
def paper_run():
    cfg = load_config(PAPER_CONFIG)
    m = Mission(cfg)
    t = RecordingTransport(cfg)
    s = run_mission(m, t)
    return cfg, m, t, s


def test_the_paper_mission_succeeds(paper_run) -> None:
    _, _, _, s = paper_run
    assert s["success"], s["failure"]


def test_no_zero_velocity_vector_is_ever_sent_to_a_free_boat(paper_run) -> None:
    _, _, t, _ = paper_run
    free_velocity = [c for _, _, c, latched in t.sent
                     if isinstance(c, VelocityCommand) and not latched]
    assert free_velocity, "the engagement sent no velocity setpoints at all"
    speeds = np.array([np.hypot(*c.velocity_world_mps) for c in free_velocity])
    assert speeds.min() > 0.0
    assert np.all(np.isfinite(speeds))


def test_every_engagement_state_change_is_an_event(paper_run) -> None:
    cfg, m, _, _ = paper_run
    eng = [e for e in m.events if e.kind == "engagement"]
    for v in cfg.vessels:
        mine = [e.text for e in eng if e.vessel == v.name]
        assert any(": planned: pass 1" in x for x in mine), mine
        assert any(": ready:" in x for x in mine), mine
    assert sum(e.kind == "latched" for e in m.events) == len(cfg.vessels)


def _missing_run(max_passes: int):
    """asv4's heading tolerance is made unreachable for the latch: every pass misses."""
    cfg = load_config(PAPER_CONFIG)
    cfg = dataclasses.replace(cfg, engagement=dataclasses.replace(
        cfg.engagement, max_passes=max_passes, timeout_s=600.0))
    m = Mission(cfg)
    t = RecordingTransport(cfg)
    # a gripper that never closes: each pass ends at the hull without a latch (a miss)
    real = t.autopilots[3].command_gripper
    t.autopilots[3].command_gripper = lambda grab, now: (4, "Gripper grab failed")  # FAILED
    s = run_mission(m, t)
    t.autopilots[3].command_gripper = real
    return cfg, m, t, s


def test_a_missing_vessel_backs_off_retries_and_the_passes_are_bounded() -> None:
    cfg, m, t, s = _missing_run(max_passes=2)
    assert s["phase"] == "failed"
    assert "asv4" in s["failure"] and "passes" in s["failure"], s["failure"]
    texts = [e.text for e in m.events if e.vessel == "asv4"]
    assert any(": backing_off:" in x for x in texts), texts
    assert any(": retrying:" in x for x in texts), texts
    assert any("pass 2" in x for x in texts), texts
    astern = [c for _, i, c, _ in t.sent
              if i == 3 and isinstance(c, HeadingSpeedCommand) and c.speed_mps < 0]
    assert astern, "backing off is astern on the boat's own heading"


def test_a_vessel_touching_the_hull_with_no_path_backs_off_and_docks() -> None:
    cfg = load_config(PAPER_CONFIG)
    # asv1 starts on the hull's west face, pointing into it: no Dubins path from there
    vessels = list(cfg.vessels)
    vessels[0] = dataclasses.replace(vessels[0],
                                     start_pose_world=np.array([-1.62, 0.3, 0.3]))
    cfg = dataclasses.replace(cfg, vessels=tuple(vessels))
    m = Mission(cfg)
    s = run_mission(m, RecordingTransport(cfg))
    texts = [e.text for e in m.events if e.vessel == "asv1"]
    assert any(": stuck:" in x for x in texts) and any(": backing_off:" in x for x in texts)
    assert s["success"], (s["failure"], texts)
    assert all(s["engagement"]["latched"])


@pytest.mark.parametrize("degraded", [False, True])
def test_a_vessel_that_drifts_off_its_attachment_point_is_reported_detached(
        degraded: bool) -> None:
    """Reported by name either way; without degraded mode the mission stops safely, with
    it (the default) the vessel is dropped from J and the other three carry on."""
    cfg = load_config(PAPER_CONFIG)
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission,
                                                               degraded_mode=degraded))
    m = Mission(cfg)
    t = RecordingTransport(cfg)
    released = []

    def on_tick(mission, state, _c) -> None:
        # the gripper slips open (physically) while the ground station still has its ACK
        if mission.phase == "manipulate" and not released and state.time_s > 0:
            t.world.release(1)
            released.append(state.time_s)

    s = run_mission(m, t, on_tick=on_tick)
    ev = [e for e in m.events if e.kind == "detached"]
    assert ev and ev[0].vessel == "asv2"
    limit = cfg.mission.detach_distance_m
    assert f"limit {limit:g} m" in ev[0].text
    if degraded:
        assert s["success"], s["failure"]
        assert "asv2" in s["manipulation"]["dropped"]
        assert any(e.kind == "degraded" and e.vessel == "asv2" for e in m.events)
    else:
        assert s["phase"] == "failed" and "detached" in s["failure"] and "asv2" in s["failure"]
    # stopped safely at the end either way: zero thrust and HOLD for everyone
    t.advance(0.5)
    assert all(ap.mode == 4 for ap in t.autopilots)


def test_a_tracker_that_disagrees_with_the_latched_vessels_stops_the_mission() -> None:
    """A spoofed (or failing) tracker reporting the object on the target mid-move: the pose
    fused from the latched vessels says otherwise, and the mission stops safely instead of
    reporting success with the object metres away."""
    from gcs.vessel import FleetState, ObjectState

    cfg = load_config(PAPER_CONFIG)
    target = np.array(cfg.mission.waypoints_world[-1], float)

    class SpoofedTracker(RecordingTransport):
        spoof = False

        def observe(self) -> FleetState:
            s = super().observe()
            if not self.spoof or s.object is None:
                return s
            fake = ObjectState(s.time_s, target.copy(), np.zeros(3), source="tracker")
            return FleetState(s.time_s, s.vessels, fake)

    m = Mission(cfg)
    t = SpoofedTracker(cfg)

    def on_tick(mission, state, _c) -> None:
        if mission.phase == "manipulate" and not t.spoof:
            t.spoof = True

    s = run_mission(m, t, on_tick=on_tick)
    assert s["phase"] == "failed" and "tracker disagrees" in s["failure"], s["failure"]
    far = float(np.hypot(*(t.world.object_pose[:2] - target[:2])))
    assert far > 1.0  # it really was metres away
    assert any(e.kind == "tracker" for e in m.events)


def test_a_free_boat_found_out_of_guided_is_put_back_into_guided() -> None:
    """A free boat in MANUAL ignores every velocity setpoint (here: switched by someone mid
    engagement); the mission sees the mode in the telemetry and asks for GUIDED again."""
    cfg = load_config(PAPER_CONFIG)
    m = Mission(cfg)
    t = RecordingTransport(cfg)
    switched = []

    def on_tick(mission, state, _c) -> None:
        if mission.phase == "engage" and not switched and state.time_s > 5.0:
            t.autopilots[0].command_set_mode(0, t.world.time_s)  # MANUAL, behind its back
            switched.append(state.time_s)

    s = run_mission(m, t, on_tick=on_tick)
    assert switched and s["success"], s["failure"]
    from gcs.vessel import ModeCommand
    asked = [tt for tt, i, c, _ in t.sent
             if i == 0 and isinstance(c, ModeCommand) and c.mode == "GUIDED"
             and tt > switched[0]]
    assert asked, "GUIDED was not requested again"
