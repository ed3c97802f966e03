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
"""

from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from asv_interface.config import MissionConfig, MissionSettings
from controllers.allocation import (
    AllocationResult,
    allocate_null_space_redistribution,
    allocate_pinv_scaled,
)
from controllers.angles import body_to_world_point, world_to_body_point, wrap_angle_rad
from controllers.attachment import (
    AttachmentResult,
    CapabilityMeasure,
    generate_attachment_poses,
    initial_phantoms,
    min_pairwise_distance_m,
    poses_from_phantoms,
)
from controllers.capability import ellipsoid_volume, normalised_jacobian, thrust_jacobian
from controllers.engagement import engagement_step, start_engagement
from controllers.kinematics import min_turn_radius_m
from controllers.manipulation import (
    PdGains,
    body_acceleration_demand,
    pd_world_acceleration_demand,
    pose_error_world,
)
from controllers.object_dynamics import predict_object_state
from controllers.object_estimate import (
    attachment_pose_from_world,
    object_pose_from_latched_vessels,
)
from gcs.controller_settings import engagement_config
from gcs.geometry_monitor import observe_fleet_geometry
from gcs.history import EventLog, LogRow, ManipRow, MissionLog  # noqa: F401 (re-exported)
from gcs.vessel import (
    MODE_GUIDED,
    MODE_HOLD,
    MODE_MANUAL,
    AddressedCommand,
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

PHASES = ("connect", "prepare", "plan", "engage", "manipulate", "hold", "braking", "done",
          "failed", "aborted")
REQUEST_RETRY_S = 1.0
OBJECT_STALE_S = 1.0
FUSED_VELOCITY_TIME_CONSTANT_S = 0.15
LATCH_RACE_WINDOW_S = 3.0  # mission s: over a busy sped-up link the ACK takes a while
TELEMETRY_POSITION_RESOLUTION_M = 0.015  # GLOBAL_POSITION_INT: 1e-7 deg ~ 1.1 cm
DETACH_HOLD_S = 2.0  # a latched vessel must be off its attachment point this long ...
DETACH_FRESH_S = 0.5  # ... judged only on telemetry (and a tracker pose) at most this old
MIN_SETPOINT_MPS = 1e-3  # a velocity setpoint slower than this is sent as a heading hold
ACCEL_LOG_LEN = 200  # commands kept for the object predictor (10 s at 20 Hz)
MAX_PREDICTION_S = 1.0  # a longer round trip is predicted over this much only
BRAKE_REST_HOLD_S = 1.0  # braking ends once the object has been at rest this long
SERVO_OPEN_HOLD_S = 1.0  # a latched vessel's gripper servo at release this long: not gripping
MIN_J_SINGULAR_RATIO = 1e-3  # J of the vessels left: sigma_min / sigma_max below this = rank < 3


@dataclass
class MissionEvent:
    time_s: float
    kind: str
    text: str
    vessel: str | None = None


class Mission:
    """The ground station's mission logic (pure: no I/O, no clock of its own)."""

    def __init__(self, cfg: MissionConfig) -> None:
        self.cfg = cfg
        self.n = len(cfg.vessels)
        self.phase = "connect"
        self.phase_started_s: float | None = None
        self.events: EventLog[MissionEvent] = EventLog()  # bounded; all in the MCAP
        self.log = MissionLog()
        self.waypoints: list[np.ndarray] = [np.array(w, float) for w in cfg.mission.waypoints_world]
        self.waypoint_index = 0
        self.attachment: AttachmentResult | None = None
        self.initial_phantom_poses: np.ndarray | None = None
        self.attachment_body: np.ndarray | None = None  # planned (n, 3)
        self.latched_body: list[np.ndarray | None] = [None] * self.n  # measured at latch
        self.latch_time_s: list[float | None] = [None] * self.n
        self._latch_refused: list[bool] = [False] * self.n
        self._off_since: dict[int, float] = {}
        self._tracker_off_since: float | None = None
        self._tracker_ok_since: float | None = None
        self.engage_started_s: float | None = None
        self.manip_started_s: float | None = None
        self.settled_since_s: float | None = None
        self.settle_time_s: float | None = None
        self.failure: str | None = None
        self._engagement = None
        self._last_request: dict[tuple[int, str], float] = {}
        self._last_status: list[str] = [""] * self.n
        self._last_object: ObjectState | None = None
        self._unhealthy_since: dict[int, float] = {}
        self._manip_start_time_s: float | None = None
        self._fused_velocity = np.zeros(3)
        self._prev_fused: tuple[float, np.ndarray] | None = None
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
        # degraded mode: vessel index -> why it is out of J (silent, disarmed, rebooted ...)
        self.dropped: dict[int, str] = {}
        self._boot_seen: list[int] = [0] * self.n
        self._rebooted: set[int] = set()
        # braking before a stop: (final phase, reason), when it began, the pose then
        self._stop_outcome: tuple[str, str] | None = None
        self._brake_start: tuple[float, np.ndarray | None] | None = None
        self._rest_since_s: float | None = None
        # (mission time, object velocity [vx, vy, w]) over the last settle_speed_window_s
        self._velocity_window: collections.deque[tuple[float, np.ndarray]] = \
            collections.deque()
        self._distrust_tracker = False
        self.safe_stop: dict[str, Any] | None = None
        self._tick_object: ObjectState | None = None
        # (time sent, body acceleration J u) of the last commands, for the predictor
        self._accel_log: collections.deque[tuple[float, np.ndarray]] = collections.deque(
            maxlen=ACCEL_LOG_LEN)
        self._rtt_s = 0.0
        self._servo_open_since: dict[int, float] = {}

    # --- public ---------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.phase in ("done", "failed", "aborted")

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
        if self.phase in ("manipulate", "hold"):
            # settle time and overshoot refer to the newest goal
            self._set_phase("manipulate", t)
            self.manip_started_s = t
            self._manip_start_pose = None
            self.log.overshoot_m = None

    def engagement_stages(self) -> dict[int, str]:
        """Each vessel's engagement state while engaging ("approaching", "backing_off" ...)."""
        if self._engagement is None or self.phase != "engage":
            return {}
        return dict(enumerate(self._engagement.status))

    def reject_goal(self, time_s: float, reason: str) -> None:
        self._event(time_s, "goal_rejected", f"goal rejected: {reason}")

    def abort(self, time_s: float, reason: str, state: FleetState | None = None,
              ) -> list[AddressedCommand]:
        """Operator stop: zero thrust and HOLD for every vessel (grippers stay as they are).

        With ``state`` (the runner's loop, still ticking) a moving object is braked first:
        call again each tick until :attr:`finished`. Without it (an exception, a crash
        path): stop at once."""
        if self.phase == "braking" and state is not None:
            return self.step(state)
        if state is not None and self.phase in ("manipulate", "hold"):
            return self._begin_stop(state, "aborted", reason)
        self.failure = reason
        self._set_phase("aborted", time_s)
        return self._safe_commands()

    def step(self, state: FleetState) -> list[AddressedCommand]:
        t = state.time_s
        if self.start_time_s is None:
            self.start_time_s = t
        if self.phase_started_s is None:
            self.phase_started_s = t
        self._note_status_texts(state)
        self._note_reboots(state)
        self._note_latches(state)
        obj = self._object(state)
        self._tick_object = obj
        rtts = sorted(v.link_rtt_s for v in state.vessels if v.link_rtt_s > 0)
        self._rtt_s = min(rtts[len(rtts) // 2], MAX_PREDICTION_S) if rtts else 0.0
        self._observe_geometry(state, obj)
        commands: list[AddressedCommand] = []
        if self.finished:
            return commands
        if self.phase == "braking":
            commands = self._phase_braking(state, obj)
            self._log(state, obj)
            return commands
        if t - self.start_time_s > self.cfg.mission.max_duration_s:
            return self._fail(t, f"mission exceeded max_duration_s = "
                                 f"{self.cfg.mission.max_duration_s:g} s in phase {self.phase}",
                              state)
        lost = self._lost_vessels(state)
        if lost:
            return self._fail(t, lost, state)
        handler = getattr(self, f"_phase_{self.phase}")
        commands = handler(state, obj)
        self._log(state, obj)
        return commands

    # --- phases ---------------------------------------------------------------------------
    def _phase_connect(self, state: FleetState, obj: ObjectState | None) -> list[AddressedCommand]:
        missing = [v.name for v in state.vessels if v.pose_world is None or not v.link_healthy]
        if obj is None:
            missing.append("object tracker")
        if not missing:
            self._set_phase("prepare", state.time_s)
        elif state.time_s - self.phase_started_s > self.cfg.gcs.arm_timeout_s:
            return self._fail(state.time_s, "no telemetry from: " + ", ".join(missing))
        return []

    def _phase_prepare(self, state: FleetState, obj: ObjectState | None) -> list[AddressedCommand]:
        cmds: list[AddressedCommand] = []
        waiting = []
        for v in state.vessels:
            why = []
            if v.mode != MODE_GUIDED:
                cmds += self._request(state.time_s, v.index, ModeCommand(MODE_GUIDED))
                why.append(f"mode {v.mode}")
            if not v.armed:
                cmds += self._request(state.time_s, v.index, ArmCommand(True), retry_s=2.0)
                why.append("not armed")
            if why:
                waiting.append(f"{v.name}: {', '.join(why)} ({v.status_text or 'waiting'})")
        if not waiting:
            self._set_phase("plan", state.time_s)
        elif state.time_s - self.phase_started_s > self.cfg.gcs.arm_timeout_s:
            return self._fail(state.time_s, "vessels not ready: " + "; ".join(waiting))
        return cmds

    def _phase_plan(self, state: FleetState, obj: ObjectState | None) -> list[AddressedCommand]:
        missing = [v.name for v in state.vessels if v.pose_world is None]
        if obj is None or missing:  # telemetry dropped (bad values) since connect: wait
            if state.time_s - self.phase_started_s > self.cfg.gcs.arm_timeout_s:
                return self._fail(state.time_s, "no pose to plan from: "
                                  + ", ".join(missing + ([] if obj else ["object"])))
            return [(v.index, HeadingSpeedCommand(float(v.pose_world[2]), 0.0))
                    for v in state.vessels if v.pose_world is not None]
        far = self._far_vessels(state, obj)
        if far:
            return self._fail(state.time_s, far)
        self.attachment = plan_attachment(self.cfg, state, obj)
        # the phantoms of NOTES P7 (for "global" the winning climb may start elsewhere)
        self.initial_phantom_poses = initial_phantom_poses(self.cfg, state, obj)
        self.attachment_body = self.attachment.poses_body
        self._event(state.time_s, "plan",
                    f"attachment poses planned: V {self.attachment.measure_initial:.3e} -> "
                    f"{self.attachment.measure_final:.3e} in {self.attachment.iterations} "
                    "iterations")
        self._start_engagement(state, obj)
        self._set_phase("engage", state.time_s)
        self.engage_started_s = state.time_s
        return self._phase_engage(state, obj)

    def _start_engagement(self, state: FleetState, obj: ObjectState) -> None:
        vs = self.cfg.vessels
        self._engagement = start_engagement(
            engagement_config(self.cfg),
            self._vessel_poses(state),
            self._targets_world(obj),
            body_to_world_point(obj.pose_world, self.cfg.object.hull.vertices_m),
            np.array([v.max_speed_mps for v in vs]),
            np.array([min_turn_radius_m(v.length_L_m, v.max_rudder_rad) for v in vs]),
            np.array([v.heading_gain_K_u for v in vs]),
        )
        self._drain_engagement_events(state.time_s)

    def _phase_engage(self, state: FleetState, obj: ObjectState | None) -> list[AddressedCommand]:
        assert self._engagement is not None
        t = state.time_s
        if obj is None:
            return self._fail(t, "object pose lost (tracker silent and no latched vessels)")
        unknown = [v.name for v in state.vessels if v.pose_world is None]
        if unknown:
            return self._fail(t, "vessel pose lost: " + ", ".join(unknown))
        far = self._far_vessels(state, obj)
        if far:
            return self._fail(t, far)
        attached = self._attached(state)
        velocities, ready, self._engagement = engagement_step(
            self._engagement, t, self._vessel_poses(state), attached,
            body_to_world_point(obj.pose_world, self.cfg.object.hull.vertices_m),
            self._targets_world(obj),
        )
        self._drain_engagement_events(t)
        gave_up = [i for i, st in enumerate(self._engagement.status) if st == "failed"]
        if gave_up:
            names = ", ".join(self.cfg.vessels[i].name for i in gave_up)
            why = "; ".join(self._engagement.failures.get(i, "") for i in gave_up)
            return self._fail(t, f"engagement failed for {names}: {why}")
        targets = self._targets_world(obj)
        astern = self._engagement.astern_speed_mps
        cmds: list[AddressedCommand] = []
        for v in state.vessels:
            i = v.index
            if attached[i]:
                if v.mode != MODE_MANUAL:
                    cmds += self._request(t, i, ModeCommand(MODE_MANUAL))
                cmds.append((i, ThrustCommand(0.0)))
                continue
            if v.latched:  # gripper closed but not verified on the hull: open it again
                cmds += self._request(t, i, GripperCommand(False), retry_s=0.5)
            if v.mode != MODE_GUIDED:
                # a free boat obeys setpoints only in GUIDED (one released after a wrong
                # latch is still in MANUAL; a pilot or a failsafe may have switched it)
                cmds += self._request(t, i, ModeCommand(MODE_GUIDED))
            cmds.append((i, self._guidance_command(v, velocities[i],
                                                   astern[i] if astern else 0.0)))
            if ready[i] and not v.latched and self._in_capture(v, targets[i]):
                cmds += self._request(t, i, GripperCommand(True), retry_s=0.5)
        if all(b is not None for b in self.latched_body) and all(
                v.mode == MODE_MANUAL for v in state.vessels):
            self._set_phase("manipulate", t)
            self.manip_started_s = t
        elif t - (self.engage_started_s or t) > self.cfg.engagement.timeout_s:
            free = [v.name for v in state.vessels if not attached[v.index]]
            return self._fail(t, "engagement timed out; not latched: " + ", ".join(free))
        return cmds

    @staticmethod
    def _guidance_command(v: VesselState, velocity: np.ndarray, astern_mps: float,
                          ) -> VelocityCommand | HeadingSpeedCommand:
        """What a free boat is sent: the engagement's velocity; backing off: astern on its
        own heading; a stop or a wait: its own heading at speed 0. Never a zero velocity
        vector, which ArduPilot reads as "steer to north" (atan2(0, 0) = 0)."""
        heading = float(v.pose_world[2]) if v.pose_world is not None else 0.0
        if astern_mps > 0:
            return HeadingSpeedCommand(heading, -float(astern_mps))
        vel = np.asarray(velocity, dtype=float)
        if not np.all(np.isfinite(vel)) or float(np.hypot(vel[0], vel[1])) < MIN_SETPOINT_MPS:
            return HeadingSpeedCommand(heading, 0.0)
        return VelocityCommand(vel.copy())

    def _in_capture(self, v: VesselState, target_world: np.ndarray) -> bool:
        """NOTES P13 checked by the ground station on the telemetry itself (not on a
        prediction) before it asks for a grab: a servo gripper closes wherever it is told."""
        if v.pose_world is None:
            return False
        e = self.cfg.engagement
        dist = float(np.hypot(*(v.pose_world[:2] - target_world[:2])))
        head = abs(float(wrap_angle_rad(v.pose_world[2] - target_world[2])))
        return dist <= e.capture_distance_m and head <= e.heading_tolerance_rad

    def _attached(self, state: FleetState) -> np.ndarray:
        """Vessels held on the hull as far as the ground station can tell: gripper closed
        (acknowledged) and the pose checked against the attachment point when it closed."""
        return np.array([v.latched and self.latched_body[v.index] is not None
                         for v in state.vessels])

    def _drain_engagement_events(self, t: float) -> None:
        if self._engagement is None:
            return
        for i, kind, text in self._engagement.events:
            name = self.cfg.vessels[i].name
            self._event(t, "engagement", f"{name}: {kind}: {text}", name)

    def _phase_manipulate(self, state: FleetState, obj: ObjectState | None,
                          ) -> list[AddressedCommand]:
        t = state.time_s
        if obj is None:
            return self._fail(t, "object pose lost (tracker silent and no latched vessels)")
        lost = [v.name for v in state.vessels if not v.latched and v.index not in self.dropped]
        if lost:
            return self._fail(t, "vessel(s) came off the object: " + ", ".join(lost), state)
        disagreement = self._tracker_disagreement(state)
        if disagreement:
            self._event(t, "tracker", disagreement)
            self._distrust_tracker = True
            return self._fail(t, disagreement, state)
        detached = self._detached_vessels(state)
        if detached:
            for _, name, text in detached:
                self._event(t, "detached", text, name)
            if not self.cfg.mission.degraded_mode:
                return self._fail(t, "vessel(s) detached: "
                                  + "; ".join(x for _, _, x in detached), state)
            for i, _, _ in detached:
                self._drop(t, state.vessels[i], "detached from its attachment point")
            too_few = self._too_few()
            if too_few:
                return self._fail(t, too_few, state)
        if self._manip_start_pose is None:
            self._manip_start_pose = obj.pose_world.copy()
            self._manip_start_time_s = t
        # intermediate waypoints: switch when close
        err = pose_error_world(self.target_pose, obj.pose_world)
        if (self.waypoint_index < len(self.waypoints) - 1
                and float(np.hypot(err[0], err[1])) < self.cfg.mission.waypoint_switch_m):
            self.waypoint_index += 1
            self._event(t, "waypoint", f"waypoint {self.waypoint_index} of "
                        f"{len(self.waypoints) - 1} (0-based)")
            err = pose_error_world(self.target_pose, obj.pose_world)
        thrust, result = self._allocate(obj, t)
        self.log.add_manip(ManipRow(t, result.raw_thrust_n.copy(), thrust.copy(),
                                    float(result.scale)))
        self._note_thrust_ratio(thrust)
        last = self.waypoint_index == len(self.waypoints) - 1
        inside = (float(np.hypot(err[0], err[1])) <= self.cfg.mission.settle_position_m
                  and abs(float(err[2])) <= self.cfg.mission.settle_angle_rad
                  and self._at_rest(obj, t))
        if last and inside:
            if self.settled_since_s is None:
                self.settled_since_s = t
                self.settle_time_s = t - (self.manip_started_s or t)
                if self.phase == "manipulate":
                    self._set_phase("hold", t)
            if (t - self.settled_since_s >= self.cfg.mission.settle_hold_s
                    and self._at_rest_now(obj)):
                self._event(t, "done", "object settled at the target")
                self._set_phase("done", t)
                return self._safe_commands()
        else:
            if self.settled_since_s is not None:
                self._event(t, "unsettled", "object left the target tolerance")
            self.settled_since_s = None
            self.settle_time_s = None
            if self.phase == "hold":
                self._set_phase("manipulate", t)
        return self._thrust_commands(state, thrust)

    _phase_hold = _phase_manipulate

    def _thrust_commands(self, state: FleetState, thrust: np.ndarray) -> list[AddressedCommand]:
        """Thrust for every vessel (zero for dropped ones); a vessel dropped because it went
        silent that is heard again, armed, is asked back into MANUAL (its GCS failsafe will
        have put it in HOLD) so that it can rejoin."""
        cmds: list[AddressedCommand] = [(i, ThrustCommand(float(thrust[i])))
                                        for i in range(self.n)]
        for i, why in self.dropped.items():
            v = state.vessels[i]
            if (why.startswith("silent") and v.link_healthy and v.armed
                    and v.mode != MODE_MANUAL and i not in self._rebooted):
                cmds += self._request(state.time_s, i, ModeCommand(MODE_MANUAL))
        return cmds

    def _at_rest(self, obj: ObjectState, t: float) -> bool:
        """The object at rest: its velocity averaged over the last
        ``mission.settle_speed_window_s`` within the settle speed and turn rate. A tracker's
        position comes in ~1 cm steps (1e-7 degree), and the PD answers each step with a
        push, so single readings of a resting object jitter around the threshold; the
        windowed mean does not, while a steady drift still shows in it."""
        vel = np.asarray(obj.velocity_world, dtype=float)
        window = self._velocity_window
        if window and window[-1][0] >= t:
            window.pop()
        window.append((t, vel.copy()))
        while window and window[0][0] < t - self.cfg.mission.settle_speed_window_s:
            window.popleft()
        return _within_rest(self.cfg.mission, np.mean([v for _, v in window], axis=0))

    def _at_rest_now(self, obj: ObjectState) -> bool:
        """This reading alone within the settle speed and turn rate ("done" needs both)."""
        return _within_rest(self.cfg.mission, np.asarray(obj.velocity_world, dtype=float))

    # --- faults: degraded mode, reboots, braking ----------------------------------------
    def _active(self) -> list[int]:
        """Latched vessels pushing the object (not dropped), by index."""
        return [i for i in range(self.n)
                if self.latched_body[i] is not None and i not in self.dropped]

    def _usable(self, v: VesselState) -> str | None:
        """Why a latched vessel cannot push the object now (None: it can)."""
        if v.index in self._rebooted:
            return "rebooted"
        if not v.link_healthy:
            return f"silent {v.telemetry_age_s:.1f} s"
        if not v.armed:
            return "disarmed"
        if v.mode != MODE_MANUAL:
            return f"left MANUAL ({v.mode})"
        if not v.latched:
            return "gripper open"
        if v.gripper_servo_closed is False:
            since = self._servo_open_since.setdefault(v.index, v.time_s)
            if v.time_s - since >= SERVO_OPEN_HOLD_S:
                return "gripper servo at release (telemetry)"
        else:
            self._servo_open_since.pop(v.index, None)
        return None

    def _drop(self, t: float, v: VesselState, why: str) -> None:
        if v.index in self.dropped:
            return
        self.dropped[v.index] = why
        self._off_since.pop(v.index, None)
        left = [self.cfg.vessels[i].name for i in self._active()]
        self._event(t, "degraded", f"{v.name} dropped from J ({why}); carrying on with "
                    f"{len(left)}: {', '.join(left) or 'none'}", v.name)

    def _update_dropped(self, state: FleetState) -> str | None:
        """Degraded mode: drop the vessels that cannot push, let back the ones that can
        again; a failure reason if the vessels left cannot move the object."""
        t = state.time_s
        self._drop_unusable(state)
        for v in state.vessels:
            i = v.index
            if i not in self.dropped or self.latched_body[i] is None:
                continue
            if self._usable(v) is None and i not in self._rebooted:
                off = self._attachment_offset(state, v, self._fresh_latched(state, v.index))
                if off is not None and off[0] <= self.cfg.mission.detach_distance_m:
                    del self.dropped[i]
                    self._event(t, "rejoined", f"{v.name} rejoined: heard again, armed, MANUAL, "
                                f"gripper closed and {off[0]:.2f} m from its attachment point "
                                f"(by the {off[1]})", v.name)
        return self._too_few()

    def _drop_unusable(self, state: FleetState) -> None:
        """Drop every active latched vessel that cannot push now (:meth:`_usable`)."""
        for v in state.vessels:
            if self.latched_body[v.index] is not None and v.index not in self.dropped:
                why = self._usable(v)
                if why is not None:
                    self._drop(state.time_s, v, why)

    def _too_few(self) -> str | None:
        """A reason to stop if the active vessels' J has lost rank 3 (every thruster pushes
        both ways, so with rank 3 the allocation can still reach any goal)."""
        if not self.dropped:
            return None
        active = self._active()
        if active and self._full_rank(active):
            return None
        gone = ", ".join(f"{self.cfg.vessels[i].name} ({why})" for i, why in self.dropped.items())
        return (f"too few vessels left to move the object ({len(active)} of {self.n}; their J "
                f"has rank < 3): lost {gone}")

    def _full_rank(self, active: list[int]) -> bool:
        c = self.cfg.object
        J = thrust_jacobian(np.array([self.latched_body[i] for i in active]), c.mass_kg,
                            c.inertia_kg_m2)
        sv = np.linalg.svd(normalised_jacobian(J, c.mass_kg, c.inertia_kg_m2),
                           compute_uv=False)
        return len(sv) == 3 and float(sv[-1]) > MIN_J_SINGULAR_RATIO * float(sv[0])

    def _note_reboots(self, state: FleetState) -> None:
        """A reboot the transport saw (clock back, a new boot after silence): the autopilot
        is MANUAL, disarmed and its gripper has opened; a latched one is lost for good."""
        for v in state.vessels:
            i = v.index
            if v.boot_count <= self._boot_seen[i]:
                continue
            self._boot_seen[i] = v.boot_count
            was_latched = self.latched_body[i] is not None
            if was_latched and self.phase in ("manipulate", "hold", "braking"):
                self._rebooted.add(i)
            self._event(state.time_s, "rebooted",
                        f"{v.name} rebooted (boot {v.boot_count}): MANUAL, disarmed, gripper "
                        f"open{'; it is lost to the mission' if was_latched else ''}", v.name)

    def _fail(self, t: float, reason: str, state: FleetState | None = None,
              ) -> list[AddressedCommand]:
        """Stop the mission: at once, or (``state`` given, the object moving) after braking."""
        if state is not None and self.phase in ("manipulate", "hold"):
            self._event(t, "failed", reason)
            return self._begin_stop(state, "failed", reason)
        self.failure = reason
        self._event(t, "failed", reason)
        self._set_phase("failed", t)
        return self._safe_commands()

    def _begin_stop(self, state: FleetState, final_phase: str, reason: str,
                    ) -> list[AddressedCommand]:
        t = state.time_s
        self.failure = reason
        obj = self._tick_object
        if obj is None or not self._active() or self.cfg.mission.brake_timeout_s <= 0:
            self._set_phase(final_phase, t)
            return self._safe_commands()
        self._stop_outcome = (final_phase, reason)
        self._brake_start = (t, obj.pose_world.copy())
        self._rest_since_s = None
        self._event(t, "braking", f"stopping ({reason}): braking the object first")
        self._set_phase("braking", t)
        return self._phase_braking(state, obj)

    def _phase_braking(self, state: FleetState, obj: ObjectState | None,
                       ) -> list[AddressedCommand]:
        """PD on zero velocity through the allocator until the object is at rest for
        ``BRAKE_REST_HOLD_S`` (or ``mission.brake_timeout_s``), then zero thrust and HOLD."""
        assert self._stop_outcome is not None and self._brake_start is not None
        t = state.time_s
        self._drop_unusable(state)  # brake only with the vessels that can push
        if self._distrust_tracker:
            obj = self._fused_object(state)
        ended = None
        if obj is None:
            ended = "object pose lost"
        elif not self._active():
            ended = "no vessel left to brake with"
        elif self._at_rest(obj, t):
            self._rest_since_s = t if self._rest_since_s is None else self._rest_since_s
            if t - self._rest_since_s >= BRAKE_REST_HOLD_S:
                ended = "at rest"
        else:
            self._rest_since_s = None
        if ended is None and t - self._brake_start[0] >= self.cfg.mission.brake_timeout_s:
            ended = f"brake_timeout_s = {self.cfg.mission.brake_timeout_s:g} s"
        if ended is not None:
            return self._finish_stop(t, obj, ended)
        thrust, _ = self._allocate(obj, t, brake=True)
        self._note_thrust_ratio(thrust)
        return [(i, ThrustCommand(float(thrust[i]))) for i in range(self.n)]

    def _finish_stop(self, t: float, obj: ObjectState | None, ended: str,
                     ) -> list[AddressedCommand]:
        assert self._stop_outcome is not None and self._brake_start is not None
        final, reason = self._stop_outcome
        t0, p0 = self._brake_start
        coast_m = coast_rad = speed = None
        if obj is not None and p0 is not None:
            coast_m = float(np.hypot(*(obj.pose_world[:2] - p0[:2])))
            coast_rad = abs(float(wrap_angle_rad(obj.pose_world[2] - p0[2])))
            speed = float(np.hypot(*np.asarray(obj.velocity_world, float)[:2]))
        self.safe_stop = {"reason": reason, "braked_s": round(t - t0, 3), "ended": ended,
                          "coast_m": coast_m, "coast_rad": coast_rad,
                          "speed_at_end_mps": speed}
        self._event(t, "stopped", f"object braked for {t - t0:.1f} s ({ended}); coasted "
                    + (f"{coast_m:.2f} m, {math.degrees(coast_rad or 0.0):.0f} deg"
                       if coast_m is not None else "an unknown distance"))
        self.failure = reason
        self._set_phase(final, t)
        return self._safe_commands()

    # --- pieces ---------------------------------------------------------------------------
    def _predicted_object(self, obj: ObjectState, t: float) -> ObjectState:
        """The object one link round trip ahead of what was observed, under the
        accelerations commanded meanwhile (eq. 4; ``manipulation.latency_compensation``):
        a pose seen a round trip late, acted on by a command arriving later still, makes
        the PD of eq. (7) chase the past (with 0.2 s and K_v = 10, K_v x delay > pi / 2:
        a limit cycle that never comes to rest)."""
        rtt = self._rtt_s
        if not self.cfg.manipulation.latency_compensation or rtt <= 0 or not self._accel_log:
            return obj
        c = self.cfg.object
        times = np.array([a for a, _ in self._accel_log])
        accels = np.array([b for _, b in self._accel_log])
        pose, vel = predict_object_state(
            obj.pose_world, obj.velocity_world, times, accels, t - rtt, t,
            c.damping_linear_per_s, c.damping_angular_per_s,
            step_s=min(0.02, self.cfg.mission.control_period_s),
            literal_damping=c.literal_damping)
        return ObjectState(obj.time_s, pose, vel, source=obj.source)

    def _allocate(self, obj: ObjectState, t: float, *, brake: bool = False,
                  ) -> tuple[np.ndarray, AllocationResult]:
        """Thrust (n,) for the active vessels (zero for the others): eq. (7) towards the
        target, or (``brake``) with the pose terms off, i.e. PD on zero velocity; on the
        object predicted a round trip ahead (:meth:`_predicted_object`)."""
        c = self.cfg
        active = self._active()
        poses = np.array([self.latched_body[i] for i in active])
        J = thrust_jacobian(poses, c.object.mass_kg, c.object.inertia_kg_m2)
        obj = self._predicted_object(obj, t)
        target = obj.pose_world if brake else self.target_pose
        world_demand = pd_world_acceleration_demand(
            target, obj.pose_world, obj.velocity_world, self.gains)
        if c.manipulation.damping_feedforward:
            kf, kft = c.object.damping_linear_per_s, c.object.damping_angular_per_s
            if c.object.literal_damping:  # the world damps with the printed K_f [K_f, K_ftheta]
                kf, kft = kf * kf, kf * kft
            body = body_acceleration_demand(
                world_demand, obj.pose_world, obj.velocity_world,
                damping_linear_per_s=kf, damping_angular_per_s=kft)
        else:
            body = body_acceleration_demand(world_demand, obj.pose_world)
        allocator = c.manipulation.allocator if self._full_rank(active) else "pinv"
        result = allocate(allocator, J, body, self.forward_limit_n[active],
                          self.reverse_limit_n[active],
                          null_space_gain_K_N=c.manipulation.null_space_gain_K_N,
                          max_iterations=c.manipulation.redistribution_max_iterations,
                          literal_max_scale=c.manipulation.literal_max_scale)
        thrust = np.zeros(self.n)
        thrust[active] = result.thrust_n
        self._accel_log.append((t, J @ result.thrust_n))
        if len(active) < self.n:  # the log keeps one column per vessel
            raw = np.zeros(self.n)
            raw[active] = result.raw_thrust_n
            result = dataclasses.replace(result, thrust_n=thrust, raw_thrust_n=raw)
        return thrust, result

    def _note_thrust_ratio(self, thrust: np.ndarray) -> None:
        ratio = np.where(thrust >= 0, thrust / self.forward_limit_n,
                         -thrust / self.reverse_limit_n)
        self.max_thrust_ratio = max(self.max_thrust_ratio, float(np.max(ratio)))

    def _lost_vessels(self, state: FleetState) -> str | None:
        """Once vessels are under command: a link the transport reports lost (silent for
        ``gcs.link_timeout_s`` of mission time, the one clock), a vessel that is no longer
        armed, or a latched vessel leaving MANUAL while the object is being moved (a
        failsafe, a pilot's switch, a stranger's command) ends the mission safely instead of
        commanding a vessel that is not doing what the ground station believes."""
        if self.phase not in ("plan", "engage", "manipulate", "hold"):
            return None
        if self.phase in ("manipulate", "hold") and self.cfg.mission.degraded_mode:
            return self._update_dropped(state)
        # the transport judges link health with gcs.link_timeout_s of mission time
        silent = [f"{v.name} (silent {v.telemetry_age_s:.1f} s)" for v in state.vessels
                  if not v.link_healthy]
        if silent:
            return "link lost: " + ", ".join(silent)
        disarmed = [v.name for v in state.vessels if not v.armed]
        if disarmed:
            return "vessel(s) disarmed under command: " + ", ".join(disarmed)
        if self.phase in ("manipulate", "hold"):
            off = [f"{v.name} ({v.mode})" for v in state.vessels if v.mode != MODE_MANUAL]
            if off:
                return "vessel(s) left MANUAL while moving the object: " + ", ".join(off)
        return None

    def _far_vessels(self, state: FleetState, obj: ObjectState) -> str | None:
        """A vessel further from the object than the operating area is wide cannot be
        docked from here (and would make the planner's grids huge): stop, naming it."""
        limit = 2.0 * float(getattr(self.cfg.mission, "operating_area_radius_m", 1000.0))
        far = [f"{v.name} ({d:.0f} m)" for v in state.vessels if v.pose_world is not None
               and (d := float(np.hypot(*(v.pose_world[:2] - obj.pose_world[:2])))) > limit]
        if far:
            return (f"vessel(s) too far from the object to dock (> {limit:g} m, twice "
                    f"mission.operating_area_radius_m): " + ", ".join(far))
        return None

    @staticmethod
    def _pose_age_s(v: VesselState, t: float) -> float:
        return max(t - v.time_s, v.telemetry_age_s)

    def _position_now(self, v: VesselState, t: float) -> np.ndarray:
        """A vessel's position brought forward to tick ``t`` by its velocity: the vessels'
        and the tracker's poses are of different ages, and the object may be moving fast."""
        return (v.pose_world[:2]
                + np.asarray(v.velocity_world_mps, float)[:2] * self._pose_age_s(v, t))

    def _fresh_latched(self, state: FleetState, also: int | None = None) -> list[VesselState]:
        """Latched vessels (not dropped, except ``also``) whose telemetry is recent enough
        to compare (at most ``DETACH_FRESH_S`` old: on a busy link the object moves on)."""
        t = state.time_s
        return [v for v in state.vessels if v.pose_world is not None
                and self.latched_body[v.index] is not None
                and (v.index not in self.dropped or v.index == also)
                and self._pose_age_s(v, t) <= DETACH_FRESH_S]

    def _tracker_pose_now(self, state: FleetState) -> np.ndarray | None:
        """The tracker's pose brought forward to this tick, if it is at most
        ``DETACH_FRESH_S`` old."""
        t = state.time_s
        tracker = self._fresh_tracker(state)
        if tracker is None or t - tracker.time_s > DETACH_FRESH_S:
            return None
        return tracker.pose_world + tracker.velocity_world * max(0.0, t - tracker.time_s)

    def _tracker_disagreement(self, state: FleetState) -> str | None:
        """The tracker's pose against the pose fused from the latched vessels (at least
        two, their telemetry at most ``DETACH_FRESH_S`` old, each brought to this tick by
        its velocity): further apart than ``mission.tracker_disagreement_m`` for
        ``DETACH_HOLD_S`` means one of them is wrong (a spoofed or failing tracker, or boats
        that came off together); the mission stops instead of steering by it."""
        t = state.time_s
        ref = self._tracker_pose_now(state)
        known = self._fresh_latched(state)
        if ref is None or len(known) < 2:
            self._tracker_off_since = None
            return None
        poses = np.array([np.concatenate([self._position_now(v, t), v.pose_world[2:3]])
                          for v in known])
        fused = object_pose_from_latched_vessels(
            poses, np.array([self.latched_body[v.index] for v in known]))
        off = float(np.hypot(*(fused[:2] - ref[:2])))
        limit = self.cfg.mission.tracker_disagreement_m
        if off <= limit:
            # agreement clears a disagreement only once it has lasted: a spoofer mixing
            # its poses with the real ones must not reset the clock with every real one
            if self._tracker_ok_since is None:
                self._tracker_ok_since = t
            if t - self._tracker_ok_since >= DETACH_HOLD_S:
                self._tracker_off_since = None
            return None
        self._tracker_ok_since = None
        if self._tracker_off_since is None:
            self._tracker_off_since = t
        if t - self._tracker_off_since < DETACH_HOLD_S:
            return None
        return (f"object tracker disagrees with the {len(known)} latched vessels by "
                f"{off:.2f} m (limit {limit:g} m for {DETACH_HOLD_S:g} s): not steering by it")

    def _attachment_offset(self, state: FleetState, v: VesselState,
                           known: list[VesselState]) -> tuple[float, str] | None:
        """How far ``v`` is from where its attachment point is on the object, and by what
        reference: the tracker's pose (brought forward to the tick) while it is fresh,
        else the pose fused from at least two *other* fresh latched vessels (else None)."""
        t = state.time_s
        ref = self._tracker_pose_now(state)
        src = "tracker"
        if ref is None:
            others = [u for u in known if u.index != v.index]
            if len(others) < 2:
                return None
            ref = object_pose_from_latched_vessels(
                np.array([u.pose_world for u in others]),
                np.array([self.latched_body[u.index] for u in others]))
            src = "other vessels"
        if v.pose_world is None or self._pose_age_s(v, t) > DETACH_FRESH_S:
            return None
        body = self.latched_body[v.index]
        assert body is not None
        off = float(np.hypot(*(self._position_now(v, t) - body_to_world_point(ref, body[:2]))))
        return off, src

    def _detached_vessels(self, state: FleetState) -> list[tuple[int, str, str]]:
        """Latched vessels further than ``mission.detach_distance_m`` from where their
        attachment point is on the object (a gripper ACKs anywhere; a servo can slip) for
        ``DETACH_HOLD_S`` of mission time without a break: compared with the tracker's pose
        (brought forward to the tick by its velocity) while it is fresh, else with the pose
        fused from the *other* latched vessels. The hold time keeps telemetry skew between
        the tracker and a boat (which moves the comparison by speed x skew on a busy link)
        from counting as a detachment."""
        limit = self.cfg.mission.detach_distance_m
        t = state.time_s
        out: list[tuple[int, str, str]] = []
        known = self._fresh_latched(state)
        for v in known:
            measured = self._attachment_offset(state, v, known)
            if measured is None:
                continue
            off, src = measured
            if off <= limit:
                self._off_since.pop(v.index, None)
                continue
            since = self._off_since.setdefault(v.index, t)
            if t - since >= DETACH_HOLD_S:
                out.append((v.index, v.name, f"{v.name} is {off:.2f} m from its attachment point "
                                    f"(by the {src}; limit {limit:g} m for "
                                    f"{DETACH_HOLD_S:g} s)"))
        return out

    def _fresh_tracker(self, state: FleetState) -> ObjectState | None:
        obj = state.object
        if obj is not None and state.time_s - obj.time_s <= OBJECT_STALE_S:
            return obj
        return None

    def _note_latches(self, state: FleetState) -> None:
        """A vessel whose gripper reports closed counts as latched only if it is where it
        should be: within the capture tolerance of its planned attachment point (NOTES
        P13). Its attachment offset is then measured against the object pose (the
        tracker's, else the last one known). A closed gripper elsewhere is reported, and
        the engage phase opens it again."""
        ref = self._fresh_tracker(state) or self._last_object
        for v in state.vessels:
            i = v.index
            if not v.latched:
                if self.latched_body[i] is not None and self.phase == "engage":
                    self._event(state.time_s, "detached", f"{v.name} gripper opened", v.name)
                    self.latched_body[i] = None
                    self.latch_time_s[i] = None
                self._latch_refused[i] = False
                continue
            if self.latched_body[i] is not None or v.pose_world is None or ref is None:
                continue
            if self.attachment_body is None:
                continue
            target = np.concatenate([
                body_to_world_point(ref.pose_world, self.attachment_body[i, :2]),
                [self.attachment_body[i, 2] + ref.pose_world[2]]])
            dist = float(np.hypot(*(v.pose_world[:2] - target[:2])))
            if dist > self.cfg.engagement.capture_distance_m + TELEMETRY_POSITION_RESOLUTION_M:
                if not self._latch_refused[i]:
                    self._latch_refused[i] = True
                    self._event(state.time_s, "engagement",
                                f"{v.name}: grab acknowledged {dist:.2f} m from its attachment "
                                "point: not counted as latched, releasing", v.name)
                continue
            self.latched_body[i] = attachment_pose_from_world(ref.pose_world, v.pose_world)
            self.latch_time_s[i] = state.time_s - (self.engage_started_s or state.time_s)
            self._event(state.time_s, "latched", f"{v.name} latched ({dist:.2f} m from its "
                        "attachment point)", v.name)

    def _object(self, state: FleetState) -> ObjectState | None:
        """Tracker pose if fresh; else fused from the latched vessels (their poses and the
        attachment offsets measured at latch); else, before manipulation, the last pose
        known (the object is taken to be at rest while the vessels dock)."""
        obj = self._fresh_tracker(state)
        if obj is not None:  # a later dropout starts its fused estimate afresh
            self._prev_fused = None
            self._fused_velocity = np.asarray(obj.velocity_world, dtype=float).copy()
        else:
            obj = self._fused_object(state)
        if obj is None and self._last_object is not None and self.phase in (
                "prepare", "plan", "engage"):
            obj = ObjectState(self._last_object.time_s, self._last_object.pose_world,
                              np.zeros(3), source="last-known")
        if obj is not None and obj.source != "last-known":
            self._last_object = obj
        return obj

    def _fused_object(self, state: FleetState) -> ObjectState | None:
        known = [(v.pose_world, self.latched_body[v.index]) for v in state.vessels
                 if v.latched and v.pose_world is not None and v.index not in self.dropped
                 and self.latched_body[v.index] is not None]
        if not known:
            return None
        pose = object_pose_from_latched_vessels(np.array([k[0] for k in known]),
                                                np.array([k[1] for k in known]))
        vel = self._fused_velocity
        if self._prev_fused is not None and state.time_s > self._prev_fused[0]:
            dt = state.time_s - self._prev_fused[0]
            d = pose - self._prev_fused[1]
            d[2] = math.atan2(math.sin(d[2]), math.cos(d[2]))
            # differenced positions carry the telemetry's quantisation (~1 cm steps of
            # GLOBAL_POSITION_INT): a first-order low-pass keeps that out of the K_v term
            a = dt / (FUSED_VELOCITY_TIME_CONSTANT_S + dt)
            vel = vel + a * (d / dt - vel)
        self._fused_velocity = vel
        self._prev_fused = (state.time_s, pose)
        return ObjectState(state.time_s, pose, vel, source="fused")

    def _observe_geometry(self, state: FleetState, obj: ObjectState | None) -> None:
        """Hull intrusion and vessel spacing as the ground station sees them (the whole
        fleet at once: :func:`gcs.geometry_monitor.observe_fleet_geometry`). A boat seen on
        the hull surface within MAVLink's ~1.1 cm position grid just after its grab was
        sent is the closing gripper snapping it on before the ACK marks it latched: not an
        intrusion."""
        if obj is None:
            return
        t = state.time_s
        poses = self._vessel_poses(state)
        # a dropped vessel (silent, rebooted) is no longer steered by the mission: where it
        # drifts is not a docking intrusion nor a contact (the summary lists it as dropped)
        for k, v in enumerate(state.vessels):
            if v.index in self.dropped:
                poses[k] = np.nan
        latched = np.array([v.latched for v in state.vessels], bool)
        race = np.zeros(len(state.vessels), bool)
        for k, v in enumerate(state.vessels):
            grab = self._last_request.get((v.index, "GripperCommand"))
            race[k] = grab is not None and t - grab <= LATCH_RACE_WINDOW_S
        index = [v.index for v in state.vessels]
        by_position = index != list(range(len(index)))  # both transports: k is index k
        pairs = self._in_contact
        if by_position:
            where = {i: k for k, i in enumerate(index)}
            pairs = {tuple(sorted((where[a], where[b]))) for a, b in pairs
                     if a in where and b in where}
        g = observe_fleet_geometry(self.cfg.object.hull, obj.pose_world, poses, latched, race,
                                   self.cfg.engagement.contact_distance_m,
                                   TELEMETRY_POSITION_RESOLUTION_M, pairs)
        if by_position:
            self._in_contact = {tuple(sorted((index[a], index[b]))) for a, b in pairs}
        self.max_hull_intrusion_m = max(self.max_hull_intrusion_m, g.max_intrusion_m)
        self.min_vessel_distance_m = min(self.min_vessel_distance_m, g.min_distance_m)
        self.contact_events += g.new_contacts

    def _targets_world(self, obj: ObjectState) -> np.ndarray:
        assert self.attachment_body is not None
        pts = body_to_world_point(obj.pose_world, self.attachment_body[:, :2])
        return np.column_stack([pts, self.attachment_body[:, 2] + obj.pose_world[2]])

    def _vessel_poses(self, state: FleetState) -> np.ndarray:
        return np.array([v.pose_world if v.pose_world is not None else np.full(3, np.nan)
                         for v in state.vessels])

    def _request(self, t: float, i: int, cmd: Any, retry_s: float = REQUEST_RETRY_S,
                 ) -> list[AddressedCommand]:
        key = (i, type(cmd).__name__)
        last = self._last_request.get(key)
        if last is not None and t - last < retry_s:
            return []
        self._last_request[key] = t
        return [(i, cmd)]

    def _safe_commands(self) -> list[AddressedCommand]:
        cmds: list[AddressedCommand] = []
        for i in range(self.n):
            cmds.append((i, ThrustCommand(0.0)))
            cmds.append((i, ModeCommand(MODE_HOLD)))
        return cmds

    def _set_phase(self, phase: str, t: float) -> None:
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
        self.log.add_tick(LogRow(state.time_s, self.phase, pose, self._vessel_poses(state),
                                 self.target_pose.copy()))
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
        c = self.cfg
        pg: dict[str, Any] = {"method": c.attachment.method}
        if self.attachment is not None:
            a = self.attachment
            J = thrust_jacobian(a.poses_body, c.object.mass_kg, c.object.inertia_kg_m2)
            pg.update({
                "measure": c.attachment.measure,
                "V_initial": float(ellipsoid_volume(thrust_jacobian(
                    self.initial_phantom_poses, c.object.mass_kg, c.object.inertia_kg_m2))),
                "V_final": ellipsoid_volume(J),
                "V_normalised_final": ellipsoid_volume(
                    normalised_jacobian(J, c.object.mass_kg, c.object.inertia_kg_m2)),
                "iterations": int(a.iterations),
                "V_monotone": bool(a.monotone),
                "min_separation_m": float(min_pairwise_distance_m(a.poses_body[:, :2])),
                "poses": np.round(a.poses_body, 6).tolist(),
            })
        eng = {
            "method": c.engagement.method,
            "latched": [b is not None for b in self.latched_body],
            "latch_time_s": [None if x is None else round(float(x), 3) for x in self.latch_time_s],
            "max_hull_intrusion_m": float(self.max_hull_intrusion_m),
            "min_vessel_distance_m": (float(self.min_vessel_distance_m)
                                      if math.isfinite(self.min_vessel_distance_m) else None),
            "vessel_contacts": int(self.contact_events),
        }
        manip: dict[str, Any] = {"allocator": c.manipulation.allocator}
        final_error = None
        if self.log.last_object_pose is not None:
            final_error = pose_error_world(self.waypoints[-1], self.log.last_object_pose)
        manip_ticks = self.log.manip.count
        last = self._last_object
        final_speed = (None if last is None
                       else float(np.hypot(*np.asarray(last.velocity_world, float)[:2])))
        manip.update({
            "settle_time_s": None if self.settle_time_s is None else round(self.settle_time_s, 3),
            "final_error": None if final_error is None else [float(x) for x in final_error],
            "overshoot_m": self._overshoot_m(),
            "max_thrust_ratio": float(self.max_thrust_ratio),
            "saturated_fraction": (self.log.saturated_ticks / manip_ticks) if manip_ticks
            else 0.0,
            # the error above is at rest: "done" needs speed and turn rate within tolerance
            "final_speed_mps": final_speed,
            "dropped": {c.vessels[i].name: why for i, why in self.dropped.items()},
            "safe_stop": self.safe_stop,
        })
        pos_err = (float(np.hypot(final_error[0], final_error[1]))
                   if final_error is not None else math.inf)
        ang_err = abs(float(final_error[2])) if final_error is not None else math.inf
        checks = {
            f"mission ended in phase {self.phase}": self.phase == "done",
            "not every vessel latched": all(eng["latched"]),
            f"final position error {pos_err:.3f} m > {c.mission.settle_position_m} m":
                pos_err <= c.mission.settle_position_m,
            f"final angle error {ang_err:.3f} rad > {c.mission.settle_angle_rad:.3f} rad":
                ang_err <= c.mission.settle_angle_rad,
            f"max thrust ratio {self.max_thrust_ratio:.6f} > 1": self.max_thrust_ratio <= 1.0,
            f"hull intrusion {eng['max_hull_intrusion_m']:.3f} m":
                eng["max_hull_intrusion_m"] <= 0.0,
            f"{eng['vessel_contacts']} vessel-vessel contact(s)": eng["vessel_contacts"] == 0,
            "capability V decreased during pose generation": bool(pg.get("V_monotone", False)),
        }
        failed = [what for what, ok in checks.items() if not ok]
        success = not failed
        return {
            "pose_generation": pg,
            "engagement": eng,
            "manipulation": manip,
            "success": success,
            "phase": self.phase,
            "failure": self.failure or ("; ".join(failed) if failed else None),
        }

    def _overshoot_m(self) -> float:
        """Largest excursion past the target along the manipulation's start->target line
        (a running value, see :meth:`_log`)."""
        if self._manip_start_pose is None or not self.log.manip.count:
            return 0.0
        return max(0.0, self.log.overshoot_m) if self.log.overshoot_m is not None else 0.0


# --- module-level helpers (pure) ------------------------------------------------------------
def allocate(name: str, J: np.ndarray, demand_body: np.ndarray, forward_limit_n: np.ndarray,
             reverse_limit_n: np.ndarray, *, null_space_gain_K_N: float = 1.0,
             max_iterations: int = 50, literal_max_scale: bool = False) -> AllocationResult:
    """Dispatch to the configured allocator ("pinv", "paper" or "optimal")."""
    if name == "pinv":
        return allocate_pinv_scaled(J, demand_body, forward_limit_n, reverse_limit_n)
    if name == "paper":
        return allocate_null_space_redistribution(
            J, demand_body, forward_limit_n, reverse_limit_n,
            null_space_gain_K_N=null_space_gain_K_N, max_iterations=max_iterations,
            literal_max_scale=literal_max_scale)
    if name == "optimal":
        from controllers.allocation_optimal import allocate_optimal

        return allocate_optimal(J, demand_body, forward_limit_n, reverse_limit_n)
    raise ValueError(f"unknown allocator {name!r}")


def initial_phantom_poses(cfg: MissionConfig, state: FleetState,
                          obj: ObjectState) -> np.ndarray:
    """Body-frame phantom poses where the centre->vessel rays meet the hull (NOTES P7)."""
    s0, th0 = _initial_phantoms(cfg, state, obj)
    return poses_from_phantoms(cfg.object.hull, s0, th0)


def _initial_phantoms(cfg: MissionConfig, state: FleetState,
                      obj: ObjectState) -> tuple[np.ndarray, np.ndarray]:
    poses = np.array([v.pose_world for v in state.vessels])
    pos_body = world_to_body_point(obj.pose_world, poses[:, :2])
    head_body = poses[:, 2] - obj.pose_world[2]
    return initial_phantoms(cfg.object.hull, pos_body, head_body,
                            cfg.attachment.achievable_cone_rad)


def plan_attachment(cfg: MissionConfig, state: FleetState, obj: ObjectState) -> AttachmentResult:
    """Run the configured pose generator from the vessels' current poses (NOTES P7)."""
    a = cfg.attachment
    hull = cfg.object.hull
    s0, th0 = _initial_phantoms(cfg, state, obj)
    measure = CapabilityMeasure(
        kind="volume" if a.measure == "volume" else "task_compatibility",
        direction_body=a.task_direction_body,
        literal_task_compatibility=a.literal_task_compatibility,
        normalised_jacobian=a.normalised_jacobian,
    )
    kwargs = dict(measure=measure, cone_half_angle_rad=a.achievable_cone_rad,
                  min_separation_m=a.min_separation_m, max_iterations=a.max_iterations)
    if a.method == "global":
        from controllers.attachment import generate_attachment_poses_global

        return generate_attachment_poses_global(hull, s0, th0, cfg.object.mass_kg,
                                                cfg.object.inertia_kg_m2, starts=a.global_starts,
                                                **kwargs)
    return generate_attachment_poses(hull, s0, th0, cfg.object.mass_kg,
                                     cfg.object.inertia_kg_m2, **kwargs)


def _within_rest(m: MissionSettings, velocity_world: np.ndarray) -> bool:
    """``velocity_world`` [vx, vy, w] within ``m.settle_speed_mps`` and
    ``m.settle_yaw_rate_radps``."""
    return (float(np.hypot(velocity_world[0], velocity_world[1])) <= m.settle_speed_mps
            and abs(float(velocity_world[2])) <= m.settle_yaw_rate_radps)
