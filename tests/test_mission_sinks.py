"""The runner's side outputs behind one interface (gcs/sinks.py): every sink sees every
tick, every event once and in order, the summary once, and is closed; a failing bus is
reported once and dropped without stopping the mission."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from asv_interface.config import load_config
from gcs.mission import Mission, MissionEvent
from gcs.runner import run_mission
from gcs.sinks import BusSink, MissionSink, RecorderSink, StatusViewSink
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG


class Collecting:
    def __init__(self) -> None:
        self.ticks: list[tuple[float, str, int]] = []
        self.events: list[MissionEvent] = []
        self.summaries: list[dict[str, Any]] = []
        self.closed = 0

    def on_tick(self, mission: Any, state: Any, commands: list) -> None:
        self.ticks.append((state.time_s, str(mission.phase), len(commands)))

    def on_event(self, event: Any) -> None:
        self.events.append(event)

    def on_summary(self, summary: dict[str, Any]) -> None:
        self.summaries.append(summary)

    def close(self) -> None:
        self.closed += 1


class FailingBus:
    def __init__(self) -> None:
        self.calls = 0

    def publish_tick(self, state: Any, commands: Any, phase: str) -> None:
        self.calls += 1
        raise OSError("router gone")

    def publish_event(self, time_s: float, kind: str, **fields: Any) -> None:
        self.calls += 1
        raise OSError("router gone")


def _short_cfg():
    cfg = load_config(PAPER_CONFIG)
    from dataclasses import replace

    return replace(cfg, mission=replace(cfg.mission, max_duration_s=3.0))


def test_every_sink_sees_every_tick_event_and_the_summary_once() -> None:
    cfg = _short_cfg()
    m = Mission(cfg)
    sink: MissionSink = Collecting()
    hooked: list[float] = []
    s = run_mission(m, InProcessTransport(cfg), sinks=[sink],
                    on_tick=lambda mm, st, c: hooked.append(st.time_s))
    assert isinstance(sink, Collecting)
    assert [t for t, _, _ in sink.ticks] == hooked  # one on_tick per tick, before the hook
    assert [(e.time_s, e.kind, e.text) for e in sink.events] == [
        (e.time_s, e.kind, e.text) for e in m.events.since(0)]
    assert sink.summaries == [s] and sink.closed == 1
    assert sink.ticks[-1][1] == s["phase"] == "failed"  # max_duration_s = 3 s


def test_a_failing_bus_is_reported_once_and_dropped(capsys: pytest.CaptureFixture) -> None:
    cfg = _short_cfg()
    bus = FailingBus()
    other = Collecting()
    s = run_mission(Mission(cfg), InProcessTransport(cfg), bus=bus, sinks=[other])
    assert bus.calls == 1
    assert capsys.readouterr().err.count("telemetry bus failed") == 1
    assert len(other.ticks) > 10 and s["phase"] == "failed"


def test_adapters_call_the_wrapped_objects() -> None:
    calls: list[tuple] = []
    rec = SimpleNamespace(
        write_tick=lambda st, c, phase, extra: calls.append(("tick", phase, extra)),
        event=lambda t, kind, **f: calls.append(("event", t, kind, f)),
        summary=lambda d: calls.append(("summary", d)))
    mission = SimpleNamespace(phase="engage", finished=False)
    state = SimpleNamespace(time_s=1.0)
    r = RecorderSink(rec)
    r.on_tick(mission, state, [])
    r.on_event(MissionEvent(1.0, "latched", "asv1 latched", "asv1"))
    r.on_summary({"success": True})
    r.close()
    assert calls == [("tick", "engage", None),
                     ("event", 1.0, "latched", {"text": "asv1 latched", "vessel": "asv1"}),
                     ("summary", {"success": True})]
    b = BusSink(FailingBus())
    b.on_tick(mission, state, [])
    assert b.failed
    b.on_event(MissionEvent(1.0, "x", "y"))  # dropped: nothing more is sent

    drawn: list[tuple[str, bool]] = []
    view = SimpleNamespace(due=lambda: False, update=lambda text, force: drawn.append(
        (text, force)))
    board = SimpleNamespace(update=lambda m, st, c, stats: {"phase": m.phase})
    sv = StatusViewSink(board, view)
    sv.on_tick(mission, state, [])
    assert drawn == []  # not due, not finished: the table is not even built
    done = SimpleNamespace(phase="done", finished=True)
    import gcs.status_view as status_view

    real = status_view.render_status
    status_view.render_status = lambda snap: f"table {snap['phase']}"
    try:
        sv.on_tick(done, state, [])
    finally:
        status_view.render_status = real
    assert drawn == [("table done", True)]
