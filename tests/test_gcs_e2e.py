"""The ground station over MAVLink against the bundled simulator (issue: the main job).

- ``python -m gcs demo --speedup 10`` end to end, compared with the in-process run;
- on the wire: the simulator runs in this process with every datagram it handles logged,
  the ground station runs as ``python -m gcs run`` in a child process, and we check what
  arrives (sysid 255, heartbeat and setpoint rates, throttle = allocator thrust through the
  throttle map) and what SIGTERM leaves behind (zero throttle, HOLD).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from asv_interface.config import MissionConfig, load_config
from asv_interface.mavlink_vocab import ROVER_MODE_NUMBERS
from gcs.mission import Mission
from gcs.replay import read_mission
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG, ROOT
from vehicle_sim.mavlink_server import SimulatorServer
from vehicle_sim.pacing import GCS_VIEW_LAG_SIM_S

pytestmark = [pytest.mark.slow, pytest.mark.integration]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _poll(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def _linear_throttle_z(thrust_n: float, forward_n: float, reverse_n: float,
                       deadzone_us: float) -> int:
    """MANUAL_CONTROL.z for a thrust, derived here from the documented maps (not with
    gcs.throttle): the linear map gives the throttle fraction f = thrust / limit (clipped
    to +-1, 0 within 1e-9 N of zero); ArduPilot reads z as RC3 = 1500 + z / 2 us and
    outputs f = (RC3 - 1500 - dz) / (500 - dz) past its dead zone dz (mirrored below), so
    z = 2 sign(f) (dz + |f| (500 - dz)), at most 1000."""
    if abs(thrust_n) < 1e-9:
        return 0
    f = min(thrust_n / forward_n, 1.0) if thrust_n > 0 else max(thrust_n / reverse_n, -1.0)
    if abs(f) < 1e-6:
        return 0
    offset_us = deadzone_us + abs(f) * (500.0 - deadzone_us)
    return int(round(math.copysign(min(2.0 * offset_us, 1000.0), f)))


@pytest.fixture(scope="module")
def inprocess_summary() -> dict:
    cfg = load_config(PAPER_CONFIG)
    return run_mission(Mission(cfg), InProcessTransport(cfg))


def test_demo_matches_the_inprocess_run(tmp_path: Path, inprocess_summary: dict) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "demo", "--speedup", "10", "--out", str(out),
         "--no-figures", "--no-zenoh"],
        capture_output=True, text=True, cwd=ROOT, env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["success"] is True
    for key in ("pose_generation", "engagement", "manipulation"):
        assert set(inprocess_summary[key]) <= set(s[key])
    a, b = np.array(s["manipulation"]["final_error"]), np.array(
        inprocess_summary["manipulation"]["final_error"])
    assert np.hypot(*(a[:2] - b[:2])) <= 0.05
    # the same plan (from telemetry-quantised start poses) ...
    assert np.allclose(s["pose_generation"]["poses"],
                       inprocess_summary["pose_generation"]["poses"], atol=0.02)
    # ... but ArduPilot boats latch a few centimetres from their planned points, differently
    # through a link with latency than in process, and the move's settle time follows the
    # attachment geometry and the link: the PD at the paper's gains swings a little longer
    # through the delays of a sped-up link on a busy machine (14-25 s against 15.2 s in
    # process at load ~6.5 on 2 cores). Within a factor of 2: it settles as the in-process
    # run does, not after minutes of hold/manipulate flips (135 s before the simulator
    # stopped outrunning a lagging GCS, 31 s before "at rest" was judged on a window).
    st_mav = s["manipulation"]["settle_time_s"]
    st_in = inprocess_summary["manipulation"]["settle_time_s"]
    assert st_mav is not None and st_in / 2 <= st_mav <= 2 * st_in, (st_mav, st_in)
    assert "simulator ready" in proc.stderr and "SUCCESS" in proc.stderr
    assert (out / "mission.mcap").stat().st_size > 0


class _WireLog:
    """Every MAVLink message the simulator handles, with simulation time and sender."""

    def __init__(self, server: SimulatorServer) -> None:
        self.rows: list[tuple[float, str, int, int, str, dict]] = []
        original = server._dispatch

        def dispatch(ep, msg, mtype):  # noqa: ANN001, ANN202
            self.rows.append((server.world.time_s, ep.name, msg.get_srcSystem(),
                              msg.get_srcComponent(), mtype, msg.to_dict()))
            return original(ep, msg, mtype)

        server._dispatch = dispatch  # type: ignore[method-assign]

    def of(self, mtype: str, vessel: str | None = None) -> list[tuple]:
        return [r for r in list(self.rows) if r[4] == mtype and (vessel is None or r[1] == vessel)]


def _config_for(server: SimulatorServer, tmp_path: Path) -> Path:
    text = PAPER_CONFIG.read_text()
    ports = server.ports()
    for v in server.cfg.vessels:
        text = re.sub(rf"(\nsysid = {v.sysid}\n)",
                      rf'\1connection = "udpout:127.0.0.1:{ports[v.name]}"\n', text, count=1)
    text = text.replace("tracker_sysid = 100",
                        f'tracker_sysid = 100\ntracker_connection = "udpout:127.0.0.1:'
                        f'{ports["tracker"]}"')
    p = tmp_path / "wire.toml"
    p.write_text(text)
    return p


def _check_left_safe(server: SimulatorServer, wire: _WireLog, cfg: MissionConfig) -> None:
    """Every vessel left at zero throttle in HOLD, still latched."""
    with server.lock:
        for i, ap in enumerate(server.autopilots):
            assert ap.mode == ROVER_MODE_NUMBERS["HOLD"], (i, ap.mode)
            assert server.world.vessel_thrust(i) == 0.0
            assert server.world.is_latched(i)
        # docked through the real link without driving into the hull or each other (the
        # world does not stop a boat at the hull: telemetry age lets it run a few cm past)
        assert server.world.stats.max_hull_intrusion_m < 0.15, server.world.stats
        assert server.world.stats.contact_events == 0, server.world.stats
    for v in cfg.vessels:
        mcs = wire.of("MANUAL_CONTROL", v.name)
        assert mcs[-1][5]["z"] == 0


def _check_gcs_identity_and_heartbeat(wire: _WireLog) -> None:
    """GCS identity (sysid 255) and heartbeat rate (simulation time)."""
    hbs = [r for r in wire.of("HEARTBEAT", "asv1")]
    assert hbs and all((r[2], r[3]) == (255, 190) for r in hbs)
    span = hbs[-1][0] - hbs[0][0]
    rate = (len(hbs) - 1) / span
    assert 0.7 <= rate <= 1.5, rate
    for mtype in ("SET_POSITION_TARGET_LOCAL_NED", "MANUAL_CONTROL", "COMMAND_LONG"):
        assert all(r[2] == 255 for r in wire.of(mtype)), mtype


def _check_approach_setpoints(wire: _WireLog, cfg: MissionConfig) -> None:
    """Setpoints at >= 10 Hz (simulation time) while a vessel approaches."""
    for v in cfg.vessels:
        first_throttle = wire.of("MANUAL_CONTROL", v.name)[0][0]
        sp = [r for r in wire.of("SET_POSITION_TARGET_LOCAL_NED", v.name)
              if r[0] < first_throttle]  # the approach (close() adds a zero setpoint)
        assert len(sp) > 20, v.name
        times = np.array([r[0] for r in sp])
        rate = (len(times) - 1) / (times[-1] - times[0])
        assert rate >= 10.0, (v.name, rate)
        assert np.max(np.diff(times)) < 1.0  # never near the 3 s guided timeout
        # velocity setpoints (3527) or, to stop or wait, heading + speed (2503); a zero
        # velocity vector never goes to a free boat (ArduPilot would steer it north)
        assert all(r[5]["type_mask"] in (3527, 2503) and r[5]["target_system"] == v.sysid
                   for r in sp)
        assert all(math.hypot(r[5]["vx"], r[5]["vy"]) > 0 for r in sp
                   if r[5]["type_mask"] == 3527), v.name
        # each stamped with the vessel's own clock of the newest telemetry the GCS had (no
        # reboot here: boot time is simulation time), never ahead of it; mostly fresh
        view_lag = times - np.array([r[5]["time_boot_ms"] for r in sp]) / 1000.0
        assert np.all(view_lag >= -0.002), (v.name, view_lag.min())
        assert np.median(view_lag) < GCS_VIEW_LAG_SIM_S, (v.name, np.median(view_lag))


def _check_throttle_is_the_recorded_thrust(wire: _WireLog, cfg: MissionConfig, out: Path) -> None:
    """Throttle on the wire = the allocator's thrust through the (linear) throttle map."""
    rec = read_mission(out / "mission.mcap")
    sent: dict[int, list[int]] = {i: [] for i in range(len(cfg.vessels))}
    for _state, commands, _phase, _extra in rec.ticks:
        for i, c in commands:
            if type(c).__name__ == "ThrustCommand":
                v = cfg.vessels[i]
                assert v.throttle_map.kind == "linear", v.name
                sent[i].append(_linear_throttle_z(
                    c.thrust_n, v.forward_thrust_limit_n, v.reverse_thrust_limit_n,
                    v.throttle_map.deadzone_us))
    for i, v in enumerate(cfg.vessels):
        got = [r[5]["z"] for r in wire.of("MANUAL_CONTROL", v.name)]
        assert all(r[5]["target"] == v.sysid for r in wire.of("MANUAL_CONTROL", v.name))
        expected = sent[i]
        assert any(z != 0 for z in expected)
        # the wire carries exactly the recorded commands, then close()'s zeros
        assert got[:len(expected)] == expected, v.name
        assert all(z == 0 for z in got[len(expected):])


def test_on_the_wire_and_sigterm(tmp_path: Path) -> None:
    speedup = 5.0
    cfg = load_config(PAPER_CONFIG)
    server = SimulatorServer(cfg, speedup=speedup, base_port=0, startup_delay_s=2.0)
    wire = _WireLog(server)
    server.start()
    gcs = None
    try:
        conf = _config_for(server, tmp_path)
        out = tmp_path / "run"
        gcs = subprocess.Popen(
            [sys.executable, "-m", "gcs", "run", "--config", str(conf), "--speedup",
             str(speedup), "--out", str(out), "--no-figures", "--no-zenoh"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env())

        def manipulating_for(seconds: float) -> Callable[[], bool]:
            def check() -> bool:
                assert gcs.poll() is None, gcs.communicate()[1][-3000:]
                mc = [r for r in wire.of("MANUAL_CONTROL") if r[5]["z"] != 0]
                return bool(mc) and server.sim_time_s - mc[0][0] > seconds
            return check

        _poll(manipulating_for(4.0), 120, "the mission to push the object for 4 s")
        gcs.send_signal(signal.SIGTERM)
        _stdout, stderr = gcs.communicate(timeout=30)
        assert gcs.returncode == 143, stderr[-3000:]
        assert "Traceback" not in stderr

        _check_left_safe(server, wire, cfg)
        _check_gcs_identity_and_heartbeat(wire)
        _check_approach_setpoints(wire, cfg)
        _check_throttle_is_the_recorded_thrust(wire, cfg, out)
        assert math.isfinite(server.sim_time_s)
    finally:
        if gcs is not None and gcs.poll() is None:
            gcs.kill()
            gcs.wait()
        server.stop()
