"""The MAVLink packer the simulator sends its telemetry with (asv_interface/mavlink_fast.py,
shared with the ground station) gives the bytes pymavlink's ``pack`` gives: random field
values, every sequence number and system id, signed (any key, link id, timestamp; the
timestamp then advances the same) and unsigned; and through the whole telemetry path, the
endpoint's frames with the fast messages are the frames it sent with pymavlink's, sequence
numbers wrapping past 255."""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from asv_interface import mavlink_fast as frames
from asv_interface.config import load_config
from asv_interface.signing import SecureMAVLink
from vehicle_sim.mavlink_server import SimulatorServer

pytestmark = pytest.mark.integration  # opens sockets / builds the MAVLink transport

PACKERS = [frames.GLOBAL_POSITION_INT, frames.ATTITUDE, frames.LOCAL_POSITION_NED,
           frames.HEARTBEAT, frames.VFR_HUD]
_INT_RANGES = {"B": (0, 2**8 - 1), "b": (-(2**7), 2**7 - 1), "H": (0, 2**16 - 1),
               "h": (-(2**15), 2**15 - 1), "I": (0, 2**32 - 1), "i": (-(2**31), 2**31 - 1)}


def _field_strategy(code: str) -> st.SearchStrategy[Any]:
    if code == "f":  # zeros often (they are what MAVLink 2 strips from the end)
        return st.one_of(st.just(0.0), st.floats(width=32, allow_nan=True))
    lo, hi = _INT_RANGES[code]
    return st.one_of(st.just(0), st.integers(lo, hi))


def _values(packer: frames.FramePacker) -> st.SearchStrategy[tuple[Any, ...]]:
    """Field values in the ``*_encode`` argument order (the packer's input)."""
    cls = next(c for c in M.mavlink_map.values() if c.msgname == packer.msgname)
    wire_codes = [c for c in cls.unpacker.format if c.isalpha()]
    codes = [wire_codes[list(cls.ordered_fieldnames).index(f)] for f in cls.fieldnames]
    return st.tuples(*(_field_strategy(c) for c in codes))


def _codec(sysid: int, compid: int, seq: int, key: bytes | None, link_id: int,
           timestamp: int) -> SecureMAVLink:
    mav = SecureMAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    if key is not None:
        mav.enable_signing(key, link_id=link_id)
        mav.signing.timestamp = timestamp
    return mav


@st.composite
def _case(draw: st.DrawFn) -> tuple[Any, ...]:
    packer = draw(st.sampled_from(PACKERS))
    values = draw(_values(packer))
    signed = draw(st.booleans())
    key = draw(st.binary(min_size=32, max_size=32)) if signed else None
    return (packer, values, draw(st.integers(1, 255)), draw(st.integers(0, 255)),
            draw(st.integers(0, 255)), key, draw(st.integers(0, 255)),
            draw(st.integers(0, 2**48 - 2)))


@settings(max_examples=400, deadline=None)
@given(_case())
def test_frames_are_pymavlinks_bytes(case: tuple[Any, ...]) -> None:
    packer, values, sysid, compid, seq, key, link_id, timestamp = case
    ours = _codec(sysid, compid, seq, key, link_id, timestamp)
    ref = _codec(sysid, compid, seq, key, link_id, timestamp)
    expected = getattr(ref, packer.encode_name)(*values).pack(ref)
    assert packer.pack(ours, values) == expected
    assert frames.FastMessage(packer, values).pack(_codec(
        sysid, compid, seq, key, link_id, timestamp)) == expected
    assert ours.signing.timestamp == ref.signing.timestamp
    assert ours.seq == ref.seq == seq  # packing leaves the sequence number to the sender


def test_an_all_zero_payload_keeps_one_byte() -> None:
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    values = (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    buf = frames.ATTITUDE.pack(mav, values)
    assert buf == mav.attitude_encode(*values).pack(mav) and buf[1] == 1


def test_array_messages_are_refused() -> None:
    with pytest.raises(ValueError, match="array"):
        frames.FramePacker(M.MAVLink_home_position_message)


def _frames_sent(srv: SimulatorServer, sink: socket.socket, fast: bool | str,
                 ticks: int) -> list[bytes]:
    """Every frame the endpoints send over ``ticks`` telemetry ticks, the fast way, as one
    pass (``"pass"``: :meth:`TelemetryEncoder.send_due`, the fixes in one batch) or with
    pymavlink's messages (the same world state each time: the world is not stepped)."""
    message = srv.telemetry.fast_message if fast else srv.telemetry.message
    now = srv.world.time_s
    out: list[bytes] = []
    for ep in srv._all_endpoints():
        ep.encoder.seq = 250  # wraps within the run
        for st_ in ep.streams.values():
            st_.next_due_s = now
        ep.next_due_s = -np.inf
    for k in range(ticks):
        if fast == "pass":
            srv.telemetry.send_due(srv._all_endpoints(), now + 0.02 * k)
        for ep in srv._all_endpoints() if fast != "pass" else ():
            ep.send_due_telemetry(now + 0.02 * k, message)
        while True:
            try:
                out.append(sink.recv(2048))
            except BlockingIOError:
                break
    return out


@contextmanager
def _fixed_server(config_path: Any) -> Iterator[tuple[SimulatorServer, socket.socket]]:
    """The paper's simulator started (sockets bound), its thread stopped, stepped by hand
    for 3 s (GPS fix, EKF origin and home set); with a non-blocking loopback sink socket
    for the endpoints to send to. Both closed on exit."""
    srv = SimulatorServer(load_config(config_path), base_port=0, startup_delay_s=0.0)
    srv.start()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        srv._stop_event.set()
        assert srv._thread is not None
        srv._thread.join()
        for _ in range(300):
            srv._step()
        sink.bind(("127.0.0.1", 0))
        sink.setblocking(False)
        yield srv, sink
    finally:
        sink.close()
        srv.stop()


def test_the_endpoints_send_the_same_frames_either_way(paper_config_path: Any) -> None:
    with _fixed_server(paper_config_path) as (srv, sink):
        for i, ep in enumerate(srv._all_endpoints()):
            ep.peer = sink.getsockname()
            for mid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE,
                        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                if mid in ep.streams:
                    ep.set_interval(mid, 20_000.0, 0.0)
            if i == 1:  # one signed vessel: the same signatures, timestamps in step
                ep.set_signing_key(bytes(range(32)), initial_timestamp=123_456)
        sigs = [ep.encoder.signing.timestamp for ep in srv._all_endpoints()]
        slow = _frames_sent(srv, sink, False, 60)
        for ep, t in zip(srv._all_endpoints(), sigs, strict=True):
            if ep.signed:
                ep.encoder.signing.timestamp = t
        fast = _frames_sent(srv, sink, True, 60)
        for ep, t in zip(srv._all_endpoints(), sigs, strict=True):
            if ep.signed:
                ep.encoder.signing.timestamp = t
        batched = _frames_sent(srv, sink, "pass", 60)
    types = {struct.unpack_from("<I", f[7:10] + b"\0")[0] for f in slow}
    assert {M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_HEARTBEAT} <= types
    assert any(f[2] & M.MAVLINK_IFLAG_SIGNED for f in slow)
    assert {f[4] for f in slow} >= {254, 255, 0, 1}  # the sequence numbers wrapped
    assert len(slow) > 500 and fast == slow and batched == slow


def _drain(sink: socket.socket) -> list[bytes]:
    out: list[bytes] = []
    while True:
        try:
            out.append(sink.recv(2048))
        except BlockingIOError:
            return out


def test_a_pass_over_a_moving_fleet_sends_what_one_by_one_sends(
        paper_config_path: Any) -> None:
    """The world moving (hulls driven, one vessel latched to the object) between ticks:
    each tick's frames from one :meth:`TelemetryEncoder.send_due` (the fixes batched)
    are those of the endpoints one by one with pymavlink's messages."""
    with _fixed_server(paper_config_path) as (srv, sink):
        eps = srv._all_endpoints()
        for ep in eps:
            ep.peer = sink.getsockname()
            for mid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE,
                        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                if mid in ep.streams:
                    ep.set_interval(mid, 40_000.0, srv.world.time_s)
        w = srv.world
        p = w.vessel_pose(0)
        w.object_pose = np.array([p[0] - 1.6, p[1], 0.0])
        assert w.try_latch(0)[0]
        w.object_velocity = np.array([0.3, -0.2, 0.05])
        for i in range(1, w.vessel_count):
            w.set_actuators(i, 0.4 + 0.1 * i, -0.3 * i)
        _drain(sink)
        sent = 0
        for _ in range(40):
            w.step(0.02)
            now = w.time_s
            saved = [(ep.encoder.seq, ep.encoder.signing.timestamp, ep.next_due_s,
                      [(st_.next_due_s, st_.interval_s) for st_ in ep.streams.values()])
                     for ep in eps]
            for ep in eps:
                ep.send_due_telemetry(now, srv.telemetry.message)
            slow = _drain(sink)
            for ep, (seq, ts, due, streams) in zip(eps, saved, strict=True):
                ep.encoder.seq, ep.encoder.signing.timestamp, ep.next_due_s = seq, ts, due
                for st_, (d, iv) in zip(ep.streams.values(), streams, strict=True):
                    st_.next_due_s, st_.interval_s = d, iv
            srv.telemetry.send_due(eps, now)
            assert _drain(sink) == slow
            sent += len(slow)
    assert sent > 200


def _geodetic_from_ecef_8(ecef_m: np.ndarray) -> tuple[float, float, float]:
    """asv_interface.frames.geodetic_from_ecef as it was: always 8 iterations."""
    import math

    from asv_interface.frames import WGS84_A_M, WGS84_E2
    x, y, z = (float(v) for v in ecef_m)
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(8):
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
        alt = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
    return math.degrees(lat), math.degrees(lon), alt


def test_geodetic_stops_at_its_fixed_point_with_the_same_bits() -> None:
    """The telemetry's WGS84 conversion leaves its iteration once the latitude repeats
    (each iteration is a function of the latitude alone): the same floats as 8 rounds."""
    from asv_interface.frames import GeodeticOrigin, geodetic_from_ecef
    rng = np.random.default_rng(12)
    for lat0, lon0 in ((38.9786, -76.48), (0.0, 0.0), (-62.5, 170.0), (89.9, 10.0)):
        origin = GeodeticOrigin(lat0, lon0, 0.0)
        for enu in rng.uniform(-5000.0, 5000.0, (3000, 3)) * [1.0, 1.0, 0.01]:
            ecef = origin._ecef_m + origin._rotation_cached.T @ enu
            assert geodetic_from_ecef(ecef) == _geodetic_from_ecef_8(ecef)
