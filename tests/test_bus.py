"""TelemetryBus over Zenoh on loopback: explicit endpoints, no multicast scouting."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from gcs.bus import BusError, NullBus, TelemetryBus, make_bus
from gcs.bus_subscribe import subscribe
from gcs.vessel import FleetState, ObjectState, ThrustCommand, VesselState

pytestmark = pytest.mark.integration


TIMEOUT_S = 5.0
LOOPBACK_EPHEMERAL = ["tcp/127.0.0.1:0"]


@pytest.fixture(autouse=True)
def no_thread_left_behind() -> Iterator[None]:
    before = {t.ident for t in threading.enumerate()}
    yield
    left = [
        t
        for t in threading.enumerate()
        if t.ident not in before and not isinstance(t, threading._DummyThread)
    ]
    assert not left, f"threads left running: {left}"


def fleet(t: float) -> FleetState:
    vessels = (
        VesselState(0, "asv0", t, np.array([1.0, 2.0, 0.5]), latched=True),
        VesselState(1, "asv 1", t, None),  # unknown pose; name needs sanitising
    )
    return FleetState(t, vessels, ObjectState(t, np.array([3.0, 4.0, 0.0]), np.zeros(3)))


class Collector:
    """Thread-safe message sink that signals when ``want`` messages have arrived."""

    def __init__(self, want: int) -> None:
        self.want = want
        self.messages: list[tuple[str, Any]] = []
        self.lock = threading.Lock()
        self.done = threading.Event()

    def __call__(self, key: str, message: Any) -> None:
        with self.lock:
            self.messages.append((key, message))
            if len(self.messages) >= self.want:
                self.done.set()

    def by_key(self) -> dict[str, list[Any]]:
        with self.lock:
            out: dict[str, list[Any]] = {}
            for key, message in self.messages:
                out.setdefault(key, []).append(message)
            return out


def test_subscriber_receives_vessel_state_phase_and_events() -> None:
    with TelemetryBus("t_bus", listen=LOOPBACK_EPHEMERAL, connect=[]) as bus:
        locators = bus.locators
        assert locators and all(loc.startswith("tcp/127.0.0.1:") for loc in locators)
        assert not any(loc.endswith(":0") for loc in locators)  # the real port

        # 2 vessels + object + phase + commands, per tick; x2 ticks; + 1 event
        sink = Collector(want=2 * 5 + 1)
        with subscribe(locators[0], "t_bus/**", sink):
            assert bus.wait_for_subscribers(TIMEOUT_S)
            for k in range(2):
                bus.publish_tick(fleet(0.1 * k), [(0, ThrustCommand(5.0))], "approach")
            bus.publish_event(0.1, "latch", vessel=0, ok=True, where=np.array([1.0, 2.0]))
            assert sink.done.wait(TIMEOUT_S), f"got only {len(sink.messages)} messages"

    got = sink.by_key()
    assert set(got) == {
        "t_bus/vessel/asv0/state",
        "t_bus/vessel/asv_1/state",
        "t_bus/object/state",
        "t_bus/mission/phase",
        "t_bus/mission/commands",
        "t_bus/mission/event",
    }
    v0 = got["t_bus/vessel/asv0/state"]
    assert [m["time_s"] for m in v0] == [0.0, 0.1]
    assert v0[0]["pose_world"] == [1.0, 2.0, 0.5] and v0[0]["latched"] is True
    assert got["t_bus/vessel/asv_1/state"][0]["pose_world"] is None
    assert got["t_bus/mission/phase"] == [
        {"time_s": 0.0, "phase": "approach"},
        {"time_s": 0.1, "phase": "approach"},
    ]
    assert got["t_bus/mission/commands"][0]["commands"] == [
        {"vessel": 0, "type": "thrust", "thrust_n": 5.0}
    ]
    assert got["t_bus/mission/event"] == [
        {"vessel": 0, "ok": True, "where": [1.0, 2.0], "time_s": 0.1, "kind": "latch"}
    ]


def test_bus_connects_out_to_a_listening_subscriber_side() -> None:
    """The other direction: the bus dials a peer that listens (e.g. a logger)."""
    with TelemetryBus("t_dial", listen=LOOPBACK_EPHEMERAL) as server_side:
        # server_side only provides a listening peer; a second bus connects to it.
        endpoint = server_side.locators[0]
        sink = Collector(want=1)
        sub_session = server_side.session
        subscriber = sub_session.declare_subscriber(
            "t_dial/mission/phase", lambda s: sink(str(s.key_expr), s.payload.to_string())
        )
        try:
            with TelemetryBus("t_dial", listen=[], connect=[endpoint]) as bus:
                assert bus.locators == []  # listens on nothing
                assert bus.wait_for_subscribers(TIMEOUT_S)
                bus.publish_tick(fleet(1.0), [], "tow")
                assert sink.done.wait(TIMEOUT_S)
        finally:
            subscriber.undeclare()
    assert '"phase":"tow"' in sink.messages[0][1]


def test_close_is_idempotent_and_publish_after_close_is_noop() -> None:
    bus = TelemetryBus("t_close", listen=LOOPBACK_EPHEMERAL)
    bus.close()
    bus.close()
    bus.publish_tick(fleet(0.0), [], "x")
    bus.publish_event(0.0, "x")
    assert bus.locators == [] and not bus.wait_for_subscribers(0.01)


def test_null_and_disabled_buses_do_nothing() -> None:
    for bus in (NullBus(), TelemetryBus(enabled=False), make_bus(enabled=False)):
        with bus:
            bus.publish_tick(fleet(0.0), [], "x")
            bus.publish_event(0.0, "x", a=1)
            assert bus.locators == [] and bus.session is None
    assert isinstance(make_bus(enabled=False), NullBus)


def test_open_failures_are_clear_bus_errors() -> None:
    with pytest.raises(BusError, match="bad zenoh configuration"):
        TelemetryBus("t_err", listen=["not-an-endpoint"])
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(BusError, match=f"cannot open zenoh session.*{port}") as info:
            TelemetryBus("t_err", listen=[f"tcp/127.0.0.1:{port}"])
    message = str(info.value)
    assert "\n" not in message and ".rs:" not in message  # one clean line
