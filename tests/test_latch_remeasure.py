"""A latch counted on telemetry from before the grab pulled the boat onto the hull gets its
attachment offset measured again on later telemetry (``gcs.mission_docking``
``_remeasure_latch``), in process and deterministic.

Over MAVLink the gripper's ACK can arrive a few milliseconds before the first position
sampled after the snap: a 10x demo counted asv1's latch on a pose 12 cm off, and when the
tracker went stale for a second the pose fused from the latched vessels moved the object by
those 12 cm, every free vessel re-planned from beside the hull, found no path, and the
mission failed. Here one vessel's telemetry shows it ``SHIFT_M`` from where it is for the
first ticks after its gripper closes.
"""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
import pytest

from asv_interface.config import load_config
from controllers.object_estimate import attachment_pose_from_world
from gcs.mission import Mission
from gcs.mission_docking import LATCH_REMEASURE_M
from gcs.mission_phase import Phase
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from gcs.vessel import AddressedCommand, FleetState
from tests.conftest import PAPER_CONFIG

pytestmark = pytest.mark.integration

SHIFT_M = np.array([0.0, 0.08])  # within the capture tolerance: the latch is counted
PRE_SNAP_TICKS = 2


class PreSnapPose(InProcessTransport):
    """The in-process fleet whose ``victim`` is reported ``SHIFT_M`` off its true position
    for the first ``PRE_SNAP_TICKS`` observations after its gripper closed."""

    def __init__(self, cfg: object, victim: int) -> None:
        super().__init__(cfg)  # type: ignore[arg-type]
        self.victim = victim
        self.shifted = 0

    def observe(self) -> FleetState:
        state = super().observe()
        v = state.vessels[self.victim]
        if not v.latched or self.shifted >= PRE_SNAP_TICKS or v.pose_world is None:
            return state
        self.shifted += 1
        pose = v.pose_world.copy()
        pose[:2] += SHIFT_M
        vessels = list(state.vessels)
        vessels[self.victim] = replace(v, pose_world=pose)
        return FleetState(state.time_s, tuple(vessels), state.object)


def test_a_latch_counted_on_a_pre_snap_pose_is_measured_again() -> None:
    cfg = load_config(PAPER_CONFIG)
    victim = 0
    t = PreSnapPose(cfg, victim)
    m = Mission(cfg)
    docked = threading.Event()

    def on_tick(mission: Mission, _state: FleetState, _cmds: list[AddressedCommand]) -> None:
        if mission.phase == Phase.MANIPULATE:
            docked.set()

    run_mission(m, t, on_tick=on_tick, stop_event=docked)
    assert t.shifted == PRE_SNAP_TICKS  # the scenario happened
    w = t.world
    truth = attachment_pose_from_world(w.object_pose, w.vessel_pose(victim))
    held = m.latched_body[victim]
    assert held is not None
    assert float(np.hypot(*(held[:2] - truth[:2]))) <= LATCH_REMEASURE_M
    assert any("measured again" in e.text for e in m.events if e.vessel == "asv1"), \
        [e.text for e in m.events if e.vessel == "asv1"]
    # the others were counted on true poses and keep the offset measured at their latch
    assert not any("measured again" in e.text for e in m.events if e.vessel != "asv1")
