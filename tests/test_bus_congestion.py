"""The bus behind a slow subscriber (gcs/bus.py): the per-tick streams may be dropped, but
an event still arrives (its own priority queue) and the run's summary waits for room
instead of being dropped (it is put once, after the vessels are safe)."""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest

from gcs.bus import TelemetryBus
from gcs.bus_subscribe import subscribe

pytestmark = pytest.mark.integration

FLOOD = 20000  # per-tick statuses of ~2 kB: far more than the transmit queue and TCP hold


def _poll(predicate: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_an_event_and_the_summary_survive_a_stalled_subscriber() -> None:
    bus = TelemetryBus("cong", listen=["tcp/127.0.0.1:0"])
    gate = threading.Event()
    got: dict[str, int] = {}
    lock = threading.Lock()

    def on_message(key: str, message: Any) -> None:
        gate.wait(30.0)  # a subscriber that stops reading for a while
        with lock:
            got[key] = got.get(key, 0) + 1

    endpoint = next(loc for loc in bus.locators if loc.startswith("tcp/127.0.0.1:"))
    sub = subscribe(endpoint, "cong/**", on_message)
    try:
        assert bus.wait_for_subscribers(20.0, "mission/status")
        pad = "x" * 2000
        for k in range(FLOOD):
            bus.publish_status({"time_s": k * 0.05, "pad": pad})
        bus.publish_event(1000.0, "fault", vessel="asv2")
        done = threading.Event()
        summary = threading.Thread(
            target=lambda: (bus.publish_summary({"success": True}), done.set()), daemon=True)
        summary.start()
        # the data queue is full: the summary waits for room (it used to be dropped at once)
        assert not done.wait(0.5)
        gate.set()
        assert done.wait(20.0)
        assert _poll(lambda: "cong/mission/summary" in got, 20.0), got
        with lock:
            assert got.get("cong/mission/event") == 1
            assert got["cong/mission/summary"] == 1
            assert got.get("cong/mission/status", 0) < FLOOD  # per-tick data was dropped
    finally:
        gate.set()
        sub.close()
        bus.close()
