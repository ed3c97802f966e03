"""McapRecorder: channels, log times, read-back, and no data loss on errors."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding

from gcs.recorder import McapRecorder
from gcs.records import tick_record
from gcs.replay import read_mission
from gcs.vessel import (
    FleetState,
    GripperCommand,
    ObjectState,
    VelocityCommand,
    VesselState,
)

NAMES = ("asv0", "asv1", "asv2")
CONFIG = {"mission": "tow", "vessels": list(NAMES), "period_s": 0.1, "gains": [1.0, 0.5]}


def fleet(t: float, *, with_object: bool = True) -> FleetState:
    vessels = tuple(
        VesselState(
            index=i,
            name=name,
            time_s=t,
            pose_world=None if (i == 2 and t < 0.15) else np.array([t, float(i), 0.1 * i]),
            latched=t > 0.25,
        )
        for i, name in enumerate(NAMES)
    )
    obj = ObjectState(t, np.array([5.0, 5.0, t]), np.zeros(3)) if with_object else None
    return FleetState(t, vessels, obj)


def commands(t: float) -> list:
    return [(0, VelocityCommand(np.array([t, -t]))), (1, GripperCommand(grab=True))]


def phase_at(k: int) -> str:
    return "approach" if k < 3 else "tow"


def write_mission(path: Path, n: int = 6, **kwargs) -> None:
    with McapRecorder(path, metadata=CONFIG, **kwargs) as rec:
        for k in range(n):
            t = 0.1 * k
            rec.write_tick(fleet(t, with_object=k != 1), commands(t), phase_at(k), {"k": k})
            if k == 3:
                rec.event(t, "phase", phase="tow", previous="approach")
                rec.event(t, "latch", vessel=1, ok=True)
        rec.event(0.1 * (n - 1), "status_text", vessel=0, text="PreArm: ok")
        rec.finish({"result": "success", "object_error_m": 0.12})


def test_channels_and_messages_via_mcap_reader(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    write_mission(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None  # finished file: summary section and footer
        topics = {c.topic: c for c in summary.channels.values()}
        expected = {
            "/mission/tick",
            "/mission/commands",
            "/mission/events",
            "/mission/config",
            "/mission/summary",
            "/object/state",
        } | {f"/vessel/{n}/state" for n in NAMES}
        assert set(topics) == expected
        for channel in topics.values():
            assert channel.message_encoding == MessageEncoding.JSON
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == SchemaEncoding.JSONSchema
            json.loads(schema.data)  # a JSON Schema document
        counts = {
            topics_by_id.topic: summary.statistics.channel_message_counts[cid]
            for cid, topics_by_id in summary.channels.items()
        }
        assert counts["/mission/tick"] == 6 and counts["/vessel/asv1/state"] == 6
        assert counts["/object/state"] == 5  # no object on tick 1
        assert counts["/mission/config"] == 1 and counts["/mission/summary"] == 1
        assert counts["/mission/events"] == 3

        ticks = [
            (m.log_time, json.loads(m.data))
            for _, _, m in reader.iter_messages(topics=["/mission/tick"])
        ]
    # Log time is the wall-clock time in ns (the payload's wall_time_unix_s); mission time
    # stays in the payload.
    assert [lt for lt, _ in ticks] == [round(d["wall_time_unix_s"] * 1e9) for _, d in ticks]
    assert [d["time_s"] for _, d in ticks] == [0.1 * k for k in range(6)]
    assert all(abs(lt / 1e9 - time.time()) < 60 for lt, _ in ticks)
    assert ticks[0][1]["state"]["vessels"][2]["pose_world"] is None


def test_read_mission_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    write_mission(path)
    rec = read_mission(path)
    assert rec.complete and rec.problems == []
    assert rec.config == CONFIG
    assert len(rec.ticks) == 6
    for k, (state, cmds, phase, extra) in enumerate(rec.ticks):
        t = 0.1 * k
        assert tick_record(state, cmds, phase, extra) == tick_record(
            fleet(t, with_object=k != 1), commands(t), phase_at(k), {"k": k}
        )
    assert [e["kind"] for e in rec.events] == ["phase", "latch", "status_text"]
    assert rec.events[1]["vessel"] == 1 and rec.events[1]["ok"] is True
    assert rec.phases == [("approach", 0.0), ("tow", pytest.approx(0.3))]
    assert rec.vessel_names == list(NAMES)
    assert rec.summary is not None
    assert rec.summary["result"] == "success" and rec.summary["completed"] is True
    assert rec.summary["recorder"]["ticks"] == 6
    assert rec.duration_s == pytest.approx(0.5)


def test_file_valid_after_exception_in_with_block(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    with pytest.raises(ZeroDivisionError), McapRecorder(path, metadata=CONFIG) as rec:
        for k in range(3):
            rec.write_tick(fleet(0.1 * k), commands(0.1 * k), "approach")
        1 / 0  # noqa: B018
    assert rec.closed
    with open(path, "rb") as f:
        assert make_reader(f).get_summary() is not None  # properly finished
    back = read_mission(path)
    assert back.complete and len(back.ticks) == 3
    assert back.events[-1]["kind"] == "error" and "ZeroDivisionError" in back.events[-1]["error"]
    assert back.summary is not None and back.summary["completed"] is False


def test_close_is_idempotent_and_writes_after_close_fail(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    rec = McapRecorder(path, metadata={})
    rec.write_tick(fleet(0.0), [], "idle")
    rec.close()
    rec.close()
    rec.finish()  # no-op once closed
    with pytest.raises(RuntimeError):
        rec.write_tick(fleet(0.1), [], "idle")
    with pytest.raises(RuntimeError):
        rec.event(0.1, "late")
    back = read_mission(path)
    assert back.complete and len(back.ticks) == 1 and back.summary is None


def test_summary_written_once(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "s.mcap", metadata={}) as rec:
        rec.summary({"a": 1})
        with pytest.raises(RuntimeError):
            rec.summary({"a": 2})
    assert read_mission(tmp_path / "s.mcap").summary["a"] == 1


def test_unclosed_file_is_still_readable(tmp_path: Path) -> None:
    """A writer that dies without closing loses at most its unflushed chunk."""
    path = tmp_path / "open.mcap"
    rec = McapRecorder(path, metadata=CONFIG, flush_interval_s=0.0)  # flush every write
    try:
        for k in range(4):
            rec.write_tick(fleet(0.1 * k), commands(0.1 * k), "approach")
        back = read_mission(path)  # read while still open: no footer yet
        assert not back.complete and back.problems
        assert len(back.ticks) == 4 and back.config == CONFIG
    finally:
        rec.close()


def test_recording_is_deterministic_given_the_clock(tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_mission(a, wall_clock=lambda: 1.0e9)
    write_mission(b, wall_clock=lambda: 1.0e9)
    assert a.read_bytes() == b.read_bytes()
