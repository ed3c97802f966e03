"""The mission's safety monitor: what stops the mission, or takes a vessel out of J.

- lost vessels (silent, disarmed, out of MANUAL while the object moves), vessels too far
  to dock, the mission's ``max_duration_s``;
- degraded mode (``mission.degraded_mode``): a latched vessel that cannot push (silent,
  disarmed, out of MANUAL, rebooted, gripper open) is dropped from J while the others keep
  rank 3; one that comes back on its attachment point rejoins (a rebooted one never does);
- reboot detection (the transport's boot count);
- detachment: a latched vessel off its attachment point for ``DETACH_HOLD_S``;
- the at-rest judgement over the velocity window (``mission.settle_speed_window_s``);
- braking before a stop: when it began, when it ends, and the summary's ``safe_stop``.

It decides and remembers; the mission (:mod:`gcs.mission`) acts on its verdicts.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from asv_interface.config import MissionConfig, MissionSettings
from controllers.angles import body_to_world_point, wrap_angle_rad
from controllers.capability import normalised_jacobian, thrust_jacobian
from controllers.object_estimate import object_pose_from_latched_vessels
from gcs.mission_estimator import (
    DETACH_FRESH_S,
    DETACH_HOLD_S,
    FleetBook,
    ObjectEstimator,
    fresh_latched,
    pose_age_s,
    position_now,
)
from gcs.mission_phase import MOVING, Phase
from gcs.vessel import MODE_MANUAL, FleetState, ObjectState, VesselState

BRAKE_REST_HOLD_S = 1.0  # braking ends once the object has been at rest this long
SERVO_OPEN_HOLD_S = 1.0  # a latched vessel's gripper servo at release this long: not gripping
MIN_J_SINGULAR_RATIO = 1e-3  # J of the vessels left: sigma_min / sigma_max below this = rank < 3
UNDER_COMMAND = frozenset({Phase.PLAN, Phase.ENGAGE, Phase.MANIPULATE, Phase.HOLD})

EventFn = Callable[[float, str, str, "str | None"], None]


def within_rest(m: MissionSettings, velocity_world: np.ndarray) -> bool:
    """``velocity_world`` [vx, vy, w] within ``m.settle_speed_mps`` and
    ``m.settle_yaw_rate_radps``."""
    return (float(np.hypot(velocity_world[0], velocity_world[1])) <= m.settle_speed_mps
            and abs(float(velocity_world[2])) <= m.settle_yaw_rate_radps)


class SafetyMonitor:
    """Degraded mode, reboots, detachment, lost vessels, at rest, braking (module docstring)."""

    def __init__(self, cfg: MissionConfig, book: FleetBook, estimator: ObjectEstimator,
                 event: EventFn) -> None:
        self.cfg = cfg
        self.n = len(cfg.vessels)
        self.book = book
        self.estimator = estimator
        self._event = event
        self.rebooted: set[int] = set()
        self._boot_seen: list[int] = [0] * self.n
        self._off_since: dict[int, float] = {}
        self._servo_open_since: dict[int, float] = {}
        # (mission time, object velocity [vx, vy, w]) over the last settle_speed_window_s
        self._velocity_window: collections.deque[tuple[float, np.ndarray]] = \
            collections.deque()
        # braking before a stop: (final phase, reason), when it began, the pose then
        self.stop_outcome: tuple[str, str] | None = None
        self.brake_start: tuple[float, np.ndarray | None] | None = None
        self._rest_since_s: float | None = None
        self.safe_stop: dict[str, Any] | None = None

    @property
    def dropped(self) -> dict[int, str]:
        return self.book.dropped

    # --- the mission as a whole --------------------------------------------------------
    def over_time(self, t: float, start_time_s: float, phase: str) -> str | None:
        """A reason to fail once the mission has run longer than ``max_duration_s``."""
        limit = self.cfg.mission.max_duration_s
        if t - start_time_s > limit:
            return f"mission exceeded max_duration_s = {limit:g} s in phase {phase}"
        return None

    def lost_vessels(self, state: FleetState, phase: str) -> str | None:
        """Once vessels are under command: a link the transport reports lost (silent for
        ``gcs.link_timeout_s`` of mission time, the one clock), a vessel that is no longer
        armed, or a latched vessel leaving MANUAL while the object is being moved (a
        failsafe, a pilot's switch, a stranger's command) ends the mission safely instead of
        commanding a vessel that is not doing what the ground station believes."""
        if phase not in UNDER_COMMAND:
            return None
        if phase in MOVING and self.cfg.mission.degraded_mode:
            return self.update_dropped(state)
        # the transport judges link health with gcs.link_timeout_s of mission time
        silent = [f"{v.name} (silent {v.telemetry_age_s:.1f} s)" for v in state.vessels
                  if not v.link_healthy]
        if silent:
            return "link lost: " + ", ".join(silent)
        disarmed = [v.name for v in state.vessels if not v.armed]
        if disarmed:
            return "vessel(s) disarmed under command: " + ", ".join(disarmed)
        if phase in MOVING:
            off = [f"{v.name} ({v.mode})" for v in state.vessels if v.mode != MODE_MANUAL]
            if off:
                return "vessel(s) left MANUAL while moving the object: " + ", ".join(off)
        return None

    def far_vessels(self, state: FleetState, obj: ObjectState) -> str | None:
        """A vessel further from the object than the operating area is wide cannot be
        docked from here (and would make the planner's grids huge): stop, naming it."""
        limit = 2.0 * float(getattr(self.cfg.mission, "operating_area_radius_m", 1000.0))
        known = [(v.name, p[:2]) for v in state.vessels if (p := v.pose_world) is not None]
        if not known:
            return None
        xy = np.array([p for _, p in known], dtype=np.float64)
        dist = np.hypot(*(xy - obj.pose_world[:2]).T)  # one pass (the fleet's every tick)
        far = [f"{known[k][0]} ({dist[k]:.0f} m)" for k in np.flatnonzero(dist > limit)]
        if far:
            return (f"vessel(s) too far from the object to dock (> {limit:g} m, twice "
                    f"mission.operating_area_radius_m): " + ", ".join(far))
        return None

    def note_reboots(self, state: FleetState, phase: str) -> None:
        """A reboot the transport saw (clock back, a new boot after silence): the autopilot
        is MANUAL, disarmed and its gripper has opened; a latched one is lost for good."""
        for v in state.vessels:
            i = v.index
            if v.boot_count <= self._boot_seen[i]:
                continue
            self._boot_seen[i] = v.boot_count
            was_latched = self.book.latched_body[i] is not None
            if was_latched and phase in (Phase.MANIPULATE, Phase.HOLD, Phase.BRAKING):
                self.rebooted.add(i)
            self._event(state.time_s, "rebooted",
                        f"{v.name} rebooted (boot {v.boot_count}): MANUAL, disarmed, gripper "
                        f"open{'; it is lost to the mission' if was_latched else ''}", v.name)

    # --- degraded mode ---------------------------------------------------------------------
    def active(self) -> list[int]:
        """Latched vessels pushing the object (not dropped), by index."""
        lb = self.book.latched_body
        return [i for i in range(self.n) if lb[i] is not None and i not in self.book.dropped]

    def usable(self, v: VesselState) -> str | None:
        """Why a latched vessel cannot push the object now (None: it can)."""
        if v.index in self.rebooted:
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

    def drop(self, t: float, v: VesselState, why: str) -> None:
        """Take ``v`` out of J (once), saying who is left."""
        if v.index in self.book.dropped:
            return
        self.book.dropped[v.index] = why
        self._off_since.pop(v.index, None)
        left = [self.cfg.vessels[i].name for i in self.active()]
        self._event(t, "degraded", f"{v.name} dropped from J ({why}); carrying on with "
                    f"{len(left)}: {', '.join(left) or 'none'}", v.name)

    def update_dropped(self, state: FleetState) -> str | None:
        """Degraded mode: drop the vessels that cannot push, let back the ones that can
        again; a failure reason if the vessels left cannot move the object."""
        t = state.time_s
        self.drop_unusable(state)
        for v in state.vessels:
            i = v.index
            if i not in self.book.dropped or self.book.latched_body[i] is None:
                continue
            if self.usable(v) is None and i not in self.rebooted:
                off = self.attachment_offset(state, v, fresh_latched(state, self.book, i))
                if off is not None and off[0] <= self.cfg.mission.detach_distance_m:
                    del self.book.dropped[i]
                    self._event(t, "rejoined", f"{v.name} rejoined: heard again, armed, MANUAL, "
                                f"gripper closed and {off[0]:.2f} m from its attachment point "
                                f"(by the {off[1]})", v.name)
        return self.too_few()

    def drop_unusable(self, state: FleetState) -> None:
        """Drop every active latched vessel that cannot push now (:meth:`usable`)."""
        for v in state.vessels:
            if self.book.latched_body[v.index] is not None and v.index not in self.book.dropped:
                why = self.usable(v)
                if why is not None:
                    self.drop(state.time_s, v, why)

    def too_few(self) -> str | None:
        """A reason to stop if the active vessels' J has lost rank 3 (every thruster pushes
        both ways, so with rank 3 the allocation can still reach any goal)."""
        if not self.book.dropped:
            return None
        active = self.active()
        if active and self.full_rank(active):
            return None
        gone = ", ".join(f"{self.cfg.vessels[i].name} ({why})"
                         for i, why in self.book.dropped.items())
        return (f"too few vessels left to move the object ({len(active)} of {self.n}; their J "
                f"has rank < 3): lost {gone}")

    def full_rank(self, active: list[int]) -> bool:
        """The normalised J of the ``active`` vessels has rank 3 (sigma ratio test)."""
        c = self.cfg.object
        J = thrust_jacobian(np.array([self.book.latched_body[i] for i in active]), c.mass_kg,
                            c.inertia_kg_m2)
        sv = np.linalg.svd(normalised_jacobian(J, c.mass_kg, c.inertia_kg_m2),
                           compute_uv=False)
        return len(sv) == 3 and float(sv[-1]) > MIN_J_SINGULAR_RATIO * float(sv[0])

    # --- detachment ------------------------------------------------------------------------
    def attachment_offset(self, state: FleetState, v: VesselState,
                          known: list[VesselState]) -> tuple[float, str] | None:
        """How far ``v`` is from where its attachment point is on the object, and by what
        reference: the tracker's pose (brought forward to the tick) while it is fresh,
        else the pose fused from at least two *other* fresh latched vessels (else None)."""
        t = state.time_s
        lb = self.book.latched_body
        ref = self.estimator.tracker_pose_now(state)
        src = "tracker"
        if ref is None:
            others = [u for u in known if u.index != v.index]
            if len(others) < 2:
                return None
            ref = object_pose_from_latched_vessels(
                np.array([u.pose_world for u in others]),
                np.array([lb[u.index] for u in others]))
            src = "other vessels"
        if v.pose_world is None or pose_age_s(v, t) > DETACH_FRESH_S:
            return None
        body = lb[v.index]
        assert body is not None
        off = float(np.hypot(*(position_now(v, t) - body_to_world_point(ref, body[:2]))))
        return off, src

    def detached_vessels(self, state: FleetState) -> list[tuple[int, str, str]]:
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
        known = fresh_latched(state, self.book)
        for v in known:
            measured = self.attachment_offset(state, v, known)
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

    # --- at rest ---------------------------------------------------------------------------
    def at_rest(self, obj: ObjectState, t: float) -> bool:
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
        return within_rest(self.cfg.mission, np.mean([v for _, v in window], axis=0))

    def at_rest_now(self, obj: ObjectState) -> bool:
        """This reading alone within the settle speed and turn rate ("done" needs both)."""
        return within_rest(self.cfg.mission, np.asarray(obj.velocity_world, dtype=float))

    # --- braking ---------------------------------------------------------------------------
    def start_braking(self, t: float, pose_world: np.ndarray, final_phase: str,
                      reason: str) -> None:
        """Remember why and from where the object is being braked."""
        self.stop_outcome = (final_phase, reason)
        self.brake_start = (t, pose_world.copy())
        self._rest_since_s = None

    def braking_ended(self, obj: ObjectState | None, t: float) -> str | None:
        """Why braking ends now (None: keep braking): pose lost, no vessel left, at rest
        for ``BRAKE_REST_HOLD_S``, or ``mission.brake_timeout_s``."""
        assert self.brake_start is not None
        ended = None
        if obj is None:
            ended = "object pose lost"
        elif not self.active():
            ended = "no vessel left to brake with"
        elif self.at_rest(obj, t):
            self._rest_since_s = t if self._rest_since_s is None else self._rest_since_s
            if t - self._rest_since_s >= BRAKE_REST_HOLD_S:
                ended = "at rest"
        else:
            self._rest_since_s = None
        if ended is None and t - self.brake_start[0] >= self.cfg.mission.brake_timeout_s:
            ended = f"brake_timeout_s = {self.cfg.mission.brake_timeout_s:g} s"
        return ended

    def finish_braking(self, t: float, obj: ObjectState | None, ended: str,
                       ) -> tuple[str, str, str]:
        """Record the summary's ``safe_stop``; (final phase, reason, the event's text)."""
        assert self.stop_outcome is not None and self.brake_start is not None
        final, reason = self.stop_outcome
        t0, p0 = self.brake_start
        coast_m = coast_rad = speed = None
        if obj is not None and p0 is not None:
            coast_m = float(np.hypot(*(obj.pose_world[:2] - p0[:2])))
            coast_rad = abs(float(wrap_angle_rad(obj.pose_world[2] - p0[2])))
            speed = float(np.hypot(*np.asarray(obj.velocity_world, float)[:2]))
        self.safe_stop = {"reason": reason, "braked_s": round(t - t0, 3), "ended": ended,
                          "coast_m": coast_m, "coast_rad": coast_rad,
                          "speed_at_end_mps": speed}
        text = (f"object braked for {t - t0:.1f} s ({ended}); coasted "
                + (f"{coast_m:.2f} m, {math.degrees(coast_rad or 0.0):.0f} deg"
                   if coast_m is not None else "an unknown distance"))
        return final, reason, text
