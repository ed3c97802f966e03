"""Replay a recording on the bus, pacing, and the replay CLI."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.bus import TelemetryBus
from gcs.bus_subscribe import subscribe
from gcs.recorder import McapRecorder
from gcs.replay import RecordingError, main, read_mission, replay_to_bus
from gcs.vessel import FleetState, ObjectState, VelocityCommand, VesselState

pytestmark = pytest.mark.integration


TIMEOUT_S = 5.0
REPO = Path(__file__).resolve().parents[1]
N_TICKS = 40
PERIOD_S = 0.05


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
    vessels = tuple(VesselState(i, f"asv{i}", t, np.array([t, float(i), 0.0])) for i in range(3))
    return FleetState(t, vessels, ObjectState(t, np.array([t, 0.0, 0.0]), np.zeros(3)))


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    path = tmp_path / "mission.mcap"
    with McapRecorder(path, metadata={"name": "test"}) as rec:
        for k in range(N_TICKS):
            t = PERIOD_S * k
            phase = "approach" if k < N_TICKS // 2 else "tow"
            rec.write_tick(fleet(t), [(0, VelocityCommand(np.array([0.1, 0.0])))], phase)
            if k == N_TICKS // 2:
                rec.event(t, "phase", phase="tow")
        rec.finish({"result": "success"})
    return path


class ListBus:
    """A bus stand-in that records what it is asked to publish, and when."""

    def __init__(self) -> None:
        self.ticks: list[tuple[float, float, str]] = []  # (wall, mission time, phase)
        self.events: list[tuple[float, str, dict[str, Any]]] = []

    def publish_tick(self, state: FleetState, commands: Any, phase: str) -> None:
        self.ticks.append((time.monotonic(), state.time_s, phase))

    def publish_event(self, time_s: float, kind: str, **fields: Any) -> None:
        self.events.append((time_s, kind, fields))


def test_replay_at_speed_0_delivers_every_tick(recording: Path) -> None:
    phases: list[dict[str, Any]] = []
    vessel_msgs: list[str] = []
    events: list[dict[str, Any]] = []
    lock = threading.Lock()
    all_in = threading.Event()

    def on_message(key: str, message: Any) -> None:
        with lock:
            if key.endswith("/mission/phase"):
                phases.append(message)
            elif key.endswith("/mission/event"):
                events.append(message)
            elif "/vessel/" in key:
                vessel_msgs.append(key)
            if len(phases) == N_TICKS and len(vessel_msgs) == 3 * N_TICKS and events:
                all_in.set()

    with (
        TelemetryBus("t_replay", listen=["tcp/127.0.0.1:0"], block_on_congestion=True) as bus,
        subscribe(bus.locators[0], "t_replay/**", on_message),
    ):
        assert bus.wait_for_subscribers(TIMEOUT_S)
        assert replay_to_bus(recording, bus, speed=0) == N_TICKS
        assert all_in.wait(TIMEOUT_S), f"{len(phases)} phases, {len(vessel_msgs)} vessel msgs"

    assert [m["time_s"] for m in phases] == [PERIOD_S * k for k in range(N_TICKS)]
    assert phases[0]["phase"] == "approach" and phases[-1]["phase"] == "tow"
    assert events[0]["kind"] == "phase" and events[0]["phase"] == "tow"


def test_replay_pacing_follows_speed(recording: Path) -> None:
    bus = ListBus()
    start = time.monotonic()
    assert replay_to_bus(recording, bus, speed=20.0) == N_TICKS
    mission_span = PERIOD_S * (N_TICKS - 1)
    assert time.monotonic() - start >= mission_span / 20.0 * 0.95
    # each tick is published no earlier than its mission time / speed after the first
    first_wall = bus.ticks[0][0]
    for wall, t, _ in bus.ticks:
        assert wall - first_wall >= t / 20.0 - 0.005
    assert bus.events == [(PERIOD_S * (N_TICKS // 2), "phase", {"phase": "tow"})]


def test_replay_can_be_stopped(recording: Path) -> None:
    stop = threading.Event()
    stop.set()
    assert replay_to_bus(recording, ListBus(), speed=1.0, stop=stop) == 0
    with pytest.raises(ValueError):
        replay_to_bus(recording, ListBus(), speed=-1.0)


def test_cli_prints_summary_and_replays(recording: Path, capsys: pytest.CaptureFixture) -> None:
    code = main([str(recording), "--speed", "0", "--zenoh-listen", "tcp/127.0.0.1:0"])
    out = capsys.readouterr().out
    assert code == 0
    assert f"{N_TICKS} ticks" in out and "asv0, asv1, asv2" in out
    assert "approach" in out and "tow" in out and '"result": "success"' in out
    assert f"replayed {N_TICKS} ticks" in out


def test_cli_summary_only(recording: Path, capsys: pytest.CaptureFixture) -> None:
    assert main([str(recording), "--no-publish"]) == 0
    assert "duration: 1.95 s" in capsys.readouterr().out


def test_cli_corrupt_file_exits_2_with_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(b"this is not an mcap file\x00\x01\x02" * 10)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-m", "gcs.replay", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        cwd=REPO,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0].startswith("error:") and "not an MCAP file" in lines[0]


@pytest.mark.parametrize("content", [None, b"", b"\x89MCAP0\r\n garbage after the magic"])
def test_cli_unreadable_files_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture, content: bytes | None
) -> None:
    path = tmp_path / "x.mcap"
    if content is not None:
        path.write_bytes(content)
    assert main([str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1
    with pytest.raises(RecordingError):
        read_mission(path)


def test_truncated_recording_is_recovered(recording: Path, tmp_path: Path) -> None:
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) - 200])  # lose the summary section / footer
    rec = read_mission(cut)
    assert not rec.complete and rec.problems
    assert len(rec.ticks) == N_TICKS  # the data section was intact
