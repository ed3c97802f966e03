"""Zenoh (issue 9): a second process receives every key docs/telemetry.md documents, the
status queryable answers, liveliness tokens appear and vanish with vessels, and ``gcs
watch`` draws the mission from what it receives."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import pytest

from asv_interface.config import load_config
from gcs.bus import TelemetryBus, open_session
from gcs.cli_runs import end_of_run
from gcs.mission import Mission
from gcs.run_outputs import RunBus
from gcs.runner import run_mission
from gcs.status_view import StatusBoard
from gcs.transport_inproc import InProcessTransport
from gcs.vessel import FleetState, ObjectState, VesselState
from gcs.watch import WatchModel
from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = pytest.mark.integration


DOC = ROOT / "docs" / "telemetry.md"


def documented_keys(section: str) -> list[str]:
    """Key suffixes (after ``<prefix>/``) in the table under ``### <section>``."""
    text = DOC.read_text()
    body = text.split(f"### {section}", 1)[1].split("\n#", 1)[0]
    return re.findall(r"^\| `<prefix>/([^`]+)`", body, flags=re.M)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


class _Drain:
    """Reads a child's stdout on a thread until it closes (the child has exited)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc, self.text = proc, ""
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        self.text = self.proc.stdout.read()

    def wait(self, timeout_s: float) -> str:
        self.proc.wait(timeout_s)
        self.thread.join(timeout_s)
        return self.text


def test_the_key_table_is_documented() -> None:
    keys = documented_keys("Published keys")
    assert {"vessel/<name>/state", "object/state", "mission/phase", "mission/commands",
            "mission/event", "mission/status", "mission/summary"} <= set(keys)
    assert documented_keys("Queryables") and documented_keys("Liveliness tokens")


def test_second_process_receives_every_documented_key() -> None:
    cfg = load_config(PAPER_CONFIG)
    bus = TelemetryBus(cfg.bus.prefix, listen=["tcp/127.0.0.1:0"])
    watcher = table = None
    try:
        endpoint = next(loc for loc in bus.locators if loc.startswith("tcp/127.0.0.1:"))
        watcher = subprocess.Popen(
            [sys.executable, "-m", "gcs", "watch", "--raw", "--connect", endpoint,
             "--exit-at-end", "--duration", "120"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env())
        table = subprocess.Popen(  # and one drawing the status table, as a person sees it
            [sys.executable, "-m", "gcs", "watch", "--connect", endpoint, "--exit-at-end",
             "--duration", "120"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env())
        assert watcher.stderr is not None and table.stderr is not None
        assert "watching" in watcher.stderr.readline()
        assert "watching" in table.stderr.readline()
        # read both outputs while the mission runs: a full pipe would stall the watcher's
        # print, then its Zenoh receive, then the bus (which drops, and the summary with it)
        readers = [_Drain(watcher), _Drain(table)]
        assert bus.wait_for_subscribers(20.0, "mission/status")
        assert bus.wait_for_subscribers(20.0, "mission/summary")
        mission = Mission(cfg)
        transport = InProcessTransport(cfg)
        board = StatusBoard(cfg.name)
        summary = run_mission(mission, transport, bus=RunBus(bus, mission, board))
        end_of_run(transport, mission, board, bus, summary)
        stdout, screen = (r.wait(60) for r in readers)
    finally:
        for proc in (watcher, table):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
        bus.close()
    received: dict[str, list[Any]] = {}
    for line in stdout.splitlines():
        key, _, payload = line.partition(" ")
        received.setdefault(key, []).append(json.loads(payload))
    expected = []
    for suffix in documented_keys("Published keys"):
        names = [v.name for v in cfg.vessels] if "<name>" in suffix else [None]
        expected += [f"{cfg.bus.prefix}/{suffix.replace('<name>', n or '')}" for n in names]
    missing = [k for k in expected if k not in received]
    assert not missing, f"documented but not received: {missing}; got {sorted(received)}"
    assert received[f"{cfg.bus.prefix}/mission/summary"][-1]["success"] is True
    final = received[f"{cfg.bus.prefix}/mission/status"][-1]
    assert final["finished"] and final["final_modes"] == {v.name: "HOLD" for v in cfg.vessels}
    last = screen.split("\nt = ")[-1]  # the last table drawn
    assert "phase done" in last and "summary: SUCCESS" in last, screen[-2000:]
    for v in cfg.vessels:
        assert re.search(rf"^{v.name}\s+ok\s.*final: HOLD$", last, flags=re.M), last


def _fleet(t: float, healthy: dict[str, bool]) -> FleetState:
    vessels = tuple(VesselState(i, name, t, np.array([float(i), 0.0, 0.0]),
                                link_healthy=ok) for i, (name, ok) in enumerate(healthy.items()))
    return FleetState(t, vessels, ObjectState(t, np.zeros(3), np.zeros(3)))


def _poll(predicate: Any, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_liveliness_tokens_follow_vessels_and_the_queryable_answers() -> None:
    import zenoh

    bus = TelemetryBus("swarm", listen=["tcp/127.0.0.1:0"])
    endpoint = next(loc for loc in bus.locators if loc.startswith("tcp/127.0.0.1:"))
    session = open_session(listen=[], connect=[endpoint], require_connect=True)
    alive: set[str] = set()
    lock = threading.Lock()

    def on_token(sample: Any) -> None:
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                alive.add(str(sample.key_expr))
            else:
                alive.discard(str(sample.key_expr))

    sub = session.liveliness().declare_subscriber("swarm/alive/**", on_token, history=True)
    try:
        assert _poll(lambda: "swarm/alive/gcs" in alive)
        bus.publish_tick(_fleet(0.0, {"asv1": True, "asv2": False}), [], "connect")
        assert _poll(lambda: "swarm/alive/vessel/asv1" in alive)
        assert "swarm/alive/vessel/asv2" not in alive
        bus.publish_tick(_fleet(0.1, {"asv1": False, "asv2": True}), [], "connect")
        assert _poll(lambda: "swarm/alive/vessel/asv2" in alive
                     and "swarm/alive/vessel/asv1" not in alive)

        # the status queryable: an error before the first status, then the latest one
        replies = list(session.get("swarm/mission/status", timeout=5.0))
        assert replies and all(r.ok is None for r in replies)
        bus.publish_status({"time_s": 0.1, "phase": "connect", "vessels": []})
        bus.publish_status({"time_s": 0.2, "phase": "prepare", "vessels": []})
        replies = [r for r in session.get("swarm/mission/status", timeout=5.0) if r.ok]
        assert [json.loads(r.ok.payload.to_bytes())["phase"] for r in replies] == ["prepare"]
        bus.publish_summary({"success": True})
        replies = [r for r in session.get("swarm/mission/summary", timeout=5.0) if r.ok]
        assert json.loads(replies[0].ok.payload.to_bytes()) == {"success": True}

        bus.close()  # the GCS goes away: its token and the vessels' vanish
        assert _poll(lambda: not alive)
    finally:
        sub.undeclare()
        session.close()
        bus.close()


def test_watch_renders_the_mission_from_bus_messages() -> None:
    cfg = load_config(PAPER_CONFIG)
    mission = Mission(cfg)
    transport = InProcessTransport(cfg)
    board = StatusBoard(cfg.name)
    model = WatchModel("swarm")
    snapshots: list[dict] = []

    class FakeBus:  # what the watcher would receive, minus the network
        def publish_tick(self, *a: Any) -> None:
            pass

        def publish_event(self, time_s: float, kind: str, **fields: Any) -> None:
            model.on_message("swarm/mission/event", {"time_s": time_s, "kind": kind, **fields})

        def publish_status(self, status: dict) -> None:
            snapshots.append(status)
            model.on_message("swarm/mission/status", json.loads(json.dumps(status)))

    summary = run_mission(mission, transport, bus=RunBus(FakeBus(), mission, board))
    first = WatchModel("swarm")
    first.on_message("swarm/mission/status", snapshots[0])
    assert "waiting" not in first.render()  # in-process vessels are heard from the start
    model.on_alive("swarm/alive/gcs", True)
    model.on_alive("swarm/alive/vessel/asv1", True)
    snap = board.finish({v.name: "HOLD" for v in cfg.vessels})
    model.on_message("swarm/mission/status", snap)
    model.on_message("swarm/mission/summary", summary)
    screen = model.render()
    assert all(len(line) <= 80 for line in screen.splitlines())
    for v in cfg.vessels:
        assert re.search(rf"^{v.name}\s+ok\s.*final: HOLD$", screen, flags=re.M), screen
    assert "phase done" in screen and "summary: SUCCESS" in screen
    assert "alive: asv1, gcs" in screen
    assert "phase: manipulate -> hold" in screen or "manipulate -> hold" in screen


@pytest.mark.parametrize("width", [80])
def test_status_table_waiting_lost_loss_and_compass(width: int) -> None:
    from gcs.status_view import render_status

    cfg = load_config(PAPER_CONFIG)
    mission = Mission(cfg)
    board = StatusBoard(cfg.name)
    never = tuple(VesselState(i, v.name, 0.0, None, link_healthy=False)
                  for i, v in enumerate(cfg.vessels))
    table = render_status(board.update(mission, FleetState(0.0, never, None), []), width)
    assert "LOST" not in table and table.count("waiting") == len(cfg.vessels)
    north = np.array([1.0, 2.0, np.pi / 2])  # theta CCW from east: north
    heard = tuple(VesselState(i, v.name, 1.0, north, link_healthy=i != 0)
                  for i, v in enumerate(cfg.vessels))
    table = render_status(board.update(mission, FleetState(1.0, heard, None), [],
                                       {cfg.vessels[1].name: {"loss_pct": 12.4}}), width)
    lines = table.splitlines()
    assert "loss" in lines[1] and "hdg" in lines[1] and "compass" in table
    assert lines[2].split()[1] == "waiting"  # vessel 0: never heard yet, not LOST
    row = lines[3].split()
    assert row[1:3] == ["ok", "12%"] and row[8] == "0"  # compass 0 = north
    lost = tuple(VesselState(i, v.name, 2.0, north, link_healthy=False)
                 for i, v in enumerate(cfg.vessels))
    table = render_status(board.update(mission, FleetState(2.0, lost, None), []), width)
    assert table.splitlines()[3].split()[1] == "LOST"
    assert all(len(line) <= width for line in table.splitlines())


def test_replay_publishes_the_status_table_too(tmp_path) -> None:
    from gcs.recorder import McapRecorder
    from gcs.replay import replay_to_bus
    from gcs.run_outputs import RunRecorder

    cfg = load_config(PAPER_CONFIG)
    mission = Mission(cfg)
    path = tmp_path / "m.mcap"
    with RunRecorder(McapRecorder(path, metadata={"config": cfg.raw}), mission) as rec:
        run_mission(mission, InProcessTransport(cfg), recorder=rec)
    statuses: list[dict] = []

    class Bus:
        def publish_tick(self, *a: Any) -> None:
            pass

        def publish_event(self, *a: Any, **k: Any) -> None:
            pass

        def publish_status(self, status: dict) -> None:
            statuses.append(status)

    n = replay_to_bus(path, Bus(), speed=0)
    assert n == len(statuses) > 100
    assert statuses[0]["phase"] in ("connect", "prepare") and statuses[-1]["phase"] == "done"
    assert statuses[-1]["finished"] and statuses[-1]["object"]["error_m"] < 0.1
    model = WatchModel("swarm")
    model.on_message("swarm/mission/status", statuses[-1])
    assert "phase done" in model.render()
