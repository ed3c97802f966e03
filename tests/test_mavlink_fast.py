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

pytestmark = pytest.mark.integration  # opens sockets / builds the MAVLink transport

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


# --- the decoder -------------------------------------------------------------------------
i32 = st.integers(-(2**31), 2**31 - 1)
u32 = st.integers(0, 2**32 - 1)


N_KINDS = 9  # _frames' kinds: 0-3 and 5-7 the fast decoder's types, 4 and 8 a STATUSTEXT


def _frames(draw_mav: mavlink2.MAVLink, kind: int, ints: list[int], floats: list[float]
            ) -> bytes:
    mav = draw_mav
    if kind == 0:
        return mav.global_position_int_encode(ints[0] & 0xFFFFFFFF, ints[1], ints[2], ints[3],
                                              ints[4], ints[5] % 32768, -(ints[6] % 32768),
                                              ints[7] % 32768, ints[8] & 0xFFFF).pack(mav)
    if kind == 1:
        return mav.attitude_encode(ints[0] & 0xFFFFFFFF, *floats[:6]).pack(mav)
    if kind == 2:
        return mav.local_position_ned_encode(ints[0] & 0xFFFFFFFF, *floats[:6]).pack(mav)
    if kind == 3:
        return mav.heartbeat_encode(ints[1] & 0xFF, ints[2] & 0xFF, ints[3] & 0xFF,
                                    ints[4] & 0xFFFFFFFF, ints[5] & 0xFF).pack(mav)
    if kind == 5:
        u16 = [x & 0xFFFF for x in ints]
        return mav.servo_output_raw_encode(ints[0] & 0xFFFFFFFF, ints[1] & 0xFF, *u16[:8],
                                           *u16[1:9]).pack(mav)
    if kind == 6:
        return mav.sys_status_encode(
            ints[0] & 0xFFFFFFFF, ints[1] & 0xFFFFFFFF, ints[2] & 0xFFFFFFFF, ints[3] & 0xFFFF,
            ints[4] & 0xFFFF, (ints[5] % 65536) - 32768, (ints[6] % 256) - 128,
            ints[7] & 0xFFFF, ints[8] & 0xFFFF, ints[0] & 0xFFFF, ints[1] & 0xFFFF,
            ints[2] & 0xFFFF, ints[3] & 0xFFFF, ints[4] & 0xFFFFFFFF, ints[5] & 0xFFFFFFFF,
            ints[6] & 0xFFFFFFFF).pack(mav)
    if kind == 7:
        return mav.vfr_hud_encode(floats[0], floats[1], (ints[0] % 65536) - 32768,
                                  ints[1] & 0xFFFF, floats[2], floats[3]).pack(mav)
    return mav.statustext_encode(ints[1] & 7, b"hello").pack(mav)  # not a fast type


def _same(a: object, b: object) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def _assert_same_message(fast: object, ref: object) -> None:
    assert type(fast) is type(ref)
    for name in ref._fieldnames:  # type: ignore[attr-defined]
        assert _same(getattr(fast, name), getattr(ref, name)), name
    for attr in ("_msgbuf", "_payload", "_crc", "_signed"):
        assert getattr(fast, attr) == getattr(ref, attr), attr
    # the decoder builds the message's __dict__ itself: every attribute, in pymavlink's order
    assert list(vars(fast)) == list(vars(ref))
    for attr, value in vars(ref).items():
        if attr != "_header":
            assert _same(vars(fast)[attr], value) and type(vars(fast)[attr]) is type(value), attr
    assert type(fast._header) is type(ref._header)  # type: ignore[attr-defined]
    assert list(vars(fast._header).items()) == list(vars(ref._header).items())  # type: ignore[attr-defined]


def _codec_state(mav: mavlink2.MAVLink) -> tuple:
    return (bytes(mav.buf), mav.buf_index, mav.expected_length, mav.total_bytes_received,
            mav.total_packets_received, mav.total_receive_errors, mav.have_prefix_error)


@settings(max_examples=300, deadline=None)
@given(datagrams=st.lists(st.tuples(
    st.integers(0, N_KINDS - 1), u8, u8, u8, st.lists(i32, min_size=9, max_size=9),
    st.lists(f32, min_size=6, max_size=6),
    st.sampled_from(["whole", "two", "split", "flip", "garbage"]), st.integers(0, 40)),
    min_size=1, max_size=12))
def test_decoder_gives_what_pymavlink_gives(datagrams: list) -> None:
    """A random stream (whole frames, two per datagram, frames split across datagrams,
    flipped bits, garbage) through the link's rule (fast decoder, else parse_buffer) and
    through parse_buffer alone: the same messages, the same codec state after each."""
    from asv_interface.mavlink_fast import TELEMETRY_DECODER
    from asv_interface.signing import SecureMAVLink

    fast_mav = SecureMAVLink(None, srcSystem=255, srcComponent=190)
    ref_mav = SecureMAVLink(None, srcSystem=255, srcComponent=190)
    for mav in (fast_mav, ref_mav):
        mav.robust_parsing = True
    pending = b""
    for kind, seq, sysid, compid, ints, floats, shape, cut in datagrams:
        tx = _codec(seq, sysid, compid)
        frame = _frames(tx, kind, ints, floats)
        if shape == "two":
            data = frame + _frames(tx, (kind + 1) % N_KINDS, ints, floats)
        elif shape == "split":
            k = min(cut, len(frame) - 1)
            data, pending = pending + frame[:k], frame[k:]
        elif shape == "flip":
            k = cut % len(frame)
            data = frame[:k] + bytes([frame[k] ^ (1 << (cut % 8))]) + frame[k + 1:]
        elif shape == "garbage":
            data = bytes((cut * 37 + j) & 0xFF for j in range(cut + 1))
        else:
            data, pending = pending + frame, b""
        fast = TELEMETRY_DECODER.decode(fast_mav, memoryview(data))
        got = [fast] if fast is not None else (fast_mav.parse_buffer(data) or [])
        want = ref_mav.parse_buffer(data) or []
        assert len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            if w.get_type() == "BAD_DATA":
                assert g.get_type() == "BAD_DATA" and bytes(g.data) == bytes(w.data)
            else:
                _assert_same_message(g, w)
        assert _codec_state(fast_mav) == _codec_state(ref_mav)
        assert fast_mav._verdict == ref_mav._verdict


def test_a_wrapped_send_still_sees_every_message(sink: socket.socket) -> None:
    """The run's recording (gcs/cli_runs.py) wraps ``link.send``: the fast path steps aside."""
    link = VesselLink(f"udpout:127.0.0.1:{sink.getsockname()[1]}", target_sysid=9,
                      heartbeat_hz=0.01, start=False)
    try:
        seen: list[str] = []
        send = link.send

        def recording(msg: object) -> bool:
            seen.append(msg.get_type())  # type: ignore[attr-defined]
            return send(msg)

        link.send = recording  # type: ignore[method-assign]
        cmds = VesselCommands(link)
        assert cmds.send_manual_control(100) and cmds.send_velocity_ned(0.1, 0.0)
        assert seen == ["MANUAL_CONTROL", "SET_POSITION_TARGET_LOCAL_NED"]
        assert [g[7] for g in _received(sink, 2)] == [69, 84]
    finally:
        link.close()
