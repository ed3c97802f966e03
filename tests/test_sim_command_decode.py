"""The simulator decodes a ground station's per-tick frames (MANUAL_CONTROL,
SET_POSITION_TARGET_LOCAL_NED, HEARTBEAT) by struct, into the message pymavlink's parser
gives; a signed endpoint, a bad CRC or several frames in a datagram still go through
pymavlink."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from vehicle_sim import mavlink_endpoint
from vehicle_sim.mavlink_endpoint import (
    VESSEL_DEFAULT_INTERVALS,
    VESSEL_REQUESTABLE,
    Endpoint,
    default_streams,
)

i16 = st.integers(-32768, 32767)
u16 = st.integers(0, 65535)
f32 = st.floats(-1e6, 1e6, width=32)

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def sock() -> Iterator[socket.socket]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


def _endpoint(sock: socket.socket) -> Endpoint:
    return Endpoint("v0", 1, sock, default_streams(VESSEL_DEFAULT_INTERVALS),
                    set(VESSEL_REQUESTABLE), index=0)


def _reference(data: bytes) -> list[Any]:
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return mav.parse_buffer(data) or []


def _frames(draw: Any) -> bytes:
    tx = mavlink2.MAVLink(None, srcSystem=draw(st.integers(1, 255)),
                          srcComponent=draw(st.integers(0, 255)))
    tx.seq = draw(st.integers(0, 255))
    kind = draw(st.sampled_from(["manual", "setpoint", "heartbeat"]))
    if kind == "manual":
        msg = tx.manual_control_encode(draw(st.integers(0, 255)), draw(i16), draw(i16),
                                       draw(i16), draw(i16), draw(u16))
    elif kind == "setpoint":
        msg = tx.set_position_target_local_ned_encode(
            draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 255)),
            draw(st.integers(0, 255)), draw(st.sampled_from([1, 7, 8, 9])), draw(u16),
            *[draw(f32) for _ in range(11)])
    else:
        msg = tx.heartbeat_encode(draw(st.integers(0, 255)), draw(st.integers(0, 255)),
                                  draw(st.integers(0, 255)), draw(st.integers(0, 2**32 - 1)),
                                  draw(st.integers(0, 255)))
    return bytes(msg.pack(tx))


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_a_command_frame_decodes_as_pymavlink_decodes_it(sock: socket.socket,
                                                         data: st.DataObject) -> None:
    frame = _frames(data.draw)
    ep = _endpoint(sock)
    got = ep.parse(frame)
    ref = _reference(frame)
    assert len(got) == len(ref) == 1
    assert got[0].get_type() == ref[0].get_type()
    assert got[0].to_dict() == ref[0].to_dict()
    assert (got[0].get_srcSystem(), got[0].get_srcComponent(), got[0].get_seq()) == (
        ref[0].get_srcSystem(), ref[0].get_srcComponent(), ref[0].get_seq())
    assert ep.decoder.total_packets_received == 1


def test_the_struct_path_is_taken_and_the_rest_goes_to_pymavlink(
        sock: socket.socket, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    real = mavlink_endpoint.COMMAND_DECODER.decode

    def counting(mav: Any, data: Any) -> Any:
        m = real(mav, data)
        calls.append(m is not None)
        return m

    monkeypatch.setattr(mavlink_endpoint.COMMAND_DECODER, "decode", counting)
    tx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = bytes(tx.manual_control_encode(1, 10, -20, 500, 0, 0).pack(tx))
    ep = _endpoint(sock)
    assert [m.z for m in ep.parse(frame)] == [500] and calls == [True]
    bad = frame[:-1] + bytes([frame[-1] ^ 1])
    assert [m.get_type() for m in ep.parse(bad)] == ["BAD_DATA"]  # pymavlink's verdict
    two = frame + bytes(tx.heartbeat_encode(6, 8, 0, 0, 4).pack(tx))
    assert [m.get_type() for m in ep.parse(two)] == ["MANUAL_CONTROL", "HEARTBEAT"]
    assert calls == [True, False, False]
    ep.set_signing_key(bytes(range(32)))
    assert [m.get_type() for m in ep.parse(frame)] in ([], ["BAD_DATA"])  # unsigned: refused
    assert calls[-1] is False
