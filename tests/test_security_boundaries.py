"""Every number checked at the boundary: telemetry, UDP source addresses, setpoints, goals,
the simulator's parameters, peers and SETUP_SIGNING, Zenoh's remote goals (issue 10)."""

from __future__ import annotations

import dataclasses
import math
import socket
import time
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.config import ConfigError, ThrottleMap, load_config, parse_config
from asv_interface.signing import SecureMAVLink, generate_key
from gcs.goals import GoalInbox, parse_goal
from gcs.link import VesselLink
from gcs.link_io import open_mavlink2
from gcs.telemetry import TelemetryCache
from gcs.vessel import ThrustCommand, VelocityCommand
from tests.conftest import PAPER_CONFIG
from tests.security_support import SendRecorder
from tests.test_link_fakes import FakeAutopilot, poll
from vehicle_sim.mavlink_server import SimulatorServer

pytestmark = pytest.mark.integration


ENC = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


def _decoded(msg: Any) -> Any:
    dec = mavlink2.MAVLink(None)
    return dec.parse_buffer(msg.pack(ENC))[0]


# --- telemetry ---------------------------------------------------------------------------
def test_attitude_yaw_nan_is_dropped_and_counted_not_a_crash() -> None:
    cache = TelemetryCache()
    assert cache.update(_decoded(ENC.attitude_encode(0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)), 1.0)
    good = cache.snapshot(1.0).theta_rad
    for yaw in (math.nan, math.inf, 1e30):
        assert not cache.update(_decoded(ENC.attitude_encode(0, 0, 0, yaw, 0, 0, 0)), 2.0)
    assert not cache.update(_decoded(ENC.attitude_encode(0, 0, 0, 0.5, 0, 0, math.nan)), 2.0)
    assert cache.snapshot(3.0).theta_rad == good
    assert cache.rejected == {"ATTITUDE": 4}


def test_out_of_range_positions_are_dropped() -> None:
    from asv_interface.frames import GeodeticOrigin

    cache = TelemetryCache(GeodeticOrigin(38.9786, -76.48, 0.0))
    bad = [
        ENC.global_position_int_encode(0, 2_000_000_000, 0, 0, 0, 0, 0, 0, 0),  # lat > 90
        ENC.global_position_int_encode(0, 389786000, -764800000, 0, 0, 0, 0, 0, 36000),
        ENC.global_position_int_encode(0, 389786000, -764800000, 0, 0, 32000, 32000, 0, 0),
        ENC.local_position_ned_encode(0, math.nan, 0, 0, 0, 0, 0),
        ENC.local_position_ned_encode(0, 1e9, 0, 0, 0, 0, 0),
        ENC.gps_global_origin_encode(2_000_000_000, 0, 0),
    ]
    for m in bad:
        assert not cache.update(_decoded(m), 1.0), m
    snap = cache.snapshot(1.0)
    assert snap.position_world_m is None and snap.ekf_origin is None
    assert cache.rejected_total == len(bad)


_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=32)
_I32 = st.integers(-2**31, 2**31 - 1)


@settings(max_examples=150, deadline=None)
@given(kind=st.sampled_from(["att", "gpi", "lpn", "origin"]),
       f=st.lists(_FLOATS, min_size=7, max_size=7), i=st.lists(_I32, min_size=4, max_size=4),
       hdg=st.integers(0, 65535), v=st.lists(st.integers(-32768, 32767), min_size=2,
                                                max_size=2))
def test_random_telemetry_never_raises_and_never_gives_a_non_finite_pose(
        kind: str, f: list[float], i: list[int], hdg: int, v: list[int]) -> None:
    from asv_interface.frames import GeodeticOrigin

    cache = TelemetryCache(GeodeticOrigin(38.9786, -76.48, 0.0))
    base = [ENC.attitude_encode(0, 0, 0, 0.3, 0, 0, 0),
            ENC.global_position_int_encode(0, 389786000, -764800000, 0, 0, 0, 0, 0, 9000),
            ENC.gps_global_origin_encode(389786000, -764800000, 0),
            ENC.local_position_ned_encode(0, 1.0, 2.0, 0, 0, 0, 0)]
    msg = {
        "att": lambda: ENC.attitude_encode(0, *f[:6]),
        "gpi": lambda: ENC.global_position_int_encode(0, i[0], i[1], i[2], i[3], v[0], v[1], 0,
                                                      hdg),
        "lpn": lambda: ENC.local_position_ned_encode(0, *f[:6]),
        "origin": lambda: ENC.gps_global_origin_encode(i[0], i[1], i[2]),
    }[kind]()
    for m in [*base, msg]:
        cache.update(_decoded(m), 1.0)
    snap = cache.snapshot(1.5)
    if snap.pose_world is not None:
        assert np.all(np.isfinite(snap.pose_world))
    if snap.velocity_world_mps is not None:
        assert np.all(np.isfinite(snap.velocity_world_mps))


def test_a_link_survives_a_nan_attitude_from_its_vehicle() -> None:
    fake = FakeAutopilot(sysid=1, heartbeat_hz=20.0)
    link = VesselLink(fake.connection, target_sysid=1, heartbeat_hz=20.0)
    try:
        poll(lambda: link.heard, what="heard")
        fake.send_attitude(0.25)
        poll(lambda: link.telemetry.snapshot(time.monotonic()).theta_rad is not None)
        for _ in range(3):
            fake.send_attitude(math.nan)
        poll(lambda: link.stats().telemetry_rejected >= 3, what="NaN counted")
        assert link.receiving
        fake.send_attitude(0.5)
        poll(lambda: abs(link.telemetry.snapshot(time.monotonic()).theta_rad
                         - (math.pi / 2 - 0.5)) < 1e-6, what="good attitude after NaN")
    finally:
        link.close()
        fake.close()


# --- source addresses ----------------------------------------------------------------------
def _stranger(port: int, sysid: int = 1, n: int = 5) -> SecureMAVLink:
    mav = SecureMAVLink(None, srcSystem=sysid, srcComponent=1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    for _ in range(n):
        s.sendto(mav.heartbeat_encode(11, 3, 0, 4, 4).pack(mav), ("127.0.0.1", port))
    s.close()
    return mav


def test_udpout_link_takes_nothing_from_a_stranger_address() -> None:
    fake = FakeAutopilot(sysid=1)  # silent: never sends on its own
    link = VesselLink(fake.connection, target_sysid=1, heartbeat_hz=20.0)
    try:
        poll(lambda: fake.received, what="first heartbeat out")
        local = link._conn.port.getsockname()
        assert local[0] == "127.0.0.1"  # bound to loopback, not 0.0.0.0
        _stranger(local[1], sysid=1)
        time.sleep(0.2)  # nothing to poll for: we check that nothing arrived
        assert not link.heard and link.stats().messages_rx == 0
        fake.send_heartbeat()
        poll(lambda: link.heard, what="the real peer heard")
    finally:
        link.close()
        fake.close()


def test_udpin_link_locks_onto_the_first_peer() -> None:
    link = VesselLink("udpin:127.0.0.1:0", target_sysid=1, heartbeat_hz=20.0)
    port = link._conn.port.getsockname()[1]
    try:
        real = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        real.bind(("127.0.0.1", 0))
        mav = SecureMAVLink(None, srcSystem=1, srcComponent=1)
        real.sendto(mav.heartbeat_encode(11, 3, 0, 15, 4).pack(mav), ("127.0.0.1", port))
        poll(lambda: link.heard, what="first peer heard")
        assert link.stats().peer == f"127.0.0.1:{real.getsockname()[1]}"
        _stranger(port, sysid=1, n=4)
        poll(lambda: link.stats().foreign_address_rx == 4, what="stranger counted")
        assert link.telemetry.snapshot(time.monotonic()).mode == "GUIDED"  # not HOLD (4)
        real.close()
    finally:
        link.close()


# --- setpoints: finite and inside the vessel's limits by construction ----------------------
_ANY = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                 st.sampled_from([3.4e38, -3.4e38, 1e308, -0.0, 0.0]))


@settings(max_examples=200, deadline=None)
@given(vx=_ANY, vy=_ANY, thrust=_ANY, idx=st.integers(0, 3),
       max_speed=st.floats(0.1, 5.0), fwd=st.floats(1.0, 2000.0), rev=st.floats(1.0, 2000.0),
       dz=st.floats(0.0, 200.0), curve=st.booleans())
def test_setpoints_leave_finite_and_inside_the_vessels_limits(
        discard_transport: Any, vx: float, vy: float, thrust: float, idx: int, max_speed: float,
        fwd: float, rev: float, dz: float, curve: bool) -> None:
    tm = (ThrottleMap("curve", (-rev, 0.0, fwd), (-1.0, 0.0, 1.0), dz) if curve
          else ThrottleMap("linear", (), (), dz))
    ch = discard_transport.vessels[idx]
    ch.vcfg = dataclasses.replace(ch.vcfg, max_speed_mps=max_speed, forward_thrust_limit_n=fwd,
                                  reverse_thrust_limit_n=rev, throttle_map=tm)
    rec = SendRecorder()
    real_send = ch.link.send
    ch.link.send = rec.send  # type: ignore[method-assign]
    try:
        discard_transport.apply([(idx, VelocityCommand(np.array([vx, vy]))),
                         (idx, ThrustCommand(thrust))])
    finally:
        ch.link.send = real_send  # type: ignore[method-assign]
    sp = [m for m in rec.msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    mc = [m for m in rec.msgs if m.get_type() == "MANUAL_CONTROL"]
    assert len(mc) == 1
    if not (math.isfinite(vx) and math.isfinite(vy)):
        # not sent at all: a zero vector instead would make Rover steer north
        assert sp == []
    else:
        assert len(sp) == 1
        assert math.isfinite(sp[0].vx) and math.isfinite(sp[0].vy)
        assert math.hypot(sp[0].vx, sp[0].vy) <= max_speed * (1 + 1e-9)
    assert -1000 <= mc[0].z <= 1000 and isinstance(mc[0].z, int)
    if not math.isfinite(thrust):
        assert mc[0].z == 0


# --- goals -----------------------------------------------------------------------------------
@pytest.mark.parametrize("payload, match", [
    ({"position_m": [1e308, 0], "heading_deg": 0}, r"goal\.position_m: outside"),
    ({"position_m": [1e6, 0], "heading_deg": 0}, r"goal\.position_m: outside"),
    ({"position_m": [1, 2], "heading_deg": 1e308}, r"goal\.heading_deg: must be within"),
    ({"position_m": [1, 2], "heading_rad": math.nan}, r"goal\.heading_rad: must be a finite"),
    ({"position_m": [1, 2], "heading_deg": 0, "speed": 1}, r"goal\.speed: unknown field"),
    ({"waypoints": [{"position_m": [1, 2], "heading_deg": 0}], "extra": 1},
     r"goal\.extra: unknown field"),
    ({"waypoints": [{"position_m": [k % 7, 0], "heading_deg": 0} for k in range(100_000)]},
     r"waypoints: 100000 given, at most 100"),
    ({"waypoints": [{"position_m": [1, 2], "heading_deg": 0, "hedding_deg": 3}]},
     r"waypoints\[0\]\.hedding_deg: unknown field"),
])
def test_bad_goals_are_rejected_naming_the_field(payload: Any, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_goal(payload)
    inbox = GoalInbox()
    inbox.submit(payload)
    [(wps, reason)] = inbox.take()
    assert wps is None and reason


def test_operating_area_polygon_and_radius_from_the_config() -> None:
    cfg = load_config(PAPER_CONFIG)
    m = dataclasses.replace(cfg.mission, operating_area_radius_m=50.0,
                            operating_area_polygon_m=((-20.0, -20.0), (20.0, -20.0),
                                                      (20.0, 20.0), (-20.0, 20.0)),
                            max_goal_waypoints=2)
    assert len(parse_goal({"position_m": [-5, -10], "heading_deg": 180}, m)) == 1
    with pytest.raises(ValueError, match="operating_area_polygon_m"):
        parse_goal({"position_m": [30, 0], "heading_deg": 0}, m)
    with pytest.raises(ValueError, match="operating_area_radius_m"):
        parse_goal({"position_m": [45, 45], "heading_deg": 0}, m)
    with pytest.raises(ValueError, match="at most 2"):
        parse_goal({"waypoints": [{"position_m": [0, 0], "heading_deg": 0}] * 3}, m)


def test_remote_goals_are_off_unless_the_config_enables_them() -> None:
    from gcs.cli_mission import remote_goals

    cfg = load_config(PAPER_CONFIG)
    assert cfg.bus.remote_goals is False

    class _Bus:
        locators = ["tcp/127.0.0.1:1"]
        subscribed: list[str] = []

        def key(self, suffix: str) -> str:
            return f"swarm/{suffix}"

        @property
        def session(self) -> Any:
            bus = self

            class _S:
                def declare_subscriber(self, key: str, _cb: Any) -> None:
                    bus.subscribed.append(key)
            return _S()

    assert remote_goals(cfg, _Bus()) is None and _Bus.subscribed == []
    on = dataclasses.replace(cfg, bus=dataclasses.replace(cfg.bus, remote_goals=True))
    inbox = remote_goals(on, _Bus())
    assert isinstance(inbox, GoalInbox) and _Bus.subscribed == ["swarm/mission/goal"]
    assert inbox.limits is on.mission


# --- the simulator ---------------------------------------------------------------------------
@pytest.fixture
def sim() -> Any:
    cfg = load_config(PAPER_CONFIG)
    server = SimulatorServer(cfg, speedup=1.0, base_port=0, host="127.0.0.1",
                             startup_delay_s=0.0).start()
    yield server
    server.stop()


class _Gcs:
    """A raw UDP MAVLink peer of one simulator socket."""

    def __init__(self, port: int, sysid: int = 255) -> None:
        self.conn = open_mavlink2(f"udpout:127.0.0.1:{port}", sysid, 190)
        self.sock = self.conn.port
        self.sock.bind(("127.0.0.1", 0))

    def send(self, msg: Any) -> None:
        self.conn.mav.send(msg)

    def recv_all(self, wait_s: float = 0.3) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            m = self.conn.recv_msg()
            if m is None:
                time.sleep(0.005)
                continue
            if m.get_type() != "BAD_DATA":
                out.append(m)
        return out

    def close(self) -> None:
        self.conn.close()


def test_simulator_refuses_out_of_range_parameters(sim: Any) -> None:
    g = _Gcs(sim.ports()["asv1"])
    slew = sim.call(lambda: sim.autopilots[0].params["MOT_SLEWRATE"])
    try:
        g.send(g.conn.mav.param_set_encode(1, 1, b"RC3_DZ", -600.0, 9))
        g.send(g.conn.mav.param_set_encode(1, 1, b"SYSID_MYGCS", 0.0, 9))
        g.send(g.conn.mav.param_set_encode(1, 1, b"MOT_SLEWRATE", 5000.0, 9))
        g.send(g.conn.mav.param_set_encode(1, 1, b"RC3_DZ", 45.0, 9))
        poll(lambda: sim.counters["asv1"].get("param_sets", 0) == 4, what="4 sets")
        p = sim.call(lambda: dict(sim.autopilots[0].params.items()))
        assert p["RC3_DZ"] == 45.0 and p["SYSID_MYGCS"] == 255.0 and p["MOT_SLEWRATE"] == slew
        assert sim.counters["asv1"]["param_rejected"] == 3
        texts = [m.text for m in g.recv_all() if m.get_type() == "STATUSTEXT"]
        assert any("RC3_DZ" in t for t in texts), texts
    finally:
        g.close()


def test_simulator_serves_every_heartbeat_peer_and_a_stray_packet_diverts_nothing(
        sim: Any) -> None:
    port = sim.ports()["asv1"]
    a, b, stray = _Gcs(port), _Gcs(port, sysid=254), _Gcs(port, sysid=77)
    try:
        a.send(a.conn.mav.heartbeat_encode(6, 8, 0, 0, 4))
        b.send(b.conn.mav.heartbeat_encode(6, 8, 0, 0, 4))
        time.sleep(0.1)
        stray.send(stray.conn.mav.param_request_read_encode(1, 1, b"RC3_DZ", -1))
        ra, rb, rs = a.recv_all(1.5), b.recv_all(0.1), stray.recv_all(0.1)
        for got in (ra, rb):
            kinds = {m.get_type() for m in got}
            assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"} <= kinds, kinds
        # the stray sender gets its answer, and only that: no telemetry stream
        assert [m.get_type() for m in rs] == ["PARAM_VALUE"], [m.get_type() for m in rs]
    finally:
        for g in (a, b, stray):
            g.close()


def test_simulator_setup_signing_then_unsigned_is_ignored(sim: Any) -> None:
    key = generate_key()
    g = _Gcs(sim.ports()["asv2"])
    try:
        g.send(g.conn.mav.setup_signing_encode(2, 1, list(key), 1))
        poll(lambda: sim.counters["asv2"].get("signing_setups", 0) == 1)
        g.send(g.conn.mav.param_set_encode(2, 1, b"RC3_DZ", 55.0, 9))  # unsigned: ignored
        poll(lambda: sim.counters["asv2"]["sig_rejected_unsigned"] >= 1)
        g.conn.mav.enable_signing(key, link_id=5)
        g.send(g.conn.mav.param_set_encode(2, 1, b"RC3_DZ", 65.0, 9))
        poll(lambda: sim.call(lambda: sim.autopilots[1].params["RC3_DZ"]) == 65.0)
        # another key, unsigned or signed with the wrong key, cannot replace it
        evil = _Gcs(sim.ports()["asv2"], sysid=255)
        evil.send(evil.conn.mav.setup_signing_encode(2, 1, [9] * 32, 1))
        evil.conn.mav.enable_signing(generate_key(), link_id=5)
        evil.send(evil.conn.mav.setup_signing_encode(2, 1, [9] * 32, 1))
        poll(lambda: sim.counters["asv2"]["sig_rejected_bad_signature"] >= 1)
        evil.close()
        assert sim.counters["asv2"]["signing_setups"] == 1
        assert sim.call(lambda: sim._endpoints[1].decoder.signing.secret_key) == key
    finally:
        g.close()


def test_simulator_refuses_setup_signing_while_armed(sim: Any) -> None:
    sim.call(lambda: setattr(sim.autopilots[0], "armed", True)
             if not callable(getattr(type(sim.autopilots[0]), "armed", None)) else None)
    if not sim.call(lambda: sim.autopilots[0].armed):
        pytest.skip("autopilot model has no settable armed flag")
    g = _Gcs(sim.ports()["asv1"])
    try:
        g.send(g.conn.mav.setup_signing_encode(1, 1, list(generate_key()), 1))
        poll(lambda: sim.counters["asv1"].get("signing_setups_refused", 0) == 1)
        assert not sim.call(lambda: sim._endpoints[0].signed)
    finally:
        g.close()


# --- Zenoh beyond loopback -------------------------------------------------------------------
def _bus_cfg(**bus: Any) -> Any:
    import tomllib

    raw = tomllib.loads(PAPER_CONFIG.read_text())
    raw["bus"].update(bus)
    return parse_config(raw, source=str(PAPER_CONFIG))


def test_listening_beyond_loopback_needs_authentication(tmp_path: Any) -> None:
    with pytest.raises(ConfigError, match=r"bus\.listen\[0\]: .* beyond loopback"):
        _bus_cfg(listen=["tcp/0.0.0.0:7447"])
    d = tmp_path / "peers.txt"
    d.write_text("ops:secret\n")
    assert _bus_cfg(listen=["tcp/0.0.0.0:7447"], auth_dictionary_file=str(d)).bus.listen
    assert _bus_cfg(listen=["tcp/0.0.0.0:7447"], insecure_remote=True).bus.insecure_remote
    assert _bus_cfg(listen=["tcp/127.0.0.1:0"]).bus.listen == ("tcp/127.0.0.1:0",)


def test_zenoh_user_password_keeps_strangers_out(tmp_path: Any) -> None:
    from gcs.bus import TelemetryBus, open_session, session_locators

    d = tmp_path / "peers.txt"
    d.write_text("ops:s3cret\n")
    good, bad = tmp_path / "good.pw", tmp_path / "bad.pw"
    good.write_text("s3cret\n")
    bad.write_text("guess\n")
    sec = dataclasses.replace(load_config(PAPER_CONFIG).bus, auth_dictionary_file=str(d),
                              auth_user="ops", auth_password_file=str(good))
    with TelemetryBus("authtest", listen=["tcp/127.0.0.1:0"], security=sec) as bus:
        where = [loc for loc in bus.locators if loc.startswith("tcp/127.0.0.1")][0]
        ok = open_session(connect=[where], require_connect=True, security=sec)
        ok.close()
        from gcs.bus import BusError

        wrong = dataclasses.replace(sec, auth_password_file=str(bad), auth_dictionary_file="")
        with pytest.raises(BusError):
            s = open_session(connect=[where], require_connect=True, security=wrong)
            s.close()
        anonymous = dataclasses.replace(sec, auth_user="", auth_password_file="",
                                        auth_dictionary_file="")
        with pytest.raises(BusError):
            s = open_session(connect=[where], require_connect=True, security=anonymous)
            s.close()
        assert session_locators(bus.session)
