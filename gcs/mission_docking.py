"""The docking phases of the mission: connect, prepare, plan (NOTES P7, eq. 5), engage
(the engagement controller, latch requests in capture tolerance, NOTES P13) and the latch
bookkeeping, as a part of :class:`gcs.mission.Mission`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.angles import body_to_world_point, world_to_body_point, wrap_angle_rad
from controllers.attachment import AttachmentResult
from controllers.engagement import Planner, engagement_step, start_engagement
from controllers.kinematics import min_turn_radius_m
from controllers.object_estimate import attachment_pose_from_world
from gcs.controller_settings import engagement_config
from gcs.mission_control import (
    MIN_SETPOINT_MPS,
    guidance_command,
    initial_phantom_poses,
    plan_attachment,
)
from gcs.mission_estimator import DETACH_FRESH_S, pose_age_s, pose_now
from gcs.mission_host import MissionHost
from gcs.mission_phase import Phase
from gcs.vessel import (
    MODE_GUIDED,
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

TELEMETRY_POSITION_RESOLUTION_M = 0.015  # GLOBAL_POSITION_INT: 1e-7 deg ~ 1.1 cm
# after a latch is counted its attachment offset is measured again for this long (mission s)
# and replaced when it differs by more than this (DockingPhases._remeasure_latch)
LATCH_SETTLE_S = 1.0
LATCH_REMEASURE_M = 0.03
LATCH_REMEASURE_RAD = 0.035  # 2 deg


def _plain_setpoints(velocities: np.ndarray, astern_mps: list[float]) -> np.ndarray:
    """(n,) the vessels whose command is their velocity as it is: not backing off, finite
    and at least ``MIN_SETPOINT_MPS`` fast (:func:`gcs.mission_control.guidance_command`'s
    last case, tested for the fleet in one pass; the others go through it).

    >>> _plain_setpoints(np.array([[1.0, 0.0], [0.0, 0.0], [np.nan, 1.0], [0.0, 1.0]]),
    ...                  [0.0, 0.0, 0.0, 0.4]).tolist()
    [True, False, False, False]
    """
    v = np.asarray(velocities, float).reshape(-1, 2)
    with np.errstate(invalid="ignore"):
        return (np.isfinite(v).all(axis=1) & (np.hypot(v[:, 0], v[:, 1]) >= MIN_SETPOINT_MPS)
                & ~(np.asarray(astern_mps, float) > 0))


class DockingPhases(MissionHost):
    """connect -> prepare -> plan -> engage, mixed into :class:`gcs.mission.Mission`
    (which holds the state declared here)."""

    if TYPE_CHECKING:
        phase_started_s: float | None
        attachment: AttachmentResult | None
        initial_phantom_poses: np.ndarray | None
        attachment_body: np.ndarray | None
        latch_time_s: list[float | None]
        _latch_refused: list[bool]
        _latch_seen_s: list[float | None]
        engage_started_s: float | None
        _engagement: Any
        planner: Planner

        def _vessel_poses(self, state: FleetState) -> np.ndarray: ...

    def _phase_start_s(self) -> float:
        """When the current phase began (Mission.step sets it before any phase runs)."""
        assert self.phase_started_s is not None
        return self.phase_started_s

    def _phase_connect(self, state: FleetState, obj: ObjectState | None) -> list[AddressedCommand]:
        missing = [v.name for v in state.vessels if v.pose_world is None or not v.link_healthy]
        if obj is None:
            missing.append("object tracker")
        if not missing:
            self._set_phase(Phase.PREPARE, state.time_s)
        elif state.time_s - self._phase_start_s() > self.cfg.gcs.arm_timeout_s:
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
            self._set_phase(Phase.PLAN, state.time_s)
        elif state.time_s - self._phase_start_s() > self.cfg.gcs.arm_timeout_s:
            return self._fail(state.time_s, "vessels not ready: " + "; ".join(waiting))
        return cmds

    def _phase_plan(self, state: FleetState, obj: ObjectState | None) -> list[AddressedCommand]:
        missing = [v.name for v in state.vessels if v.pose_world is None]
        if obj is None or missing:  # telemetry dropped (bad values) since connect: wait
            if state.time_s - self._phase_start_s() > self.cfg.gcs.arm_timeout_s:
                return self._fail(state.time_s, "no pose to plan from: "
                                  + ", ".join(missing + ([] if obj else ["object"])))
            return [(v.index, HeadingSpeedCommand(float(v.pose_world[2]), 0.0))
                    for v in state.vessels if v.pose_world is not None]
        far = self.safety.far_vessels(state, obj)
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
        self._set_phase(Phase.ENGAGE, state.time_s)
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
            planner=self.planner,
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
        far = self.safety.far_vessels(state, obj)
        if far:
            return self._fail(t, far)
        attached = self._attached(state)
        poses = self._vessel_poses(state)
        velocities, ready, self._engagement = engagement_step(
            self._engagement, t, poses, attached,
            body_to_world_point(obj.pose_world, self.cfg.object.hull.vertices_m),
            self._targets_world(obj), planner=self.planner,
        )
        self._drain_engagement_events(t)
        gave_up = [i for i, st in enumerate(self._engagement.status) if st == "failed"]
        if gave_up:
            names = ", ".join(self.cfg.vessels[i].name for i in gave_up)
            why = "; ".join(self._engagement.failures.get(i, "") for i in gave_up)
            return self._fail(t, f"engagement failed for {names}: {why}")
        cmds = self._engage_commands(state, obj, poses, attached, velocities, ready)
        if all(b is not None for b in self.latched_body) and all(
                v.mode == MODE_MANUAL for v in state.vessels):
            self._set_phase(Phase.MANIPULATE, t)
            self.manip_started_s = t
        elif t - (self.engage_started_s or t) > self.cfg.engagement.timeout_s:
            free = [v.name for v in state.vessels if not attached[v.index]]
            return self._fail(t, "engagement timed out; not latched: " + ", ".join(free))
        return cmds

    def _engage_commands(self, state: FleetState, obj: ObjectState, poses: np.ndarray,
                         attached: np.ndarray, velocities: np.ndarray, ready: np.ndarray,
                         ) -> list[AddressedCommand]:
        """A latched vessel: MANUAL, zero thrust; a free one: GUIDED, its guidance, and a
        grab once it is ready and in capture tolerance."""
        assert self._engagement is not None
        t = state.time_s
        targets = self._targets_world(obj)
        astern = list(self._engagement.astern_speed_mps or [0.0] * len(state.vessels))
        for i in np.flatnonzero(self._held_off_hull(obj, poses, attached)).tolist():
            astern[i] = max(astern[i], self._engagement.config.brake_astern_mps)
        plain = _plain_setpoints(velocities, astern).tolist()
        rows = list(np.array(velocities, dtype=float))  # each setpoint its own row of a copy
        is_attached, is_ready = np.asarray(attached, bool).tolist(), np.asarray(ready).tolist()
        cmds: list[AddressedCommand] = []
        for v in state.vessels:
            i = v.index
            if is_attached[i]:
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
            if plain[i]:  # what guidance_command returns for it, decided fleet-wide
                cmds.append((i, VelocityCommand(rows[i])))
            else:
                cmds.append((i, self._guidance_command(v, velocities[i], astern[i])))
            if is_ready[i] and not v.latched and self._in_capture(v, targets[i]):
                cmds += self._request(t, i, GripperCommand(True), retry_s=0.5)
        return cmds

    def _held_off_hull(self, obj: ObjectState, poses_world: np.ndarray,
                       attached: np.ndarray) -> np.ndarray:
        """(n,) the free vessels (docking method; ``poses_world`` (n, 3), NaN rows unknown)
        closer to the hull than the engagement's stop point (``stop_margin_m``, signed
        distance): each is held off the hull by the slow astern target the engagement uses
        at its stop point, whatever its guidance says.

        Nothing else may drive a free boat deeper: behind a lossy link a grab lands late
        (the MAVLink channel resends it after its command timeout), the gripper closes
        wherever the boat then is, and a boat snapped onto the hull away from its
        attachment point is released right there, on the hull; its pass would then steer
        it through the hull towards its stop point (a hull intrusion). Held astern it backs
        off slowly: a grab in flight still closes within the capture distance, and a boat
        that does not latch misses its pass and backs off (tests/test_docking_late_grab.py)."""
        cfg = self._engagement.config
        pos = np.asarray(poses_world, float)[:, :2]
        held = np.zeros(len(pos), bool)
        if cfg.method != "docking":
            return held
        hull = self.cfg.object.hull
        # the hull lies within its circumradius of the object's origin: a vessel further out
        # than that plus the margin is certainly clear (most of a large fleet)
        reach_m = float(np.max(np.hypot(*hull.vertices_m.T))) + cfg.stop_margin_m
        with np.errstate(invalid="ignore"):
            near = np.hypot(*(pos - obj.pose_world[:2]).T) < reach_m  # NaN: False
        near &= ~np.asarray(attached, bool)
        if near.any():
            body = np.atleast_2d(world_to_body_point(obj.pose_world, pos[near]))
            held[near] = np.atleast_1d(hull.signed_distance_m(body)) < cfg.stop_margin_m
        return held

    @staticmethod
    def _guidance_command(v: VesselState, velocity: np.ndarray, astern_mps: float,
                          ) -> VelocityCommand | HeadingSpeedCommand:
        return guidance_command(v, velocity, astern_mps)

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

    def _note_latches(self, state: FleetState) -> None:
        """A vessel whose gripper reports closed counts as latched only if it is where it
        should be: within the capture tolerance of its planned attachment point (NOTES
        P13). Its attachment offset is then measured against the object pose (the
        tracker's, else the last one known), and measured again while it settles
        (:meth:`_remeasure_latch`). A closed gripper elsewhere is reported, and the engage
        phase opens it again."""
        ref = self.estimator.fresh_tracker(state) or self.estimator.last_object
        for v in state.vessels:
            i = v.index
            if not v.latched:
                if self.latched_body[i] is not None and self.phase == Phase.ENGAGE:
                    self._event(state.time_s, "detached", f"{v.name} gripper opened", v.name)
                    self.latched_body[i] = None
                    self.latch_time_s[i] = None
                    self._latch_seen_s[i] = None
                self._latch_refused[i] = False
                continue
            if self.latched_body[i] is not None:
                self._remeasure_latch(state, v)
                continue
            if v.pose_world is None or ref is None or self.attachment_body is None:
                continue
            target = np.concatenate([
                body_to_world_point(ref.pose_world, self.attachment_body[i, :2]),
                [self.attachment_body[i, 2] + ref.pose_world[2]]])
            dist = float(np.hypot(*(v.pose_world[:2] - target[:2])))
            if dist > self._capture_limit_m():
                if not self._latch_refused[i]:
                    self._latch_refused[i] = True
                    self._event(state.time_s, "engagement",
                                f"{v.name}: grab acknowledged {dist:.2f} m from its attachment "
                                "point: not counted as latched, releasing", v.name)
                continue
            self.latched_body[i] = attachment_pose_from_world(ref.pose_world, v.pose_world)
            self._latch_seen_s[i] = state.time_s
            self.latch_time_s[i] = state.time_s - (self.engage_started_s or state.time_s)
            self._event(state.time_s, "latched", f"{v.name} latched ({dist:.2f} m from its "
                        "attachment point)", v.name)

    def _remeasure_latch(self, state: FleetState, v: VesselState) -> None:
        """For ``LATCH_SETTLE_S`` after a latch was counted, its attachment offset is
        measured again on each tick's telemetry (the vessel's pose and the tracker's, both
        at most ``DETACH_FRESH_S`` old, brought to the tick) and kept if it differs by more
        than ``LATCH_REMEASURE_M`` / ``LATCH_REMEASURE_RAD`` and is still within the capture
        tolerance. The offset taken when the grab was acknowledged can be from telemetry
        sampled before the gripper pulled the boat onto the hull (the simulated one snaps
        it on, a real one draws it against its fenders): 12 cm in a 10x demo, and the pose
        fused from the latched vessels when the tracker went stale then put the object
        12 cm from where it was, so every free vessel re-planned from beside the hull,
        found no path, and the mission failed."""
        i = v.index
        since = self._latch_seen_s[i]
        t = state.time_s
        if since is None or t - since > LATCH_SETTLE_S or v.pose_world is None \
                or self.attachment_body is None or pose_age_s(v, t) > DETACH_FRESH_S:
            return
        obj = self.estimator.tracker_pose_now(state)
        if obj is None:
            return
        new = attachment_pose_from_world(obj, pose_now(v, t))
        old = self.latched_body[i]
        assert old is not None
        moved_m = float(np.hypot(*(new[:2] - old[:2])))
        if (moved_m <= LATCH_REMEASURE_M
                and abs(float(wrap_angle_rad(new[2] - old[2]))) <= LATCH_REMEASURE_RAD):
            return
        if float(np.hypot(*(new[:2] - self.attachment_body[i, :2]))) > self._capture_limit_m():
            return  # (the safety monitor judges a vessel that comes off its point)
        self.latched_body[i] = new
        self._event(t, "engagement", f"{v.name}: attachment offset measured again on "
                    f"later telemetry ({moved_m:.2f} m from the first)", v.name)

    def _capture_limit_m(self) -> float:
        """How far from its attachment point a latched vessel's telemetry may put it: the
        capture tolerance (NOTES P13) and the position telemetry's resolution."""
        return self.cfg.engagement.capture_distance_m + TELEMETRY_POSITION_RESOLUTION_M

    def _targets_world(self, obj: ObjectState) -> np.ndarray:
        assert self.attachment_body is not None
        pts = body_to_world_point(obj.pose_world, self.attachment_body[:, :2])
        return np.column_stack([pts, self.attachment_body[:, 2] + obj.pose_world[2]])
