"""Faults while the object moves, in-process (fast, deterministic): a dead radio, a reboot,
a stop that brakes the object first, and "done" meaning at rest.

The same faults over real sockets and processes: tests/test_faults_udp.py.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from asv_interface.config import load_config
from gcs.mission import Mission
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from gcs.vessel import FleetState, VesselState
from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = pytest.mark.integration


FIVE_BOATS = ROOT / "configs" / "five_boats.toml"


class FaultyFleet(InProcessTransport):
    """The in-process fleet with one vessel's radio dying (``kill``) or its autopilot
    rebooting (``reboot``) at ``fault_at_s`` of mission time. A dead radio: its commands and
    the GCS heartbeats no longer reach it (its RC override lapses after RC_OVERRIDE_TIME, its
    GCS failsafe puts it in HOLD) and the ground station hears nothing (its last state,
    ageing). A reboot: silent for ``boot_s``, then back MANUAL, disarmed, gripper open."""

    def __init__(self, cfg, victim: int, kind: str, **kw) -> None:
        super().__init__(cfg, **kw)
        self.victim, self.kind = victim, kind
        self.fault_at_s: float | None = None
        self.boot_s = 2.0
        self._frozen: VesselState | None = None
        self._rebooted = False
        ap = self.autopilots[victim]
        real_heartbeat = ap.gcs_heartbeat
        ap.gcs_heartbeat = lambda sysid, t: None if self._dead(t) else real_heartbeat(sysid, t)

    def _dead(self, t: float) -> bool:
        if self.fault_at_s is None or t < self.fault_at_s:
            return False
        return self.kind == "kill" or t < self.fault_at_s + self.boot_s

    def _apply_now(self, commands) -> None:
        t = self.world.time_s
        super()._apply_now([(i, c) for i, c in commands if i != self.victim or not self._dead(t)])

    def advance(self, period_s: float) -> None:
        t = self.world.time_s
        if (self.kind == "reboot" and not self._rebooted and self.fault_at_s is not None
                and t >= self.fault_at_s):
            self._rebooted = True  # the autopilot restarts: motors off, gripper servo opens
            i = self.victim
            self.world.release(i)
            self._gripper_closed[i] = False
            self.autopilots[i].command_arm(False, True, t)
            self.autopilots[i].command_set_mode(0, t)
        super().advance(period_s)

    def observe(self) -> FleetState:
        s = super().observe()
        t = s.time_s
        if self.fault_at_s is None or t < self.fault_at_s:
            return s
        i = self.victim
        v = s.vessels[i]
        if self._dead(t):
            if self._frozen is None:
                self._frozen = v
            age = t - self.fault_at_s
            v = replace(self._frozen, time_s=t, telemetry_age_s=age,
                        link_healthy=age <= self.cfg.gcs.link_timeout_s)
        elif self.kind == "reboot":
            v = replace(v, boot_count=1)
        return FleetState(t, tuple(v if k == i else s.vessels[k] for k in range(len(s.vessels))),
                          s.object)


def _fault_in_manipulation(t: FaultyFleet, after_s: float):
    def on_tick(m: Mission, state: FleetState, _c) -> None:
        if m.phase == "manipulate" and t.fault_at_s is None:
            t.fault_at_s = state.time_s + after_s
    return on_tick


def test_five_vessels_one_radio_dead_mid_move_finish_with_four() -> None:
    cfg = load_config(FIVE_BOATS)
    t = FaultyFleet(cfg, victim=4, kind="kill")
    m = Mission(cfg)
    s = run_mission(m, t, on_tick=_fault_in_manipulation(t, 2.0))
    assert s["success"], s["failure"]
    assert list(s["manipulation"]["dropped"]) == ["asv5"]
    dropped = [e for e in m.events if e.kind == "degraded"]
    assert len(dropped) == 1 and "asv5" in dropped[0].text
    assert "carrying on with 4" in dropped[0].text
    # dropped once the link timeout (mission time) has passed, not before
    assert dropped[0].time_s - t.fault_at_s == pytest.approx(cfg.gcs.link_timeout_s, abs=0.11)
    goal = cfg.mission.waypoints_world[-1]
    pose = t.world.object_pose
    assert np.hypot(*(pose[:2] - goal[:2])) <= cfg.mission.settle_position_m
    # the dead boat's last thrust lapsed with its RC override; the others got it there
    assert t.world.vessel_thrust(4) == 0.0


def test_a_lost_vessel_that_leaves_j_without_rank_3_brakes_the_object_and_stops() -> None:
    cfg = load_config(PAPER_CONFIG)  # 4 vessels: losing 2 leaves rank 2 at most
    cfg = replace(cfg, vessels=cfg.vessels)

    class TwoDead(FaultyFleet):
        def observe(self) -> FleetState:
            s = super().observe()
            if self.fault_at_s is None or s.time_s < self.fault_at_s:
                return s
            vs = list(s.vessels)
            vs[0] = replace(vs[0], link_healthy=False, telemetry_age_s=9.0)
            return FleetState(s.time_s, tuple(vs), s.object)

    t = TwoDead(cfg, victim=1, kind="kill")
    m = Mission(cfg)
    s = run_mission(m, t, on_tick=_fault_in_manipulation(t, 2.0))
    assert s["phase"] == "failed" and "too few vessels left" in s["failure"]
    stop = s["manipulation"]["safe_stop"]
    assert stop is not None and stop["coast_m"] is not None


@pytest.mark.parametrize("brake", [True, False])
def test_a_stop_while_moving_brakes_the_object_to_rest_first(brake: bool) -> None:
    """A failure mid-move (here a dead radio without degraded mode): the others brake the
    object before zero thrust and HOLD. Without braking it coasts on at speed."""
    cfg = load_config(PAPER_CONFIG)
    cfg = replace(cfg, mission=replace(cfg.mission, degraded_mode=False,
                                       brake_timeout_s=20.0 if brake else 0.0))
    t = FaultyFleet(cfg, victim=1, kind="kill")
    m = Mission(cfg)
    s = run_mission(m, t, on_tick=_fault_in_manipulation(t, 1.0))
    assert s["phase"] == "failed" and "link lost: asv2" in s["failure"]
    speed = float(np.hypot(*t.world.object_velocity[:2]))
    if brake:
        stop = s["manipulation"]["safe_stop"]
        assert stop["ended"] == "at rest", stop
        assert speed <= cfg.mission.settle_speed_mps
        kinds = [e.kind for e in m.events]
        assert kinds.index("braking") < kinds.index("stopped")
    else:
        assert s["manipulation"]["safe_stop"] is None
        assert speed > 3 * cfg.mission.settle_speed_mps  # it would have coasted


def test_a_rebooted_latched_vessel_is_detected_at_once_and_never_rejoins() -> None:
    cfg = load_config(FIVE_BOATS)
    t = FaultyFleet(cfg, victim=2, kind="reboot")
    m = Mission(cfg)
    s = run_mission(m, t, on_tick=_fault_in_manipulation(t, 2.0))
    back = t.fault_at_s + t.boot_s
    reboot = [e for e in m.events if e.kind == "rebooted"]
    assert reboot and reboot[0].vessel == "asv3"
    # detected on the first telemetry after it came back (within one tick), not later
    assert back - 1e-9 <= reboot[0].time_s <= back + cfg.mission.control_period_s + 1e-9
    assert "asv3" in s["manipulation"]["dropped"]
    assert not any(e.kind == "rejoined" for e in m.events)
    assert s["success"], s["failure"]


def test_a_vessel_silent_for_a_while_rejoins_when_it_is_back_in_place() -> None:
    cfg = load_config(FIVE_BOATS)

    class Outage(FaultyFleet):
        def _dead(self, t: float) -> bool:  # the radio is back after 2.5 s
            return self.fault_at_s is not None and self.fault_at_s <= t < self.fault_at_s + 2.5

        def observe(self) -> FleetState:
            s = super().observe()
            if not self._dead(s.time_s):
                self._frozen = None
            return s

    t = Outage(cfg, victim=0, kind="kill")
    m = Mission(cfg)
    s = run_mission(m, t, on_tick=_fault_in_manipulation(t, 1.0))
    kinds = [e.kind for e in m.events if e.vessel == "asv1"]
    assert "degraded" in kinds and "rejoined" in kinds
    assert s["success"], s["failure"]
    assert s["manipulation"]["dropped"] == {}


def test_done_means_at_rest_with_a_slow_link() -> None:
    """With 100 ms each way the object swings through the goal; "done" waits until it has
    stopped there (it used to report success at the moment the pose was in tolerance)."""
    cfg = load_config(PAPER_CONFIG)
    t = InProcessTransport(cfg, command_latency_s=0.1, telemetry_latency_s=0.1)
    m = Mission(cfg)
    s = run_mission(m, t)
    assert s["success"], s["failure"]
    speed = float(np.hypot(*t.world.object_velocity[:2]))
    assert speed <= cfg.mission.settle_speed_mps
    assert s["manipulation"]["final_speed_mps"] <= cfg.mission.settle_speed_mps
    # and it stays there with the thrust off: it was at rest, not passing through
    for _ in range(100):
        t.advance(0.05)
    goal = cfg.mission.waypoints_world[-1]
    assert np.hypot(*(t.world.object_pose[:2] - goal[:2])) <= cfg.mission.settle_position_m


def test_without_the_predictor_the_slow_link_never_comes_to_rest() -> None:
    """The reason for ``manipulation.latency_compensation``: with 0.2 s round trip the PD
    of eq. (7) with K_v = 10 limit-cycles (K_v x delay > pi / 2) and is never at rest; the
    mission says so instead of reporting success mid-swing."""
    cfg = load_config(PAPER_CONFIG)
    cfg = replace(cfg, mission=replace(cfg.mission, max_duration_s=100.0),
                  manipulation=replace(cfg.manipulation, latency_compensation=False))
    t = InProcessTransport(cfg, command_latency_s=0.1, telemetry_latency_s=0.1)
    s = run_mission(Mission(cfg), t)
    assert not s["success"] and "max_duration_s" in s["failure"]
    assert s["manipulation"]["safe_stop"] is not None  # braked before the stop


def test_a_gripper_servo_that_shows_release_drops_the_vessel_within_a_second() -> None:
    """The ground station's belief "latched" (from its own ACKed grab) is checked against
    the gripper servo's output in telemetry every tick: a release it did not send (a
    stranger's DO_GRIPPER, a pilot, a servo reset) drops the vessel at once, long before it
    has drifted far enough for the attachment-point check."""
    cfg = load_config(FIVE_BOATS)
    t = InProcessTransport(cfg)
    released: list[float] = []

    def on_tick(m: Mission, state: FleetState, _c) -> None:
        if m.phase == "manipulate" and not released and state.time_s - m.manip_started_s > 2:
            t.autopilots[1].command_gripper(False, state.time_s)  # not through the GCS
            released.append(state.time_s)
        if released:
            assert state.vessels[1].latched  # the GCS's ACK belief is unchanged ...

    m = Mission(cfg)
    s = run_mission(m, t, on_tick=on_tick)
    ev = [e for e in m.events if e.kind == "degraded" and e.vessel == "asv2"]
    assert ev and "gripper servo at release" in ev[0].text  # ... the servo tells the truth
    assert ev[0].time_s - released[0] <= 1.0 + 2 * cfg.mission.control_period_s
    assert s["success"], s["failure"]


def test_the_simulated_gripper_servo_follows_grab_release_and_boot() -> None:
    cfg = load_config(PAPER_CONFIG)
    t = InProcessTransport(cfg)
    ap = t.autopilots[0]
    assert ap.gripper_servo() == (9, 1100)  # released at boot
    assert t.observe().vessels[0].gripper_servo_closed is False
    ap.command_gripper(True, 0.0)
    assert ap.gripper_servo() == (9, 1900)
    assert t.observe().vessels[0].gripper_servo_closed is True
    ap.command_gripper(False, 0.0)
    assert t.observe().vessels[0].gripper_servo_closed is False


@pytest.mark.parametrize("poses", [
    [[1.5, 0.0, np.pi]],  # one vessel left: rank 1, J J^T exactly singular
    [[1.5, -1.0, 2.4], [-1.5, 1.0, -2.44]],  # two: rank 2, J J^T nearly singular
])
def test_braking_with_a_rank_deficient_j_is_least_squares_not_a_crash(poses) -> None:
    """Found by the command-path property test: braking with the vessels left after losses
    went through J^T (J J^T)^-1 with J J^T singular (LinAlgError) or nearly so (garbage)."""
    from controllers.allocation import allocate_pinv_scaled, pseudo_inverse
    from controllers.capability import thrust_jacobian

    J = thrust_jacobian(np.array(poses), 1000.0, 1083.0)
    np.testing.assert_allclose(pseudo_inverse(J), np.linalg.pinv(J), atol=1e-12)
    demand = np.array([-0.2, 0.1, 0.05])
    r = allocate_pinv_scaled(J, demand, np.full(len(poses), 500.0), np.full(len(poses), 300.0))
    assert np.all(np.isfinite(r.thrust_n))
    assert np.all(r.thrust_n <= 500.0 + 1e-9) and np.all(r.thrust_n >= -300.0 - 1e-9)
