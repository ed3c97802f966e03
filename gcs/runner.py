"""The mission runner: the one loop every transport shares.

    state = transport.observe(); commands = mission.step(state); transport.apply(commands)
    record + publish; transport.advance(control period)

Recording and telemetry hang off this loop, so what the MCAP file holds is exactly what the
mission saw and did. Whatever ends the loop (done, failure, Ctrl-C, an exception), the
vessels are left safe (zero thrust, HOLD) and the recording is closed with its summary.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import Any, Protocol

from gcs.mission import Mission
from gcs.vessel import AddressedCommand, FleetState, FleetTransport


class TickSink(Protocol):
    def write_tick(self, state: FleetState, commands: list[AddressedCommand], phase: str,
                   extra: dict | None = None) -> None: ...


def run_mission(
    mission: Mission,
    transport: FleetTransport,
    *,
    recorder: Any | None = None,
    bus: Any | None = None,
    on_tick: Callable[[Mission, FleetState, list[AddressedCommand]], None] | None = None,
    stop_event: threading.Event | None = None,
    goals: Any | None = None,
) -> dict[str, Any]:
    """Run ``mission`` over ``transport`` until it finishes or ``stop_event`` is set.

    ``goals`` (a :class:`gcs.goals.GoalInbox`) delivers new goals between ticks.
    """
    period = mission.cfg.mission.control_period_s
    events_sent = 0
    state: FleetState | None = None
    completed = False
    try:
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
            if recorder is not None:
                recorder.write_tick(state, commands, mission.phase, None)
            if bus is not None:
                bus = _publish(bus, lambda b, s=state, c=commands: b.publish_tick(
                    s, c, mission.phase))
            events_sent, bus = _flush_events(mission, recorder, bus, events_sent)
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
        _best_effort("recording the last events",
                     lambda: _flush_events(mission, recorder, bus, events_sent))
        raise
    finally:
        # each step on its own: a failure in one must not skip the others or hide the cause
        _best_effort("closing the transport (vessels to zero thrust + HOLD)", transport.close)
        summary: dict[str, Any] = {}
        try:
            summary = mission.summary()
        except Exception as exc:  # noqa: BLE001
            print(f"warning: building the summary failed ({exc!r})", file=sys.stderr)
            summary = {"success": False, "failure": mission.failure or repr(exc)}
        if not completed:
            summary["completed"] = False
        if recorder is not None:
            _best_effort("writing the summary", lambda: recorder.summary(summary))
    return summary


def _best_effort(what: str, fn: Callable[[], Any]) -> None:
    try:
        fn()
    except Exception as exc:  # noqa: BLE001 - reported; the caller's own error wins
        print(f"warning: {what} failed ({exc!r})", file=sys.stderr)


def _flush_events(mission: Mission, recorder: Any | None, bus: Any | None,
                  start: int) -> tuple[int, Any | None]:
    """Record and publish the mission's new events; returns (count, the bus or None)."""
    for ev in mission.events.since(start):  # bounded in memory: serial numbers, not indices
        if recorder is not None:
            recorder.event(ev.time_s, ev.kind, text=ev.text, vessel=ev.vessel)
        if bus is not None:
            bus = _publish(bus, lambda b, ev=ev: b.publish_event(
                ev.time_s, ev.kind, text=ev.text, vessel=ev.vessel))
    return mission.events.total, bus


def _publish(bus: Any, send: Callable[[Any], None]) -> Any | None:
    """Telemetry is a side output: a failing bus is reported once and dropped, never
    allowed to stop the mission."""
    try:
        send(bus)
        return bus
    except Exception as exc:  # noqa: BLE001
        print(f"warning: telemetry bus failed ({exc}); continuing without it", file=sys.stderr)
        return None
