"""The mission runner: the one loop every transport shares.

    state = transport.observe(); commands = mission.step(state); transport.apply(commands)
    record + publish; transport.advance(control period)

Recording, telemetry and the status view hang off this loop as sinks
(:class:`gcs.sinks.MissionSink`: every tick, every event, the summary), so what the MCAP
file holds is exactly what the mission saw and did. Whatever ends the loop (done, failure,
Ctrl-C, an exception), the vessels are left safe (zero thrust, HOLD) and the recording is
closed with its summary.
"""

from __future__ import annotations

import functools
import sys
import threading
from collections.abc import Callable, Iterable
from typing import Any

from controllers.engagement import plan_now
from gcs.mission import Mission
from gcs.planner import OffTickPlanner, off_tick_planner
from gcs.sinks import BusSink, MissionSink, RecorderSink
from gcs.vessel import AddressedCommand, FleetState, FleetTransport


def run_mission(
    mission: Mission,
    transport: FleetTransport,
    *,
    recorder: Any | None = None,
    bus: Any | None = None,
    on_tick: Callable[[Mission, FleetState, list[AddressedCommand]], None] | None = None,
    stop_event: threading.Event | None = None,
    goals: Any | None = None,
    sinks: Iterable[MissionSink] = (),
) -> dict[str, Any]:
    """Run ``mission`` over ``transport`` until it finishes or ``stop_event`` is set.

    The side outputs: ``recorder`` (as a :class:`gcs.sinks.RecorderSink`), ``bus`` (as a
    :class:`gcs.sinks.BusSink`) and any further ``sinks``, in that order. ``on_tick`` is
    called after them each tick (a hook: it may change what the next tick sees). ``goals``
    (a :class:`gcs.goals.GoalInbox`) delivers new goals between ticks.
    """
    outputs: list[MissionSink] = []
    if recorder is not None:
        outputs.append(RecorderSink(recorder))
    if bus is not None:
        outputs.append(BusSink(bus))
    outputs.extend(sinks)
    events = _EventFeed(mission, outputs)
    period = mission.cfg.mission.control_period_s
    state: FleetState | None = None
    completed = False
    planner: OffTickPlanner | None = None
    try:
        planner = _plans_off_tick(mission, transport)
        while True:
            state = transport.observe()
            if goals is not None:
                for waypoints, error in goals.take():
                    if waypoints is None:
                        mission.reject_goal(state.time_s, error)
                    else:
                        mission.set_goal(waypoints, state.time_s)
            if stop_event is not None and stop_event.is_set():
                commands = mission.abort(state.time_s, "stopped by the operator")
            else:
                commands = mission.step(state)
            transport.apply(commands)
            for sink in outputs:
                sink.on_tick(mission, state, commands)
            events.deliver()
            if on_tick is not None:
                on_tick(mission, state, commands)
            if mission.finished:
                break
            transport.advance(period)
        completed = True
    except BaseException as exc:
        t = state.time_s if state is not None else 0.0
        if not mission.finished:
            reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"error: {exc!r}"
            safe = mission.abort(t, reason)
            _best_effort("sending the safe stop", lambda: transport.apply(safe))
        _best_effort("recording the last events", events.deliver)
        raise
    finally:
        # each step on its own: a failure in one must not skip the others or hide the cause
        _best_effort("closing the transport (vessels to zero thrust + HOLD)", transport.close)
        if planner is not None:
            _best_effort("stopping the docking planner", planner.close)
        summary = _summary(mission)
        if not completed:
            summary["completed"] = False
        for sink in outputs:
            _best_effort("writing the summary", functools.partial(sink.on_summary, summary))
            _best_effort("closing a side output", sink.close)
    return summary


def _plans_off_tick(mission: Mission, transport: FleetTransport) -> OffTickPlanner | None:
    """Over a wall-clock transport (``plans_off_tick``) the mission's docking plans go
    off the control tick (:mod:`gcs.planner`: inline for a small fleet, else a worker
    process started here, ahead of the first plan); None if the mission keeps its planner."""
    if not getattr(transport, "plans_off_tick", False) or mission.planner is not plan_now:
        return None
    wall_period_s = mission.cfg.mission.control_period_s / getattr(transport, "speedup", 1.0)
    planner = off_tick_planner(len(mission.cfg.vessels), wall_period_s)
    mission.planner = planner
    return planner


class _EventFeed:
    """Hands the mission's new events to every sink, each event once, in order."""

    def __init__(self, mission: Mission, sinks: list[MissionSink]) -> None:
        self.mission = mission
        self.sinks = sinks
        self.sent = 0

    def deliver(self) -> None:
        for ev in self.mission.events.since(self.sent):  # bounded: serial numbers, not indices
            for sink in self.sinks:
                sink.on_event(ev)
        self.sent = self.mission.events.total


def _summary(mission: Mission) -> dict[str, Any]:
    try:
        return mission.summary()
    except Exception as exc:  # noqa: BLE001
        print(f"warning: building the summary failed ({exc!r})", file=sys.stderr)
        return {"success": False, "failure": mission.failure or repr(exc)}


def _best_effort(what: str, fn: Callable[[], Any]) -> None:
    try:
        fn()
    except Exception as exc:  # noqa: BLE001 - reported; the caller's own error wins
        print(f"warning: {what} failed ({exc!r})", file=sys.stderr)
