"""A spoofer process against a mission over real UDP (issue 10, "Done when" 1).

With signing on, the spoofer (unsigned frames, frames signed with a wrong key, and frames
captured on the link earlier and replayed) cannot arm/disarm, change mode, open a gripper,
set a parameter, install its own key, or move the ground station's view of a vessel or of
the object; the mission still succeeds and both ends count the drops. The GCS's sockets
accept datagrams from any address in this test (``udp_peer = "any"``), so signing alone
stands between the spoofer and the ground station.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asv_interface.frames import GeodeticOrigin, degrees_to_e7
from asv_interface.signing import generate_key, read_key_file
from tests.security_support import UdpMission, signed_config, start_attacker

pytestmark = [pytest.mark.slow, pytest.mark.integration]

# Docking over UDP is sensitive to scheduling jitter (x speedup in sim time) on a loaded
# 2-core machine: every run goes at 2x (the fuzzed mission, which must succeed too, does).
SPEEDUP = 2.0
SIGNED_SPEEDUP = 2.0
FAKE_XY = (50.0, 50.0)  # where the spoofer says everything is: far from any real position


def _spec(m: UdpMission, tmp_path: Path, duration_s: float) -> Path:
    cfg = m.cfg
    origin = GeodeticOrigin(*cfg.sim.geodetic_origin)
    lat, lon, _ = origin.geodetic_from_enu(np.array([FAKE_XY[0], FAKE_XY[1], 0.0]))
    spec: dict[str, Any] = {
        "sim_ports": m.ports,
        "gcs_ports": m.gcs_ports(),
        "sysids": {**{v.name: v.sysid for v in cfg.vessels},
                   "tracker": cfg.object.tracker_sysid},
        "gcs_sysid": cfg.gcs.sysid,
        "wrong_key_hex": generate_key().hex(),
        "fake_latlon_e7": [degrees_to_e7(lat), degrees_to_e7(lon)],
        "duration_s": duration_s,
        "rate_hz": 1.0,
    }
    path = tmp_path / "spoof.json"
    path.write_text(json.dumps(spec))
    return path


def _start_spoofer(m: UdpMission, tmp_path: Path, duration_s: float) -> subprocess.Popen[str]:
    return start_attacker("spoofer.py", _spec(m, tmp_path, duration_s))


class _Watch:
    """on_tick: starts the spoofer once docking is under way, and records how far the
    ground station's view strays from the simulator's truth."""

    def __init__(self, m: UdpMission, tmp_path: Path, start_at_s: float, duration_s: float,
                 replays: bool) -> None:
        self.m = m
        self.start_at_s = start_at_s
        self.replays = replays
        self.proc = _start_spoofer(m, tmp_path, duration_s)
        self.started = False
        self.max_vessel_error_m = 0.0
        self.max_object_error_m = 0.0
        self.armed_seen: set[int] = set()
        self.disarmed_after_arming: list[int] = []

    def __call__(self, mission: Any, state: Any, commands: Any) -> None:
        server = self.m.server
        if not self.started and state.time_s >= self.start_at_s:
            go: dict[str, Any] = {}
            relay = self.m.relay
            if self.replays and relay is not None:  # what an eavesdropper recorded so far
                go["replay_to_sim"] = {"asv1": [f.hex() for f in relay.to_upstream[:400]]}
                go["replay_to_gcs"] = {"asv1": [f.hex() for f in relay.from_upstream[:400]]}
            assert self.proc.stdin is not None
            self.proc.stdin.write(json.dumps(go) + "\n")
            self.proc.stdin.flush()
            self.started = True
        truth = server.call(lambda: ([server.world.vessel_pose(i).copy()
                                      for i in range(len(state.vessels))],
                                     server.world.object_pose.copy(),
                                     [ap.armed for ap in server.autopilots]))
        poses, obj, armed = truth
        for v, p in zip(state.vessels, poses, strict=True):
            if v.pose_world is not None:
                self.max_vessel_error_m = max(self.max_vessel_error_m,
                                              float(np.hypot(*(v.pose_world[:2] - p[:2]))))
        if state.object is not None:
            self.max_object_error_m = max(self.max_object_error_m, float(
                np.hypot(*(state.object.pose_world[:2] - obj[:2]))))
        if not mission.finished:
            for i, a in enumerate(armed):
                if a:
                    self.armed_seen.add(i)
                elif i in self.armed_seen and mission.phase in ("engage", "manipulate"):
                    self.disarmed_after_arming.append(i)

    def finish(self) -> str:
        assert self.started, "the mission ended before the spoofer started"
        out, err = self.proc.communicate(timeout=60)
        assert self.proc.returncode == 0, err
        return out


def test_signed_mission_ignores_a_spoofer(tmp_path: Path) -> None:
    cfg = signed_config(tmp_path, signed=True, udp_peer="any")
    keys = {v.name: read_key_file(v.signing_key_file) for v in cfg.vessels}
    m = UdpMission(cfg, speedup=SIGNED_SPEEDUP, relay_vessel="asv1")
    watch = _Watch(m, tmp_path, start_at_s=10.0, duration_s=12.0, replays=True)
    try:
        summary = m.run(on_tick=watch)
        out = watch.finish()
        sc = m.server.counters
        gcs = m.transport.link_stats()
        params = m.server.call(lambda: [(ap.params["SYSID_MYGCS"], ap.params["RC3_DZ"])
                                        for ap in m.server.autopilots])
        sim_keys = m.server.call(lambda: {ep.name: ep.decoder.signing.secret_key
                                          for ep in m.server._endpoints})
    finally:
        m.close()
    assert int(out.split()[-1]) > 1500, out
    assert summary["success"] is True, summary.get("failure")
    assert watch.disarmed_after_arming == []
    # the view never jumped to the spoofer's (50, 50), > 45 m from anything real (the
    # bound is the telemetry's age at 2 m/s with the sim 4x faster on a loaded machine)
    assert watch.max_vessel_error_m < 5.0, watch.max_vessel_error_m
    assert watch.max_object_error_m < 5.0, watch.max_object_error_m
    # parameters and keys untouched
    assert params == [(255.0, 30.0)] * len(cfg.vessels)
    assert sim_keys == keys
    # the drops are counted on both ends
    for v in cfg.vessels:
        assert sc[v.name]["sig_rejected_unsigned"] > 50, sc[v.name]
        assert sc[v.name]["sig_rejected_bad_signature"] > 50, sc[v.name]
        assert gcs[v.name]["rejected_unsigned"] > 10, gcs[v.name]
        assert gcs[v.name]["rejected_bad_signature"] > 10, gcs[v.name]
        assert gcs[v.name]["signed"] is True
    assert sc["asv1"]["sig_rejected_replayed"] > 50, sc["asv1"]
    assert gcs["asv1"]["rejected_replayed"] > 50, gcs["asv1"]
    t = gcs["tracker"]
    assert t["rejected_unsigned"] > 10 and t["rejected_bad_signature"] > 10, (t, out)
    assert not m.server.errors


def test_unsigned_spoof_is_detected_as_a_failure(tmp_path: Path) -> None:
    """Without signing the simulator obeys the spoofer's disarm / release / HOLD; the
    mission must then fail naming it, never report SUCCESS."""
    import dataclasses

    cfg = signed_config(tmp_path, signed=False)
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission,
                                                               max_duration_s=90.0))
    m = UdpMission(cfg, speedup=SPEEDUP)
    watch = _Watch(m, tmp_path, start_at_s=10.0, duration_s=3.0, replays=False)
    try:
        summary = m.run(on_tick=watch)
        watch.finish()
    finally:
        m.close()
    assert summary["success"] is False
    failure = str(summary.get("failure")).lower()
    assert any(w in failure for w in ("disarm", "release", "unlatch", "hold", "detach")), failure


def test_spoofer_frames_are_what_the_simulator_would_obey_unsigned(tmp_path: Path) -> None:
    """Guard against a vacuous spoof test: the same frames, sent to an unsigned simulator,
    do change its parameters (so in the signed test it is signing that stops them)."""
    cfg = signed_config(tmp_path, signed=False)
    m = UdpMission(cfg, speedup=SPEEDUP)
    try:
        proc = _start_spoofer(m, tmp_path, 0.5)
        _out, err = proc.communicate("{}\n", timeout=60)
        assert proc.returncode == 0, err
        params = m.server.call(lambda: [(ap.params["SYSID_MYGCS"], ap.params["RC3_DZ"])
                                        for ap in m.server.autopilots])
        sc = m.server.counters
    finally:
        m.close()
    assert all(p == (254.0, 150.0) for p in params), params
    assert all(sc[v.name]["param_sets"] > 0 for v in cfg.vessels)
    assert math.isfinite(sc["asv1"].get("setpoints_ignored", 0))


def test_unsigned_tracker_takeover_is_not_a_success(tmp_path: Path) -> None:
    """An unsigned tracker whose socket a spoofer can reach (udp_peer = "any") is told the
    object sits on the target: the mission must stop on the disagreement with the pose
    fused from the latched vessels, not report SUCCESS with the object metres away."""
    import dataclasses

    cfg = signed_config(tmp_path, signed=False, udp_peer="any")
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission,
                                                               max_duration_s=90.0))
    target = cfg.mission.waypoints_world[-1]
    m = UdpMission(cfg, speedup=SPEEDUP)
    origin = GeodeticOrigin(*cfg.sim.geodetic_origin)
    lat, lon, _ = origin.geodetic_from_enu(np.array([target[0], target[1], 0.0]))
    path = _spec(m, tmp_path, 30.0)
    spec = json.loads(path.read_text())
    spec.update(only="tracker", rate_hz=20.0, fake_latlon_e7=[degrees_to_e7(lat),
                                                               degrees_to_e7(lon)],
                fake_yaw_ned=math.pi / 2 - float(target[2]))
    path.write_text(json.dumps(spec))
    proc = start_attacker("spoofer.py", path)
    started: list[bool] = []

    def on_tick(mission: Any, state: Any, commands: Any) -> None:
        if not started and mission.phase == "manipulate":
            assert proc.stdin is not None
            proc.stdin.write("{}\n")
            proc.stdin.flush()
            started.append(True)

    try:
        summary = m.run(on_tick=on_tick)
        true_obj = m.server.call(lambda: m.server.world.object_pose.copy())
    finally:
        proc.kill()
        proc.communicate(timeout=30)
        m.close()
    assert started, "never reached manipulation"
    far = float(np.hypot(*(true_obj[:2] - target[:2])))
    # never SUCCESS with the object metres away; whether the spoofed poses reach the mission
    # at all depends on the interleaving with the real tracker's (when they do, the
    # tracker-vs-vessels cross-check stops it: test_engagement_never_parks.py)
    assert not (summary["success"] and far > 0.5), (far, summary.get("failure"))
