"""A grab that lands late (in process, deterministic): the netem mission's hull intrusion.

Behind a lossy link (tests/test_netem.py: 20 % loss, 100 ms each way) the MAVLink channel
sends a grab and, its command or ACK lost, resends it only after its command timeout
(1.5 s); the mission's repeated requests meanwhile are the same pending job. So a grab can
land seconds after the boat was in capture tolerance, wherever the boat then is: the
simulated gripper snaps it onto the hull up to the capture distance from the hull, the
ground station finds it too far from its attachment point and releases it there, on the
hull - and its pass used to steer it on through the hull towards its stop point
(0.044-0.114 m in the netem runs, the mission failed). Here that grab is held back as the
channel would, for one boat; no boat may go into the hull, by the ground station's
monitor nor by the simulator's true poses.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import pytest

from asv_interface.config import MissionConfig, load_config
from gcs.mission import Mission
from gcs.mission_phase import Phase
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from gcs.vessel import AddressedCommand, FleetState, GripperCommand
from tests.conftest import PAPER_CONFIG

pytestmark = pytest.mark.integration


class LateGrabs(InProcessTransport):
    """The in-process fleet (100 ms each way) whose grabs for ``victim`` land ``delay_s``
    after they were first asked for, one at a time (the requests repeated while one is in
    flight are dropped, as the MAVLink channel drops a job equal to a pending one)."""

    def __init__(self, cfg: MissionConfig, victim: int, delay_s: float) -> None:
        super().__init__(cfg, command_latency_s=0.1, telemetry_latency_s=0.1)
        self.victim, self.delay_s = victim, delay_s
        self.in_flight_until: float | None = None
        self.late_grabs = 0

    def apply(self, commands: Sequence[AddressedCommand]) -> None:
        t = self.world.time_s
        out = []
        for i, cmd in commands:
            if i == self.victim and isinstance(cmd, GripperCommand) and cmd.grab:
                if self.in_flight_until is None:
                    self.in_flight_until = t + self.delay_s
                continue
            out.append((i, cmd))
        if self.in_flight_until is not None and t >= self.in_flight_until:
            out.append((self.victim, GripperCommand(True)))
            self.in_flight_until = None
            self.late_grabs += 1
        super().apply(out)


def test_a_boat_snapped_onto_the_hull_by_a_late_grab_is_not_driven_through_it() -> None:
    cfg = load_config(PAPER_CONFIG)
    t = LateGrabs(cfg, victim=3, delay_s=2.5)
    m = Mission(cfg)
    docked = threading.Event()

    def on_tick(mission: Mission, _state: FleetState, _cmds: list[AddressedCommand]) -> None:
        if mission.phase == Phase.MANIPULATE:
            docked.set()  # the docking is what this test is about

    s = run_mission(m, t, on_tick=on_tick, stop_event=docked)
    # the scenario happened: a late grab snapped asv4 on away from its attachment point
    refused = [e for e in m.events if e.vessel == "asv4" and "not counted as latched" in e.text]
    assert refused, [e.text for e in m.events if e.vessel == "asv4"]
    assert t.late_grabs >= 2  # the refused one and the one that held
    eng = s["engagement"]
    assert all(eng["latched"]), eng
    assert eng["max_hull_intrusion_m"] <= 0.0, eng
    # the truth agrees: no boat was inside the hull (the monitor is not hiding one)
    assert t.world.stats.max_hull_intrusion_m <= 0.0
