"""A Hypothesis state machine drives :class:`gcs.mission.Mission` with random-but-typed
telemetry: vessels appearing and disappearing, links flipping, arming, mode changes,
grippers latching and opening, the object jumping or vanishing, non-finite values, time
going backwards or jumping, reboots, new goals and operator stops - and, to reach the
later phases, vessels put on their attachment points and the object on its target.

Invariants after every tick: the mission never raises; every command is addressed to a
vessel of the fleet, finite, and a thrust within that vessel's limits; the phase moves only
along :data:`gcs.mission_phase.ALLOWED_TRANSITIONS`; once finished it stays finished and
sends only safe commands (zero thrust, HOLD); a failed or aborted mission says why.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from asv_interface.config import load_config
from controllers.angles import body_to_world_point
from gcs.mission import Mission
from gcs.mission_phase import ALLOWED_TRANSITIONS, FINISHED, Phase
from gcs.vessel import (
    MODE_GUIDED,
    MODE_HOLD,
    MODE_MANUAL,
    ArmCommand,
    FleetState,
    GripperCommand,
    HeadingSpeedCommand,
    ModeCommand,
    ObjectState,
    ThrustCommand,
    VelocityCommand,
    VesselState,
)
from tests.conftest import PAPER_CONFIG

_BASE = load_config(PAPER_CONFIG)
# a short pose generation and timeouts: the machine reaches every phase within its steps
CFG = dataclasses.replace(
    _BASE,
    attachment=dataclasses.replace(_BASE.attachment, max_iterations=3),
    gcs=dataclasses.replace(_BASE.gcs, arm_timeout_s=5.0),
    engagement=dataclasses.replace(_BASE.engagement, timeout_s=20.0),
    mission=dataclasses.replace(_BASE.mission, max_duration_s=120.0, settle_hold_s=0.5,
                                brake_timeout_s=2.0))
N = len(CFG.vessels)
MODES = (MODE_GUIDED, MODE_MANUAL, MODE_HOLD, "UNKNOWN", "ACRO")
WEIRD = (math.nan, math.inf, -math.inf, 1e300, -1e300)

finite = st.floats(-30.0, 30.0, allow_nan=False)
odd = st.one_of(finite, st.sampled_from(WEIRD))
vessel = st.integers(0, N - 1)
pose = st.tuples(odd, odd, odd).map(lambda p: np.array(p, float))
safe_kinds = (ThrustCommand, ModeCommand)


@settings(max_examples=25, stateful_step_count=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
class MissionMachine(RuleBasedStateMachine):
    @initialize()
    def start(self) -> None:
        self.mission = Mission(CFG)
        self.t = 0.0
        self.vessels = [VesselState(i, v.name, 0.0, np.array(v.start_pose_world, float),
                                    mode=MODE_MANUAL, armed=False)
                        for i, v in enumerate(CFG.vessels)]
        # the tracker: pose, velocity and how old its reading is (None: silent)
        self.object: tuple[np.ndarray, np.ndarray, float] | None = (np.zeros(3), np.zeros(3),
                                                                    0.0)
        self.commands: list = []
        self.was_finished = False

    # --- the telemetry ---------------------------------------------------------------
    def _set(self, i: int, **kw) -> None:
        self.vessels[i] = dataclasses.replace(self.vessels[i], **kw)

    @rule(i=vessel, p=pose)
    def vessel_moves(self, i: int, p: np.ndarray) -> None:
        self._set(i, pose_world=p)

    @rule(i=vessel)
    def vessel_pose_unknown(self, i: int) -> None:
        self._set(i, pose_world=None)

    @rule(i=vessel, healthy=st.booleans(), age=st.floats(0.0, 10.0))
    def link(self, i: int, healthy: bool, age: float) -> None:
        self._set(i, link_healthy=healthy, telemetry_age_s=age)

    @rule(i=vessel, armed=st.booleans())
    def arming(self, i: int, armed: bool) -> None:
        self._set(i, armed=armed)

    @rule(i=vessel, mode=st.sampled_from(MODES))
    def mode(self, i: int, mode: str) -> None:
        self._set(i, mode=mode)

    @rule(i=vessel, latched=st.booleans(), servo=st.sampled_from([None, True, False]))
    def gripper(self, i: int, latched: bool, servo: bool | None) -> None:
        self._set(i, latched=latched, gripper_servo_closed=servo)

    @rule(i=vessel, rtt=st.one_of(st.floats(0.0, 3.0), st.sampled_from(WEIRD)),
          v=st.tuples(odd, odd))
    def link_rtt_and_velocity(self, i: int, rtt: float, v: tuple[float, float]) -> None:
        self._set(i, link_rtt_s=rtt, velocity_world_mps=np.array(v, float))

    @rule(i=vessel, text=st.sampled_from(["", "PreArm: GPS", "Arm: denied"]))
    def status_text(self, i: int, text: str) -> None:
        self._set(i, status_text=text)

    @rule(i=vessel)
    def reboot(self, i: int) -> None:
        v = self.vessels[i]
        self._set(i, boot_count=v.boot_count + 1, armed=False, mode=MODE_MANUAL, latched=False)

    @rule(p=pose, vel=st.tuples(odd, odd, odd), age=st.floats(-1.0, 5.0))
    def object_jumps(self, p: np.ndarray, vel: tuple, age: float) -> None:
        self.object = (p, np.array(vel, float), age)

    @rule()
    def object_lost(self) -> None:
        self.object = None

    # --- helping the mission along ---------------------------------------------------
    @rule()
    def everyone_ready(self) -> None:
        """Every vessel known, heard, GUIDED and armed (what prepare asks for)."""
        for i in range(N):
            p = self.vessels[i].pose_world
            if p is None or not np.all(np.isfinite(p)):
                p = np.array(CFG.vessels[i].start_pose_world, float)
            self._set(i, pose_world=p, link_healthy=True, telemetry_age_s=0.0,
                      mode=MODE_GUIDED, armed=True)
        if self.object is None or not np.all(np.isfinite(self.object[0])):
            self.object = (np.zeros(3), np.zeros(3), 0.0)

    @precondition(lambda self: self.mission.attachment_body is not None)
    @rule(which=st.lists(vessel, min_size=1, max_size=N, unique=True))
    def dock(self, which: list[int]) -> None:
        """Vessels on their attachment points with the gripper closed, MANUAL."""
        obj = self.object[0] if self.object is not None else np.zeros(3)
        if not np.all(np.isfinite(obj)):
            obj = np.zeros(3)
        self.object = (obj.copy(), np.zeros(3), 0.0)
        body = self.mission.attachment_body
        for i in which:
            xy = body_to_world_point(obj, body[i, :2])
            self._set(i, pose_world=np.array([xy[0], xy[1], body[i, 2] + obj[2]]),
                      latched=True, mode=MODE_MANUAL, armed=True, link_healthy=True,
                      telemetry_age_s=0.0, gripper_servo_closed=True)

    @rule()
    def object_on_target(self) -> None:
        self.object = (self.mission.target_pose.copy(), np.zeros(3), 0.0)

    @rule(goal=st.sampled_from([Phase.ENGAGE, Phase.MANIPULATE, Phase.HOLD, Phase.DONE]),
          ticks=st.integers(1, 60))
    def carry_on(self, goal: Phase, ticks: int) -> None:
        """Up to ``ticks`` control periods of a fleet that does its part: heard and known
        while docking, on the attachment points once they are planned, the object on its
        target while it is moved."""
        order = list(Phase)
        for _ in range(ticks):
            m = self.mission
            if m.finished or order.index(m.phase) >= order.index(goal):
                return
            if m.phase in (Phase.CONNECT, Phase.PREPARE, Phase.PLAN):
                self.everyone_ready()
            elif m.phase == Phase.ENGAGE:
                self.dock(list(range(N)))
            elif m.phase in (Phase.MANIPULATE, Phase.HOLD):
                self.object_on_target()
            self.t += CFG.mission.control_period_s
            self._run(self.mission.step)

    @rule(goal=st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=3))
    def new_goal(self, goal: list[tuple[float, float, float]]) -> None:
        self.mission.set_goal([np.array(g) for g in goal], self.t)

    # --- time ---------------------------------------------------------------------------
    def _state(self) -> FleetState:
        vs = tuple(dataclasses.replace(v, time_s=self.t) for v in self.vessels)
        obj = None
        if self.object is not None:
            pose, vel, age = self.object
            obj = ObjectState(self.t - age, pose, vel)
        return FleetState(self.t, vs, obj)

    def _obey(self) -> None:
        """The fleet does as it is told: modes, arming, grippers (not motion)."""
        for i, c in self.commands:
            if isinstance(c, ModeCommand):
                self._set(i, mode=c.mode)
            elif isinstance(c, ArmCommand):
                self._set(i, armed=c.arm)
            elif isinstance(c, GripperCommand):
                self._set(i, latched=c.grab, gripper_servo_closed=c.grab)

    def _run(self, commands_of) -> None:
        m = self.mission
        before = m.phase
        first_event = m.events.total
        self.commands = commands_of(self._state())
        path = [e.text for e in m.events.since(first_event) if e.kind == "phase"]
        phase = before
        for text in path:
            a, b = (Phase(x) for x in text.split(" -> "))
            assert a == phase, (path, before)
            assert b in ALLOWED_TRANSITIONS[a], f"{a} -> {b} is not an allowed transition"
            phase = b
        assert m.phase == phase
        self._check_commands()
        self._obey()

    @rule(dt=st.one_of(st.floats(-2.0, 2.0), st.floats(-2.0, 30.0)))
    def time_jumps(self, dt: float) -> None:
        self.t += dt
        self._run(self.mission.step)

    @rule(ticks=st.integers(1, 40))
    def run_a_while(self, ticks: int) -> None:
        for _ in range(ticks):
            self.t += CFG.mission.control_period_s
            self._run(self.mission.step)

    @rule(with_state=st.booleans(), now=st.integers(0, 3))
    def operator_stop(self, with_state: bool, now: int) -> None:
        if now:  # rarer than the other rules: most missions should get somewhere first
            return
        self._run(lambda s: self.mission.abort(s.time_s, "stopped by the operator",
                                               s if with_state else None))

    # --- invariants ---------------------------------------------------------------------
    def _check_commands(self) -> None:
        for i, c in self.commands:
            assert 0 <= i < N
            v = CFG.vessels[i]
            if isinstance(c, ThrustCommand):
                assert math.isfinite(c.thrust_n)
                assert -v.reverse_thrust_limit_n - 1e-9 <= c.thrust_n <= (
                    v.forward_thrust_limit_n + 1e-9), c
            elif isinstance(c, VelocityCommand):
                assert np.all(np.isfinite(c.velocity_world_mps)), c
            elif isinstance(c, HeadingSpeedCommand):
                assert math.isfinite(c.heading_world_rad) and math.isfinite(c.speed_mps), c
            else:
                assert isinstance(c, ModeCommand | ArmCommand | GripperCommand), c
        if self.was_finished:
            assert all(isinstance(c, safe_kinds) for _, c in self.commands), self.commands
            assert all(c.thrust_n == 0.0 for _, c in self.commands
                       if isinstance(c, ThrustCommand))
            assert all(c.mode == MODE_HOLD for _, c in self.commands
                       if isinstance(c, ModeCommand))

    @invariant()
    def finished_stays_finished(self) -> None:
        m = self.mission
        if self.was_finished:
            assert m.finished
        self.was_finished = m.finished
        assert m.finished == (m.phase in FINISHED)

    @invariant()
    def a_stopped_mission_says_why(self) -> None:
        m = self.mission
        if m.phase in (Phase.FAILED, Phase.ABORTED):
            assert isinstance(m.failure, str) and m.failure

    @invariant()
    def the_summary_can_always_be_built(self) -> None:
        s = self.mission.summary()
        assert s["phase"] == str(self.mission.phase)


TestMission = MissionMachine.TestCase
