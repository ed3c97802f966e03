"""Record a mission to an MCAP file (JSON messages with JSON-Schema'd channels).

Channels (topic -> one message of):

* ``/mission/config``    once, first: the config dict given as ``metadata``;
* ``/mission/tick``      every tick: the whole :func:`gcs.records.tick_record`;
* ``/vessel/<name>/state`` every tick, per vessel: :func:`gcs.records.vessel_to_dict`;
* ``/object/state``      every tick the object is known: :func:`gcs.records.object_to_dict`;
* ``/mission/commands``  every tick: ``{time_s, phase, commands: [...]}``;
* ``/mission/events``    free-form: ``{time_s, kind, **fields}`` (phase changes, latch
  results, status texts, errors...);
* ``/mission/summary``   once, at the end;
* anything else through :meth:`McapRecorder.write_json` (the figures' data, raw MAVLink)
  and :meth:`McapRecorder.write_foxglove` (Foxglove's well-known protobuf messages, with
  the schemas of ``foxglove-sdk``; see :mod:`gcs.foxglove_scene` and :mod:`gcs.run_outputs`).

Log (and publish) time is *wall-clock* epoch time in nanoseconds, when the message was
written (so Foxglove's timeline shows the real date and time of the run); mission time
stays in every payload (``time_s``), and readers (:mod:`gcs.replay`) order and pace by it.

Nothing is lost on a crash short of the process dying, and a killed process loses at most
the last ``flush_interval_s`` (0.5 s) of data: chunks are at most ``chunk_size`` (256 KiB)
and the chunk in progress is written out and the file flushed every ``flush_interval_s``
of wall time and after every ``error`` event. ``__exit__`` closes the file even when the
``with`` body raised (after logging the exception as an ``error`` event and an incomplete
summary), and ``close`` is idempotent. A file whose writer died without closing still
reads back (every complete chunk) with :func:`gcs.replay.read_mission`.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, IndexType, Writer

from gcs.records import (
    commands_to_list,
    safe_name,
    tick_record,
    to_jsonable,
)
from gcs.vessel import AddressedCommand, FleetState

PROFILE = ""  # no ROS profile: plain JSON
LIBRARY = "swarm-gcs gcs.recorder"

TOPIC_TICK = "/mission/tick"
TOPIC_OBJECT = "/object/state"
TOPIC_COMMANDS = "/mission/commands"
TOPIC_EVENTS = "/mission/events"
TOPIC_CONFIG = "/mission/config"
TOPIC_SUMMARY = "/mission/summary"
# the figures' data, written through write_json by gcs.run_outputs
TOPIC_PLAN = "/mission/plan"
TOPIC_ANALYSIS = "/mission/analysis"
TOPIC_MANIP = "/mission/manip"


def vessel_topic(name: str) -> str:
    return f"/vessel/{safe_name(name)}/state"


# --- JSON schemas (draft 2020-12; for tools such as Foxglove, not validated on write) ----
_NUM = {"type": "number"}
_POSE = {"type": ["array", "null"], "items": _NUM, "minItems": 3, "maxItems": 3}
_VEC2 = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_WALL = {"type": "number", "description": "unix time at which the recorder wrote this"}

VESSEL_SCHEMA: dict[str, Any] = {
    "title": "swarm.VesselState",
    "type": "object",
    "properties": {
        "index": {"type": "integer"},
        "name": {"type": "string"},
        "time_s": _NUM,
        "pose_world": {**_POSE, "description": "[x_m east, y_m north, theta_rad CCW]"},
        "velocity_world_mps": _VEC2,
        "mode": {"type": "string"},
        "armed": {"type": "boolean"},
        "latched": {"type": "boolean"},
        "link_healthy": {"type": "boolean"},
        "ready_to_arm": {"type": "boolean"},
        "status_text": {"type": "string"},
        "wall_time_unix_s": _WALL,
    },
    "required": ["index", "name", "time_s", "pose_world"],
}
OBJECT_SCHEMA: dict[str, Any] = {
    "title": "swarm.ObjectState",
    "type": "object",
    "properties": {
        "time_s": _NUM,
        "pose_world": _VEC3,
        "velocity_world": _VEC3,
        "source": {"type": "string"},
        "wall_time_unix_s": _WALL,
    },
    "required": ["time_s", "pose_world", "velocity_world"],
}
COMMAND_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "vessel": {"type": "integer"},
        "type": {"enum": ["velocity", "thrust", "gripper", "mode", "arm"]},
        "velocity_world_mps": _VEC2,
        "thrust_n": _NUM,
        "grab": {"type": "boolean"},
        "mode": {"type": "string"},
        "arm": {"type": "boolean"},
    },
    "required": ["vessel", "type"],
}
COMMANDS_SCHEMA: dict[str, Any] = {
    "title": "swarm.MissionCommands",
    "type": "object",
    "properties": {
        "time_s": _NUM,
        "phase": {"type": "string"},
        "commands": {"type": "array", "items": COMMAND_SCHEMA},
        "wall_time_unix_s": _WALL,
    },
    "required": ["time_s", "commands"],
}
TICK_SCHEMA: dict[str, Any] = {
    "title": "swarm.MissionTick",
    "type": "object",
    "properties": {
        "v": {"type": "integer"},
        "time_s": _NUM,
        "phase": {"type": "string"},
        "state": {
            "type": "object",
            "properties": {
                "time_s": _NUM,
                "vessels": {"type": "array", "items": VESSEL_SCHEMA},
                "object": {"anyOf": [OBJECT_SCHEMA, {"type": "null"}]},
            },
        },
        "commands": {"type": "array", "items": COMMAND_SCHEMA},
        "extra": {"type": "object"},
        "wall_time_unix_s": _WALL,
    },
    "required": ["time_s", "phase", "state", "commands"],
}
EVENT_SCHEMA: dict[str, Any] = {
    "title": "swarm.MissionEvent",
    "type": "object",
    "properties": {"time_s": _NUM, "kind": {"type": "string"}, "wall_time_unix_s": _WALL},
    "required": ["time_s", "kind"],
    "additionalProperties": True,
}
CONFIG_SCHEMA: dict[str, Any] = {"title": "swarm.MissionConfig", "type": "object"}
SUMMARY_SCHEMA: dict[str, Any] = {"title": "swarm.MissionSummary", "type": "object"}


CHUNK_SIZE = 256 * 1024
FLUSH_INTERVAL_S = 0.5


def time_ns(time_s: float) -> int:
    """Seconds -> MCAP nanoseconds (MCAP times are unsigned: clamped at 0)."""
    return max(0, round(float(time_s) * 1e9))


def _dumps(payload: Any) -> bytes:
    return json.dumps(payload, separators=(",", ":"), default=repr).encode()


class McapRecorder:
    """Mission recorder; use as a context manager::

        with McapRecorder("runs/m1.mcap", metadata=config) as rec:
            for ...:
                rec.write_tick(state, commands, phase, extra)
                rec.event(state.time_s, "phase", phase="tow")
            rec.finish({"result": "ok"})

    ``metadata`` is the mission config: written once on ``/mission/config`` (and as an
    MCAP metadata record). Safe to call from several threads.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, Any] | None = None,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        chunk_size: int = CHUNK_SIZE,
        compression: str = "zstd",
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.path = Path(path)
        self._wall_clock = wall_clock
        self._flush_interval_s = float(flush_interval_s)
        self._lock = threading.RLock()
        self._closed = False
        self._summary_written = False
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        # stats for the summary
        self.tick_count = 0
        self.event_count = 0
        self.first_time_s: float | None = None
        self.last_time_s: float | None = None
        self.phases: list[tuple[str, float]] = []  # (phase, first tick time), in order
        self.vessel_names: list[str] = []

        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        try:
            # no per-chunk message indexes: the writer keeps every chunk's index in memory
            # for the summary section, and with a chunk closed every flush_interval_s the
            # message-index offsets (a dict per chunk, one entry per channel: ~2.5 kB) grew
            # memory by ~5 kB per wall second (~18 MB/h); the chunk indexes alone are ~0.3 kB
            # each, and readers scan a chunk without message indexes (MCAP spec: optional)
            self._writer = Writer(self._stream, compression=comp, chunk_size=int(chunk_size),
                                  index_types=IndexType.ALL & ~IndexType.MESSAGE)
            self._writer.start(profile=PROFILE, library=LIBRARY)
            config = to_jsonable(dict(metadata or {}))
            self._writer.add_metadata(
                "mission",
                {
                    "config_json": json.dumps(config, default=repr),
                    "created_wall_time_unix_s": repr(self._wall_clock()),
                    "format": "swarm-gcs mission recording v1",
                },
            )
            self._write(TOPIC_CONFIG, CONFIG_SCHEMA, self.wall_ns(), config)
            self._writer.flush()
        except BaseException:
            self._stream.close()
            raise
        self._last_flush = time.monotonic()

    # --- context manager ------------------------------------------------------------------
    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if not self._closed:
                self._record_exit(exc_type, exc)
        except Exception:
            if exc is None:
                raise  # nothing else to report: let the caller see why
            # else: keep the body's exception, which is the one that matters
        finally:
            self.close()

    def _record_exit(self, exc_type: type[BaseException] | None, exc: BaseException | None) -> None:
        t = self.last_time_s if self.last_time_s is not None else 0.0
        if exc is not None:
            error = f"{exc_type.__name__ if exc_type else 'Exception'}: {exc}"
            self.event(t, "error", error=error, where="exit")
            if not self._summary_written:
                self.summary({"completed": False, "error": error})
        elif not self._summary_written:
            self.summary({})

    # --- writing --------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def write_tick(
        self,
        state: FleetState,
        commands: Iterable[AddressedCommand],
        phase: str,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        """Record one mission tick (on the tick, per-vessel, object and commands channels)."""
        record = tick_record(state, list(commands), phase, extra)
        t = record["time_s"]
        with self._lock:
            self._check_open()
            wall = self._wall_clock()
            log = time_ns(wall)
            self._write(TOPIC_TICK, TICK_SCHEMA, log, {**record, "wall_time_unix_s": wall})
            for vessel in record["state"]["vessels"]:
                if vessel["name"] not in self.vessel_names:
                    self.vessel_names.append(vessel["name"])
                self._write(
                    vessel_topic(vessel["name"]),
                    VESSEL_SCHEMA,
                    log,
                    {**vessel, "wall_time_unix_s": wall},
                )
            if record["state"]["object"] is not None:
                obj = {**record["state"]["object"], "wall_time_unix_s": wall}
                self._write(TOPIC_OBJECT, OBJECT_SCHEMA, log, obj)
            cmds = {
                "time_s": t,
                "phase": record["phase"],
                "commands": record["commands"],
                "wall_time_unix_s": wall,
            }
            self._write(TOPIC_COMMANDS, COMMANDS_SCHEMA, log, cmds)
            self.tick_count += 1
            self._note_time(t)
            if not self.phases or self.phases[-1][0] != record["phase"]:
                self.phases.append((record["phase"], t))
            self._maybe_flush()

    def write_commands(
        self, time_s: float, commands: Iterable[AddressedCommand], phase: str = ""
    ) -> None:
        """Record commands sent outside a tick (e.g. the safe stop on close)."""
        with self._lock:
            self._check_open()
            wall = self._wall_clock()
            payload = {
                "time_s": float(time_s),
                "phase": phase,
                "commands": commands_to_list(commands),
                "wall_time_unix_s": wall,
            }
            self._write(TOPIC_COMMANDS, COMMANDS_SCHEMA, time_ns(wall), payload)
            self._maybe_flush()

    def event(self, time_s: float, kind: str, **fields: Any) -> None:
        """Record a free-form event (``kind`` e.g. "phase", "latch", "status_text", "error")."""
        with self._lock:
            self._check_open()
            wall = self._wall_clock()
            payload = {
                **to_jsonable(fields),
                "time_s": float(time_s),
                "kind": str(kind),
                "wall_time_unix_s": wall,
            }
            self._write(TOPIC_EVENTS, EVENT_SCHEMA, time_ns(wall), payload)
            self.event_count += 1
            self._note_time(float(time_s))
            if kind == "error":
                self.flush()
            else:
                self._maybe_flush()

    def summary(self, d: Mapping[str, Any]) -> None:
        """Write the end-of-mission summary (once): ``d`` plus the recorder's own counts."""
        with self._lock:
            self._check_open()
            if self._summary_written:
                raise RuntimeError("McapRecorder: the summary was already written")
            wall = self._wall_clock()
            payload = {
                "completed": True,
                **to_jsonable(dict(d)),
                "recorder": self.stats(),
                "wall_time_unix_s": wall,
            }
            self._write(TOPIC_SUMMARY, SUMMARY_SCHEMA, time_ns(wall), payload)
            self._summary_written = True
            self.flush()

    def wall_ns(self) -> int:
        """Now, as a log time (wall-clock epoch nanoseconds, from the recorder's clock)."""
        return time_ns(self._wall_clock())

    def write_json(self, topic: str, schema: dict[str, Any], payload: Any,
                   log_time_ns: int | None = None, *, plain: bool = False) -> None:
        """Write one JSON message on ``topic`` (channel registered on first use, with
        ``schema``, a JSON Schema whose ``title`` names it). ``plain=True``: ``payload``
        is already made of JSON types (skips the conversion of numpy values)."""
        data = _dumps(payload if plain else to_jsonable(payload))
        with self._lock:
            self._check_open()
            log = self.wall_ns() if log_time_ns is None else int(log_time_ns)
            self._add(self._channel(topic, schema), log, data)
            self._maybe_flush()

    def write_foxglove(self, topic: str, message: Any, log_time_ns: int | None = None) -> None:
        """Write a ``foxglove.messages`` object (protobuf, with the SDK's own schema)."""
        with self._lock:
            self._check_open()
            log = self.wall_ns() if log_time_ns is None else int(log_time_ns)
            channel_id = self._channels.get(topic)
            if channel_id is None:
                schema = message.get_schema()
                schema_id = self._schemas.get(schema.name)
                if schema_id is None:
                    schema_id = self._writer.register_schema(
                        name=schema.name, encoding=schema.encoding, data=bytes(schema.data))
                    self._schemas[schema.name] = schema_id
                channel_id = self._writer.register_channel(
                    topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schema_id)
                self._channels[topic] = channel_id
            self._add(channel_id, log, bytes(message.encode()))
            self._maybe_flush()

    def stats(self) -> dict[str, Any]:
        first, last = self.first_time_s, self.last_time_s
        return {
            "ticks": self.tick_count,
            "events": self.event_count,
            "first_time_s": first,
            "last_time_s": last,
            "duration_s": (last - first) if first is not None and last is not None else 0.0,
            "phases": [{"phase": p, "start_s": s} for p, s in self.phases],
            "vessels": list(self.vessel_names),
        }

    def finish(self, summary: Mapping[str, Any] | None = None) -> None:
        """Write the summary (``summary``, or a default one if none was written) and close."""
        with self._lock:
            if self._closed:
                return
            if summary is not None or not self._summary_written:
                self.summary(summary or {})
            self.close()

    def flush(self) -> None:
        """Write out the chunk in progress and flush the file (not fsync'ed)."""
        with self._lock:
            if self._closed:
                return
            self._writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        """Finish the MCAP file (indexes, summary section) and close it. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._stream.close()

    # --- internals ------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"McapRecorder({self.path}): already closed")

    def _note_time(self, t: float) -> None:
        if self.first_time_s is None or t < self.first_time_s:
            self.first_time_s = t
        if self.last_time_s is None or t > self.last_time_s:
            self.last_time_s = t

    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            title = schema.get("title", topic)
            schema_id = self._schemas.get(title)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=title,
                    encoding=SchemaEncoding.JSONSchema,
                    data=json.dumps(schema).encode(),
                )
                self._schemas[title] = schema_id
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.JSON, schema_id=schema_id
            )
            self._channels[topic] = channel_id
        return channel_id

    def _write(self, topic: str, schema: dict[str, Any], log_time: int, payload: Any) -> None:
        self._add(self._channel(topic, schema), log_time, _dumps(payload))

    def _add(self, channel_id: int, log_time: int, data: bytes) -> None:
        seq = self._sequence.get(channel_id, 0)
        self._sequence[channel_id] = seq + 1
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time,
            publish_time=log_time,
            data=data,
            sequence=seq,
        )

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self._flush_interval_s:
            self.flush()
