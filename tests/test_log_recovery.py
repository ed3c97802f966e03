"""Logs that survive (issue 9): a log cut anywhere gives up every complete chunk before the
cut; a SIGKILLed run's log reaches to within 1 s of the kill; the figures' data in the log
is the mission's own; runs never overwrite each other."""

from __future__ import annotations

import io
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from asv_interface.config import load_config
from gcs import cli
from gcs.mission import Mission
from gcs.plots import figure_data_from_mission, figure_data_from_recording
from gcs.recorder import CHUNK_SIZE, McapRecorder
from gcs.replay import read_mission
from gcs.run_outputs import RunRecorder
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Mission]:
    cfg = load_config(PAPER_CONFIG)
    mission = Mission(cfg)
    path = tmp_path_factory.mktemp("rec") / "mission.mcap"
    with RunRecorder(McapRecorder(path, metadata={"config": cfg.raw}), mission) as rec:
        run_mission(mission, InProcessTransport(cfg), recorder=rec)
    return path, mission


def _chunks(data: bytes) -> list[tuple[int, int, int]]:
    """(start offset, end offset, message count) of every chunk of a complete file."""
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    out = []
    for ci in summary.chunk_indexes:
        start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
        n = 0
        reader = StreamReader(io.BytesIO(data[start:end]), skip_magic=True,
                              record_size_limit=None)
        try:
            for r in reader.records:
                n += isinstance(r, Message)
        except EndOfFile:  # skip_magic: the stream simply ends after the chunk
            pass
        out.append((start, end, n))
    return out


def test_chunks_are_small_and_the_figure_data_is_the_missions(recorded) -> None:
    path, mission = recorded
    chunks = _chunks(path.read_bytes())
    assert len(chunks) > 1
    assert max(end - start for start, end, _ in chunks) <= CHUNK_SIZE + 64 * 1024
    data = figure_data_from_recording(read_mission(path))
    assert data is not None and data.equals(figure_data_from_mission(mission))


def test_summary_of_a_log_cut_at_random_offsets(recorded, tmp_path: Path, capsys) -> None:
    path, _ = recorded
    data = path.read_bytes()
    chunks = _chunks(data)
    rng = random.Random(9)
    cuts = sorted(rng.randrange(chunks[0][0] + 1, len(data)) for _ in range(10))
    for cut in cuts:
        cut_file = tmp_path / f"cut{cut}.mcap"
        cut_file.write_bytes(data[:cut])
        assert cli.main(["summary", str(cut_file), "--compact"]) == 0
        s = json.loads(capsys.readouterr().out)
        complete = sum(n for start, end, n in chunks if end <= cut)
        # every message of every complete chunk, and none of a chunk cut in two
        assert s["recording"]["messages"] == complete, (cut, len(data))
        assert s["recording"]["complete"] is False
        assert ("problems" in s["recording"]) and s["recording"]["problems"]


def test_summary_and_plot_of_a_file_that_is_not_a_log(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert cli.main(["summary", str(bad)]) == 2
    assert cli.main(["plot", str(bad), "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error: ") for line in err)


def test_sigkilled_run_is_readable_to_within_a_second(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "simulate", "--config", str(PAPER_CONFIG), "--out",
         str(out), "--no-figures"], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
        text=True, cwd=ROOT, env=env)
    try:
        assert proc.stderr is not None
        for line in proc.stderr:  # kill mid-run: once docking has begun
            if "engage" in line:
                break
        time.sleep(0.2)  # let it write a while after that
        killed_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    rec = read_mission(out / "mission.mcap")
    assert not rec.complete and rec.summary is None
    assert rec.last_log_time_ns is not None
    lost_s = (killed_ns - rec.last_log_time_ns) / 1e9
    assert lost_s <= 1.0, f"the log ends {lost_s:.2f} s before the kill"
    assert rec.ticks and rec.analysis  # and it still has the figures' data
    assert cli.main(["plot", str(out / "mission.mcap"), "--out", str(tmp_path / "figs")]) == 0
    assert (tmp_path / "figs" / "fig4_attachment.png").exists()


def test_runs_never_overwrite_each_other(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    # the paper's mission cut to 3 s (it ends "failed", exit 1): what is checked here is
    # where each run's log goes, not the mission, so five runs cost seconds, not a minute
    short = tmp_path / "short.toml"
    short.write_text(PAPER_CONFIG.read_text().replace("max_duration_s = 600.0",
                                                       "max_duration_s = 3.0", 1))
    args = ["simulate", "--config", str(short), "--quiet", "--no-figures"]
    assert cli.main(args) == 1
    assert cli.main(args) == 1  # same second, same mission: a second directory
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2 and all(r.name.endswith("paper-section-iv") or "-paper-section-iv"
                                  in r.name for r in runs)
    assert all((r / "mission.mcap").stat().st_size > 0 for r in runs)
    capsys.readouterr()
    # --out into a non-empty directory: refused (exit 2, one line) unless --force
    before = (runs[0] / "mission.mcap").read_bytes()
    assert cli.main([*args, "--out", str(runs[0])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not empty" in err[0] and "--force" in err[0]
    assert (runs[0] / "mission.mcap").read_bytes() == before
    (runs[0] / "fig8_object_motion.png").write_bytes(b"from an older run")
    assert cli.main([*args, "--out", str(runs[0]), "--force"]) == 1
    assert not (runs[0] / "fig8_object_motion.png").exists()  # --no-figures: none left over
    assert (runs[0] / "mission.mcap").read_bytes() != before
    assert cli.main([*args, "--out", str(tmp_path / "fresh")]) == 1  # new or empty: fine
    assert (tmp_path / "fresh" / "mission.mcap").stat().st_size > 0


def test_plot_of_a_log_without_figure_data_says_so(tmp_path: Path, capsys) -> None:
    cfg = load_config(PAPER_CONFIG)
    path = tmp_path / "plain.mcap"
    with McapRecorder(path, metadata={"config": cfg.raw}) as rec:  # no RunRecorder
        run_mission(Mission(cfg), InProcessTransport(cfg), recorder=rec)
    assert cli.main(["plot", str(path), "--out", str(tmp_path / "figs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no figure data" in err[0]
    assert cli.main(["summary", str(path)]) == 0  # the summary is there all the same
    assert json.loads(capsys.readouterr().out)["success"] is True


def test_foxglove_scene_geometry_is_consistent(recorded) -> None:
    """At the end, each boat's /tf sits on its attachment point of the /scene, placed by the
    object's /tf: frames, quaternions and the object frame agree."""
    import math

    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    path, mission = recorded

    def decoder(schema):
        pool = descriptor_pool.DescriptorPool()
        for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(fd)
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))

    tf: dict[str, tuple[float, float, float]] = {}
    spheres = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=["/tf", "/scene"]):
            msg = decoder(schema).FromString(message.data)
            if channel.topic == "/tf":
                q = msg.rotation
                tf[msg.child_frame_id] = (msg.translation.x, msg.translation.y,
                                          2.0 * math.atan2(q.z, q.w))
            else:
                for e in msg.entities:
                    if e.id == "attachment_points":
                        assert e.frame_id == "object"
                        spheres = [(s.pose.position.x, s.pose.position.y) for s in e.spheres]
    ox, oy, oth = tf["object"]
    assert math.hypot(ox - mission.target_pose[0], oy - mission.target_pose[1]) < 0.1
    assert len(spheres) == len(mission.cfg.vessels)
    for v, (sx, sy) in zip(mission.cfg.vessels, spheres, strict=True):
        wx = ox + math.cos(oth) * sx - math.sin(oth) * sy
        wy = oy + math.sin(oth) * sx + math.cos(oth) * sy
        vx, vy, _ = tf[v.name]
        assert math.hypot(vx - wx, vy - wy) < 0.3, (v.name, (vx, vy), (wx, wy))
