"""``gcs run --resume`` (issue 11): a mission stopped mid-move continues from its log.

In process: a run is stopped in manipulation (its vessels left in HOLD, latched), the
world goes on, and a :class:`gcs.resume.ResumedMission` read from the run's recording
finishes the move over the same world. Over MAVLink with real processes: the simulator
runs, ``gcs run`` is SIGKILLed in manipulation, ``gcs run --resume`` finishes it.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from asv_interface.config import load_config
from gcs.mission import Mission
from gcs.plots import figure_data_from_recording, write_figures
from gcs.recorder import McapRecorder
from gcs.replay import read_mission
from gcs.resume import ResumedMission, ResumeError, find_last_run, read_resume_point
from gcs.run_outputs import RunRecorder
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = pytest.mark.integration


MOVE_S = 4.0  # mission s of manipulation before the first run is stopped


def _run(mission: Mission, transport: InProcessTransport, out: Path,
         stop_when=None) -> dict:  # noqa: ANN001
    out.mkdir(parents=True, exist_ok=True)
    stop = threading.Event()

    def on_tick(m: Mission, state, _commands) -> None:  # noqa: ANN001
        if stop_when is not None and stop_when(m, state):
            stop.set()

    cfg = mission.cfg
    with RunRecorder(McapRecorder(out / "mission.mcap", metadata={"config": cfg.raw}),
                     mission) as rec:
        return run_mission(mission, transport, recorder=rec, on_tick=on_tick, stop_event=stop)


def _moving(m: Mission, state) -> bool:  # noqa: ANN001
    return m.phase == "manipulate" and state.time_s - (m.manip_started_s or 1e9) >= MOVE_S


@pytest.fixture(scope="module")
def stopped(tmp_path_factory: pytest.TempPathFactory):
    """A run of the paper's mission stopped after MOVE_S s of manipulation."""
    cfg = load_config(PAPER_CONFIG)
    tmp = tmp_path_factory.mktemp("resume")
    transport = InProcessTransport(cfg)
    first = Mission(cfg)
    s = _run(first, transport, tmp / "runs" / "20260101T000000Z-paper-section-iv", _moving)
    assert s["phase"] == "aborted" and not s["success"]
    return cfg, tmp, transport, first


def test_resume_point_from_the_stopped_run(stopped) -> None:
    cfg, tmp, _transport, first = stopped
    run_dir = find_last_run(cfg, tmp / "runs")
    point = read_resume_point(run_dir, cfg)
    assert point.phase == "aborted" and point.log_complete
    assert np.allclose(point.attachment_body, first.attachment_body)
    assert np.allclose(point.latched_body, np.array(first.latched_body))
    assert len(point.waypoints) == 1 and np.allclose(point.waypoints[0], first.waypoints[-1])
    assert point.plan is not None and point.object_pose is not None


def test_resumed_mission_finishes_the_move(stopped, tmp_path: Path) -> None:
    cfg, tmp, transport, first = stopped
    # the boats sit in HOLD for a while (the ground station is gone), latched
    transport.closed = False
    transport.advance(10.0)
    assert all(ap.mode_name == "HOLD" for ap in transport.autopilots)
    point = read_resume_point(tmp / "runs" / "20260101T000000Z-paper-section-iv", cfg)
    resumed = ResumedMission(cfg, point)
    s = _run(resumed, transport, tmp_path / "second")
    assert s["success"] is True, s["failure"]
    assert s["resumed_from"] == str(point.run_dir)
    kinds = [e.kind for e in resumed.events]
    assert "resume" in kinds and "plan" not in kinds  # no re-planning over a latched fleet
    phases = [e.text for e in resumed.events if e.kind == "phase"]
    assert phases[:3] == ["connect -> resume", "resume -> manipulate", "manipulate -> hold"]
    err = s["manipulation"]["final_error"]
    assert np.hypot(err[0], err[1]) <= cfg.mission.settle_position_m
    # the attachment plan is the first run's, and the second run's log has it for figures
    assert np.allclose(s["pose_generation"]["poses"], first.summary()["pose_generation"]["poses"],
                       atol=1e-6)
    rec = read_mission(tmp_path / "second" / "mission.mcap")
    assert rec.plan is not None and rec.summary is not None and rec.summary["success"]
    figures = write_figures(figure_data_from_recording(rec), tmp_path / "figs")
    assert {p.name for p in figures} >= {"fig4_attachment.png", "fig8_object_motion.png",
                                         "fig9_thrust.png"}
    # a finished run leaves nothing to resume
    with pytest.raises(ResumeError, match="nothing to resume"):
        read_resume_point(tmp_path / "second", cfg)


def test_resume_refuses_a_fleet_that_is_not_as_left(stopped, tmp_path: Path) -> None:
    cfg, tmp, _transport, _first = stopped
    point = read_resume_point(tmp / "runs" / "20260101T000000Z-paper-section-iv", cfg)
    fresh = InProcessTransport(cfg)  # a new world: boats at their start, unlatched
    resumed = ResumedMission(cfg, point)
    s = run_mission(resumed, fresh)
    assert s["phase"] == "failed"
    assert "cannot resume" in s["failure"] and "gripper not closed" in s["failure"]
    assert "from its attachment point" in s["failure"]


def test_a_run_stopped_before_latching_is_not_resumable(tmp_path: Path) -> None:
    cfg = load_config(PAPER_CONFIG)
    out = tmp_path / "early"
    _run(Mission(cfg), InProcessTransport(cfg), out, lambda m, _s: m.phase == "engage")
    with pytest.raises(ResumeError, match="before every vessel was latched"):
        read_resume_point(out, cfg)
    with pytest.raises(ResumeError, match="no run of mission"):
        find_last_run(cfg, tmp_path / "nothing")


# --- real processes -----------------------------------------------------------------------
def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


SECOND_WAYPOINT = "{ position_m = [-12.0, -16.0], heading_deg = 180.0 }"


def _config_for(ports: dict[str, int], tmp_path: Path) -> Path:
    """The paper's mission against the simulator's ports, with a second waypoint (a longer
    move: time to kill the ground station in it, and a waypoint left to resume)."""
    cfg = load_config(PAPER_CONFIG)
    text = PAPER_CONFIG.read_text()
    for v in cfg.vessels:
        text = re.sub(rf"(\nsysid = {v.sysid}\n)",
                      rf'\1connection = "udpout:127.0.0.1:{ports[v.name]}"\n', text, count=1)
    text = text.replace("tracker_sysid = 100",
                        f'tracker_sysid = 100\ntracker_connection = "udpout:127.0.0.1:'
                        f'{ports["tracker"]}"')
    text = text.replace("heading_deg = 180.0 }]", f"heading_deg = 180.0 }}, {SECOND_WAYPOINT}]",
                        1)
    assert SECOND_WAYPOINT in text
    p = tmp_path / "wire.toml"
    p.write_text(text)
    return p


def _poll(predicate, timeout_s: float, what: str, proc: subprocess.Popen):  # noqa: ANN001
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the ground station ended early waiting for {what}"
        got = predicate()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _manipulating(root: Path, cfg):  # noqa: ANN001
    """The run directory once its log's checkpoint says the object is being moved."""
    def check():  # noqa: ANN202
        for run in root.glob("*/mission.mcap") if root.exists() else []:
            try:
                point = read_resume_point(run.parent, cfg)
            except ResumeError:
                return None
            if point.phase == "manipulate":
                return run.parent
        return None
    return check


def _read_until(stream, pattern: str, proc: subprocess.Popen, timeout_s: float) -> str:  # noqa: ANN001
    """Lines of ``stream`` until one matches ``pattern`` (a reader thread: no blind sleep)."""
    found: list[str] = []
    done = threading.Event()

    def reader() -> None:  # reads on to the end: a full pipe would block the child
        for line in stream:
            if not done.is_set():
                found.append(line)
                if re.search(pattern, line):
                    done.set()
        done.set()

    threading.Thread(target=reader, daemon=True).start()
    assert done.wait(timeout_s), f"timed out waiting for {pattern!r}: {''.join(found)[-3000:]}"
    match = [line for line in found if re.search(pattern, line)]
    assert match, (proc.poll(), "".join(found)[-3000:])
    return match[0]


@pytest.mark.slow
def test_sigkilled_run_resumes_over_mavlink(tmp_path: Path) -> None:
    speedup = 5.0
    sim = subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim", "--config", str(PAPER_CONFIG), "--speedup",
         str(speedup), "--base-port", "0", "--startup-delay", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT, env=_env())
    gcs = resumed = None
    try:
        assert sim.stdout is not None
        ready = _read_until(sim.stdout, r"^READY ", sim, 60)
        info = json.loads(ready.split(" ", 1)[1])
        ports = {**info["vessels"], "tracker": info["tracker"]}
        conf = _config_for(ports, tmp_path)
        args = [sys.executable, "-m", "gcs", "run", "--config", str(conf), "--speedup",
                str(speedup), "--no-figures", "--no-zenoh"]
        gcs = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               cwd=tmp_path, env=_env())
        cfg = load_config(conf)
        crashed = _poll(_manipulating(tmp_path / "runs", cfg), 240, "manipulation", gcs)
        gcs.send_signal(signal.SIGKILL)
        gcs.wait(timeout=30)
        assert find_last_run(cfg, tmp_path / "runs") == crashed

        # a plain run over the latched fleet is refused: exit 2, one line, use --resume
        plain = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path,
                               env=_env(), timeout=120)
        assert plain.returncode == 2, plain.stderr[-3000:]
        assert "--resume" in plain.stderr and "latched" in plain.stderr
        assert "Traceback" not in plain.stderr

        resumed = subprocess.run([*args, "--resume"], capture_output=True, text=True,
                                 cwd=tmp_path, env=_env(), timeout=400)
        assert resumed.returncode == 0, resumed.stderr[-4000:]
        s = json.loads(resumed.stdout.strip().splitlines()[-1])
        assert s["success"] is True and s["resumed_from"] == str(crashed.resolve())
        err = s["manipulation"]["final_error"]
        assert np.hypot(err[0], err[1]) <= 0.1  # at the last waypoint, the one left to go
        runs = sorted(p for p in (tmp_path / "runs").iterdir())
        # a new directory; the crashed one kept as it was
        assert len(runs) == 2 and crashed.resolve() in [r.resolve() for r in runs]
        assert read_mission(crashed / "mission.mcap").summary is None  # untouched
    finally:
        for p in (gcs, sim):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()



def test_resume_errors_are_one_line_exit_2(stopped, tmp_path: Path, capsys,
                                            monkeypatch) -> None:
    from gcs import cli

    cfg, tmp, _transport, _first = stopped
    crashed = tmp / "runs" / "20260101T000000Z-paper-section-iv"
    monkeypatch.chdir(tmp_path)  # no runs/ here
    for args in (["--resume"], ["--resume", str(tmp_path / "nope")],
                 ["--resume", str(crashed), "--out", str(crashed)]):
        assert cli.main(["run", "--config", str(PAPER_CONFIG), "--no-zenoh", *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: --"), err
    assert not (tmp_path / "runs").exists()


def test_gripper_servo_is_validated_and_read_from_its_output(tmp_path: Path) -> None:
    import dataclasses

    from asv_interface.config import ConfigError
    from gcs.vessel_channel import servo_closed as gripper_servo_closed

    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER_CONFIG.read_text().replace(
        "sysid = 1\n", "sysid = 1\ngripper_servo_channel = 17\n", 1))
    with pytest.raises(ConfigError, match=r"gripper_servo_channel.*<= 16"):
        load_config(bad)
    v = load_config(PAPER_CONFIG).vessels[0]
    outputs = (1500,) * 8 + (1900, 1100)
    assert gripper_servo_closed(outputs, v) is True
    assert gripper_servo_closed(outputs,
                                dataclasses.replace(v, gripper_servo_channel=10)) is False
    assert gripper_servo_closed(outputs,
                                dataclasses.replace(v, gripper_servo_channel=0)) is None
    assert gripper_servo_closed(outputs[:8], v) is None  # not reported
