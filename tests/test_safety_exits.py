"""Every way the mission stops on its own leaves the boats safe and says why (issue 13)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from asv_interface.config import load_config
from gcs.mission import Mission
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from gcs.vessel import FleetState
from tests.conftest import PAPER_CONFIG

pytestmark = pytest.mark.integration


HOLD = 4


@pytest.fixture
def cfg():
    return load_config(PAPER_CONFIG)


def _all_safe(t: InProcessTransport) -> bool:
    t.advance(0.2)
    return all(ap.mode == HOLD for ap in t.autopilots) and all(
        t.world.vessel_thrust(i) == 0.0 for i in range(len(t.autopilots)))


def test_max_duration_stops_the_mission(cfg) -> None:
    cfg = replace(cfg, mission=replace(cfg.mission, max_duration_s=8.0))
    t = InProcessTransport(cfg)
    s = run_mission(Mission(cfg), t)
    assert s["phase"] == "failed" and "max_duration_s = 8 s in phase engage" in s["failure"]
    assert _all_safe(t)


def test_no_telemetry_within_the_connect_timeout_stops_the_mission(cfg) -> None:
    cfg = replace(cfg, gcs=replace(cfg.gcs, arm_timeout_s=2.0))

    class Silent(InProcessTransport):
        def observe(self) -> FleetState:
            s = super().observe()
            return FleetState(s.time_s, tuple(replace(v, pose_world=None) for v in s.vessels),
                              None)

    t = Silent(cfg)
    s = run_mission(Mission(cfg), t)
    assert s["phase"] == "failed"
    assert s["failure"].startswith("no telemetry from: asv1, asv2, asv3, asv4, object tracker")


def test_a_latched_vessel_leaving_manual_stops_it_without_degraded_mode(cfg) -> None:
    cfg = replace(cfg, mission=replace(cfg.mission, degraded_mode=False))
    t = InProcessTransport(cfg)

    def on_tick(m: Mission, state: FleetState, _c) -> None:
        if m.phase == "manipulate" and state.time_s - m.manip_started_s > 1.0:
            t.autopilots[2].command_set_mode(HOLD, state.time_s)  # a pilot's switch

    s = run_mission(Mission(cfg), t, on_tick=on_tick)
    assert s["phase"] == "failed" and "left MANUAL while moving the object: asv3 (HOLD)" \
        in s["failure"]
    assert s["manipulation"]["safe_stop"] is not None  # braked first
    assert _all_safe(t)


def test_an_exception_in_the_loop_leaves_the_boats_safe_and_the_summary_incomplete(cfg) -> None:
    class Broken(InProcessTransport):
        calls = 0

        def apply(self, commands) -> None:
            self.calls += 1
            if self.calls == 300:
                raise RuntimeError("radio driver crashed")
            super().apply(commands)

    t = Broken(cfg)
    m = Mission(cfg)
    with pytest.raises(RuntimeError, match="radio driver crashed"):
        run_mission(m, t)
    assert m.phase == "aborted" and "radio driver crashed" in (m.failure or "")
    assert t.closed and _all_safe(t)
