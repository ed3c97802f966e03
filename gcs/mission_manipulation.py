"""The phases that move the object, as a part of :class:`gcs.mission.Mission`: manipulate
and hold (eq. 7 to the waypoints in turn through the allocator, eqs. 7-8 or the exact one;
settle, then done), the faults that stop them (degraded mode), and braking (PD on zero
velocity, eq. 7 with the pose terms off) before any stop while the object moves."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from controllers.allocation import AllocationResult
from controllers.manipulation import PdGains, pose_error_world
from gcs.allocation_cache import AllocationCache
from gcs.history import ManipRow, MissionLog
from gcs.mission_control import allocate_for_object
from gcs.mission_host import MissionHost
from gcs.mission_phase import Phase
from gcs.vessel import (
    MODE_MANUAL,
    AddressedCommand,
    FleetState,
    ModeCommand,
    ObjectState,
    ThrustCommand,
)


class ManipulationPhases(MissionHost):
    """manipulate <-> hold -> done, and braking, mixed into :class:`gcs.mission.Mission`
    (which holds the state declared here)."""

    _alloc_cache: AllocationCache | None = None  # made at the first allocation

    if TYPE_CHECKING:
        n: int
        failure: str | None
        log: MissionLog
        waypoints: list[np.ndarray]
        waypoint_index: int
        settled_since_s: float | None
        settle_time_s: float | None
        max_thrust_ratio: float
        forward_limit_n: np.ndarray
        reverse_limit_n: np.ndarray
        gains: PdGains
        _manip_start_time_s: float | None
        _manip_start_pose: np.ndarray | None
        _tick_object: ObjectState | None

        @property
        def target_pose(self) -> np.ndarray: ...
        @property
        def dropped(self) -> dict[int, str]: ...
        def _safe_commands(self) -> list[AddressedCommand]: ...

    def _phase_manipulate(self, state: FleetState, obj: ObjectState | None,
                          ) -> list[AddressedCommand]:
        """manipulate and hold: eq. (7) to the waypoints in turn; settle, then done."""
        t = state.time_s
        stop = self._manipulation_fault(state, obj)
        if stop is not None:
            return stop
        assert obj is not None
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
        if self._settle(obj, err, t):
            self._event(t, "done", "object settled at the target")
            self._set_phase(Phase.DONE, t)
            return self._safe_commands()
        return self._thrust_commands(state, thrust)

    def _manipulation_fault(self, state: FleetState, obj: ObjectState | None,
                            ) -> list[AddressedCommand] | None:
        """The stop commands if the object cannot be moved on (pose lost, a vessel off,
        the tracker disagreeing, detachment); None to carry on (maybe degraded)."""
        t = state.time_s
        if obj is None:
            return self._fail(t, "object pose lost (tracker silent and no latched vessels)")
        lost = [v.name for v in state.vessels if not v.latched and v.index not in self.dropped]
        if lost:
            return self._fail(t, "vessel(s) came off the object: " + ", ".join(lost), state)
        disagreement = self.estimator.tracker_disagreement(state)
        if disagreement:
            self._event(t, "tracker", disagreement)
            self.estimator.distrust_tracker = True
            return self._fail(t, disagreement, state)
        detached = self.safety.detached_vessels(state)
        if detached:
            for _, name, text in detached:
                self._event(t, "detached", text, name)
            if not self.cfg.mission.degraded_mode:
                return self._fail(t, "vessel(s) detached: "
                                  + "; ".join(x for _, _, x in detached), state)
            for i, _, _ in detached:
                self.safety.drop(t, state.vessels[i], "detached from its attachment point")
            too_few = self.safety.too_few()
            if too_few:
                return self._fail(t, too_few, state)
        return None

    def _settle(self, obj: ObjectState, err: np.ndarray, t: float) -> bool:
        """Track the hold at the last waypoint (manipulate <-> hold); True once the object
        has stayed inside tolerance and at rest ``settle_hold_s`` and is at rest now."""
        m = self.cfg.mission
        last = self.waypoint_index == len(self.waypoints) - 1
        inside = (float(np.hypot(err[0], err[1])) <= m.settle_position_m
                  and abs(float(err[2])) <= m.settle_angle_rad
                  and self.safety.at_rest(obj, t))
        if last and inside:
            if self.settled_since_s is None:
                self.settled_since_s = t
                self.settle_time_s = t - (self.manip_started_s or t)
                if self.phase == Phase.MANIPULATE:
                    self._set_phase(Phase.HOLD, t)
            return t - self.settled_since_s >= m.settle_hold_s and self.safety.at_rest_now(obj)
        if self.settled_since_s is not None:
            self._event(t, "unsettled", "object left the target tolerance")
        self.settled_since_s = None
        self.settle_time_s = None
        if self.phase == Phase.HOLD:
            self._set_phase(Phase.MANIPULATE, t)
        return False

    def _thrust_commands(self, state: FleetState, thrust: np.ndarray) -> list[AddressedCommand]:
        """Thrust for every vessel (zero for dropped ones); a vessel dropped because it went
        silent that is heard again, armed, is asked back into MANUAL (its GCS failsafe will
        have put it in HOLD) so that it can rejoin."""
        cmds: list[AddressedCommand] = [(i, ThrustCommand(x))  # tolist: Python floats
                                        for i, x in enumerate(thrust[:self.n].tolist())]
        for i, why in self.dropped.items():
            v = state.vessels[i]
            if (why.startswith("silent") and v.link_healthy and v.armed
                    and v.mode != MODE_MANUAL and i not in self.safety.rebooted):
                cmds += self._request(state.time_s, i, ModeCommand(MODE_MANUAL))
        return cmds

    def _at_rest(self, obj: ObjectState, t: float) -> bool:
        """The windowed at-rest judgement (:meth:`gcs.mission_safety.SafetyMonitor.at_rest`)."""
        return self.safety.at_rest(obj, t)

    def _begin_stop(self, state: FleetState, final_phase: Phase, reason: str,
                    ) -> list[AddressedCommand]:
        t = state.time_s
        self.failure = reason
        obj = self._tick_object
        if obj is None or not self.safety.active() or self.cfg.mission.brake_timeout_s <= 0:
            self._set_phase(final_phase, t)
            return self._safe_commands()
        self.safety.start_braking(t, obj.pose_world, final_phase, reason)
        self._event(t, "braking", f"stopping ({reason}): braking the object first")
        self._set_phase(Phase.BRAKING, t)
        return self._phase_braking(state, obj)

    def _phase_braking(self, state: FleetState, obj: ObjectState | None,
                       ) -> list[AddressedCommand]:
        """PD on zero velocity through the allocator until the object is at rest for
        ``BRAKE_REST_HOLD_S`` (or ``mission.brake_timeout_s``), then zero thrust and HOLD."""
        t = state.time_s
        self.safety.drop_unusable(state)  # brake only with the vessels that can push
        if self.estimator.distrust_tracker:
            obj = self.estimator.fused(state)
        ended = self.safety.braking_ended(obj, t)
        if ended is not None:
            final, reason, text = self.safety.finish_braking(t, obj, ended)
            self._event(t, "stopped", text)
            self.failure = reason
            self._set_phase(final, t)
            return self._safe_commands()
        assert obj is not None
        thrust, _ = self._allocate(obj, t, brake=True)
        self._note_thrust_ratio(thrust)
        return [(i, ThrustCommand(x)) for i, x in enumerate(thrust[:self.n].tolist())]

    def _allocate(self, obj: ObjectState, t: float, *, brake: bool = False,
                  ) -> tuple[np.ndarray, AllocationResult]:
        """Thrust (n,) for the active vessels (zero for the others): eq. (7) towards the
        target, or (``brake``) with the pose terms off, i.e. PD on zero velocity; on the
        object predicted a round trip ahead (latency compensation)."""
        cache = self._alloc_cache
        if cache is None:
            cache = self._alloc_cache = AllocationCache()
        c = self.cfg.object
        act = cache.get(self.safety.active(), self.latched_body, c.mass_kg, c.inertia_kg_m2,
                        self.forward_limit_n, self.reverse_limit_n, self.safety.full_rank)
        obj = self.estimator.predicted(obj, t)
        target = obj.pose_world if brake else self.target_pose
        allocator = self.cfg.manipulation.allocator if act.full_rank else "pinv"
        J, result = allocate_for_object(self.cfg, self.gains, act.matrices, obj, target,
                                        allocator, act.forward_limit_n, act.reverse_limit_n)
        thrust = np.zeros(self.n)
        thrust[act.index] = result.thrust_n
        self.estimator.note_command(t, J @ result.thrust_n)
        if len(act.active) < self.n:  # the log keeps one column per vessel
            raw = np.zeros(self.n)
            raw[act.index] = result.raw_thrust_n
            result = dataclasses.replace(result, thrust_n=thrust, raw_thrust_n=raw)
        return thrust, result

    def _note_thrust_ratio(self, thrust: np.ndarray) -> None:
        ratio = np.where(thrust >= 0, thrust / self.forward_limit_n,
                         -thrust / self.reverse_limit_n)
        self.max_thrust_ratio = max(self.max_thrust_ratio, float(np.max(ratio)))
