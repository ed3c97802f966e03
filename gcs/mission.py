"""The mission: one phase machine, one code path for every transport.

``Mission.step(state) -> commands`` is called once per control period with the latest
:class:`~gcs.vessel.FleetState`; it knows nothing of sockets or simulated worlds.

Phases::

    connect -> prepare -> plan -> engage -> manipulate -> hold -> done
                                    (any) -> failed      (operator) -> aborted

- connect: every vessel's pose known and link healthy, the object's pose known;
- prepare: GUIDED and armed (requests re-sent until the state shows them; refusals are
  reported with the autopilot's own STATUSTEXT);
- plan: attachment poses from the pose generator, eq. (5);
- engage: the engagement controller's velocity setpoints; a latch request when a vessel is
  in capture tolerance (NOTES P13); a latched vessel goes to MANUAL with zero thrust;
- manipulate: PD demand (eq. 7) -> allocator (eqs. 7-8 or the exact one) -> thrust;
  waypoints in turn; a new goal may be set at any time and keeps vessels latched;
- hold: the object inside tolerance *and at rest* (speed and turn rate within
  ``settle_speed_mps`` / ``settle_yaw_rate_radps``) at the last waypoint; keep controlling
  until it has stayed so ``settle_hold_s``; then done: zero thrust, HOLD.

Faults while the object is being moved (manipulate, hold):

- degraded mode (``mission.degraded_mode``): a latched vessel that goes silent (the
  transport's ``gcs.link_timeout_s`` of mission time), disarms, leaves MANUAL or reboots is
  dropped from J and the others carry on while their J keeps rank 3 (every thruster pushes
  both ways, so rank 3 is enough to reach any goal); one that comes back (link healthy,
  armed, MANUAL, gripper closed, on its attachment point) rejoins. A rebooted vessel's
  gripper has opened: it never rejoins.
- braking: any stop while the object moves (a failure, too few vessels left, the operator)
  first brakes the object (PD on zero velocity, eq. 7 with the pose terms off, through the
  same allocator and limits) until it is at rest or ``mission.brake_timeout_s`` has passed;
  then zero thrust and HOLD. The summary says how far it coasted meanwhile.

Its parts: the phases and their transitions (:mod:`gcs.mission_phase`), the object-pose
estimator (:mod:`gcs.mission_estimator`), the safety monitor (:mod:`gcs.mission_safety`),
the control laws (:mod:`gcs.mission_control`), the docking phases
(:mod:`gcs.mission_docking`), the manipulation and braking phases
(:mod:`gcs.mission_manipulation`) and the typed summary (:mod:`gcs.mission_summary`); this
class runs the phases over them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from asv_interface.config import MissionConfig
from controllers.attachment import AttachmentResult
from controllers.contact_scoring import prepare_pair_search
from controllers.engagement import Planner, plan_now
from controllers.manipulation import PdGains
from gcs.geometry_monitor import observe_state_geometry
from gcs.history import EventLog, LogRow, ManipRow, MissionLog  # noqa: F401 (re-exported)
from gcs.mission_docking import TELEMETRY_POSITION_RESOLUTION_M, DockingPhases
from gcs.mission_estimator import FleetBook, ObjectEstimator, sanitised
from gcs.mission_manipulation import ManipulationPhases
from gcs.mission_phase import FINISHED, MOVING, Phase
from gcs.mission_safety import SafetyMonitor
from gcs.mission_summary import (
    EngagementSummary,
    ManipulationSummary,
    MissionSummary,
    PoseGenerationSummary,
    failed_checks,
)
from gcs.vessel import (
    MODE_HOLD,
    AddressedCommand,
    FleetState,
    ModeCommand,
    ObjectState,
    ThrustCommand,
)

REQUEST_RETRY_S = 1.0
_UNKNOWN_POSE = np.full(3, np.nan)  # a vessel's row in _vessel_poses when its pose is unknown
LATCH_RACE_WINDOW_S = 3.0  # mission s: over a busy sped-up link the ACK takes a while
DOCKING = frozenset({Phase.PREPARE, Phase.PLAN, Phase.ENGAGE})  # the object taken at rest

PhaseHandler = Callable[[FleetState, "ObjectState | None"], list[AddressedCommand]]


@dataclass
class MissionEvent:
    time_s: float
    kind: str
    text: str
    vessel: str | None = None


class Mission(DockingPhases, ManipulationPhases):
    """The ground station's mission logic (pure: no I/O, no clock of its own)."""

    def __init__(self, cfg: MissionConfig) -> None:
        self.cfg = cfg
        self.n = len(cfg.vessels)
        prepare_pair_search(self.n)  # the geometry monitor's imports before the first tick
        self.phase: Phase = Phase.CONNECT
        self.phase_started_s: float | None = None
        self.events: EventLog[MissionEvent] = EventLog()  # bounded; all in the MCAP
        self.log = MissionLog()
        self.waypoints: list[np.ndarray] = [np.array(w, float) for w in cfg.mission.waypoints_world]
        self.waypoint_index = 0
        self.attachment: AttachmentResult | None = None
        self.initial_phantom_poses: np.ndarray | None = None
        self.attachment_body: np.ndarray | None = None  # planned (n, 3)
        self.book = FleetBook([None] * self.n)  # latched_body (measured at latch), dropped
        self.latch_time_s: list[float | None] = [None] * self.n
        self._latch_refused: list[bool] = [False] * self.n
        self._latch_seen_s: list[float | None] = [None] * self.n  # when each latch was counted
        self.engage_started_s: float | None = None
        self.manip_started_s: float | None = None
        self.settled_since_s: float | None = None
        self.settle_time_s: float | None = None
        self.failure: str | None = None
        self._engagement: Any = None
        # makes the docking plans: synchronous (ready when asked) unless the runner hands
        # the mission a worker (MAVLink: planning off the control tick)
        self.planner: Planner = plan_now
        self._last_request: dict[tuple[int, str], float] = {}
        # vessel index -> when its last GripperCommand was sent (the latch race)
        self._grab_sent_s: dict[int, float] = {}
        self._last_status: list[str] = [""] * self.n
        self._manip_start_time_s: float | None = None
        self._manip_start_pose: np.ndarray | None = None
        self.max_hull_intrusion_m = 0.0
        self.min_vessel_distance_m = math.inf
        self.contact_events = 0
        self._in_contact: set[tuple[int, int]] = set()
        self.max_thrust_ratio = 0.0
        limits = [(v.forward_thrust_limit_n, v.reverse_thrust_limit_n) for v in cfg.vessels]
        self.forward_limit_n = np.array([f for f, _ in limits])
        self.reverse_limit_n = np.array([r for _, r in limits])
        m = cfg.manipulation
        self.gains = PdGains(m.K_p, m.K_v, m.K_ptheta, m.K_vtheta)
        self.start_time_s: float | None = None
        self.estimator = ObjectEstimator(cfg, self.book)
        self.safety = SafetyMonitor(cfg, self.book, self.estimator, self._event)
        self._tick_object: ObjectState | None = None
        self._handlers: dict[Phase, PhaseHandler] = self._phase_handlers()

    def _phase_handlers(self) -> dict[Phase, PhaseHandler]:
        """The dispatch table: each phase's handler (a subclass may add or replace some)."""
        return {
            Phase.CONNECT: self._phase_connect,
            Phase.PREPARE: self._phase_prepare,
            Phase.PLAN: self._phase_plan,
            Phase.ENGAGE: self._phase_engage,
            Phase.MANIPULATE: self._phase_manipulate,
            Phase.HOLD: self._phase_manipulate,
            Phase.BRAKING: self._phase_braking,
        }

    # --- state shared with the estimator and the safety monitor ---------------------------
    @property
    def latched_body(self) -> list[np.ndarray | None]:
        """Each vessel's attachment pose measured at latch (body frame; None: not latched)."""
        return self.book.latched_body

    @latched_body.setter
    def latched_body(self, value: list[np.ndarray | None]) -> None:
        self.book.latched_body = list(value)

    @property
    def dropped(self) -> dict[int, str]:
        """Degraded mode: vessel index -> why it is out of J (silent, disarmed, rebooted ...)."""
        return self.book.dropped

    @property
    def safe_stop(self) -> dict[str, Any] | None:
        return self.safety.safe_stop

    @property
    def _last_object(self) -> ObjectState | None:
        return self.estimator.last_object

    # --- public ---------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.phase in FINISHED

    @property
    def target_pose(self) -> np.ndarray:
        return self.waypoints[self.waypoint_index]

    def set_goal(self, waypoints_world: list[np.ndarray], time_s: float | None = None) -> None:
        """A new goal (one or more object poses) while the mission runs; vessels stay latched."""
        if not waypoints_world:
            raise ValueError("a goal needs at least one pose")
        self.waypoints = [np.array(w, dtype=float) for w in waypoints_world]
        self.waypoint_index = 0
        self.settled_since_s = None
        self.settle_time_s = None
        t = time_s if time_s is not None else (self.log.last_time_s or 0.0)
        self._event(t, "goal", f"new goal: {len(self.waypoints)} waypoint(s), last "
                    f"{np.round(self.waypoints[-1], 3).tolist()}")
        if self.phase in MOVING:
            # settle time and overshoot refer to the newest goal
            self._set_phase(Phase.MANIPULATE, t)
            self.manip_started_s = t
            self._manip_start_pose = None
            self.log.overshoot_m = None

    def engagement_stages(self) -> dict[int, str]:
        """Each vessel's engagement state while engaging ("approaching", "backing_off" ...)."""
        if self._engagement is None or self.phase != Phase.ENGAGE:
            return {}
        return dict(enumerate(self._engagement.status))

    def reject_goal(self, time_s: float, reason: str) -> None:
        self._event(time_s, "goal_rejected", f"goal rejected: {reason}")

    def abort(self, time_s: float, reason: str, state: FleetState | None = None,
              ) -> list[AddressedCommand]:
        """Operator stop: zero thrust and HOLD for every vessel (grippers stay as they are).

        With ``state`` (the runner's loop, still ticking) a moving object is braked first:
        call again each tick until :attr:`finished`. Without it (an exception, a crash
        path): stop at once. A finished mission stays as it ended (its phase and failure
        are kept): the commands are the safe ones again."""
        if self.finished:
            return self._safe_commands()
        state = sanitised(state) if state is not None else None
        if self.phase == Phase.BRAKING and state is not None:
            return self.step(state)
        if state is not None and self.phase in MOVING:
            return self._begin_stop(state, Phase.ABORTED, reason)
        self.failure = reason
        self._set_phase(Phase.ABORTED, time_s)
        return self._safe_commands()

    def step(self, state: FleetState) -> list[AddressedCommand]:
        """One control period: observe ``state``, run the phase's handler, log the tick."""
        state = sanitised(state)
        t = state.time_s
        if self.start_time_s is None:
            self.start_time_s = t
        if self.phase_started_s is None:
            self.phase_started_s = t
        self._note_status_texts(state)
        self.safety.note_reboots(state, self.phase)
        self._note_latches(state)
        obj = self.estimator.estimate(state, docking=self.phase in DOCKING)
        self._tick_object = obj
        self.estimator.note_round_trip(state)
        self._observe_geometry(state, obj)
        if self.finished:
            return []
        if self.phase != Phase.BRAKING:  # braking is the way out: it is never cut short
            reason = (self.safety.over_time(t, self.start_time_s, self.phase)
                      or self.safety.lost_vessels(state, self.phase))
            if reason:
                return self._fail(t, reason, state)
        commands = self._handlers[self.phase](state, obj)
        self._log(state, obj)
        return commands

    # --- stopping: at once, or braking first -------------------------------------------------
    def _fail(self, t: float, reason: str, state: FleetState | None = None,
              ) -> list[AddressedCommand]:
        """Stop the mission: at once, or (``state`` given, the object moving) after braking."""
        if state is not None and self.phase in MOVING:
            self._event(t, "failed", reason)
            return self._begin_stop(state, Phase.FAILED, reason)
        self.failure = reason
        self._event(t, "failed", reason)
        self._set_phase(Phase.FAILED, t)
        return self._safe_commands()

    # --- pieces ---------------------------------------------------------------------------
    def _fresh_tracker(self, state: FleetState) -> ObjectState | None:
        return self.estimator.fresh_tracker(state)

    def _observe_geometry(self, state: FleetState, obj: ObjectState | None) -> None:
        """Hull intrusion and vessel spacing as the ground station sees them
        (:func:`gcs.geometry_monitor.observe_state_geometry`): a dropped vessel is no longer
        steered by the mission, and a boat on the hull surface just after its grab was sent
        is the gripper snapping it on, not an intrusion."""
        if obj is None:
            return
        g, self._in_contact = observe_state_geometry(
            self.cfg.object.hull, obj.pose_world, state, self._vessel_poses(state),
            set(self.dropped), self._grab_sent_s, LATCH_RACE_WINDOW_S,
            self.cfg.engagement.contact_distance_m, TELEMETRY_POSITION_RESOLUTION_M,
            self._in_contact)
        self.max_hull_intrusion_m = max(self.max_hull_intrusion_m, g.max_intrusion_m)
        self.min_vessel_distance_m = min(self.min_vessel_distance_m, g.min_distance_m)
        self.contact_events += g.new_contacts

    def _vessel_poses(self, state: FleetState) -> np.ndarray:
        """(n, 3): each vessel's pose, a row of NaN where unknown (a fresh array)."""
        unknown = _UNKNOWN_POSE
        rows = [unknown if v.pose_world is None else v.pose_world for v in state.vessels]
        if not rows:
            return np.array(rows)
        return np.concatenate(rows).reshape(len(rows), -1)

    def _request(self, t: float, i: int, cmd: Any, retry_s: float = REQUEST_RETRY_S,
                 ) -> list[AddressedCommand]:
        key = (i, type(cmd).__name__)
        last = self._last_request.get(key)
        if last is not None and t - last < retry_s:
            return []
        self._last_request[key] = t
        if key[1] == "GripperCommand":
            self._grab_sent_s[i] = t  # the geometry monitor's latch race
        return [(i, cmd)]

    def _safe_commands(self) -> list[AddressedCommand]:
        cmds: list[AddressedCommand] = []
        for i in range(self.n):
            cmds.append((i, ThrustCommand(0.0)))
            cmds.append((i, ModeCommand(MODE_HOLD)))
        return cmds

    def _set_phase(self, phase: Phase | str, t: float) -> None:
        phase = Phase(phase)
        if phase != self.phase:
            self._event(t, "phase", f"{self.phase} -> {phase}")
            self.phase = phase
            self.phase_started_s = t

    def _event(self, t: float, kind: str, text: str, vessel: str | None = None) -> None:
        self.events.append(MissionEvent(t, kind, text, vessel))

    def _note_status_texts(self, state: FleetState) -> None:
        for v in state.vessels:
            if v.status_text and v.status_text != self._last_status[v.index]:
                self._last_status[v.index] = v.status_text
                self._event(state.time_s, "statustext", v.status_text, v.name)

    def _log(self, state: FleetState, obj: ObjectState | None) -> None:
        pose = obj.pose_world.copy() if obj is not None else np.full(3, np.nan)
        self.log.add_tick(LogRow(state.time_s, str(self.phase), pose,
                                 self._vessel_poses(state), self.target_pose.copy()))
        start = self._manip_start_pose
        if (start is not None and np.all(np.isfinite(pose))
                and state.time_s >= (self._manip_start_time_s or -math.inf)):
            # the summary's overshoot, as a running value: past the target along the
            # manipulation's start -> final waypoint line
            axis = self.waypoints[-1][:2] - start[:2]
            norm = float(np.linalg.norm(axis))
            if norm >= 1e-9:
                axis /= norm
                self.log.note_overshoot(float((pose[:2] - self.waypoints[-1][:2]) @ axis))

    # --- results --------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """The summary contract (issue 2): pose_generation, engagement, manipulation, success."""
        return self.typed_summary().to_dict()

    def typed_summary(self) -> MissionSummary:
        """The summary as dataclasses (:mod:`gcs.mission_summary`)."""
        c = self.cfg
        pg = PoseGenerationSummary.build(c, self.attachment, self.initial_phantom_poses)
        eng = EngagementSummary.build(c.engagement.method, self.latched_body, self.latch_time_s,
                                      self.max_hull_intrusion_m, self.min_vessel_distance_m,
                                      self.contact_events)
        manip = ManipulationSummary.build(
            c, self.log, self.waypoints[-1], self.settle_time_s,
            manipulated=self._manip_start_pose is not None,
            max_thrust_ratio=self.max_thrust_ratio, last_object=self.estimator.last_object,
            dropped=self.dropped, safe_stop=self.safe_stop)
        phase = str(self.phase)
        return MissionSummary(pg, eng, manip, phase, self.failure,
                              failed_checks(c, phase, pg, eng, manip))
