"""Read a mission recording (:mod:`gcs.recorder`) back, and replay it on the telemetry bus.

``python -m gcs replay FILE [--speed K] [--zenoh-connect ENDPOINT]`` prints a summary of
the recording (duration, phases, vessels, final summary) and re-publishes its ticks and
events on the bus at K x real time (K = 0: as fast as possible). A file that is not a
readable recording is one line on stderr and exit code 2.

``python -m gcs summary FILE`` prints the mission's summary JSON (with a ``recording``
section: complete or not, what was read); ``python -m gcs plot FILE --out DIR`` draws the
Figs. 4-9 analogues from the file alone (:mod:`gcs.plots`).

The file is read linearly, record by record (the ``mcap`` library's ``StreamReader``, not
its indexed reader, which needs the summary section at the end), so a recording whose
writer died before closing it still reads back: every complete chunk before the cut (the
recorder closes a chunk at least every 0.5 s, see :mod:`gcs.recorder`).
``Recording.complete`` is then False and ``Recording.problems`` says why.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from gcs.bus import DEFAULT_ENDPOINT, DEFAULT_PREFIX, BusError, TelemetryBus
from gcs.recorder import (
    TOPIC_ANALYSIS,
    TOPIC_CONFIG,
    TOPIC_EVENTS,
    TOPIC_MANIP,
    TOPIC_PLAN,
    TOPIC_SUMMARY,
    TOPIC_TICK,
)
from gcs.records import RecordError, decode_tick
from gcs.vessel import AddressedCommand, FleetState

_READ_TOPICS = (TOPIC_TICK, TOPIC_EVENTS, TOPIC_CONFIG, TOPIC_SUMMARY, TOPIC_PLAN,
                TOPIC_ANALYSIS, TOPIC_MANIP)

Tick = tuple[FleetState, list[AddressedCommand], str, dict[str, Any]]


class RecordingError(Exception):
    """The file is not a readable mission recording (message is one line)."""


@dataclass
class Recording:
    path: Path
    config: dict[str, Any] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # MCAP metadata records
    ticks: list[Tick] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] | None = None
    complete: bool = True  # False: truncated / partly unreadable (see problems)
    problems: list[str] = field(default_factory=list)
    # File order of ticks and events: ("tick" | "event", index into ticks / events).
    timeline: list[tuple[str, int]] = field(default_factory=list)
    # the figures' data (gcs.plots.figure_data_from_recording)
    figure_context: dict[str, Any] | None = None
    plan: dict[str, Any] | None = None
    analysis: list[dict[str, Any]] = field(default_factory=list)
    manip: list[dict[str, Any]] = field(default_factory=list)
    # every message read (all channels), and their log times (wall-clock epoch ns)
    message_count: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name

    @property
    def start_s(self) -> float:
        return self.ticks[0][0].time_s if self.ticks else 0.0

    @property
    def end_s(self) -> float:
        return self.ticks[-1][0].time_s if self.ticks else 0.0

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def phases(self) -> list[tuple[str, float]]:
        """``(phase, first tick time)`` for each phase change, in order."""
        out: list[tuple[str, float]] = []
        for state, _commands, phase, _extra in self.ticks:
            if not out or out[-1][0] != phase:
                out.append((phase, state.time_s))
        return out

    @property
    def vessel_names(self) -> list[str]:
        names: list[str] = []
        for state, *_ in self.ticks:
            for v in state.vessels:
                if v.name not in names:
                    names.append(v.name)
        return names


def read_mission(path: str | os.PathLike[str]) -> Recording:
    """Read a recording; :class:`RecordingError` if it is not one (or not readable)."""
    path = Path(path)
    rec = Recording(path=path)
    try:
        stream = open(path, "rb")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise RecordingError(f"cannot open {path}: {exc.strerror or exc}") from exc
    channels: dict[int, Channel] = {}
    schemas: dict[int, str] = {}
    saw_header = saw_footer = False
    with stream:
        reader = StreamReader(stream, validate_crcs=True, record_size_limit=1 << 30)
        try:
            for record in reader.records:
                if isinstance(record, Header):
                    saw_header = True
                elif isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    rec.topics[record.topic] = schemas.get(record.schema_id, "")
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        rec.problems.append(f"message on unknown channel {record.channel_id}")
                        continue
                    rec.message_count += 1
                    lt = int(record.log_time)
                    if rec.first_log_time_ns is None or lt < rec.first_log_time_ns:
                        rec.first_log_time_ns = lt
                    if rec.last_log_time_ns is None or lt > rec.last_log_time_ns:
                        rec.last_log_time_ns = lt
                    _take_message(rec, channel.topic, record.data)
                elif isinstance(record, Metadata):
                    rec.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    saw_footer = True
                elif isinstance(record, DataEnd):
                    pass
        except InvalidMagic as exc:
            raise RecordingError(f"{path}: not an MCAP file") from exc
        except Exception as exc:  # truncated or corrupted past some point
            if not saw_header:
                raise RecordingError(f"{path}: not a readable MCAP file ({exc})") from exc
            rec.complete = False
            if isinstance(exc, EndOfFile):
                rec.problems.append(f"file ends early, after {len(rec.ticks)} ticks")
            else:
                rec.problems.append(f"unreadable after {len(rec.ticks)} ticks: {exc!r}")
    if not saw_header:
        raise RecordingError(f"{path}: not an MCAP file (no header)")
    if not saw_footer and rec.complete:
        rec.complete = False
        rec.problems.append("file not closed by its writer (no footer)")
    is_mission = any(c.topic in (TOPIC_CONFIG, TOPIC_TICK) for c in channels.values())
    if not is_mission:
        raise RecordingError(f"{path}: MCAP file without mission channels ({TOPIC_TICK})")
    return rec


def _take_message(rec: Recording, topic: str, data: bytes) -> None:
    if topic not in _READ_TOPICS:
        return  # per-vessel / object / commands: redundant with the tick record
    try:
        payload = json.loads(data)
    except ValueError as exc:
        rec.problems.append(f"{topic}: bad JSON ({exc})")
        return
    if topic == TOPIC_TICK:
        try:
            rec.ticks.append(decode_tick(payload))
        except RecordError as exc:
            rec.problems.append(f"{topic}: {exc}")
            return
        rec.timeline.append(("tick", len(rec.ticks) - 1))
    elif topic == TOPIC_EVENTS:
        rec.events.append(payload)
        rec.timeline.append(("event", len(rec.events) - 1))
    elif topic == TOPIC_CONFIG:
        rec.config = payload
    elif topic == TOPIC_PLAN:
        rec.figure_context = payload.get("context")
        if payload.get("plan") is not None:
            rec.plan = payload["plan"]
    elif topic == TOPIC_ANALYSIS:
        rec.analysis.append(payload)
    elif topic == TOPIC_MANIP:
        rec.manip.append(payload)
    else:
        rec.summary = payload


# --- replay -------------------------------------------------------------------------------
class _Bus(Protocol):
    def publish_tick(
        self, state: FleetState, commands: Sequence[AddressedCommand], phase: str
    ) -> None: ...

    def publish_event(self, time_s: float, kind: str, **fields: Any) -> None: ...


def replay_to_bus(
    path: str | os.PathLike[str] | Recording,
    bus: _Bus,
    speed: float = 1.0,
    *,
    stop: threading.Event | None = None,
    events: bool = True,
) -> int:
    """Re-publish a recording's ticks (and events) on ``bus`` at ``speed`` x real time.

    ``speed=0``: as fast as possible. Setting ``stop`` ends the replay early. Returns the
    number of ticks published.
    """
    if speed < 0:
        raise ValueError(f"speed must be >= 0, got {speed}")
    rec = path if isinstance(path, Recording) else read_mission(path)
    stop = stop or threading.Event()
    status = _ReplayStatus.of(rec) if hasattr(bus, "publish_status") else None
    t0: float | None = None
    wall0 = time.monotonic()
    published = 0
    for kind, index in rec.timeline:
        if stop.is_set():
            break
        if kind == "tick":
            state, commands, phase, _extra = rec.ticks[index]
            t = state.time_s
        else:
            event = rec.events[index]
            t = float(event.get("time_s", 0.0))
        if t0 is None:
            t0 = t
        if speed > 0:
            wait = wall0 + (t - t0) / speed - time.monotonic()
            if wait > 0 and stop.wait(wait):
                break
        if kind == "tick":
            bus.publish_tick(state, commands, phase)
            if status is not None:
                bus.publish_status(status.update(state, commands, phase))  # type: ignore[attr-defined]
            published += 1
        elif events:
            skip = ("time_s", "kind", "wall_time_unix_s")  # the recorder's, not the event's
            fields = {k: v for k, v in event.items() if k not in skip}
            bus.publish_event(t, str(event.get("kind", "")), **fields)
    return published


class _ReplayStatus:
    """The status table's data (``mission/status``) rebuilt from a recording, so that
    ``gcs watch`` shows a replay as it showed the live mission."""

    def __init__(self, rec: Recording, cfg: Any) -> None:
        from gcs.status_view import StatusBoard

        self.cfg = cfg
        self.phase = ""
        self.failure: str | None = None
        self.target_pose = np.zeros(3)
        self._board = StatusBoard(cfg.name)
        self._targets = sorted((float(r["time_s"]), r["target_pose"]) for r in rec.analysis
                               if r.get("target_pose") is not None)
        self._k = 0
        fails = [e for e in rec.events if e.get("kind") == "failed"]
        self._failure = str(fails[-1].get("text")) if fails else None

    @classmethod
    def of(cls, rec: Recording) -> _ReplayStatus | None:
        from asv_interface.config import ConfigError, parse_config

        raw = rec.config.get("config") if isinstance(rec.config, dict) else None
        if not isinstance(raw, dict):
            return None
        try:
            return cls(rec, parse_config(raw, source=str(rec.path)))
        except (ConfigError, KeyError, TypeError, ValueError):
            return None  # a config this version cannot read: ticks and events only

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "failed", "aborted")

    def update(self, state: FleetState, commands: Sequence[AddressedCommand],
               phase: str) -> dict[str, Any]:
        self.phase = phase
        while self._k < len(self._targets) and self._targets[self._k][0] <= state.time_s:
            self.target_pose = np.asarray(self._targets[self._k][1], float)
            self._k += 1
        self.failure = self._failure if phase in ("failed", "aborted") else None
        return self._board.update(self, state, list(commands))


# --- CLI ----------------------------------------------------------------------------------
def format_summary(rec: Recording) -> str:
    lines = [f"recording: {rec.path}" + ("" if rec.complete else "  (INCOMPLETE)")]
    lines += [f"  problem: {p}" for p in rec.problems[:5]]
    if len(rec.problems) > 5:
        lines.append(f"  ... and {len(rec.problems) - 5} more problems")
    lines.append(
        f"duration: {rec.duration_s:.2f} s (mission time {rec.start_s:.2f} .. {rec.end_s:.2f} s),"
        f" {len(rec.ticks)} ticks, {len(rec.events)} events"
    )
    lines.append("vessels: " + (", ".join(rec.vessel_names) or "(none)"))
    lines.append("phases:")
    lines += [f"  {start:9.2f} s  {phase}" for phase, start in rec.phases] or ["  (none)"]
    if rec.summary is None:
        lines.append("summary: (none)")
    else:
        hidden = ("recorder", "wall_time_unix_s")
        shown = {k: v for k, v in rec.summary.items() if k not in hidden}
        lines.append("summary: " + json.dumps(shown, sort_keys=True, default=repr))
    return "\n".join(lines)


def summary_json(rec: Recording) -> dict[str, Any]:
    """The mission's summary (or ``{"completed": false}`` if the run never wrote one) with
    a ``recording`` section saying what was read."""
    out: dict[str, Any] = dict(rec.summary) if rec.summary is not None else {
        "completed": False, "success": False,
        "failure": "no summary in the recording (the run did not finish writing it)"}
    out["recording"] = {
        "file": str(rec.path),
        "complete": rec.complete,
        "problems": rec.problems[:20],
        "messages": rec.message_count,
        "ticks": len(rec.ticks),
        "events": len(rec.events),
        "mission_time_s": [rec.start_s, rec.end_s],
        "log_time_ns": [rec.first_log_time_ns, rec.last_log_time_ns],
        "phases": [{"phase": p, "start_s": t} for p, t in rec.phases],
        "vessels": rec.vessel_names,
    }
    return out


def run_summary(args: argparse.Namespace) -> int:
    """``gcs summary FILE``: the summary JSON on stdout; exit 2 if not a recording."""
    try:
        rec = read_mission(args.file)
    except RecordingError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary_json(rec), indent=None if args.compact else 2, default=repr))
    return 0


def add_summary_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="mission recording (.mcap)")
    parser.add_argument("--compact", action="store_true", help="one line of JSON")


def run_plot(args: argparse.Namespace) -> int:
    """``gcs plot FILE --out DIR``: the Figs. 4-9 analogues from the recording alone."""
    from gcs.plots import figure_data_from_recording, write_figures

    try:
        rec = read_mission(args.file)
    except RecordingError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    data = figure_data_from_recording(rec)
    if data is None:
        print(f"error: {args.file}: no figure data in this recording (written before "
              "/mission/plan existed?)", file=sys.stderr)
        return 2
    out = Path(args.out)
    written = write_figures(data, out)
    note = "" if rec.complete else " (from an incomplete recording)"
    print(f"{len(written)} figures in {out}/{note}: " + ", ".join(p.name for p in written))
    return 0


def add_plot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="mission recording (.mcap)")
    parser.add_argument("--out", type=Path, required=True, help="directory for the PNGs")


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="mission recording (.mcap)")
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="K",
        help="replay at K x real time; 0 = as fast as possible (default 1)",
    )
    parser.add_argument(
        "--zenoh-connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    parser.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"zenoh endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT} "
        "unless --zenoh-connect is given)",
    )
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="key prefix (default: swarm)")
    parser.add_argument(
        "--wait-for-subscriber",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S s for a subscriber before replaying (default 0)",
    )
    parser.add_argument(
        "--no-publish", action="store_true", help="only print the summary of the recording"
    )


def run_replay(args: argparse.Namespace) -> int:
    """Print the recording's summary and replay it on the bus; returns the exit code."""
    if args.speed < 0:
        print(f"error: --speed must be >= 0, got {args.speed}", file=sys.stderr)
        return 2
    try:
        rec = read_mission(args.file)
    except RecordingError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_summary(rec), flush=True)
    if args.no_publish:
        return 0
    connect = list(args.zenoh_connect or [])
    listen = list(args.zenoh_listen or []) or ([] if connect else [DEFAULT_ENDPOINT])
    try:
        bus = TelemetryBus(
            args.prefix,
            listen=listen,
            connect=connect,
            block_on_congestion=True,
            require_connect=bool(connect),
        )
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    try:
        with bus:
            where = ", ".join(bus.locators + connect) or "(nowhere)"
            if args.wait_for_subscriber > 0 and not bus.wait_for_subscribers(
                args.wait_for_subscriber
            ):
                print("no subscriber yet; replaying anyway", file=sys.stderr)
            speed = "max" if args.speed == 0 else f"{args.speed:g}x"
            print(f"replaying {len(rec.ticks)} ticks at {speed} on {where}", flush=True)
            n = replay_to_bus(rec, bus, args.speed)
            if rec.summary is not None and hasattr(bus, "publish_summary"):
                bus.publish_summary(rec.summary)
            print(f"replayed {n} ticks", flush=True)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m gcs replay", description="Summarise and replay a mission recording."
    )
    add_replay_arguments(parser)
    return run_replay(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
