"""``python -m vehicle_sim --workers K`` (issue 12): the physics in one process, the
endpoints in K worker processes. Small fleets over real UDP on 127.0.0.1 (ephemeral
ports); rates counted in simulation time (the messages' time_boot_ms), so a busy machine
slows a test but cannot fail it."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from asv_interface.config import load_config
from tests.bench_support import load_bench
from tests.conftest import PAPER_CONFIG, ROOT
from tests.test_sim_frames import _drain
from tests.test_sim_rates import RATE_HZ, _client, _count, _say  # 20 Hz asked for
from tests.test_sim_support import (
    CMD_DO_GRIPPER,
    MODE_GUIDED,
    Link,
    paper_config,
    wait_until,
)
from vehicle_sim.__main__ import main as sim_main
from vehicle_sim.worker_server import WorkerSimulatorServer, slices

pytestmark = pytest.mark.integration

N_VESSELS = 6
WINDOW_MS = (1000, 3000)  # boot time: 2 s of simulation time, 40 messages per vessel


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _gone(pid: int) -> bool:
    """No such process any more (or only its zombie, waiting to be reaped)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return any(line.startswith("State:") and "Z" in line.split()[1] for line in f)
    except FileNotFoundError:
        return True


def _fleet(tmp_path: Path, n: int) -> Path:
    path = tmp_path / "fleet.toml"
    path.write_text(load_bench("fleet_scale").config_toml(n))
    return path


def test_six_vessels_over_two_workers_keep_their_ports_sysids_and_rates(
        tmp_path: Path) -> None:
    srv = WorkerSimulatorServer(load_config(_fleet(tmp_path, N_VESSELS)), workers=2,
                                base_port=0, host="127.0.0.1", startup_delay_s=0.0,
                                speedup=2.0)
    srv.start()
    ports = [srv.ports()[f"asv{i + 1}"] for i in range(N_VESSELS)]
    socks, encs = _client(ports)
    counts, newest = [0] * N_VESSELS, [0] * N_VESSELS
    sysids: list[set[int]] = [set() for _ in range(N_VESSELS)]
    try:
        assert len(set(ports)) == N_VESSELS and len(set(srv.worker_pids())) == 2
        deadline = time.monotonic() + 120.0
        next_say = 0.0
        while min(newest) < WINDOW_MS[1] + 200:
            now = time.monotonic()
            assert now < deadline, f"sim time {srv.sim_time_s:.2f} s, newest {newest}"
            if now >= next_say:
                _say(socks, encs, request=srv.sim_time_s * 1000 < WINDOW_MS[0] - 300)
                next_say = now + 0.25
            _count(socks, counts, newest, WINDOW_MS, sysids)
    finally:
        for s in socks:
            s.close()
        srv.stop()
    stats = srv.telemetry_stats()
    assert srv.errors == []
    assert sysids == [{k + 1} for k in range(N_VESSELS)]  # each port: its own system
    expected = RATE_HZ * (WINDOW_MS[1] - WINDOW_MS[0]) / 1000.0
    assert sum(counts) >= 0.95 * expected * N_VESSELS, counts
    assert min(counts) >= 0.9 * expected, counts
    assert max(counts) <= expected + 1, counts
    assert stats["delivered_of_requested_sim"] >= 0.95, stats
    assert stats["workers"] == 2 and len(stats["workers_cpu_s"]) == 2
    assert all(_gone(p) for p in srv.worker_pids())


def test_commands_through_a_worker_arm_mode_gripper_and_params() -> None:
    srv = WorkerSimulatorServer(paper_config(), workers=2, base_port=0, host="127.0.0.1",
                                startup_delay_s=0.5, speedup=2.0)
    srv.start()
    assert slices(4, 2) == [[0, 1], [2, 3]]
    grip, boat = Link(srv.ports()["asv1"], target=1), Link(srv.ports()["asv4"], target=4)
    try:
        boat.wait_ready(srv)  # heartbeats, then COMPONENT_ARM_DISARM until ACCEPTED
        assert boat.set_mode(MODE_GUIDED) == 0
        hb = boat.wait_mode(MODE_GUIDED, timeout=10.0)
        assert hb.get_srcSystem() == 4 and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        boat.mav.param_request_read_send(4, 1, b"RC1_DZ", -1)
        pv = boat.wait("PARAM_VALUE", lambda m: m.param_id == "RC1_DZ")
        assert pv.param_value == srv.call(lambda: srv.autopilots[3].params["RC1_DZ"])
        grip.heartbeat()
        grip.wait("HEARTBEAT")
        with srv.lock:  # 0.1 m off asv1's bow: within the capture distance
            p = srv.world.vessel_pose(0)
            srv.world.object_pose = np.array([p[0] - 1.6, p[1], 0.0])
        assert grip.command(CMD_DO_GRIPPER, 1, 1) == 0
        grip.wait_text("Gripper load grabbed")  # a status text, sent by the worker
        assert srv.call(lambda: srv.world.is_latched(0))
        assert boat.conn.mav_loss == 0 and grip.conn.mav_loss == 0  # sequence numbers run on
    finally:
        grip.close()
        boat.close()
        srv.stop()
    assert srv.errors == []
    c = srv.counters
    assert c["asv4"]["commands"] >= 2 and c["asv4"]["param_reads"] == 1, c["asv4"]
    assert not srv.running


def test_killing_the_owner_leaves_no_worker_behind() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim", "--config", str(PAPER_CONFIG), "--base-port",
         "0", "--host", "127.0.0.1", "--workers", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT, env=_env())
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("READY "), line
        pids = json.loads(line[6:])["workers"]
        assert len(pids) == 2 and not any(_gone(p) for p in pids)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    wait_until(lambda: all(_gone(p) for p in pids), 20.0, what="every worker gone")


@pytest.mark.parametrize("value", ["0", "-1", "5", "two", "1.5"])
def test_bad_worker_counts_are_refused_in_one_line(
        value: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(sim_main(["--config", str(PAPER_CONFIG), "--workers", value]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("error: ") and "--workers" in err, err
    assert "Traceback" not in err


@pytest.mark.slow
def test_a_gcs_mission_completes_over_two_workers(tmp_path: Path) -> None:
    """The demo's mission (paper.toml) through ``SimulatorProcess(workers=2)`` and
    ``python -m gcs run`` at speedup 5."""
    from gcs.sim_process import SimulatorProcess

    speedup = 5.0
    with SimulatorProcess(PAPER_CONFIG, speedup=speedup, workers=2) as sim:
        assert len(sim.worker_pids) == 2
        text = PAPER_CONFIG.read_text()
        for name, port in sim.ports["vessels"].items():
            text = text.replace(f'\nname = "{name}"\n',
                                f'\nname = "{name}"\nconnection = "udpout:127.0.0.1:{port}"\n',
                                1)
        text = text.replace("tracker_sysid = 100", "tracker_sysid = 100\ntracker_connection = "
                            f'"udpout:127.0.0.1:{sim.ports["tracker"]}"')
        assert text.count("udpout:") == len(sim.ports["vessels"]) + 1
        conf = tmp_path / "over_workers.toml"
        conf.write_text(text)
        out = tmp_path / "run"
        proc = subprocess.run(
            [sys.executable, "-m", "gcs", "run", "--config", str(conf), "--speedup",
             str(speedup), "--out", str(out), "--no-figures", "--no-zenoh"],
            capture_output=True, text=True, cwd=ROOT, env=_env(), timeout=280)
        pids = sim.worker_pids
        sim_err = "".join(sim._stderr_tail[-20:])
    assert "Traceback" not in proc.stderr + sim_err, (proc.stderr[-3000:], sim_err)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"], (summary.get("failure"), proc.stderr[-2000:], sim_err)
    assert all(summary["engagement"]["latched"]), summary["engagement"]
    wait_until(lambda: all(_gone(p) for p in pids), 20.0, what="every worker gone")


def test_a_worker_sends_the_single_processs_frames_from_the_shared_state() -> None:
    """The world moving (hulls driven, one vessel latched to a moving object, one armed):
    each tick, the endpoints over the mirror of the published state send byte for byte
    what the single process's endpoints send from the world itself (every stream)."""
    from vehicle_sim.mavlink_endpoint import Endpoint
    from vehicle_sim.mavlink_telemetry import TelemetryEncoder
    from vehicle_sim.shared_state import MirrorAutopilot, MirrorWorld, StateBoard

    srv = _stepped_server()
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    board = StateBoard(srv.world.vessel_count)
    mirror = MirrorWorld(srv.world.vessel_count)
    socks: list[socket.socket] = []
    try:
        for s in sinks:
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        eps = srv._all_endpoints()
        twins = []
        for ep in eps:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            ap = None if ep.autopilot is None else MirrorAutopilot(mirror, ep.index)
            twins.append(Endpoint(name=ep.name, sysid=ep.sysid, sock=s,
                                  streams=_copy_streams(ep), requestable=ep.requestable,
                                  autopilot=ap, index=ep.index))  # type: ignore[arg-type]
        for ep, sink in [(e, sinks[0]) for e in eps] + [(t, sinks[1]) for t in twins]:
            ep.peer = sink.getsockname()
            for mid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE,
                        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                        M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_HOME_POSITION):
                if mid in ep.streams:
                    ep.set_interval(mid, 60_000.0, srv.world.time_s)
        w = srv.world
        p = w.vessel_pose(0)
        w.object_pose = np.array([p[0] - 1.6, p[1], 0.0])
        assert w.try_latch(0)[0]
        w.object_velocity = np.array([0.3, -0.2, 0.05])
        srv.autopilots[1].command_arm(True, True, w.time_s)
        for i in range(1, w.vessel_count):
            w.set_actuators(i, 0.4 + 0.1 * i, -0.3 * i)
        mirror_tel = TelemetryEncoder(mirror, srv.origin)  # type: ignore[arg-type]
        sent = 0
        for k in range(60):
            w.step(0.02)
            now = w.time_s
            if k == 20:  # the gripper servo's PWM changes (and the vessel is let go) ...
                srv.autopilots[0].command_gripper(False, now)
            if k == 40:  # ... and a parameter takes the servo off the gripper
                assert srv.autopilots[0].params.set("SERVO9_FUNCTION", 0.0)
            board.publish(w, srv.autopilots, now)
            mirror.load(*board.read())
            srv.telemetry.send_due(eps, now)
            mirror_tel.send_due(twins, now)
            one, two = _drain(sinks[0]), _drain(sinks[1])
            assert one == two
            sent += len(one)
        types = {f[7] | f[8] << 8 for f in one}
        assert sent > 300 and board.retries == 0, (sent, types)
    finally:
        board.close()
        for s in sinks + socks:
            s.close()
        srv.stop()


def _copy_streams(ep: Any) -> dict[int, Any]:
    from dataclasses import replace

    return {mid: replace(st) for mid, st in ep.streams.items()}


def _stepped_server() -> Any:
    """The paper fleet's server, its sockets bound, its thread stopped, 3 s stepped."""
    from vehicle_sim.mavlink_server import SimulatorServer

    srv = SimulatorServer(load_config(PAPER_CONFIG), base_port=0, host="127.0.0.1",
                          startup_delay_s=0.0)
    srv.start()
    srv._stop_event.set()
    assert srv._thread is not None
    srv._thread.join()
    for _ in range(300):  # GPS fix, EKF origin and home set
        srv._step()
    return srv


def test_faults_over_workers_a_dead_radio_goes_silent_a_reboot_starts_afresh() -> None:
    from tests.test_sim_support import wait_sim_time

    srv = WorkerSimulatorServer(paper_config(), workers=2, base_port=0, host="127.0.0.1",
                                startup_delay_s=0.5, speedup=2.0,
                                faults=["kill:asv2@t=2", "reboot:asv3@t=2"])
    srv.start()
    dead, rebooted = Link(srv.ports()["asv2"], target=2), Link(srv.ports()["asv3"], target=3)
    try:
        for link in (dead, rebooted):
            link.heartbeat()
            link.wait("HEARTBEAT")
        wait_sim_time(srv, 2.2, dead)
        dead.drain()
        wait_sim_time(srv, 4.0, dead)  # heartbeating all along
        assert dead.poll(timeout=0.2) is None  # nothing from a dead radio
        hb = rebooted.wait("HEARTBEAT", lambda m: m.get_seq() == 0, timeout=10.0,
                           keepalive=True)  # a fresh link: sequence numbers from 0
        assert hb.get_srcSystem() == 3
        att = rebooted.wait("ATTITUDE", timeout=10.0, keepalive=True)
        assert 1500 <= att.time_boot_ms < 2500  # silent 2 s from t = 2, its clock from 0
    finally:
        dead.close()
        rebooted.close()
        srv.stop()
    assert [str(spec) for _, spec in srv.faults.fired] == ["kill:asv2@t=2", "reboot:asv3@t=2"]
    assert srv.errors == []
