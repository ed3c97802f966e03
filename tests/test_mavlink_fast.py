"""asv_interface.mavlink_fast: the pre-built frame encoders give pymavlink's bytes exactly,
and a VesselLink uses them only where that holds (unsigned ``udpout:``), keeping its
sequence numbers through the wrap."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.mavlink_fast import MANUAL_CONTROL, SET_POSITION_TARGET_LOCAL_NED
from gcs.commands import VesselCommands
from gcs.link import VesselLink

u8 = st.integers(0, 255)
i16 = st.integers(-32768, 32767)
u16 = st.integers(0, 65535)
f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)


def _codec(seq: int, sysid: int, compid: int) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return mav


@settings(max_examples=300, deadline=None)
@given(seq=u8, sysid=u8, compid=u8, target=u8, x=i16, y=i16, z=i16, r=i16, buttons=u16,
       ext=st.lists(i16, min_size=8, max_size=8), buttons2=u16, enabled=u8)
def test_manual_control_frames_are_pymavlinks(seq: int, sysid: int, compid: int, target: int,
                                              x: int, y: int, z: int, r: int, buttons: int,
                                              ext: list[int], buttons2: int,
                                              enabled: int) -> None:
    mav = _codec(seq, sysid, compid)
    ref = mav.manual_control_encode(target, x, y, z, r, buttons, buttons2, enabled,
                                    *ext).pack(mav)
    values = MANUAL_CONTROL.fields(target=target, x=x, y=y, z=z, r=r, buttons=buttons,
                                   buttons2=buttons2, enabled_extensions=enabled,
                                   s=ext[0], t=ext[1], aux1=ext[2], aux2=ext[3], aux3=ext[4],
                                   aux4=ext[5], aux5=ext[6], aux6=ext[7])
    assert MANUAL_CONTROL.frame(seq, sysid, compid, values) == ref


@settings(max_examples=300, deadline=None)
@given(seq=u8, t_ms=st.integers(0, 2**32 - 1), target=u8, comp=u8, frame=u8, mask=u16,
       floats=st.lists(f32 | st.just(0.0), min_size=11, max_size=11))
def test_position_target_frames_are_pymavlinks(seq: int, t_ms: int, target: int, comp: int,
                                               frame: int, mask: int,
                                               floats: list[float]) -> None:
    mav = _codec(seq, 255, 190)
    ref = mav.set_position_target_local_ned_encode(t_ms, target, comp, frame, mask,
                                                   *floats).pack(mav)
    names = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
    values = SET_POSITION_TARGET_LOCAL_NED.fields(
        time_boot_ms=t_ms, target_system=target, target_component=comp,
        coordinate_frame=frame, type_mask=mask, **dict(zip(names, floats, strict=True)))
    assert SET_POSITION_TARGET_LOCAL_NED.frame(seq, 255, 190, values) == ref


def test_all_zero_payload_keeps_one_byte() -> None:
    mav = _codec(7, 255, 190)
    ref = mav.manual_control_encode(0, 0, 0, 0, 0, 0).pack(mav)
    assert MANUAL_CONTROL.frame(7, 255, 190, MANUAL_CONTROL.fields()) == ref


@pytest.fixture
def sink() -> Iterator[socket.socket]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    yield s
    s.close()


def _received(sink: socket.socket, count: int) -> list[bytes]:
    out = []
    while len(out) < count:
        data = sink.recv(512)
        if data[5] == 0 and data[7] == 0:  # msg id 0: the link's heartbeat
            continue
        out.append(data)
    return out


@pytest.mark.parametrize("signed", [False, True])
def test_link_sends_pymavlinks_bytes_through_the_sequence_wrap(sink: socket.socket,
                                                               signed: bool) -> None:
    key = bytes(range(32)) if signed else None
    link = VesselLink(f"udpout:127.0.0.1:{sink.getsockname()[1]}", target_sysid=9,
                      heartbeat_hz=0.01, start=False, signing_key=key)
    try:
        cmds = VesselCommands(link)
        link.mav.seq = 250
        ref = _codec(250, 255, 190)
        expected: list[bytes] = []
        for k in range(12):
            zs = [(k * 97) % 2001 - 1000, -(k * 31) % 1000]
            assert cmds.send_manual_control(zs[0], zs[1])
            ref.seq = (250 + k) % 256  # pack() does not advance it (send() does)
            expected.append(ref.manual_control_encode(9, 0, zs[1], zs[0], 0, 0).pack(ref))
        assert cmds.send_velocity_ned(0.5, -0.25)
        got = _received(sink, 13)
        assert link.mav.seq == (250 + 13) % 256
        assert [g[4] for g in got] == [(250 + k) % 256 for k in range(13)]
        if signed:  # pymavlink's own signed frames: the flag, a 13-byte signature
            assert all(g[2] & mavlink2.MAVLINK_IFLAG_SIGNED for g in got)
            rx = mavlink2.MAVLink(None)
            rx.signing.secret_key = key
            rx.signing.allow_unsigned_callback = None
            assert [m.get_type() for g in got for m in rx.parse_buffer(g) or ()] == (
                ["MANUAL_CONTROL"] * 12 + ["SET_POSITION_TARGET_LOCAL_NED"])
        else:
            assert got[:12] == expected
            m = mavlink2.MAVLink(None).parse_buffer(got[12])[0]
            assert (m.vx, m.vy, m.type_mask) == (0.5, -0.25, 3527)
        assert link.stats().messages_tx == 13
    finally:
        link.close()
