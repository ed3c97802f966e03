"""The object-pose estimator of the mission: which pose the ground station steers by.

- the tracker's pose while it is fresh (at most ``OBJECT_STALE_S`` old);
- else the pose fused from the latched vessels (their poses and the attachment offsets
  measured at latch), its velocity a low-passed difference of fused poses;
- else, before manipulation, the last pose known (the object is taken to be at rest while
  the vessels dock);
- the object predicted one link round trip ahead under the accelerations commanded
  meanwhile (``manipulation.latency_compensation``, eq. 4);
- the tracker checked against the pose fused from the latched vessels (a spoofed or
  failing tracker, or boats that came off together).

The mission's bookkeeping of who holds the object where (:class:`FleetBook`) is shared
with the safety monitor (:mod:`gcs.mission_safety`).
"""

from __future__ import annotations

import collections
import collections.abc
import dataclasses
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from asv_interface.config import MissionConfig
from controllers.object_dynamics import predict_object_state
from controllers.object_estimate import object_pose_from_latched_vessels
from gcs.telemetry import MAX_LOCAL_M
from gcs.vessel import FleetState, ObjectState, VesselState

OBJECT_STALE_S = 1.0
FUSED_VELOCITY_TIME_CONSTANT_S = 0.15
DETACH_HOLD_S = 2.0  # a latched vessel must be off its attachment point this long ...
DETACH_FRESH_S = 0.5  # ... judged only on telemetry (and a tracker pose) at most this old
ACCEL_LOG_LEN = 200  # commands kept for the object predictor (10 s at 20 Hz)
MAX_PREDICTION_S = 1.0  # a longer round trip is predicted over this much only


@dataclass
class FleetBook:
    """Who holds the object where: the attachment pose measured at latch (body frame,
    None: not latched) and the latched vessels dropped from J in degraded mode (index ->
    why)."""

    latched_body: list[np.ndarray | None]
    dropped: dict[int, str] = field(default_factory=dict)


def _pose_ok(p: np.ndarray | None) -> bool:
    return (p is not None and bool(np.all(np.isfinite(p)))
            and max(abs(float(p[0])), abs(float(p[1]))) <= MAX_LOCAL_M)


def _vessel_sane(v: VesselState) -> VesselState:
    if (v.pose_world is None or _pose_ok(v.pose_world)) and math.isfinite(v.link_rtt_s) \
            and not math.isnan(v.telemetry_age_s) \
            and bool(np.all(np.isfinite(v.velocity_world_mps))):
        return v
    return dataclasses.replace(
        v, pose_world=v.pose_world if _pose_ok(v.pose_world) else None,
        link_rtt_s=v.link_rtt_s if math.isfinite(v.link_rtt_s) else 0.0,
        telemetry_age_s=math.inf if math.isnan(v.telemetry_age_s) else v.telemetry_age_s,
        velocity_world_mps=(v.velocity_world_mps
                            if np.all(np.isfinite(v.velocity_world_mps)) else np.zeros(2)))


def sanitised(state: FleetState) -> FleetState:
    """``state`` with what no transport passes on made harmless (the transports reject
    such telemetry already: :mod:`gcs.telemetry`): a non-finite pose, or one further than
    ``MAX_LOCAL_M`` from the origin, is unknown; a non-finite velocity is zero, round trip
    0, age infinite. The same object when all is well.

    >>> from gcs.vessel import ObjectState
    >>> v = VesselState(0, "a", 0.0, np.array([1.0, float("nan"), 0.0]))
    >>> s = sanitised(FleetState(0.0, (v,), ObjectState(0.0, np.zeros(3), np.zeros(3))))
    >>> s.vessels[0].pose_world is None, s.object is not None
    (True, True)
    """
    vessels = tuple(_vessel_sane(v) for v in state.vessels)
    obj = state.object
    if obj is not None and not (_pose_ok(obj.pose_world) and math.isfinite(obj.time_s)):
        obj = None
    elif obj is not None and not np.all(np.isfinite(obj.velocity_world)):
        obj = dataclasses.replace(obj, velocity_world=np.zeros(3))
    if obj is state.object and all(a is b for a, b in zip(vessels, state.vessels,
                                                          strict=True)):
        return state
    return FleetState(state.time_s, vessels, obj)


def pose_age_s(v: VesselState, t: float) -> float:
    """How old a vessel's pose is at tick ``t``."""
    return max(t - v.time_s, v.telemetry_age_s)


def position_now(v: VesselState, t: float) -> np.ndarray:
    """A vessel's position brought forward to tick ``t`` by its velocity: the vessels'
    and the tracker's poses are of different ages, and the object may be moving fast."""
    pose = v.pose_world
    assert pose is not None, "position_now needs a vessel whose pose is known"
    return pose[:2] + np.asarray(v.velocity_world_mps, float)[:2] * pose_age_s(v, t)


def pose_now(v: VesselState, t: float) -> np.ndarray:
    """:func:`position_now` with the vessel's last reported heading: [x_m, y_m, theta_rad]."""
    pose = v.pose_world
    assert pose is not None, "pose_now needs a vessel whose pose is known"
    return np.concatenate([position_now(v, t), pose[2:3]])


def fresh_latched(state: FleetState, book: FleetBook, also: int | None = None,
                  ) -> list[VesselState]:
    """Latched vessels (not dropped, except ``also``) whose telemetry is recent enough
    to compare (at most ``DETACH_FRESH_S`` old: on a busy link the object moves on)."""
    t = state.time_s
    return [v for v in state.vessels if v.pose_world is not None
            and book.latched_body[v.index] is not None
            and (v.index not in book.dropped or v.index == also)
            and pose_age_s(v, t) <= DETACH_FRESH_S]


class ObjectEstimator:
    """The object's pose and velocity as the mission sees them (see the module docstring)."""

    def __init__(self, cfg: MissionConfig, book: FleetBook) -> None:
        self.cfg = cfg
        self.book = book
        self.last_object: ObjectState | None = None
        self.distrust_tracker = False
        self.rtt_s = 0.0
        self._fused_velocity = np.zeros(3)
        self._prev_fused: tuple[float, np.ndarray] | None = None
        self._tracker_off_since: float | None = None
        self._tracker_ok_since: float | None = None
        # (time sent, body acceleration J u) of the last commands, for the predictor
        self._accel_log: collections.deque[tuple[float, np.ndarray]] = collections.deque(
            maxlen=ACCEL_LOG_LEN)
        self._accel_unsorted = False  # a command noted earlier than the one before it

    def fresh_tracker(self, state: FleetState) -> ObjectState | None:
        """The tracker's object state if it is at most ``OBJECT_STALE_S`` old."""
        obj = state.object
        if obj is not None and state.time_s - obj.time_s <= OBJECT_STALE_S:
            return obj
        return None

    def estimate(self, state: FleetState, docking: bool) -> ObjectState | None:
        """Tracker pose if fresh; else fused from the latched vessels; else, while
        ``docking`` (prepare, plan, engage), the last pose known at rest."""
        obj = self.fresh_tracker(state)
        if obj is not None:  # a later dropout starts its fused estimate afresh
            self._prev_fused = None
            self._fused_velocity = np.asarray(obj.velocity_world, dtype=float).copy()
        else:
            obj = self.fused(state)
        if obj is None and self.last_object is not None and docking:
            obj = ObjectState(self.last_object.time_s, self.last_object.pose_world,
                              np.zeros(3), source="last-known")
        if obj is not None and obj.source != "last-known":
            self.last_object = obj
        return obj

    def fused(self, state: FleetState) -> ObjectState | None:
        """The pose fused from the latched vessels not dropped; its velocity a first-order
        low-pass of the differenced poses."""
        lb = self.book.latched_body
        known = [(v.pose_world, lb[v.index]) for v in state.vessels
                 if v.latched and v.pose_world is not None and v.index not in self.book.dropped
                 and lb[v.index] is not None]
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

    # --- latency compensation ---------------------------------------------------------
    def note_round_trip(self, state: FleetState) -> None:
        """The median link round trip of this tick (capped at ``MAX_PREDICTION_S``)."""
        rtts = sorted(v.link_rtt_s for v in state.vessels if v.link_rtt_s > 0)
        self.rtt_s = min(rtts[len(rtts) // 2], MAX_PREDICTION_S) if rtts else 0.0

    def note_command(self, t: float, body_acceleration: np.ndarray) -> None:
        """The body acceleration ``J u`` commanded at ``t`` (for :meth:`predicted`)."""
        log = self._accel_log
        if log and not t >= log[-1][0]:
            self._accel_unsorted = True  # :meth:`predicted` then reads the whole log
        log.append((t, body_acceleration))

    def predicted(self, obj: ObjectState, t: float) -> ObjectState:
        """The object one link round trip ahead of what was observed, under the
        accelerations commanded meanwhile (eq. 4; ``manipulation.latency_compensation``):
        a pose seen a round trip late, acted on by a command arriving later still, makes
        the PD of eq. (7) chase the past (with 0.2 s and K_v = 10, K_v x delay > pi / 2:
        a limit cycle that never comes to rest)."""
        rtt = self.rtt_s
        if not self.cfg.manipulation.latency_compensation or rtt <= 0 or not self._accel_log:
            return obj
        c = self.cfg.object
        rows = self._accel_rows(t - rtt)
        times = np.array([a for a, _ in rows])
        accels = np.array([b for _, b in rows])
        pose, vel = predict_object_state(
            obj.pose_world, obj.velocity_world, times, accels, t - rtt, t,
            c.damping_linear_per_s, c.damping_angular_per_s,
            step_s=min(0.02, self.cfg.mission.control_period_s),
            literal_damping=c.literal_damping)
        return ObjectState(obj.time_s, pose, vel, source=obj.source)

    def _accel_rows(self, t_from_s: float) -> collections.abc.Sequence[tuple[float, np.ndarray]]:
        """The commands :func:`predict_object_state` can pick from ``t_from_s`` on: the
        last one at or before it (``t_from_s + 1e-12``, its own test) and all later ones,
        or all if none is; the whole log if it was ever out of time order (its binary
        search would then pick otherwise)."""
        log = self._accel_log
        if self._accel_unsorted:
            return log
        limit = t_from_s + 1e-12
        i = len(log) - 1
        while i > 0 and log[i][0] > limit:
            i -= 1
        return list(itertools.islice(log, i, None)) if i else log

    # --- the tracker against the latched vessels -----------------------------------------
    def tracker_pose_now(self, state: FleetState) -> np.ndarray | None:
        """The tracker's pose brought forward to this tick, if it is at most
        ``DETACH_FRESH_S`` old."""
        t = state.time_s
        tracker = self.fresh_tracker(state)
        if tracker is None or t - tracker.time_s > DETACH_FRESH_S:
            return None
        return tracker.pose_world + tracker.velocity_world * max(0.0, t - tracker.time_s)

    def tracker_disagreement(self, state: FleetState) -> str | None:
        """The tracker's pose against the pose fused from the latched vessels (at least
        two, their telemetry at most ``DETACH_FRESH_S`` old, each brought to this tick by
        its velocity): further apart than ``mission.tracker_disagreement_m`` for
        ``DETACH_HOLD_S`` means one of them is wrong (a spoofed or failing tracker, or boats
        that came off together); the mission stops instead of steering by it."""
        t = state.time_s
        ref = self.tracker_pose_now(state)
        known = fresh_latched(state, self.book)
        if ref is None or len(known) < 2:
            self._tracker_off_since = None
            return None
        poses = np.array([pose_now(v, t) for v in known])
        fused = object_pose_from_latched_vessels(
            poses, np.array([self.book.latched_body[v.index] for v in known]))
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
