"""The demo's log in Foxglove's terms (issue 9): well-known schemas with valid messages,
wall-clock log times, non-empty schemas, raw MAVLink; the live Foxglove view over its
WebSocket protocol; ``gcs plot`` of the log = the run's own figures."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from gcs.plots import FIGURES
from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = [pytest.mark.slow, pytest.mark.integration]

FOXGLOVE_SCHEMAS = {"/tf": "foxglove.FrameTransform", "/scene": "foxglove.SceneUpdate",
                    "/fix/asv1": "foxglove.LocationFix", "/fix/object": "foxglove.LocationFix",
                    "/log": "foxglove.Log"}


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


class LiveClient:
    """A Foxglove WebSocket client (protocol ``foxglove.sdk.v1``) in a thread: subscribes
    to every advertised channel and counts the binary messages per schema."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.schemas: dict[int, str] = {}
        self.by_schema: dict[str, int] = {}
        self.error: BaseException | None = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self.thread.start()

    async def _main(self) -> None:
        import websockets

        try:
            async with websockets.connect(self.url, subprotocols=["foxglove.sdk.v1"]) as ws:
                sub_id = 0
                subs: dict[int, int] = {}
                while not self.stop.is_set():
                    try:
                        msg = await asyncio.wait_for(ws.recv(), 0.2)
                    except TimeoutError:
                        continue
                    if isinstance(msg, str):
                        d = json.loads(msg)
                        if d.get("op") == "advertise":
                            new = []
                            for ch in d["channels"]:
                                self.schemas[ch["id"]] = ch["schemaName"]
                                sub_id += 1
                                subs[sub_id] = ch["id"]
                                new.append({"id": sub_id, "channelId": ch["id"]})
                            await ws.send(json.dumps({"op": "subscribe",
                                                      "subscriptions": new}))
                    elif msg[0] == 1:  # MessageData: opcode, subscription id (u32), ...
                        sid = int.from_bytes(msg[1:5], "little")
                        name = self.schemas.get(subs.get(sid, -1), "?")
                        self.by_schema[name] = self.by_schema.get(name, 0) + 1
        except websockets.ConnectionClosed:
            pass  # the ground station stopped its server at the end of the run
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            if not self.stop.is_set():
                self.error = exc


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("demo_logs")
    conf = tmp / "paper.toml"
    conf.write_text(PAPER_CONFIG.read_text().replace(
        '[bus]\nenabled = true\n', '[bus]\nenabled = true\nlisten = ["tcp/127.0.0.1:0"]\n'))
    out = tmp / "run"
    t_start = time.time_ns()
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "demo", "--config", str(conf), "--speedup", "2",
         "--out", str(out), "--foxglove", "--foxglove-port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env())
    client = None
    stderr: list[str] = []
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            stderr.append(line)
            if line.startswith("FOXGLOVE ") and client is None:
                client = LiveClient(line.split()[1])
        stdout = proc.stdout.read() if proc.stdout else ""
        proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if client is not None:
            client.stop.set()
            client.thread.join(5)
    t_end = time.time_ns()
    return {"proc": proc, "out": out, "stderr": "".join(stderr), "stdout": stdout,
            "client": client, "span_ns": (t_start, t_end)}


def _decoder(schema_data: bytes, name: str) -> Any:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def test_demo_succeeds(demo_run: dict[str, Any]) -> None:
    assert demo_run["proc"].returncode == 0, demo_run["stderr"][-4000:]
    assert "SUCCESS" in demo_run["stderr"]


def test_demo_log_has_valid_foxglove_channels(demo_run: dict[str, Any]) -> None:
    import jsonschema

    t0, t1 = demo_run["span_ns"]
    with open(demo_run["out"] / "mission.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        for topic, name in FOXGLOVE_SCHEMAS.items():
            assert topic in topics, (topic, sorted(topics))
            schema = summary.schemas[topics[topic].schema_id]
            assert (schema.name, schema.encoding, topics[topic].message_encoding) == (
                name, "protobuf", "protobuf")
        for channel in summary.channels.values():  # every channel has a real schema
            schema = summary.schemas.get(channel.schema_id)
            assert schema is not None and schema.data, channel.topic
        assert {"/mavlink/asv1", "/mavlink/tracker"} <= set(topics)
        decoders: dict[int, Any] = {}
        validators: dict[int, Any] = {}
        counts: dict[str, int] = {}
        frames: set[str] = set()
        levels: set[int] = set()
        directions: set[str] = set()
        for schema, channel, message in reader.iter_messages():
            assert t0 <= message.log_time <= t1, (channel.topic, message.log_time, t0, t1)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.encoding == "protobuf":
                cls = decoders.get(schema.id) or decoders.setdefault(
                    schema.id, _decoder(schema.data, schema.name))
                decoded = cls.FromString(message.data)  # raises on a malformed message
                assert decoded.ListFields()  # a non-empty message of that schema
                if schema.name == "foxglove.FrameTransform":
                    frames.add(decoded.child_frame_id)
                    stamp = decoded.timestamp.seconds * 10**9 + decoded.timestamp.nanos
                    assert abs(stamp - message.log_time) < 10**6
                elif schema.name == "foxglove.Log":
                    levels.add(decoded.level)
                elif schema.name == "foxglove.LocationFix":
                    assert abs(decoded.latitude - 38.9786) < 0.01
            elif channel.topic == "/mavlink/asv1":
                directions.add(json.loads(message.data)["direction"])
            if schema.encoding != "protobuf" and counts[channel.topic] <= 50:
                # JSON: validate a sample of each channel
                v = validators.get(schema.id) or validators.setdefault(
                    schema.id, jsonschema.Draft202012Validator(json.loads(schema.data)))
                v.validate(json.loads(message.data))
                if channel.topic == "/mavlink/asv1":
                    payload = json.loads(message.data)
                    assert bytes.fromhex(payload["bytes_hex"])[0] in (0xFD, 0xFE)
                    assert payload["fields"]
    assert frames == {"object", "asv1", "asv2", "asv3", "asv4"}
    assert directions == {"rx", "tx"}  # what the vessel sent us and what we sent it
    scene = [e for e in _scene_entities(demo_run["out"] / "mission.mcap")]
    ids = {e for e in scene}
    assert {"hull", "attachment_points", "target", "docking_paths"} <= ids
    assert {f"vessel/asv{i}" for i in range(1, 5)} <= ids
    assert levels  # events were logged (Info at least)
    assert counts["/tf"] > 100 and counts["/mavlink/asv1"] > 100


def _scene_entities(path: Path) -> list[str]:
    ids = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, _channel, message in reader.iter_messages(topics=["/scene"]):
            cls = _decoder(schema.data, schema.name)
            ids += [e.id for e in cls.FromString(message.data).entities]
    return ids


def test_live_foxglove_view_sends_scene_and_transforms(demo_run: dict[str, Any]) -> None:
    client = demo_run["client"]
    assert client is not None, "no FOXGLOVE line on stderr"
    assert client.error is None, repr(client.error)
    assert client.by_schema.get("foxglove.SceneUpdate", 0) > 0, client.by_schema
    assert client.by_schema.get("foxglove.FrameTransform", 0) > 0, client.by_schema
    assert client.by_schema.get("swarm.VesselState", 0) > 0, client.by_schema  # Plot panel
    assert client.by_schema.get("swarm.MissionEvent", 0) > 0, client.by_schema


def test_gcs_plot_of_the_demo_log_gives_the_same_figures(demo_run: dict[str, Any],
                                                          tmp_path: Path) -> None:
    from matplotlib.image import imread

    out = demo_run["out"]
    proc = subprocess.run([sys.executable, "-m", "gcs", "plot", str(out / "mission.mcap"),
                           "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT,
                          env=_env(), timeout=120)
    assert proc.returncode == 0, proc.stderr
    run_figures = sorted(p.name for p in out.glob("fig*.png"))
    assert run_figures == sorted(p.name for p in tmp_path.glob("fig*.png"))
    assert set(FIGURES[:4]) <= set(run_figures)  # (Figs. 8-9 need a manipulation phase)
    for name in run_figures:
        a, b = imread(out / name), imread(tmp_path / name)
        assert a.shape == b.shape and np.array_equal(a, b), name


def test_gcs_summary_of_the_demo_log(demo_run: dict[str, Any]) -> None:
    proc = subprocess.run([sys.executable, "-m", "gcs", "summary",
                           str(demo_run["out"] / "mission.mcap")], capture_output=True,
                          text=True, cwd=ROOT, env=_env(), timeout=60)
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["recording"]["complete"] is True and s["recording"]["problems"] == []
    assert s == {**json.loads((demo_run["out"] / "summary.json").read_text()),
                 "completed": True, "recorder": s["recorder"],
                 "wall_time_unix_s": s["wall_time_unix_s"], "recording": s["recording"]}

