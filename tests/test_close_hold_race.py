"""Closing the fleet: a HOLD answered after the close stopped waiting must not break the
close (at 240 vessels a late HOLD thread wrote the results while the close read them:
``RuntimeError: dictionary changed size during iteration``). Deterministic: the late
answer is released from inside the close's own loop over the results."""

from __future__ import annotations

import logging
import threading
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from gcs import transport_mavlink
from gcs.commands import CommandResult
from gcs.transport_mavlink import MavlinkFleetTransport

pytestmark = pytest.mark.integration  # opens sockets / builds the MAVLink transport


class _Commands:
    def __init__(self, release: threading.Event | None, wrote: threading.Event) -> None:
        self.release, self.wrote = release, wrote

    def send_manual_control(self, z: int) -> bool:
        return True

    def send_heading_speed_ned(self, yaw: float, speed: float) -> bool:
        return True

    def set_mode(self, mode: str, **_: Any) -> CommandResult:
        if self.release is not None:  # the late one: answers once the close reads results
            self.release.wait(10.0)
        return CommandResult(command=176, accepted=True, result=0, attempts=1, elapsed_s=0.0)


def _channel(name: str, commands: _Commands) -> Any:
    telemetry = SimpleNamespace(snapshot=lambda now: SimpleNamespace(pose_world=np.zeros(3)))
    link = SimpleNamespace(heard=True, telemetry=telemetry)
    return SimpleNamespace(name=name, link=link, commands=commands, stop=lambda: None)


def test_a_hold_answered_after_the_close_deadline_does_not_break_the_close(monkeypatch) -> None:
    release, wrote = threading.Event(), threading.Event()
    late = _channel("late", _Commands(release, wrote))
    prompt = _channel("prompt", _Commands(None, wrote))
    t = MavlinkFleetTransport.__new__(MavlinkFleetTransport)
    t.vessels = [prompt, late]
    t.tracker = None
    t.close_timeout_s = 0.3
    t.cfg = SimpleNamespace(gcs=SimpleNamespace(command_timeout_s=0.1))
    t.command_pool = SimpleNamespace(shutdown=lambda timeout_s: None)
    monkeypatch.setattr(transport_mavlink.time, "sleep", lambda s: None)

    real_log = transport_mavlink.log.log
    late_thread: list[threading.Thread] = []

    def log_then_let_the_late_one_answer(level: int, msg: str, *args: Any) -> None:
        real_log(level, msg, *args)
        if not release.is_set():
            release.set()  # the late HOLD thread now writes its result ...
            late_thread[0].join(5.0)  # ... while the close is inside its loop

    monkeypatch.setattr(transport_mavlink.log, "log", log_then_let_the_late_one_answer)
    start = threading.Thread.start

    def recording_start(self: threading.Thread) -> None:
        if self.name == "gcs-hold-late":
            late_thread.append(self)
        start(self)

    monkeypatch.setattr(threading.Thread, "start", recording_start)
    logging.getLogger("gcs").setLevel(logging.INFO)
    t._safe_stop()  # raised RuntimeError before the results were copied under a lock
    assert release.is_set() and late_thread and not late_thread[0].is_alive()
    assert set(t.hold_results) == {"prompt"}  # what had answered by the deadline
