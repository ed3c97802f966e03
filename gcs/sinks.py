"""Side outputs of the mission loop behind one interface.

The runner (:func:`gcs.runner.run_mission`) hands every tick, every mission event and
the end-of-mission summary to each :class:`MissionSink` in turn; adapters turn those into
the recorder's, the telemetry bus's and the status view's own calls:

- :class:`RecorderSink`: the MCAP recorder (:class:`gcs.recorder.McapRecorder`), the
  record of what the mission saw and did;
- :class:`BusSink`: the telemetry bus (:class:`gcs.bus.TelemetryBus` or
  :class:`gcs.run_outputs.RunBus`): a side output, so a failing bus is reported once and
  dropped, never allowed to stop the mission;
- :class:`StatusViewSink`: the live status table (:class:`gcs.status_view.StatusBoard`
  drawn on a :class:`gcs.status_view.LiveView`).

A sink wraps an object its caller owns (and closes): ``close`` ends the sink's own use of
it only.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, Protocol

from gcs.vessel import AddressedCommand, FleetState


class MissionSink(Protocol):
    """What the mission loop tells a side output."""

    def on_tick(self, mission: Any, state: FleetState,
                commands: list[AddressedCommand]) -> None:
        """After the tick's commands were applied: the state the mission saw, its commands
        (``mission.phase`` is the phase after the tick)."""

    def on_event(self, event: Any) -> None:
        """A new mission event (:class:`gcs.mission.MissionEvent`: time_s, kind, text,
        vessel), in order, each once."""

    def on_summary(self, summary: dict[str, Any]) -> None:
        """The end-of-mission summary (once, also after a failure)."""

    def close(self) -> None:
        """The loop is over (the wrapped object stays its owner's to close)."""


class RecorderSink:
    """The MCAP recorder: ``write_tick``, ``event``, ``summary``."""

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder

    def on_tick(self, mission: Any, state: FleetState,
                commands: list[AddressedCommand]) -> None:
        self.recorder.write_tick(state, commands, str(mission.phase), None)

    def on_event(self, event: Any) -> None:
        self.recorder.event(event.time_s, event.kind, text=event.text, vessel=event.vessel)

    def on_summary(self, summary: dict[str, Any]) -> None:
        self.recorder.summary(summary)

    def close(self) -> None:
        """The recorder is closed by whoever opened it (after the summary)."""


class BusSink:
    """The telemetry bus: ``publish_tick``, ``publish_event``. Telemetry is a side output:
    a failing bus is reported once on stderr and dropped, never allowed to stop the
    mission. The final summary and modes are published by the command line itself."""

    def __init__(self, bus: Any) -> None:
        self.bus: Any | None = bus

    @property
    def failed(self) -> bool:
        return self.bus is None

    def on_tick(self, mission: Any, state: FleetState,
                commands: list[AddressedCommand]) -> None:
        phase = str(mission.phase)
        self._publish(lambda b: b.publish_tick(state, commands, phase))

    def on_event(self, event: Any) -> None:
        self._publish(lambda b: b.publish_event(event.time_s, event.kind, text=event.text,
                                                vessel=event.vessel))

    def on_summary(self, summary: dict[str, Any]) -> None:
        """Not here: the command line publishes the summary with the final modes."""

    def close(self) -> None:
        """The bus is closed by whoever opened it."""

    def _publish(self, send: Callable[[Any], None]) -> None:
        if self.bus is None:
            return
        try:
            send(self.bus)
        except Exception as exc:  # noqa: BLE001
            print(f"warning: telemetry bus failed ({exc}); continuing without it",
                  file=sys.stderr)
            self.bus = None


class StatusViewSink:
    """The live status table: redrawn when the view is due (the table costs time: it is
    built only to be drawn) and once more when the mission finishes."""

    def __init__(self, board: Any, view: Any,
                 link_stats: Callable[[], dict[str, dict] | None] | None = None) -> None:
        self.board = board
        self.view = view
        self.link_stats = link_stats

    def on_tick(self, mission: Any, state: FleetState,
                commands: list[AddressedCommand]) -> None:
        from gcs.status_view import render_status

        if mission.finished or self.view.due():
            stats = self.link_stats() if self.link_stats is not None else None
            self.view.update(render_status(self.board.update(mission, state, commands, stats)),
                             force=mission.finished)

    def on_event(self, event: Any) -> None:
        """Events show in the table's recent lines (the board reads them off the mission)."""

    def on_summary(self, summary: dict[str, Any]) -> None:
        """The command line draws the final table with the vessels' final modes."""

    def close(self) -> None:
        """The view is the command line's."""
