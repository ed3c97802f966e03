"""Side outputs of one mission run, hung off the runner without changing it.

:func:`gcs.runner.run_mission` calls ``recorder.write_tick / event / summary`` and
``bus.publish_tick / publish_event``. :class:`RunRecorder` and :class:`RunBus` stand in for
the plain recorder and bus and add what needs the mission object:

* :class:`RunRecorder` writes, besides the project's own channels (:mod:`gcs.recorder`),
  the figures' data (``/mission/plan``: the config values the figures use and the
  attachment plan; ``/mission/analysis``: the mission's per-tick log; ``/mission/manip``:
  thrust before and after allocation; ``/mission/checkpoint``: what ``gcs run --resume``
  needs, :mod:`gcs.resume`), the Foxglove channels (:mod:`gcs.foxglove_scene`)
  and the raw MAVLink traffic per vessel (``/mavlink/<vessel>``); the Foxglove messages go
  to the live server too when there is one (:mod:`gcs.foxglove_live`).
* :class:`RunBus` publishes the status table's data (``<prefix>/mission/status``) and keeps
  the vessels' liveliness tokens (:mod:`gcs.bus`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterable
from typing import Any

from gcs.foxglove_scene import TOPIC_LOG, SceneBuilder, log_message
from gcs.plots import attachment_plan, figure_context, log_row, manip_row
from gcs.recorder import (
    EVENT_SCHEMA,
    OBJECT_SCHEMA,
    TOPIC_ANALYSIS,
    TOPIC_EVENTS,
    TOPIC_MANIP,
    TOPIC_OBJECT,
    TOPIC_PLAN,
    VESSEL_SCHEMA,
    _dumps,
    vessel_topic,
)
from gcs.records import object_to_dict, safe_name, to_jsonable, vessel_to_dict
from gcs.resume import CHECKPOINT_SCHEMA, TOPIC_CHECKPOINT, CheckpointWriter, checkpoint
from gcs.status_view import StatusBoard
from gcs.vessel import AddressedCommand, FleetState

PLAN_SCHEMA: dict[str, Any] = {
    "title": "swarm.FigurePlan",
    "type": "object",
    "properties": {
        "context": {"type": "object", "description": "config values the figures use"},
        "plan": {"type": ["object", "null"], "description": "attachment poses and climb"},
    },
    "required": ["context"],
}
_POSE = {"type": ["array", "null"], "items": {"type": ["number", "null"]}}
ANALYSIS_SCHEMA: dict[str, Any] = {
    "title": "swarm.MissionLogRow",
    "type": "object",
    "properties": {
        "time_s": {"type": "number"},
        "phase": {"type": "string"},
        "object_pose": {**_POSE, "description": "the object pose the mission used"},
        "vessel_poses": {"type": "array", "items": _POSE},
        "target_pose": _POSE,
    },
    "required": ["time_s", "phase"],
}
MANIP_SCHEMA: dict[str, Any] = {
    "title": "swarm.ManipulationRow",
    "type": "object",
    "properties": {
        "time_s": {"type": "number"},
        "raw_thrust_n": {"type": "array", "items": {"type": "number"}},
        "applied_thrust_n": {"type": "array", "items": {"type": "number"}},
        "scale": {"type": "number"},
    },
    "required": ["time_s", "raw_thrust_n", "applied_thrust_n"],
}
MAVLINK_SCHEMA: dict[str, Any] = {
    "title": "swarm.MavlinkMessage",
    "type": "object",
    "properties": {
        "direction": {"enum": ["rx", "tx"]},
        "sysid": {"type": "integer"},
        "compid": {"type": "integer"},
        "msg_id": {"type": "integer"},
        "name": {"type": "string"},
        "bytes_hex": {"type": "string", "description": "the whole MAVLink frame"},
        "fields": {"type": "object", "description": "pymavlink's decoded fields"},
        "wall_time_unix_s": {"type": "number"},
    },
    "required": ["direction", "msg_id", "name", "bytes_hex", "fields"],
}


def mavlink_topic(vessel: str) -> str:
    return f"/mavlink/{safe_name(vessel)}"


class RunRecorder:
    """A :class:`gcs.recorder.McapRecorder` plus the mission's figures and Foxglove channels.

    ``live`` (a :class:`gcs.foxglove_live.FoxgloveLive`) also gets every Foxglove message.
    """

    def __init__(self, recorder: Any, mission: Any, *, live: Any | None = None,
                 scene_period_s: float = 0.2) -> None:
        self.recorder = recorder
        self.mission = mission
        self.live = live
        self.scene = SceneBuilder(mission.cfg, scene_period_s=scene_period_s)
        self._rows = 0
        self._manip = 0
        self._plan_written = False
        self._checkpoints = CheckpointWriter()
        self._lock = threading.RLock()
        self._context = figure_context(mission.cfg)
        recorder.write_json(TOPIC_PLAN, PLAN_SCHEMA, {"context": self._context, "plan": None})

    # --- the runner's recorder interface ---------------------------------------------------
    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.recorder.__exit__(*exc)

    @property
    def path(self) -> Any:
        return self.recorder.path

    @property
    def closed(self) -> bool:
        return self.recorder.closed

    def write_tick(self, state: FleetState, commands: Iterable[AddressedCommand], phase: str,
                   extra: dict | None = None) -> None:
        commands = list(commands)
        with self._lock:
            rec, m = self.recorder, self.mission
            rec.write_tick(state, commands, phase, extra)
            wall = rec.wall_ns()
            if not self._plan_written and m.attachment is not None:
                rec.write_json(TOPIC_PLAN, PLAN_SCHEMA,
                               {"context": self._context, "plan": attachment_plan(m)}, wall)
                self._plan_written = True
            # the mission keeps its newest rows (numbered): write those not yet written
            for k, row in m.log.recent_ticks:
                if k >= self._rows:
                    rec.write_json(TOPIC_ANALYSIS, ANALYSIS_SCHEMA, log_row(row), wall,
                                   plain=True)
            self._rows = m.log.ticks.count
            for k, row in m.log.recent_manip:
                if k >= self._manip:
                    rec.write_json(TOPIC_MANIP, MANIP_SCHEMA, manip_row(row), wall, plain=True)
            self._manip = m.log.manip.count
            if self._checkpoints.due(m, state.time_s):  # what gcs run --resume starts from
                rec.write_json(TOPIC_CHECKPOINT, CHECKPOINT_SCHEMA, checkpoint(m), wall,
                               plain=True)
            for topic, msg in self.scene.tick(m, state, commands, wall):
                self._foxglove(topic, msg, wall)
            if self.live is not None:
                self._live_states(self.live, state, wall)

    def write_commands(self, time_s: float, commands: Iterable[AddressedCommand],
                       phase: str = "") -> None:
        self.recorder.write_commands(time_s, commands, phase)

    def event(self, time_s: float, kind: str, **fields: Any) -> None:
        with self._lock:
            self.recorder.event(time_s, kind, **fields)
            wall = self.recorder.wall_ns()
            text = str(fields.get("text", "") or "")
            if not text:
                text = ", ".join(f"{k}={v}" for k, v in fields.items() if k != "vessel")
            vessel = fields.get("vessel")
            self._foxglove(TOPIC_LOG, log_message(wall, time_s, kind, text,
                                                  None if vessel is None else str(vessel)),
                           wall)
            if self.live is not None:
                self.live.log_json(TOPIC_EVENTS, EVENT_SCHEMA, _dumps(
                    {**to_jsonable(fields), "time_s": float(time_s), "kind": str(kind),
                     "wall_time_unix_s": wall / 1e9}), wall)

    def summary(self, d: Any) -> None:
        self.recorder.summary(d)

    def finish(self, summary: Any = None) -> None:
        self.recorder.finish(summary)

    def flush(self) -> None:
        self.recorder.flush()

    def close(self) -> None:
        self.recorder.close()

    # --- raw MAVLink ------------------------------------------------------------------------
    def mavlink_listener(self, vessel: str, direction: str = "rx") -> Any:
        """A ``callback(msg)`` for :meth:`gcs.link.VesselLink.add_listener` that records
        each pymavlink message on ``/mavlink/<vessel>`` (frame bytes + decoded fields);
        ``direction`` "rx" (from the vessel) or "tx" (to it, called after the send)."""
        topic = mavlink_topic(vessel)

        def on_message(msg: Any) -> None:
            if self.recorder.closed:
                return
            try:
                buf = bytes(msg.get_msgbuf() or b"")
                fields = msg.to_dict()
                fields.pop("mavpackettype", None)
                payload = {
                    "direction": direction, "sysid": int(msg.get_srcSystem()),
                    "compid": int(msg.get_srcComponent()), "msg_id": int(msg.get_msgId()),
                    "name": str(msg.get_type()), "bytes_hex": buf.hex(), "fields": fields,
                }
                self.recorder.write_json(topic, MAVLINK_SCHEMA, payload, plain=True)
            except RuntimeError:  # closed meanwhile
                pass

        return on_message

    # --- internals ----------------------------------------------------------------------------
    @staticmethod
    def _live_states(live: Any, state: FleetState, wall: int) -> None:
        """The project's per-vessel and object JSON channels, live (as in the recording)."""
        wall_s = wall / 1e9
        for v in state.vessels:
            live.log_json(vessel_topic(v.name), VESSEL_SCHEMA,
                          _dumps({**vessel_to_dict(v), "wall_time_unix_s": wall_s}), wall)
        obj = object_to_dict(state.object)
        if obj is not None:
            live.log_json(TOPIC_OBJECT, OBJECT_SCHEMA, _dumps(
                {**obj, "wall_time_unix_s": wall_s}), wall)

    def _foxglove(self, topic: str, msg: Any, wall: int) -> None:
        self.recorder.write_foxglove(topic, msg, wall)
        if self.live is not None:
            self.live.log(topic, msg, wall)


class RunBus:
    """A :class:`gcs.bus.TelemetryBus` plus the status table's data on ``mission/status``."""

    def __init__(self, bus: Any, mission: Any, board: StatusBoard,
                 link_stats: Any | None = None, status_period_s: float = 0.1) -> None:
        self.bus = bus
        self.mission = mission
        self.board = board
        self.link_stats = link_stats
        self.status_period_s = float(status_period_s)
        self._next_status = -math.inf
        self._phase = ""

    def publish_tick(self, state: FleetState, commands: Iterable[AddressedCommand],
                     phase: str) -> None:
        """Every tick: the bus's per-tick keys; the status at most every
        ``status_period_s`` of wall time, and on every phase change."""
        commands = list(commands)
        self.bus.publish_tick(state, commands, phase)
        now = time.monotonic()
        if now >= self._next_status or phase != self._phase or self.mission.finished:
            self._next_status = now + self.status_period_s
            self._phase = phase
            stats = self.link_stats() if self.link_stats is not None else None
            self.bus.publish_status(self.board.update(self.mission, state, commands, stats))

    def publish_event(self, time_s: float, kind: str, **fields: Any) -> None:
        self.bus.publish_event(time_s, kind, **fields)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)
