"""Foxglove's well-known messages (``foxglove-sdk``) for a mission: the 3D scene, the map, logs.

:class:`SceneBuilder` turns what the mission sees and commands into ``(topic, message)``
pairs of :mod:`foxglove.messages` objects; the recorder writes them into the mission's MCAP
file (protobuf, with the SDK's schemas) and :mod:`gcs.foxglove_live` serves them to a live
Foxglove app. Topics:

* ``/tf``                      ``foxglove.FrameTransform``: ``world`` -> ``object``,
  ``world`` -> each vessel (frames named after the vessels), every ``tf_period_s`` (0.1 s)
  of mission time (not every tick: the control loop's time is precious at high speedups);
* ``/scene``                   ``foxglove.SceneUpdate``: hull, vessels, attachment points,
  thrust arrows, planned docking paths, target pose; every ``scene_period_s`` of mission
  time and on each phase change;
* ``/fix/<vessel>``, ``/fix/object``  ``foxglove.LocationFix`` from the geodetic origin
  (``sim.geodetic_origin``), every ``fix_period_s`` (0.5 s) of mission time;
* ``/log``                     ``foxglove.Log``: mission events and autopilot STATUSTEXT.

``world`` is the paper frame (local ENU: x east, y north, z up; angles CCW from east),
which is also Foxglove's convention (z up, right-handed), so poses go across unchanged.
Message timestamps are wall-clock epoch time (the same as the log time); mission time is
in the log texts and in the project's own JSON channels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import foxglove.messages as fm
import numpy as np

from asv_interface.frames import GeodeticOrigin
from controllers.angles import body_to_world_point
from gcs.records import safe_name
from gcs.vessel import AddressedCommand, FleetState, ThrustCommand, VelocityCommand

TOPIC_TF = "/tf"
TOPIC_SCENE = "/scene"
TOPIC_LOG = "/log"
WORLD = "world"
OBJECT = "object"

#: Event kinds by Foxglove log level; anything else is Info (new kinds need no code).
ERROR_KINDS = frozenset({"failed", "detached", "error", "aborted"})
WARNING_KINDS = frozenset({"goal_rejected", "warning", "link_lost"})
WARNING_WORDS = ("missed", "backing off", "refused", "failed", "timed out", "lost")


def fix_topic(name: str) -> str:
    return f"/fix/{safe_name(name)}"


def event_level(kind: str, text: str = "") -> fm.LogLevel:
    """Foxglove log level of a mission event: by kind, and for ``engagement`` (and other
    informational kinds) Warning when the text reports a miss or a refusal.

    >>> event_level("failed").name, event_level("engagement", "asv2: missed (0.45 m off)").name
    ('Error', 'Warning')
    >>> event_level("phase", "connect -> prepare").name
    'Info'
    """
    if kind in ERROR_KINDS:
        return fm.LogLevel.Error
    if kind in WARNING_KINDS:
        return fm.LogLevel.Warning
    low = text.lower()
    if kind in ("engagement", "statustext") and any(w in low for w in WARNING_WORDS):
        return fm.LogLevel.Warning
    return fm.LogLevel.Info


def timestamp(wall_ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=int(wall_ns // 1_000_000_000), nsec=int(wall_ns % 1_000_000_000))


def _quat(theta: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def _pose(x: float = 0.0, y: float = 0.0, theta: float = 0.0, z: float = 0.0) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=float(z)),
                   orientation=_quat(float(theta)))


def _color(r: float, g: float, b: float, a: float = 1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


def _points(xy: np.ndarray, z: float = 0.0) -> list[fm.Point3]:
    return [fm.Point3(x=float(p[0]), y=float(p[1]), z=z) for p in np.asarray(xy)]


VESSEL_COLORS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
                 (0.58, 0.4, 0.74), (0.55, 0.34, 0.29)]


def log_message(wall_ns: int, time_s: float, kind: str, text: str,
                vessel: str | None = None) -> fm.Log:
    """A mission event (or STATUSTEXT) as a ``foxglove.Log``; ``name`` is the vessel or gcs."""
    return fm.Log(timestamp=timestamp(wall_ns), level=event_level(kind, text),
                  message=f"[t={time_s:.2f} s] {kind}: {text}", name=vessel or "gcs",
                  file="", line=0)


class SceneBuilder:
    """Builds the Foxglove messages of each tick (see the module doc)."""

    def __init__(self, cfg: Any, scene_period_s: float = 0.2, tf_period_s: float = 0.1,
                 fix_period_s: float = 0.5) -> None:
        self.cfg = cfg
        self.names = [v.name for v in cfg.vessels]
        self.hull = np.asarray(cfg.object.hull.vertices_m, float)
        self.origin = GeodeticOrigin(*cfg.sim.geodetic_origin)
        self.scene_period_s = float(scene_period_s)
        self.tf_period_s = float(tf_period_s)
        self.fix_period_s = float(fix_period_s)
        self._next_fix_s = -math.inf
        self._next_scene_s = -math.inf
        self._next_tf_s = -math.inf
        self._last_phase = ""
        # entities that change rarely, rebuilt only when their inputs change
        self._cache: dict[str, tuple[Any, Any]] = {}

    def _cached(self, name: str, key: Any, build: Any) -> Any:
        hit = self._cache.get(name)
        if hit is not None and hit[0] is key:
            return hit[1]
        entity = build()
        self._cache[name] = (key, entity)
        return entity

    def tick(self, mission: Any, state: FleetState, commands: Sequence[AddressedCommand],
             wall_ns: int) -> list[tuple[str, Any]]:
        """The messages for one tick: transforms, scene and fixes when due."""
        ts = timestamp(wall_ns)
        out: list[tuple[str, Any]] = []
        phase = str(getattr(mission, "phase", ""))
        scene_due = state.time_s >= self._next_scene_s or phase != self._last_phase
        if state.time_s >= self._next_tf_s or scene_due:
            self._next_tf_s = state.time_s + self.tf_period_s - 1e-9
            out += self.transforms(state, ts)
        if scene_due:
            self._next_scene_s = state.time_s + self.scene_period_s - 1e-9
            self._last_phase = phase
            out.append((TOPIC_SCENE, self.scene(mission, state, commands, ts)))
        if state.time_s >= self._next_fix_s:
            self._next_fix_s = state.time_s + self.fix_period_s - 1e-9
            out.extend(self.fixes(state, ts))
        return out

    def transforms(self, state: FleetState, ts: fm.Timestamp) -> list[tuple[str, Any]]:
        out: list[tuple[str, Any]] = []
        obj = state.object
        if obj is not None:
            p = obj.pose_world
            out.append((TOPIC_TF, fm.FrameTransform(
                timestamp=ts, parent_frame_id=WORLD, child_frame_id=OBJECT,
                translation=fm.Vector3(x=float(p[0]), y=float(p[1]), z=0.0),
                rotation=_quat(float(p[2])))))
        for v in state.vessels:
            if v.pose_world is None:
                continue
            p = v.pose_world
            out.append((TOPIC_TF, fm.FrameTransform(
                timestamp=ts, parent_frame_id=WORLD, child_frame_id=safe_name(v.name),
                translation=fm.Vector3(x=float(p[0]), y=float(p[1]), z=0.0),
                rotation=_quat(float(p[2])))))
        return out

    # --- map ------------------------------------------------------------------------------
    def fixes(self, state: FleetState, ts: fm.Timestamp) -> list[tuple[str, fm.LocationFix]]:
        out = []
        items = [(v.name, v.pose_world) for v in state.vessels]
        if state.object is not None:
            items.append(("object", state.object.pose_world))
        for name, pose in items:
            if pose is None:
                continue
            lat, lon, alt = self.origin.geodetic_from_enu(np.array([pose[0], pose[1], 0.0]))
            frame = OBJECT if name == "object" else safe_name(name)
            out.append((fix_topic(name), fm.LocationFix(
                timestamp=ts, frame_id=frame, latitude=float(lat), longitude=float(lon),
                altitude=float(alt), position_covariance=[0.0] * 9,
                position_covariance_type=fm.LocationFixPositionCovarianceType.Unknown)))
        return out

    # --- 3D scene ------------------------------------------------------------------------------
    def scene(self, mission: Any, state: FleetState, commands: Sequence[AddressedCommand],
              ts: fm.Timestamp) -> fm.SceneUpdate:
        entities = [self._cached("hull", self.hull, lambda: self._hull_entity(ts))]
        entities += self._vessel_entities(mission, state, commands, ts)
        att = self._cached("attachment", getattr(mission, "attachment_body", None),
                           lambda: self._attachment_entity(mission, ts))
        if att is not None:
            entities.append(att)
        eng = getattr(mission, "_engagement", None)
        plans = getattr(eng, "plans", None) if getattr(mission, "phase", "") == "engage" \
            else None
        paths = self._cached("paths", plans, lambda: self._paths_entity(mission, ts))
        if paths is not None:
            entities.append(paths)
        try:
            target_key = mission.target_pose  # the same array until the target changes
        except (AttributeError, IndexError):
            target_key = None
        target = self._cached("target", target_key, lambda: self._target_entity(mission, ts))
        if target is not None:
            entities.append(target)
        return fm.SceneUpdate(entities=entities)

    def _hull_entity(self, ts: fm.Timestamp) -> fm.SceneEntity:
        tri = []
        for k in range(1, len(self.hull) - 1):  # convex: a fan
            tri += [self.hull[0], self.hull[k], self.hull[k + 1]]
        return fm.SceneEntity(
            timestamp=ts, frame_id=OBJECT, id="hull", frame_locked=True,
            lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop, pose=_pose(),
                                    thickness=0.05, points=_points(self.hull, 0.02),
                                    color=_color(0.2, 0.2, 0.2))],
            triangles=[fm.TriangleListPrimitive(pose=_pose(), points=_points(np.array(tri)),
                                                color=_color(0.6, 0.6, 0.6, 0.6))],
        )

    def _vessel_entities(self, mission: Any, state: FleetState,
                         commands: Sequence[AddressedCommand],
                         ts: fm.Timestamp) -> list[fm.SceneEntity]:
        thrust = {i: c.thrust_n for i, c in commands if isinstance(c, ThrustCommand)}
        vel = {i: np.asarray(c.velocity_world_mps, float) for i, c in commands
               if isinstance(c, VelocityCommand)}
        out = []
        for v in state.vessels:
            if v.pose_world is None:
                continue
            vc = self.cfg.vessels[v.index]
            r, g, b = VESSEL_COLORS[v.index % len(VESSEL_COLORS)]
            length = float(getattr(vc, "length_L_m", 1.0) or 1.0)
            arrows = []
            if v.index in thrust:  # along the heading, 1 m = the thrust limit
                t = float(thrust[v.index])
                lim = vc.forward_thrust_limit_n if t >= 0 else vc.reverse_thrust_limit_n
                frac = t / lim if lim else 0.0
                if abs(frac) > 1e-6:
                    arrows.append(fm.ArrowPrimitive(
                        pose=_pose(0.0, 0.0, 0.0 if frac > 0 else math.pi, 0.3),
                        shaft_length=max(0.05, abs(frac)), shaft_diameter=0.05,
                        head_length=0.15, head_diameter=0.12, color=_color(0.9, 0.1, 0.1)))
            elif v.index in vel:  # the velocity setpoint, in the world, drawn in the body
                sp = vel[v.index]
                speed = float(np.hypot(sp[0], sp[1]))
                if speed > 1e-6:
                    ang = math.atan2(sp[1], sp[0]) - float(v.pose_world[2])
                    arrows.append(fm.ArrowPrimitive(
                        pose=_pose(0.0, 0.0, ang, 0.3), shaft_length=max(0.05, speed),
                        shaft_diameter=0.04, head_length=0.12, head_diameter=0.1,
                        color=_color(0.1, 0.4, 0.9)))
            out.append(fm.SceneEntity(
                timestamp=ts, frame_id=safe_name(v.name), id=f"vessel/{safe_name(v.name)}",
                frame_locked=True,
                cubes=[fm.CubePrimitive(pose=_pose(z=0.1),
                                        size=fm.Vector3(x=length, y=0.4 * length, z=0.2),
                                        color=_color(r, g, b, 0.9 if v.link_healthy else 0.3))],
                arrows=arrows,
                texts=[fm.TextPrimitive(pose=_pose(z=0.6), billboard=True, font_size=14.0,
                                        scale_invariant=True, color=_color(0, 0, 0),
                                        text=f"{v.name} {v.mode}"
                                             + (" latched" if v.latched else ""))],
            ))
        return out

    def _attachment_entity(self, mission: Any, ts: fm.Timestamp) -> fm.SceneEntity | None:
        poses = getattr(mission, "attachment_body", None)
        if poses is None:
            return None
        poses = np.asarray(poses, float)
        spheres = [fm.SpherePrimitive(pose=_pose(p[0], p[1], p[2], 0.05),
                                      size=fm.Vector3(x=0.15, y=0.15, z=0.15),
                                      color=_color(0.9, 0.1, 0.1, 0.8)) for p in poses]
        arrows = [fm.ArrowPrimitive(pose=_pose(p[0], p[1], p[2], 0.05), shaft_length=0.3,
                                    shaft_diameter=0.03, head_length=0.1, head_diameter=0.08,
                                    color=_color(0.9, 0.1, 0.1, 0.8)) for p in poses]
        return fm.SceneEntity(timestamp=ts, frame_id=OBJECT, id="attachment_points",
                              frame_locked=True, spheres=spheres, arrows=arrows)

    def _paths_entity(self, mission: Any, ts: fm.Timestamp) -> fm.SceneEntity | None:
        eng = getattr(mission, "_engagement", None)
        plans = getattr(eng, "plans", None) or ()
        lines = []
        for i, plan in enumerate(plans):
            xy = getattr(getattr(plan, "path", None), "xy", None)
            if xy is None or len(xy) < 2:
                continue
            xy = np.asarray(xy, float)
            step = max(1, len(xy) // 200)
            r, g, b = VESSEL_COLORS[i % len(VESSEL_COLORS)]
            lines.append(fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(), thickness=0.03,
                points=_points(np.vstack([xy[::step], xy[-1:]]), 0.01),
                color=_color(r, g, b, 0.8)))
        if not lines or getattr(mission, "phase", "") != "engage":
            return fm.SceneEntity(timestamp=ts, frame_id=WORLD, id="docking_paths")
        return fm.SceneEntity(timestamp=ts, frame_id=WORLD, id="docking_paths", lines=lines)

    def _target_entity(self, mission: Any, ts: fm.Timestamp) -> fm.SceneEntity | None:
        try:
            target = np.asarray(mission.target_pose, float)
        except (AttributeError, IndexError):
            return None
        outline = body_to_world_point(target, self.hull)
        return fm.SceneEntity(
            timestamp=ts, frame_id=WORLD, id="target",
            lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop, pose=_pose(),
                                    thickness=0.04, points=_points(outline, 0.01),
                                    color=_color(0.1, 0.7, 0.1))],
            arrows=[fm.ArrowPrimitive(pose=_pose(target[0], target[1], target[2], 0.02),
                                      shaft_length=0.8, shaft_diameter=0.05, head_length=0.2,
                                      head_diameter=0.15, color=_color(0.1, 0.7, 0.1))],
        )
